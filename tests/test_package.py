"""The package's face (docs/model.md sections 9 and 10): the contract's names in `__all__`,
`import jaxemu` loads no command line, no flat name shadows a submodule, and the documented
commands still start."""
import subprocess
import sys
import types

import pytest

import jaxemu as je

SPEC9 = ["Params", "paper_params", "mars_params", "transfer_functions", "Trajectory",
         "landing_trajectory", "Gains", "default_gains", "simulate", "tracking_errors",
         "SpacecraftState", "LawInput", "DivertLanding", "monte_carlo", "identify", "linearize"]


def test_the_contracts_names_are_in_all():
    assert set(SPEC9) <= set(je.__all__)
    assert all(hasattr(je, n) for n in je.__all__)


def test_no_flat_name_shadows_a_submodule():
    subs = {n for n in dir(je) if isinstance(getattr(je, n), types.ModuleType)}
    assert subs and not subs & set(je.__all__)


def test_import_jaxemu_loads_no_command_line():
    code = ("import sys, jaxemu; bad = [m for m in sys.modules if m == 'argparse' or "
            "m.startswith(('jaxemu.cli', 'tuning'))]; print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.mark.parametrize("module", ["tuning.identify", "jaxemu.margins", "jaxemu.montecarlo",
                                    "jaxemu.launch", "tuning.evaluate", "tuning.tune", "jaxemu"])
def test_the_documented_commands_start(module):
    r = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0 and "usage" in (r.stdout + r.stderr).lower(), r.stderr[-2000:]

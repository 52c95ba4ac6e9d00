"""The package's face (docs/model.md sections 9 and 10): the contract's names in `__all__`,
`import jaxemu` loads no command line, no flat name shadows a submodule, and the documented
commands still start."""
import json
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


COMMANDS = ["tuning.identify", "jaxemu.margins", "jaxemu.montecarlo", "jaxemu.launch",
            "tuning.evaluate", "tuning.tune", "tuning.bound", "jaxemu"]

# `python -m MODULE --help` for every documented command in one fresh interpreter (runpy's
# run_module as -m runs it, one after the other): the exit code and what each printed. One
# start and one import of jax for the seven instead of seven.
_HELP_SCRIPT = r"""
import contextlib, io, json, runpy, sys
out = {}
for module in sys.argv[1:]:
    buf = io.StringIO()
    code = 0
    sys.argv = [module, "--help"]
    try:
        with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(buf):
            runpy.run_module(module, run_name="__main__", alter_sys=True)
    except SystemExit as e:
        code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    except BaseException as e:
        code, _ = 1, buf.write(repr(e))
    out[module] = {"rc": code, "output": buf.getvalue()}
print("HELP " + json.dumps(out))
"""


@pytest.fixture(scope="module")
def helps():
    r = subprocess.run([sys.executable, "-c", _HELP_SCRIPT, *COMMANDS], capture_output=True,
                       text=True, timeout=300)
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("HELP ")]
    assert r.returncode == 0 and lines, r.stderr[-2000:]
    return json.loads(lines[-1][len("HELP "):])


@pytest.mark.parametrize("module", COMMANDS)
def test_the_documented_commands_start(module, helps):
    r = helps[module]
    assert r["rc"] == 0 and "usage" in r["output"].lower(), r["output"][-2000:]

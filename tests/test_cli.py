import os
import subprocess
import sys

import numpy as np
import pytest

from jaxemu.__main__ import main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_reproduce_writes_table_and_figures(tmp_path, capsys):
    assert main(["reproduce", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    rows = [l.split() for l in out.splitlines() if l.strip().startswith(("paper", "literal", "feedback"))]
    assert len(rows) == 6
    assert "e_y: the lateral distance helicopter - spacecraft" in out      # not an alarm
    paper1 = [r for r in rows if r[0] == "paper" and r[1] == "1"][0]
    assert float(paper1[2]) == pytest.approx(3.9, rel=0.1)
    pngs = sorted(p.name for p in tmp_path.iterdir())
    assert pngs == sorted(f"trial{i}_{m}.png" for i in (1, 2) for m in ("paper", "literal", "feedback"))
    assert all((tmp_path / p).stat().st_size > 20_000 for p in pngs)


def test_reproduce_3d_writes_its_figures_and_the_feedback_rows_match_an_independent_loop(
        tmp_path, capsys):
    """`reproduce --dims 3`: six PNGs and a table whose feedback rows (default 3-D gains, the
    paper's two trials in 3-D) are the plain-NumPy implementation of section 14's loop
    (`tests/_reference3d.py`): float32 against float64, rel 1e-3. A tripwire too: one run of
    this command was seen to diverge (75 m) where every other run gives 0.18 m (docs/3d.md)."""
    from _reference3d import simulate_reference_3d, spec_params_3d
    import jaxemu as je
    from jaxemu.control.trajectory3d import TRIALS_3D
    assert main(["reproduce", "--dims", "3", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    rows = {(l.split()[0], l.split()[1]): l.split() for l in out.splitlines()
            if l.strip().startswith(("paper", "literal", "feedback"))}
    assert len(rows) == 6
    pngs = sorted(p.name for p in tmp_path.iterdir())
    assert pngs == sorted(f"trial{i}_{m}_3d.png" for i in (1, 2) for m in je.MODES)
    assert all((tmp_path / p).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and
               (tmp_path / p).stat().st_size > 50_000 for p in pngs)
    g = list(je.default_gains_3d("feedback"))
    for trial in (1, 2):
        ref = simulate_reference_3d(*TRIALS_3D[trial], g, "feedback", "linear",
                                    spec_params_3d("paper"))
        ez = float(np.max(np.abs(ref["z_h"] - ref["z_s"])))
        assert float(rows[("feedback", str(trial))][2]) == pytest.approx(ez, rel=1e-3), trial
        assert rows[("feedback", str(trial))][-1] == "False"


@pytest.mark.parametrize("args", [[], ["reproduce", "--inversion", "cubic"], ["fly"]])
def test_bad_arguments_exit_2(args):
    with pytest.raises(SystemExit) as e:
        main(args)
    assert e.value.code == 2


def test_module_help_runs():
    r = subprocess.run([sys.executable, "-m", "jaxemu", "reproduce", "--help"], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "--out" in r.stdout


# ------------------------------------------------------------ end to end, more commands

PNG = b"\x89PNG\r\n\x1a\n"
ALONG = ["-20", "0.3", "4"]          # z0 [m], phi0 [rad], tf [s]


def test_margins_cli_on_an_adaptive_file_along_a_landing(tmp_path, capsys):
    """`python -m jaxemu.margins` on an adaptive gains file (disturbance observers) with
    --along, --plot-time and --json: exit 0, the files it says it wrote are there (a PNG, the
    JSON with its keys), and the margins along the landing agree with those at hover: along
    a landing the roll loop does not change and the height loop is the hover loop with the
    heave gain times cos(phi) (docs/model.md section 13), so the roll margins along it are
    the hover ones and the worst height |GM| is at most that of its first sample, phi =
    phi0: hover's + 20 log10(1 / cos phi0) (0.4 dB)."""
    import json
    import math
    import jaxemu as je
    from jaxemu.io.gainsfile import write_gains_file
    from jaxemu.margins import main as margins_main
    g = str(tmp_path / "adaptive.json")
    write_gains_file(g, "feedback", je.default_gains("feedback"),
                     {"reference": "spacecraft", "inversion": "coupled", "adapt": "disturbance"})
    js, png = str(tmp_path / "m.json"), str(tmp_path / "along.png")
    assert margins_main([g, "--along", *ALONG, "--plot-time", png, "--json", js]) == 0
    out = capsys.readouterr().out
    assert "with the 'disturbance' adaptation in the loop" in out
    assert "along the landing (-20.0, 0.3, 4.0) (40 points):" in out    # every 10th of 400
    wrote = [l.split(" ", 1)[1] for l in out.splitlines() if l.startswith("wrote ")]
    assert sorted(wrote) == sorted([js, png])
    with open(png, "rb") as f:
        assert f.read(8) == PNG
    assert os.path.getsize(png) > 20_000
    d = json.load(open(js))
    assert set(d) == {"height", "roll", "along"}
    hover_keys = {"gain_margin_db", "phase_margin_deg", "disk_alpha", "disk_gain_range",
                  "disk_phase_deg", "delay_margin_s", "gain_crossover_rad_s",
                  "phase_crossover_rad_s", "ms", "stable", "closed_loop_poles"}
    along = d["along"]
    for loop in ("height", "roll"):
        assert set(d[loop]) == hover_keys and d[loop]["stable"] is True
        assert set(along[loop]) == {"gain_margin_db", "phase_margin_deg", "delay_margin_s",
                                    "ms", "stable"}
        assert along[loop]["stable"] is True
    # the margins along the landing against those at hover (the adaptation in the loop)
    for k in ("gain_margin_db", "phase_margin_deg", "delay_margin_s", "ms"):
        if along["roll"][k] != pytest.approx(d["roll"][k], rel=2e-3):
            raise AssertionError(f"roll {k}: {along['roll'][k]} along the landing, {d['roll'][k]} "
                           f"at hover")
    slack = -20 * math.log10(math.cos(float(ALONG[1])))
    if not along["height"]["gain_margin_db"] <= abs(d["height"]["gain_margin_db"]) + slack + 0.02:
        raise AssertionError(f"height |GM| {along['height']['gain_margin_db']} dB along the landing, "
                       f"{d['height']['gain_margin_db']} dB at hover")


def test_reproduce_uses_the_params_file(tmp_path, capsys):
    """A params file with z_w 1.5 times the paper's: every figure of the table is that of the
    changed helicopter, none that of the paper's."""
    import jaxemu as je
    from jaxemu.io.paramsfile import write_params_file
    p0 = je.paper_params()
    p1 = p0.replace(z_w=1.5 * p0.z_w)
    pf = str(tmp_path / "heli.json")
    write_params_file(pf, p1)
    assert main(["reproduce", "--params", pf, "--out", str(tmp_path / "figs")]) == 0
    rows = [l.split() for l in capsys.readouterr().out.splitlines()
            if l.strip().startswith(("paper", "literal", "feedback"))]
    assert len(rows) == 6
    cols = {2: "max_ez", 3: "rms_ez", 6: "max_ey"}           # printed to 4 digits
    for r in rows:
        mode, trial = r[0], int(r[1])
        e = lambda p: je.tracking_errors(je.simulate(je.paper_trial(trial),
                                                     je.default_gains(mode), p, mode=mode,
                                                     inversion="linear"))
        e1, e0 = e(p1), e(p0)
        for i, k in cols.items():
            assert float(r[i]) == pytest.approx(float(getattr(e1, k)), rel=1e-3), (r, k)
        # the paper's helicopter gives another row (each by 8 % or more in one column)
        assert max(abs(float(r[i]) / float(getattr(e0, k)) - 1) for i, k in cols.items()) \
            > 0.04, r
    assert len(list((tmp_path / "figs").glob("trial*.png"))) == 6

"""Bad input at every command line: a table of (command, arguments, message) run in process.

Each row must exit 2 with a one-line "error: ..." (or argparse's usage error) on stderr that
matches the row's pattern (naming the argument, the file and the row where there is one),
print no traceback, and leave the working folder exactly as it was: nothing written,
nothing half-written. The rows cover output paths whose parent is a regular file, infeasible
or below-ground landings, divert rows beyond the position-emulation envelope, malformed CSV
rows, out-of-range numbers and unknown choices.
"""
from __future__ import annotations

import os
import re

import pytest

import jaxemu as je
from jaxemu.io.gainsfile import write_gains_file

from jaxemu.cli import identify, launch, margins, montecarlo, reproduce
from tuning import bound, evaluate, tradeoff, tune

MAINS = {"evaluate": evaluate.main, "tune": tune.main, "margins": margins.main,
         "montecarlo": montecarlo.main, "launch": launch.main, "reproduce": reproduce.main,
         "tradeoff": tradeoff.main, "identify": identify.main, "bound": bound.main}

FILES = {
    "infeasible.csv": "z0,phi0,tf\n-100,0,10\n-3000,0,2\n",
    "below.csv": "z0,phi0,tf\n10,0,10\n",
    "nonnum.csv": "z0,phi0,tf\n-100,0,abc\n",
    "short.csv": "z0,phi0,tf\n-100,0,10\n-100,0\n",
    "long.csv": "z0,phi0,tf\n-100,0,10,7\n",
    "header.csv": "z,phi,t\n-100,0,10\n",
    "inf.csv": "z0,phi0,tf\n-100,inf,10\n",
    "envelope.csv": "z0,tf,y1,t_div\n-110,11,5,2\n",
    "div_infeasible.csv": "z0,tf,y1,t_div\n-50,12,500,2\n",
    "div_late.csv": "z0,tf,y1,t_div\n-50,12,5,12\n",
    "div_header.csv": "z0,tf,y\n-50,12,5\n",
    "afile": "",
}

# (command, arguments, pattern of the message); {G} feedback gains, {GP} paper gains, {GD} a
# divert gains file (reference spacecraft, track position), {X} a file in the way of a path
ROWS = [
    ("evaluate", "{G} --json {X}/a.json", r"--json .*afile is a file"),
    ("evaluate", "{G} --save-rollouts {X}/a.npz", r"--save-rollouts .*afile is a file"),
    ("evaluate", "{G} --json ok.json --save-rollouts {X}/a.npz", r"--save-rollouts"),
    ("evaluate", "{G} --json same.json --save-rollouts same.json", r"same path as --json"),
    ("evaluate", "{G} --cases infeasible.csv", r"infeasible.csv: row 2: infeasible"),
    ("evaluate", "{G} --cases below.csv", r"below.csv: row 1: needs z0 < 0"),
    ("evaluate", "{G} --cases nonnum.csv", r"nonnum.csv: row 1: tf = 'abc' is not a number"),
    ("evaluate", "{G} --cases short.csv", r"short.csv: row 2 has 2 cells, the header 3"),
    ("evaluate", "{G} --cases long.csv", r"long.csv: row 1 has 4 cells, the header 3"),
    ("evaluate", "{G} --cases header.csv", r"header.csv.*z0,phi0,tf"),
    ("evaluate", "{G} --cases inf.csv", r"inf.csv: row 1: phi0 = 'inf' is not finite"),
    ("evaluate", "{G} --cases missing.csv", r"cannot read cases file 'missing.csv'"),
    ("evaluate", "{GD} --scenarios envelope.csv", r"envelope.csv: row 1: .*envelope"),
    ("evaluate", "{GD} --scenarios div_infeasible.csv", r"div_infeasible.csv: row 1: infeasible"),
    ("evaluate", "{GD} --scenarios div_late.csv", r"div_late.csv: row 1: t_div"),
    ("evaluate", "{GD} --scenarios div_header.csv", r"div_header.csv.*missing"),
    ("evaluate", "{G} --scenarios div_late.csv", r"div_late.csv: row 1: t_div"),
    ("evaluate", "missing.json", r"cannot read gains file 'missing.json'"),
    ("evaluate", "{G} --params missing.json", r"cannot read params file 'missing.json'"),
    ("tune", "--steps 1 --batch 2 --tf 1 1 --z0 -2 -1 --out {X}/g.json", r"--out .*afile"),
    ("tune", "--steps 1 --tf 1 1 --z0 10 50 --out g.json", r"z0 range must be < 0"),
    ("tune", "--steps 1 --tf 2 2 --z0 -3000 -2000 --out g.json", r"no feasible landing"),
    ("tune", "--steps 1 --tf 5 1 --out g.json", r"tf range must be finite with lo <= hi"),
    ("tune", "--mode nosuch --out g.json", r"invalid choice: 'nosuch'"),
    ("tune", "--y1 1 5 --out g.json", r"--y1 .*--scenario divert"),
    ("tune", "--scenario divert --out g.json", r"need --reference spacecraft"),
    ("tune", "--resume --out missing.json", r"cannot read gains file 'missing.json'"),
    ("tune", "--spread identified --out g.json", r"--spread identified .*needs --robust"),
    ("tune", "--trim hover --out g.json", r"invalid choice: 'hover'"),
    ("tune", "--dims 3 --reference spacecraft --trim measured --steps 1 --batch 2 --out g.json",
     r"--trim measured is not available with --dims 3"),
    ("margins", "{G} --json {X}/m.json", r"--json .*afile is a file"),
    ("margins", "{G} --plot {X}/m.png", r"--plot .*afile is a file"),
    ("margins", "{G} --plot-time {X}/t.png --along -100 0 10", r"--plot-time .*afile"),
    ("margins", "{G} --plot-time t.png", r"--plot-time needs --along"),
    ("margins", "{G} --along 100 0 10", r"--along needs z0 < 0"),
    ("margins", "{GP}", r"'paper' gains file: margins apply to the 'feedback' law only"),
    ("montecarlo", "--gains {G} --n 4 --json {X}/mc.json", r"--json .*afile is a file"),
    ("montecarlo", "--gains {G} --n 4 --plot {X}/mc.png", r"--plot .*afile is a file"),
    ("montecarlo", "--gains {G} --n 4 --campaign {X}/c", r"--campaign .*afile is a file"),
    ("montecarlo", "--gains {G} --n 4 --campaign {X}", r"--campaign .*is a file, not a folder"),
    ("montecarlo", "--gains {G} --n 0", r"--n must be a positive integer"),
    ("montecarlo", "--gains {G} --n 4 --chunk 0", r"--chunk must be a positive integer"),
    ("montecarlo", "--gains {G} --n 4 --scenario divert", r"reference 'spacecraft'"),
    ("montecarlo", "--gains {G} --n 4 --mode paper", r"--mode paper differs"),
    ("montecarlo", "--n 4 --spread identified", r"--spread identified needs --params"),
    ("launch", "--processes 2 --port 99999 -- montecarlo --n 4 --campaign c",
     r"--port must be a TCP port"),
    ("launch", "--processes 0 -- montecarlo --n 4 --campaign c", r"--processes must be >= 1"),
    ("launch", "--processes 2 -- montecarlo --n 4", r"--campaign DIR"),
    ("launch", "--processes 2 -- tune --n 4 --campaign c", r"must be one of"),
    ("launch", "--processes 2 --grace -1 -- montecarlo --n 4 --campaign c",
     r"--grace must be 0\.\.3600 seconds, got -1"),
    ("launch", "--processes 2 --grace nan -- montecarlo --n 4 --campaign c",
     r"--grace must be 0\.\.3600 seconds, got nan"),
    ("reproduce", "reproduce --out {X}/r", r"--out .*afile is a file"),
    ("reproduce", "reproduce --out {X}", r"--out .*is a file, not a folder"),
    ("reproduce", "reproduce --params missing.json", r"cannot read params file"),
    ("tradeoff", "{GD} --json {X}/t.json", r"--json .*afile is a file"),
    ("tradeoff", "{GD} --plot {X}/t.png", r"--plot .*afile is a file"),
    ("tradeoff", "{GD} --weights 2", r"--weights must lie in \[0, 1\]"),
    ("tradeoff", "{G}", r"not tuned with --mode feedback --track position"),
    ("identify", "--synthesize {X}/s.csv --seconds 1", r"--synthesize .*afile is a file"),
    ("bound", "--z0 -300 --tf 8", r"infeasible landing: 6\|z0\|/tf\^2 = 28.12"),
    ("bound", "--z0 5", r"need --z0 < 0"),
    ("bound", "--phi0 nan", r"--phi0 must be finite"),
    ("bound", "--iters 0", r"--iters must be >= 1"),
    ("bound", "--json {X}/b.json", r"--json .*afile is a file"),
    ("bound", "--plot {X}/b.png", r"--plot .*afile is a file"),
    ("bound", "missing.json", r"cannot read gains file 'missing.json'"),
    ("bound", "--params missing.json", r"cannot read params file"),
    ("bound", "{GD}", r"tracks 'position': the bound is for the attitude track"),
    ("bound", "{G3}", r"3-D gains file: the bound is planar"),
    ("bound", "{GA}", r"adapts \('disturbance'\): the bound flies the nominal plant"),
]


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    for name, text in FILES.items():
        (d / name).write_text(text)
    g = je.default_gains("feedback")
    write_gains_file(str(d / "g.json"), "feedback", g, {"inversion": "coupled"})
    write_gains_file(str(d / "gp.json"), "paper", je.default_gains("paper"), {})
    write_gains_file(str(d / "gd.json"), "feedback", g, {
        "inversion": "coupled", "reference": "spacecraft", "track": "position"})
    write_gains_file(str(d / "g3.json"), "feedback", je.default_gains_3d("feedback"),
                     {"reference": "spacecraft"})
    write_gains_file(str(d / "ga.json"), "feedback", g, {"adapt": "disturbance"})
    return d


def _tree(d):
    return sorted((os.path.relpath(os.path.join(r, f), d), os.path.getsize(os.path.join(r, f)))
                  for r, _, fs in os.walk(d) for f in fs)


@pytest.mark.parametrize("command, args, pattern", ROWS,
                         ids=[f"{c}:{a[:40]}" for c, a, _ in ROWS])
def test_bad_input_is_refused_clearly_and_writes_nothing(workdir, monkeypatch, capsys,
                                                          command, args, pattern):
    monkeypatch.chdir(workdir)
    argv = args.format(G="g.json", GP="gp.json", GD="gd.json", G3="g3.json", GA="ga.json",
                       X="afile").split()
    before = _tree(workdir)
    try:
        code = MAINS[command](argv)
    except SystemExit as e:                     # argparse's own usage errors
        code = e.code
    err = capsys.readouterr().err
    assert code == 2, (code, err)
    assert "Traceback" not in err
    assert re.search(pattern, err), err
    assert _tree(workdir) == before, "a file was written"


def test_every_command_line_has_rows():
    assert {c for c, _, _ in ROWS} == set(MAINS)

import os
import subprocess
import sys

import pytest

from jaxemu.__main__ import main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_reproduce_writes_table_and_figures(tmp_path, capsys):
    assert main(["reproduce", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    rows = [l.split() for l in out.splitlines() if l.strip().startswith(("paper", "literal", "feedback"))]
    assert len(rows) == 6
    paper1 = [r for r in rows if r[0] == "paper" and r[1] == "1"][0]
    assert float(paper1[2]) == pytest.approx(3.9, rel=0.1)
    pngs = sorted(p.name for p in tmp_path.iterdir())
    assert pngs == sorted(f"trial{i}_{m}.png" for i in (1, 2) for m in ("paper", "literal", "feedback"))
    assert all((tmp_path / p).stat().st_size > 20_000 for p in pngs)


@pytest.mark.parametrize("args", [[], ["reproduce", "--inversion", "cubic"], ["fly"]])
def test_bad_arguments_exit_2(args):
    with pytest.raises(SystemExit) as e:
        main(args)
    assert e.value.code == 2


def test_module_help_runs():
    r = subprocess.run([sys.executable, "-m", "jaxemu", "reproduce", "--help"], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "--out" in r.stdout

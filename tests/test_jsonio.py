"""jaxemu.core.jsonio: output-path checks and all-or-none writes, against the file system."""
import os

import pytest

from jaxemu.core.jsonio import check_output_paths, png_path, write_all


def test_write_all_writes_every_file_or_none(tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "b.npz"

    def boom(f):
        f.write(b"partial")
        raise OSError("disk full")
    with pytest.raises(OSError, match="disk full"):
        write_all([(str(a), lambda f: f.write("{}"), False), (str(b), boom, True)])
    assert os.listdir(tmp_path) == []                   # no file, no temporary left behind
    a.write_text("old")
    write_all([(str(a), lambda f: f.write("new"), False), (str(b), lambda f: f.write(b"x"), True)])
    assert a.read_text() == "new" and b.read_bytes() == b"x"
    assert sorted(os.listdir(tmp_path)) == ["a.json", "b.npz"]


@pytest.mark.parametrize("kw, message", [
    (dict(json="FILE/x.json"), r"--json FILE/x.json: .*FILE is a file, not a folder"),
    (dict(json="FILE/deeper/x.json"), r"FILE is a file, not a folder"),
    (dict(out="DIR"), r"--out DIR: is a folder, not a file"),
    (dict(campaign="FILE", folders=("campaign",)), r"--campaign FILE: is a file"),
    (dict(json="same", plot="same"), r"--plot same: the same path as --json"),
])
def test_check_output_paths_refuses(tmp_path, monkeypatch, kw, message):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "FILE").write_text("")
    (tmp_path / "DIR").mkdir()
    with pytest.raises(ValueError, match=message):
        check_output_paths(**kw)
    assert sorted(os.listdir(tmp_path)) == ["DIR", "FILE"]


def test_check_output_paths_accepts_new_folders_and_none(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    check_output_paths(json="new/deeper/x.json", plot=None, campaign="c", folders=("campaign",))
    (tmp_path / "c").mkdir()
    check_output_paths(campaign="c", folders=("campaign",))
    assert sorted(os.listdir(tmp_path)) == ["c"]


def test_png_path_adds_the_extension_matplotlib_adds():
    assert png_path("fig") == "fig.png" and png_path("fig.png") == "fig.png"
    assert png_path("d/fig.svg") == "d/fig.svg"

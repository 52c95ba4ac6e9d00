"""The gains file: one module reads and writes it; a versioned schema (docs/model.md section 9)."""
import json

import numpy as np
import pytest

import jaxemu as je
from jaxemu.io import gainsfile

GAINS = dict(zip(je.Gains._fields, (0.1, 0.04, 0.05, 1.0, 0.2, 0.5, 0.0, 0.0)))


def test_round_trip_reproduces_the_tuned_system(tmp_path, params):
    path = str(tmp_path / "g.json")
    g = je.Gains(*GAINS.values())
    gainsfile.write_gains_file(path, "feedback", g, {"inversion": "coupled",
                                                     "reference": "spacecraft"},
                               config={"anything": 1})
    raw = json.load(open(path))
    assert raw["schema_version"] == gainsfile.SCHEMA_VERSION and raw["config"] == {"anything": 1}
    assert set(raw["gains"]) == set(je.Gains._fields)
    gf = gainsfile.load_gains_file(path)
    tr = je.paper_trial(2)
    a = je.simulate(tr, gf["gains"], params, mode=gf["mode"], **gf["options"])
    b = je.simulate(tr, g, params, mode="feedback", inversion="coupled", reference="spacecraft")
    np.testing.assert_array_equal(a.z_h, b.z_h)


def test_a_file_written_before_the_schema_version_is_read(tmp_path):
    """Files of the first tuner (no "schema_version") have the same layout: version 1."""
    path = tmp_path / "old.json"
    path.write_text(json.dumps({"gains": GAINS, "mode": "feedback",
                                "options": {"inversion": "coupled"}, "loss_history": [1.0]}))
    gf = gainsfile.load_gains_file(str(path))
    assert gf["schema_version"] == 1 and gf["gains"].k_coll == 0.1


@pytest.mark.parametrize("content, match", [
    ({"schema_version": 3, "gains": GAINS, "mode": "paper"}, "schema_version 3"),
    ({"gains": {**GAINS, "k_yaw": 1.0}, "mode": "paper"}, "unknown gains"),
    ({"gains": {**GAINS, "d": float("inf")}, "mode": "paper"}, "gain d must be a finite"),
    ({"gains": GAINS, "mode": "paper", "options": {"yaw_mode": 1}}, "unknown simulate option"),
    ({"gains": GAINS, "mode": "paper", "options": {"dt": True}}, "dt must be a positive"),
])
def test_bad_files_are_refused_naming_the_problem(tmp_path, content, match):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(content).replace("Infinity", "1e999"))
    with pytest.raises(gainsfile.GainsFileError, match=match):
        gainsfile.load_gains_file(str(path))


def test_writing_refuses_what_simulate_would_refuse(tmp_path):
    with pytest.raises(ValueError, match="unknown simulate option"):
        gainsfile.write_gains_file(str(tmp_path / "g.json"), "paper", je.default_gains(),
                                   {"checkpoint": 10})
    assert not (tmp_path / "g.json").exists()

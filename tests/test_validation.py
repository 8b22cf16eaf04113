"""rwhe validate / rwhe_graph.validate: cross-validation by stops, and its file."""

import json

import pytest
from conftest import SAMPLE, run_cli

from rwhe_graph import CalibrationError, validate
from rwhe_graph.sim.simulate import corner_problem, shah_protocol


def test_validate_reports_every_method_and_the_chosen_one():
    problem = corner_problem(2, seed=3, n_stops=12, robot_rotation_noise_deg=0.05,
                             robot_translation_noise_mm=0.5)
    result = validate(problem, ["rp1", "joint"], folds=4)
    doc = result.to_dict()
    assert doc["folds"] == 4 and doc["method"] == result.method == "joint"
    assert set(doc["methods"]) == {"rp1", "joint"}
    for entry in doc["methods"].values():
        assert len(entry["rms_px"]) == len(entry["predicted_rms_px"]) == 2
        assert all(0.2 < v < 3.0 for v in entry["rms_px"])
    stops = {(s["stop"], s["camera"]) for s in doc["stops"]}
    assert len(stops) == len(doc["stops"]) == sum(
        len(problem.corner_stops(n)) for n in problem.camera_names)
    assert all(s["predicted_px"] > 0 for s in doc["stops"])
    assert "rp1" in result.table() and "reported: joint" in result.table()


def test_validate_refuses_pose_only_data_and_too_few_stops():
    with pytest.raises(CalibrationError, match="board poses only"):
        validate(shah_protocol(12, seed=1))
    with pytest.raises(CalibrationError, match="too few"):
        validate(corner_problem(1, seed=1, n_stops=5))
    with pytest.raises(CalibrationError, match="unknown method"):
        validate(corner_problem(1, seed=1, n_stops=8), ["nope"])


def test_cli_writes_the_file_table_and_recording(tmp_path):
    out, rrd = tmp_path / "v.json", tmp_path / "v.rrd"
    code, text, err = run_cli("validate", SAMPLE, "--method", "rp1", "c2", "--folds", "3",
                              "-o", out, "--rerun", rrd)
    assert code == 0, err
    doc = json.loads(out.read_text())
    assert doc["folds"] == 3 and doc["method"] == "rp1" and set(doc["methods"]) == {"rp1", "c2"}
    assert "held-out prediction" in text and rrd.stat().st_size > 0

"""result.json: strict JSON (no NaN), the estimated robot poses, and read back."""

import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import SAMPLE

from rwhe_graph.errors import CalibrationError
from rwhe_graph.io.writers import STRICT_ENV, json_text
from rwhe_graph.model.geometry import invert, rotation_angle_deg
from rwhe_graph.pipeline import calibrate
from rwhe_graph.result import SavedResult, read_result


def _strict(text: str):
    """json.loads that refuses NaN and Infinity, as parsers outside Python do."""
    def refuse(constant):
        raise ValueError(f"not JSON: {constant}")

    return json.loads(text, parse_constant=refuse)


def _rwhe(*args):
    return subprocess.run([sys.executable, "-m", "rwhe_graph.app.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def joint(tmp_path_factory):
    """The sample calibrated by the joint method (rwhe calibrate -o), and the file."""
    out = tmp_path_factory.mktemp("result") / "result.json"
    proc = _rwhe("calibrate", SAMPLE, "--method", "joint", "-o", out, "-q")
    assert proc.returncode == 0, proc.stderr
    return out


def test_result_json_is_strict_json(joint):
    """The joint method records no single initial error: null, with the reason beside it
    (it was NaN, which strict parsers refuse)."""
    doc = _strict(joint.read_text())
    assert doc["optimizer"]["initial_error"] is None
    assert "re-weighted graphs" in doc["optimizer"]["initial_error_note"]
    assert doc["optimizer"]["final_error"] > 0 and "final_error_note" not in doc["optimizer"]


def test_closed_form_and_compare_json_are_strict(tmp_path):
    """A closed-form method runs no optimiser: both errors null with the reason, in
    result.json and in compare.json's results."""
    proc = _rwhe("simulate", "shah", tmp_path / "shah", "--eta", "0.02", "--seed", "4")
    assert proc.returncode == 0, proc.stderr
    proc = _rwhe("calibrate", tmp_path / "shah", "--method", "shah", "-o", tmp_path / "r.json",
                 "-q")
    assert proc.returncode == 0, proc.stderr
    optimizer = _strict((tmp_path / "r.json").read_text())["optimizer"]
    assert optimizer["initial_error"] is None and optimizer["final_error"] is None
    assert "closed-form" in optimizer["final_error_note"]
    proc = _rwhe("compare", tmp_path / "shah", "--methods", "c2", "shah", "--output-dir",
                 tmp_path, "-q")
    assert proc.returncode == 0, proc.stderr
    compared = _strict((tmp_path / "compare.json").read_text())
    assert [r["method"] for r in compared["results"]] == ["c2", "shah"]


def test_json_text_writes_null_for_non_finite_numbers(monkeypatch):
    data = {"a": float("nan"), "b": [float("inf"), np.float64(-np.inf), 1.5],
            "c": np.array([1.0, np.nan]), "d": {np.int64(3): np.float32(2.0)}, "e": True}
    monkeypatch.delenv(STRICT_ENV, raising=False)
    assert _strict(json_text(data)) == {"a": None, "b": [None, None, 1.5], "c": [1.0, None],
                                        "d": {"3": 2.0}, "e": True}
    monkeypatch.setenv(STRICT_ENV, "1")
    with pytest.raises(ValueError, match=r"\$\.a, \$\.b\[0\], \$\.b\[1\], \$\.c\[1\]"):
        json_text(data)


def test_estimated_robot_poses_in_result_json(joint):
    doc = _strict(joint.read_text())
    estimated = doc["estimated_robot_poses"]
    assert estimated["relative_to"] == "the robot's reported poses"
    from rwhe_graph.io.readers import load_dataset

    problem = load_dataset(SAMPLE)
    assert [s["stop"] for s in estimated["stops"]] == list(range(len(problem.stops)))
    for entry, stop in zip(estimated["stops"], problem.stops):
        held_T_estimated = stop.hand_T_base @ invert(np.array(entry["hand_T_base"]))
        assert np.isclose(entry["rotation_deg"], rotation_angle_deg(held_T_estimated[:3, :3]))
        np.testing.assert_allclose(entry["translation_hand"], held_T_estimated[:3, 3])
        assert np.isclose(entry["translation"], np.linalg.norm(held_T_estimated[:3, 3]))
    # The sample's robot is good to well under a degree and a millimetre.
    assert max(e["rotation_deg"] for e in estimated["stops"]) < 0.5
    assert max(e["translation"] for e in estimated["stops"]) < 3.0


def test_methods_that_keep_the_robot_poses_estimate_none():
    from rwhe_graph.sim.simulate import corner_problem

    result = calibrate(corner_problem(1, seed=2), "c2", covariance=False)
    assert result.estimated_robot_poses is None and result.robot_corrections() == {}
    assert "estimated_robot_poses" not in result.to_json()
    assert result.reprojection_residuals(estimated=True) == [{}]


def test_result_round_trip():
    from rwhe_graph.sim.simulate import corner_problem

    result = calibrate(corner_problem(2, seed=1), "joint")
    doc = result.to_json()
    saved = SavedResult.from_json(doc)
    assert saved.to_json() is doc and saved.summary() == result.summary()
    assert (saved.method, saved.mount, saved.units) == (result.method, result.mount,
                                                        result.problem.units)
    assert saved.cameras == tuple(result.problem.camera_names)
    np.testing.assert_allclose(saved.X, result.X)
    np.testing.assert_allclose(saved.world_T_base, result.world_T_base)
    for mine, theirs in zip(saved.camera_T_hand, result.camera_T_hand):
        np.testing.assert_allclose(mine, theirs)
    for (K, dist), (K0, dist0) in zip(saved.intrinsics, result.intrinsics):
        np.testing.assert_allclose(K, K0)
        np.testing.assert_allclose(dist, dist0)
    for name in result.covariance.blocks:
        np.testing.assert_allclose(saved.sigma(name).vector, result.covariance.sigma(name))
    assert saved.warnings == tuple(result.warnings)
    assert saved.estimated_robot_poses.keys() == result.estimated_robot_poses.keys()
    for i, B in result.estimated_robot_poses.items():
        np.testing.assert_allclose(saved.estimated_robot_poses[i], B, atol=1e-12)
    assert saved.metrics["rrmse_px"] == result.metrics.rrmse_px
    with pytest.raises(AttributeError, match="eye-in-hand result has world_T_base"):
        _ = saved.hand_T_board


def test_read_result_file_and_eye_to_hand(tmp_path):
    from rwhe_graph.sim.simulate import corner_problem

    result = calibrate(corner_problem(1, seed=3, mount="eye-to-hand"), "c2")
    path = tmp_path / "r.json"
    path.write_text(json_text(result.to_json()))
    saved = read_result(path)
    assert saved.mount.name == "eye-to-hand" and saved.source == str(path)
    np.testing.assert_allclose(saved.hand_T_board, result.hand_T_board)
    np.testing.assert_allclose(saved.camera_T_base[0], result.camera_T_base[0])
    assert saved.estimated_robot_poses is None


def test_read_result_refuses_what_it_cannot_use(tmp_path):
    doc = calibrate(SAMPLE, "c2", covariance=False).to_json()
    with pytest.raises(CalibrationError, match="no mount"):
        SavedResult.from_json({k: v for k, v in doc.items() if k != "mount"})
    bent = json.loads(json_text(doc))
    bent["camera_T_hand"][1][0][0] = 2.0
    with pytest.raises(CalibrationError, match=r"camera_T_hand\[1\] \(camera1\): not a rigid"):
        SavedResult.from_json(bent)
    with pytest.raises(CalibrationError, match="one 4x4 matrix per camera"):
        SavedResult.from_json(dict(doc, camera_T_hand=doc["camera_T_hand"][:1]))
    (tmp_path / "x.json").write_text("{")
    with pytest.raises(CalibrationError, match="not JSON"):
        read_result(tmp_path / "x.json")


def test_result_from_json_reads_a_document_or_a_file(tmp_path):
    """Issue 21: there was no Result.from_json."""
    from rwhe_graph import Result
    from rwhe_graph.sim.simulate import shah_protocol

    result = calibrate(shah_protocol(n_stops=10, translation_scale=1000, seed=3), "shah")
    path = tmp_path / "result.json"
    path.write_text(json_text(result.to_json()))
    for saved in (Result.from_json(result.to_json()), Result.from_json(path)):
        np.testing.assert_allclose(saved.world_T_base, result.world_T_base)
        assert saved.method == "shah"

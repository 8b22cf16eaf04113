"""The kinematic method on a simulated arm whose DH table is off (sim.arm)."""

import json

import gtsam
import numpy as np
import pytest
from conftest import run_cli

from rwhe_graph import CalibrationError, calibrate
from rwhe_graph.estimation.stats import chi2_quantile
from rwhe_graph.io.readers import native
from rwhe_graph.sim.arm import ArmConfig
from rwhe_graph.sim.simulate import corner_problem


@pytest.fixture(scope="module")
def arm():
    return corner_problem(1, seed=101, n_stops=20, arm=ArmConfig())


def _nees(result, problem):
    X, Zs = problem.mount.truth(problem.ground_truth)
    out = []
    for name, estimate, true in (("X", result.X, X), ("Z0", result.Z[0], Zs[0])):
        e = gtsam.Pose3.Logmap(gtsam.Pose3(true).inverse() * gtsam.Pose3(estimate))
        out.append(float(e @ np.linalg.solve(result.covariance.blocks[name], e)))
    return out


def test_the_kinematics_in_the_graph_beat_the_pose_only_joint_method(arm):
    """The arm's DH errors bias every pose-only method's X by millimetres; with the joint
    readings and the nominal model the graph calibrates them, and its sigmas hold the
    truth."""
    kinematic, joint = calibrate(arm, "kinematic"), calibrate(arm, "joint")
    k, j = kinematic.metrics.ground_truth, joint.metrics.ground_truth
    assert k.X.e_t < 0.8 * j.X.e_t and k.Z[0].e_t < j.Z[0].e_t, (k, j)
    assert max(_nees(kinematic, arm)) < chi2_quantile(0.95, 6), _nees(kinematic, arm)
    assert kinematic.metrics.rrmse_px[0] < 0.7 * joint.metrics.rrmse_px[0]
    robot = kinematic.to_json()["robot"]
    assert robot["corrected"]["model"] == "dh" and len(robot["corrected"]["links"]) == 6
    deviations = robot["deviations"]
    assert len(deviations) == 24 and deviations["joint1.offset"]["identified"] is False
    truth = dict(zip(arm.ground_truth["robot_parameters"], arm.ground_truth["robot_delta"]))
    for name in ("joint2.offset", "joint3.offset", "link3.a"):  # identified, and recovered
        d = deviations[name]
        assert d["identified"] and abs(d["value"] - truth[name]) < 4 * d["sigma"], (name, d)


def test_auto_takes_the_kinematics_and_predicts_new_stops_better(arm):
    """On this seed the arm's error is mild (benchmarks/README.md: 0.17-0.91, median 0.43
    of the pose-only default's held-out RMS over 10 seeds); the kinematics' own prediction
    of the held-out stops is about right."""
    result = calibrate(arm)
    assert result.method == "kinematic" and result.selection.default == "kinematic"
    scores = result.selection.scores
    assert scores["kinematic"].total_rms_px < 0.8 * scores["joint"].total_rms_px
    assert 0.7 < np.median(scores["kinematic"].ratios()) < 1.4


def test_the_kinematic_method_needs_joints():
    with pytest.raises(CalibrationError, match="joint readings"):
        calibrate(corner_problem(1, seed=1, n_stops=8), "kinematic")


def test_an_arm_dataset_round_trips_and_calibrates_from_the_cli(arm, tmp_path):
    native.write(arm, tmp_path / "arm")
    out = tmp_path / "r.json"
    code, _, err = run_cli("calibrate", tmp_path / "arm", "--method", "kinematic",
                           "-o", out)
    assert code == 0, err
    doc = json.loads(out.read_text())
    assert doc["method"] == "kinematic" and "robot" in doc

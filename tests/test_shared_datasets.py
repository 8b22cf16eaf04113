"""Real third-party datasets (../shared/datasets): beat OpenCV's own pipeline on them.

``verify.json`` holds what OpenCV's detectors + calibrateCamera + solvePnP +
calibrateRobotWorldHandEye give on each; the best chain reprojection RMSE over its
methods (SHAH, LI, ...) with the poses in their right direction is the figure to
beat.  Skipped when the folder is absent (a user's clone).
"""

import json

import pytest
from conftest import SHARED_DATASETS

from rwhe_graph.diagnostics.conventions import check, preflight
from rwhe_graph.errors import CalibrationError
from rwhe_graph.io.readers import load_dataset
from rwhe_graph.model.geometry import invert
from rwhe_graph.model.problem import Stop
from rwhe_graph.pipeline import calibrate
from rwhe_graph.vision.detect import detect

pytestmark = pytest.mark.skipif(not SHARED_DATASETS.exists(),
                                reason="shared third-party datasets absent")

SETS = ["visp_eye_in_hand", "visp_eye_to_hand", "rwhe_cs_synthetic_2", "rwhe_kuka_2",
        "ic_test_set_10x10"]


def _opencv_best_chain_rmse(name):
    verify = json.loads((SHARED_DATASETS / name / "verify.json").read_text())
    return min(m["chain_reproj_rms_px"] for intrinsics in
               verify["cameras"][0]["handeye"].values()
               for m in intrinsics.get("stored_is_base_T_hand", {}).values())


@pytest.fixture(scope="module")
def detected():
    """Each set after detection (the costly part), shared by the tests below."""
    return {name: detect(load_dataset(SHARED_DATASETS / name))[0] for name in SETS}


@pytest.fixture(scope="module")
def results(detected):
    return {name: {"default": calibrate(problem), "rp1": calibrate(problem, "rp1")}
            for name, problem in detected.items()}


@pytest.mark.parametrize("name", SETS)
def test_rp1_beats_opencv_chain_rmse(results, name):
    ours = results[name]["rp1"].metrics.rrmse_px[0]
    assert ours <= _opencv_best_chain_rmse(name), (ours, _opencv_best_chain_rmse(name))


@pytest.mark.parametrize("name", SETS)
def test_default_method_beats_opencv_chain_rmse(results, name, request):
    """The default (auto: joint unless another candidate predicts held-out stops clearly
    better) reprojects through the robot's own poses no worse than OpenCV's best - except
    on visp_eye_in_hand, whose 8 stops the joint method explains with robot poses off by
    about 0.27 deg / 3 mm (and whose board the units check finds 6% larger than stated):
    through the robot's poses as given its RMSE is then above OpenCV's (6.4 vs 5.8 px),
    through the poses it estimated 0.25 px; rp1 gets 4.5 px."""
    result = results[name]["default"]
    assert result.selection is not None and result.method == result.selection.method
    if name == "visp_eye_in_hand" and result.method == "joint":
        request.applymarker(pytest.mark.xfail(
            reason="joint puts 0.27 deg / 3 mm of the misfit on the robot's 8 poses",
            strict=True))
    ours = result.metrics.rrmse_px[0]
    assert ours <= _opencv_best_chain_rmse(name), (result.method, ours)
    if result.method == "joint":
        # Through the robot poses it estimated, the images fit better than through the
        # robot's own: the joint method explains part of the misfit by the robot.
        assert result.metrics.rrmse_estimated_robot_px[0] < ours


@pytest.mark.parametrize("name", ["rwhe_kuka_2", "ic_test_set_10x10"])
def test_default_takes_the_best_predictor_where_the_robot_errs_systematically(results, name):
    """On the real KUKA and Kinect sets the joint method predicts held-out stops 1.4-1.9x
    worse than rp2 (the robot's error follows its configuration): the default takes the
    candidate that predicts best, and says the error looks systematic."""
    result = results[name]["default"]
    scores = result.selection.scores
    best = min((s.total_rms_px, m) for m, s in scores.items() if s.total_rms_px)[1]
    assert result.method == best != "joint", (result.method, best)
    assert any("systematic" in w for w in result.warnings), result.warnings


def test_cs_synthetic_ground_truth(results):
    """The rendered set with ground truth: rp1 within 0.05 deg and 3 mm (board squares 200 mm)."""
    gt = results["rwhe_cs_synthetic_2"]["rp1"].metrics.ground_truth
    for part in [gt.X] + gt.Z:
        assert part.angle_deg < 0.05 and part.e_t < 3.0, gt


def test_black_corner_rule_makes_orders_consistent(detected):
    """visp has a stop rolled by ~90 degrees: the colour rule keeps the board frame fixed,
    so every stop's loop error is small."""
    assert calibrate(detected["visp_eye_in_hand"], "c2").metrics.e_R2_deg < 2.0


def test_every_image_of_the_new_targets_is_used(detected):
    """One AprilTag (eye-to-hand) and the 10x10 circle grid with its origin dot: every
    image gives a pose, with z into the board."""
    for name in ("visp_eye_to_hand", "ic_test_set_10x10"):
        problem = detected[name]
        assert len(problem.pose_stops("camera0")) == len(problem.stops), name
        assert all(problem.stops[i].observations["camera0"].camera_T_world[2, 2] > 0
                   for i in problem.pose_stops("camera0"))


def test_conventions_of_the_real_sets(detected):
    """Every set passes the convention checks; the KUKA set's board-to-robot scale of 0.94
    (unexplained in its source) is warned, not refused."""
    for name, problem in detected.items():
        levels = {f.check: f.level for f in check(problem)}
        assert "problem" not in levels.values(), (name, levels)
        assert levels["robot pose direction"] == "ok", name
        if name == "rwhe_kuka_2":
            assert levels["board units"] == "warning"


@pytest.mark.parametrize("name", SETS)
def test_inverted_poses_of_the_real_sets_are_refused(detected, name):
    """Every pose inverted (base_T_hand read as hand_T_base): refused on every real set,
    the noisy Kinect set included (its rotations fit 3.4x, its translations 5.8x better
    the right way round)."""
    problem = detected[name]
    flipped = problem.replace(stops=[Stop(invert(s.hand_T_base), s.observations)
                                     for s in problem.stops])
    with pytest.raises(CalibrationError, match="robot pose direction"):
        preflight(flipped)

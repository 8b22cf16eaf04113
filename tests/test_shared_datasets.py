"""Real third-party datasets (../shared/datasets): beat OpenCV's own pipeline on them.

``verify.json`` holds what findChessboardCorners + calibrateCamera + solvePnP +
calibrateRobotWorldHandEye give on each; the chain reprojection RMSE of SHAH and
LI is the figure to beat.  Skipped when the folder is absent (a user's clone).
"""

import json

import pytest

from rwhe_graph.calibrate import calibrate
from rwhe_graph.readers import load_dataset

from conftest import SHARED_DATASETS

pytestmark = pytest.mark.skipif(not SHARED_DATASETS.exists(),
                                reason="shared third-party datasets absent")

CHESSBOARD_SETS = ["visp_eye_in_hand", "rwhe_cs_synthetic_2", "rwhe_kuka_2"]


def _opencv_best_chain_rmse(name):
    verify = json.loads((SHARED_DATASETS / name / "verify.json").read_text())
    methods = verify["cameras"][0]["handeye"]["calibrated"]["stored_is_base_T_hand"]
    return min(m["chain_reproj_rms_px"] for m in methods.values())


@pytest.fixture(scope="module")
def results():
    return {name: {m: calibrate(load_dataset(SHARED_DATASETS / name), m) for m in ("c2", "rp1")}
            for name in CHESSBOARD_SETS}


@pytest.mark.parametrize("name", CHESSBOARD_SETS)
def test_rp1_beats_opencv_chain_rmse(results, name):
    ours = results[name]["rp1"].metrics.rrmse_px[0]
    assert ours < _opencv_best_chain_rmse(name), (ours, _opencv_best_chain_rmse(name))


def test_cs_synthetic_ground_truth(results):
    """The rendered set with ground truth: rp1 within 0.05 deg and 3 mm (board squares 200 mm)."""
    gt = results["rwhe_cs_synthetic_2"]["rp1"].metrics.ground_truth
    for part in [gt.X] + gt.Z:
        assert part.angle_deg < 0.05 and part.e_t < 3.0, gt


def test_black_corner_rule_makes_orders_consistent(results):
    """visp has a stop rolled by ~90 degrees: the colour rule keeps the board frame fixed,
    so every stop's loop error is small."""
    r = results["visp_eye_in_hand"]["c2"]
    assert r.metrics.e_R2_deg < 2.0


def test_non_chessboard_targets_are_refused_clearly():
    from rwhe_graph.errors import CalibrationError
    with pytest.raises(CalibrationError, match="not supported yet"):
        load_dataset(SHARED_DATASETS / "ic_test_set_10x10")

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest
from conftest import SAMPLE

from rwhe_graph.errors import CalibrationError
from rwhe_graph.estimation.baselines import BASELINES
from rwhe_graph.estimation.starts import opencv_robot_world_hand_eye, shah_closed_form
from rwhe_graph.pipeline import calibrate
from rwhe_graph.sim.simulate import shah_protocol


def _poses(eta, scale, seed):
    p = shah_protocol(25, eta=eta, translation_scale=scale, seed=seed)
    return (p, [s.observations["camera0"].camera_T_world for s in p.stops],
            [s.hand_T_base for s in p.stops])


@pytest.mark.parametrize("name", sorted(BASELINES))
@pytest.mark.parametrize("scale", [1.0, 1000.0])
def test_exact_on_noise_free_shah_data(name, scale):
    for seed in range(3):
        problem, A, B = _poses(0.0, scale, seed)
        x, z = BASELINES[name](A, B)
        gt = problem.ground_truth
        np.testing.assert_allclose(x[:3, :3], np.asarray(gt["world_T_base"])[:3, :3], atol=1e-8)
        np.testing.assert_allclose(z[:3, :3], np.asarray(gt["camera_T_hand"][0])[:3, :3],
                                   atol=1e-8)
        np.testing.assert_allclose(x[:3, 3], np.asarray(gt["world_T_base"])[:3, 3],
                                   atol=1e-7 * scale)
        np.testing.assert_allclose(z[:3, 3], np.asarray(gt["camera_T_hand"][0])[:3, 3],
                                   atol=1e-7 * scale)


@pytest.mark.parametrize("name, flag", [("shah", cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH),
                                        ("li-kronecker", cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI)])
@pytest.mark.parametrize("eta", [0.0, 0.02, 0.1])
def test_agrees_with_opencv(name, flag, eta):
    for seed in range(3):
        _, A, B = _poses(eta, 1000.0, seed)
        ours = BASELINES[name](A, B)
        theirs = opencv_robot_world_hand_eye(A, B, method=flag)
        for a, b in zip(ours, theirs):
            assert np.linalg.norm(a[:3, :3] - b[:3, :3]) < 1e-6
            assert np.linalg.norm(a[:3, 3] - b[:3, 3]) < 1e-6 * 1000


@pytest.mark.parametrize("shuffled", [False, True])
def test_shah_closed_form_is_opencvs(shuffled):
    """The closed form the checks and the start use: OpenCV's answers, also on pairs that
    fit no loop (robot poses shuffled: the two Kronecker vectors' determinants then differ
    in sign, and each takes its own), and OpenCV's refusal of too few stops."""
    for seed in range(3):
        _, A, B = _poses(0.05, 1000.0, seed)
        if shuffled:
            B = [B[k] for k in np.random.default_rng(seed).permutation(len(B))]
        for a, b in zip(shah_closed_form(A, B), opencv_robot_world_hand_eye(A, B)):
            assert np.linalg.norm(a[:3, :3] - b[:3, :3]) < 1e-9
            assert np.linalg.norm(a[:3, 3] - b[:3, 3]) < 1e-9 * 1000
    with pytest.raises(CalibrationError, match="at least 3 stops"):
        shah_closed_form(A[:2], B[:2])


@pytest.mark.parametrize("name", sorted(BASELINES))
def test_noisy_data_close_to_truth(name):
    """Small rotation noise on B: every method within a few degrees (Li's dual quaternion,
    which mixes rotation and translation in one homogeneous system, is the loosest)."""
    errs = []
    for seed in range(5):
        problem = shah_protocol(25, eta=0.01, translation_scale=1000.0, seed=seed)
        result = calibrate(problem, name)
        errs.append(result.metrics.ground_truth.X.angle_deg)
    assert np.median(errs) < 3.0, errs


def test_baselines_run_per_camera_from_the_cli_path(tmp_path):
    """Through the CLI on the two-camera sample: one Z per camera, X from the camera with
    the most stops, no start and no covariance (closed forms report none)."""
    out = tmp_path / "zhuang.json"
    proc = subprocess.run([sys.executable, "-m", "rwhe_graph.app.cli", "calibrate", str(SAMPLE),
                           "--method", "zhuang", "-o", str(out), "-q"], capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(out.read_text())
    assert doc["start"] is None and "covariance" not in doc
    assert doc["method"] == "zhuang" and len(doc["camera_T_hand"]) == 2
    gt = doc["metrics"]["ground_truth"]
    for part in [gt["X"]] + gt["Z"]:
        assert part["angle_deg"] < 0.5 and part["e_t"] < 3.0, gt
    # In process, the same: the typed result has no start and no covariance.
    result = calibrate(shah_protocol(10, seed=2), "zhuang")
    assert result.start is None and result.covariance is None
    assert result.to_json()["method"] == "zhuang"

"""Every method of the paper against ground truth, with pixel and robot noise."""

import numpy as np
import pytest

from rwhe_graph.methods import method_names
from rwhe_graph.model.geometry import rotation_error_deg
from rwhe_graph.pipeline import calibrate
from rwhe_graph.sim.simulate import RenderConfig, rendered, shah_protocol
from rwhe_graph.vision.detect import detect


def _corner_problem(n_cameras=1, seed=0, mount="eye-in-hand", miss=0.0, stops=20):
    cfg = RenderConfig(n_stops=stops, n_cameras=n_cameras, render_images=False,
                       corner_noise_px=0.3, robot_rotation_noise_deg=0.03,
                       robot_translation_noise_mm=0.2, miss_fraction=miss, mount=mount, seed=seed)
    problem, _ = rendered(cfg)
    return detect(problem)[0]


def _worst(result):
    gt = result.metrics.ground_truth
    parts = [gt.X] + gt.Z
    return max(p.angle_deg for p in parts), max(p.e_t for p in parts)


@pytest.mark.parametrize("method", [m for m in method_names()  # kinematic needs joints
                                    if m not in method_names(family="comparison")
                                    and m != "kinematic"])
@pytest.mark.parametrize("n_cameras", [1, 2])
def test_method_recovers_ground_truth_with_noise(method, n_cameras):
    result = calibrate(_corner_problem(n_cameras, seed=3), method)
    rot, trans = _worst(result)
    assert rot < 1.0 and trans < 8.0, (rot, trans)


@pytest.mark.parametrize("method", ["c1-separable", "c2-separable", "geodesic"])
def test_pose_only_methods_exact_without_noise(method):
    result = calibrate(shah_protocol(25, eta=0.0, translation_scale=1000.0, seed=2), method)
    gt = result.metrics.ground_truth
    assert gt.X.e_R_frobenius < 1e-6 and gt.X.e_t < 1e-5
    assert gt.Z[0].e_R_frobenius < 1e-6 and gt.Z[0].e_t < 1e-5


def test_reprojection_methods_lower_rmse_every_seed():
    """rp1 and rp2 minimise reprojection error: lower than c1/c2 in every seed."""
    for seed in range(4):
        problem = _corner_problem(2, seed=seed)
        rmse = {m: max(calibrate(problem, m).metrics.rrmse_px) for m in ("c1", "c2", "rp1",
                                                                            "rp2")}
        assert rmse["rp1"] < min(rmse["c1"], rmse["c2"]), rmse
        assert rmse["rp2"] <= rmse["rp1"] + 1e-9, rmse


def test_rp2_returns_refined_intrinsics():
    problem = _corner_problem(1, seed=5)
    doc = calibrate(problem, "rp2").to_json()
    K0 = problem.cameras[0].K
    K2 = np.asarray(doc["intrinsics"][0]["K"])
    assert K2.shape == (3, 3) and not np.allclose(K0, K2) and abs(K2[0, 1]) < 1e-6
    assert np.allclose(K2, K0, rtol=0.02)


def test_camera_missing_a_third_of_stops():
    problem = _corner_problem(2, seed=8, miss=0.35, stops=24)
    counts = [len(problem.pose_stops(c)) for c in problem.camera_names]
    assert min(counts) <= 0.75 * len(problem.stops)
    for method in ("c2", "rp1"):
        rot, trans = _worst(calibrate(problem, method))
        assert rot < 1.0 and trans < 8.0


def test_weights_can_be_turned_off():
    problem = _corner_problem(2, seed=8, miss=0.35, stops=24)
    a = calibrate(problem, "c2", weights=True)
    b = calibrate(problem, "c2", weights=False)
    assert not np.allclose(a.world_T_base, b.world_T_base)


@pytest.mark.parametrize("method", ["c2", "rp1"])
def test_eye_to_hand_as_accurate_as_eye_in_hand(method):
    result = calibrate(_corner_problem(2, seed=4, mount="eye-to-hand"), method)
    doc = result.to_json()
    assert "camera_T_base" in doc and "hand_T_board" in doc and "world_T_base" not in doc
    gt = result.problem.ground_truth
    hand_T_board = np.asarray(doc["hand_T_board"])
    assert rotation_error_deg(hand_T_board[:3, :3], np.asarray(gt["hand_T_board"])[:3, :3]) < 1.0
    assert np.linalg.norm(hand_T_board[:3, 3] - np.asarray(gt["hand_T_board"])[:3, 3]) < 8.0
    rot, trans = _worst(result)
    assert rot < 1.0 and trans < 8.0


def test_reprojection_method_needs_corners():
    from rwhe_graph.errors import CalibrationError
    with pytest.raises(CalibrationError, match="corners and intrinsics"):
        calibrate(shah_protocol(10, seed=1), "rp1")


def test_geodesic_sigmas_weigh_rotation_against_translation():
    problem = _corner_problem(1, seed=6)
    tight_rotation = calibrate(problem, "geodesic", geodesic_sigmas=(0.01, 10.0))
    tight_translation = calibrate(problem, "geodesic", geodesic_sigmas=(5.0, 0.1))
    assert not np.allclose(tight_rotation.world_T_base, tight_translation.world_T_base)
    # Trusting rotations more leaves a smaller mean loop rotation error, and vice versa.
    assert tight_rotation.metrics.e_R2_deg < tight_translation.metrics.e_R2_deg
    assert tight_translation.metrics.e_t < tight_rotation.metrics.e_t

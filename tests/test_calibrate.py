"""Methods against ground truth: Shah-protocol poses and rendered images, with noise."""

import numpy as np
import pytest
from conftest import SAMPLE

from rwhe_graph.io.readers import load_dataset
from rwhe_graph.pipeline import calibrate
from rwhe_graph.sim.simulate import RenderConfig, shah_protocol, write_rendered


def _gt_errors(result):
    gt = result.metrics.ground_truth
    return [gt.X] + gt.Z


@pytest.mark.parametrize("method", ["c1", "c2"])
@pytest.mark.parametrize("scale", [1.0, 1000.0])
def test_shah_noise_free_is_exact(method, scale):
    result = calibrate(shah_protocol(25, eta=0.0, translation_scale=scale, seed=5), method)
    gt = result.problem.ground_truth
    np.testing.assert_allclose(result.world_T_base, gt["world_T_base"], atol=1e-6 * max(1, scale))
    np.testing.assert_allclose(result.camera_T_hand[0], gt["camera_T_hand"][0],
                               atol=1e-6 * max(1, scale))
    assert _gt_errors(result)[0].e_R_frobenius < 1e-6


@pytest.mark.parametrize("method", ["c1", "c2"])
def test_closed_form_start_is_the_reliable_default(method):
    """Over 20 noisy seeds the closed-form start never ends worse than identity; identity
    falls into a 180-degree local minimum on Simulated Dataset I (translations in (0, 1))."""
    identity_worse = 0
    for seed in range(20):
        problem = shah_protocol(25, eta=0.1, translation_scale=1.0, seed=seed)
        closed = calibrate(problem, method, start="closed-form").optimizer.final_error
        identity = calibrate(problem, method, start="identity").optimizer.final_error
        assert closed <= identity * (1 + 1e-6) + 1e-12
        identity_worse += identity > closed * (1 + 1e-6) + 1e-12
    assert identity_worse >= 5


@pytest.mark.parametrize("method", ["c1", "c2"])
def test_sample_dataset_recovers_ground_truth(method):
    result = calibrate(load_dataset(SAMPLE), method)
    errors = _gt_errors(result)
    assert len(errors) == 3  # X and two cameras
    for e in errors:
        assert e.angle_deg < 0.5 and e.e_t < 3.0, errors
    assert all(r < 0.6 for r in result.metrics.rrmse_px)
    # The sample has a stop where camera1 misses the board.
    assert len(result.problem.pose_stops("camera1")) < len(result.problem.stops)


@pytest.mark.parametrize("method", ["c1", "c2"])
def test_fresh_rendered_dataset(rendered_small, method):
    result = calibrate(load_dataset(rendered_small), method)
    for e in _gt_errors(result):
        assert e.angle_deg < 0.5 and e.e_t < 3.0


def test_fresh_rendered_two_cameras_other_seed(tmp_path):
    cfg = RenderConfig(n_stops=12, n_cameras=2, image_size=(480, 360), pixel_noise=2.5,
                       robot_rotation_noise_deg=0.03, robot_translation_noise_mm=0.3, seed=23)
    write_rendered(cfg, tmp_path)
    problem = load_dataset(tmp_path)
    for method in ("c1", "c2"):
        result = calibrate(problem, method)
        for e in _gt_errors(result):
            assert e.angle_deg < 0.5 and e.e_t < 3.0


def test_result_document_contract():
    result = calibrate(load_dataset(SAMPLE), "c2")
    doc = result.to_json()
    for key in ("method", "mount", "world_T_base", "camera_T_hand", "intrinsics", "metrics",
                "covariance", "timing_s"):
        assert key in doc
    assert np.asarray(doc["world_T_base"]).shape == (4, 4)
    assert len(doc["camera_T_hand"]) == 2 and np.asarray(doc["intrinsics"][1]["K"]).shape == (3, 3)
    for key in ("rrmse_px", "e_R1", "e_R2_deg", "e_t", "e_C", "rae"):
        assert key in doc["metrics"]
    t = doc["timing_s"]
    for key in ("detection", "intrinsics", "solve", "total"):
        assert t[key] > 0
    # Detection, intrinsics and the solve happen inside the call, one after the other.
    assert t["detection"] + t["intrinsics"] + t["solve"] <= t["total"]
    assert abs(sum(t["solve_stages"].values()) - t["solve"]) < 1e-12
    # Covariance is positive definite and small for a good dataset: under a degree and
    # a centimetre (whether the sigmas are right is for the coverage tests).
    for name in ("X", "Z0", "Z1"):
        cov = np.asarray(doc["covariance"][name])
        assert np.all(np.linalg.eigvalsh(cov) > 0)
        sigma = np.asarray(doc["covariance"]["sigma"][name])
        np.testing.assert_allclose(sigma, np.sqrt(np.diag(cov)))
        assert np.all(np.degrees(sigma[:3]) < 1.0) and np.all(sigma[3:] < 10.0), (name, sigma)
    # The blocks say what they account for: c2 estimates its two residual variances apart.
    assert "rotation and translation" in doc["covariance"]["basis"]
    assert doc["covariance"]["intrinsics"]


def test_half_turns_between_stops_are_not_refused():
    """Relative rotations of exactly 180 degrees: the axis of R - R^T vanishes there; the
    log map does not, so such stops count as rotating."""
    from rwhe_graph.diagnostics.observability import check_motions
    from rwhe_graph.model.geometry import make_pose
    from rwhe_graph.model.problem import Camera, Chessboard, Observation, Problem, Stop

    half_x = np.diag([1.0, -1.0, -1.0])
    half_y = np.diag([-1.0, 1.0, -1.0])
    stops = [Stop(make_pose(R, [k, 0, 0]), {"camera0": Observation(
        camera_T_world=make_pose(np.eye(3), [0, 0, 500]))})
        for k, R in enumerate([np.eye(3), half_x, half_y, half_x @ half_y])]
    problem = Problem(Chessboard(6, 8, 25.0), [Camera("camera0")], stops)
    warnings = check_motions(problem)
    assert not any("never rotates" in w for w in warnings)

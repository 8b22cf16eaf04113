import numpy as np
import pytest

from rwhe_graph.diagnostics import metrics
from rwhe_graph.model.geometry import make_pose
from rwhe_graph.sim.simulate import RenderConfig, rendered


def _rz(deg):
    t = np.radians(deg)
    return np.array([[np.cos(t), -np.sin(t), 0], [np.sin(t), np.cos(t), 0], [0, 0, 1]])


def test_loop_metrics_hand_computed():
    # X = Z = I; stop 0: A rotates 10 deg about z and moves (3, 4, 0); stop 1: exact.
    A = [make_pose(_rz(10), [3, 4, 0]), np.eye(4)]
    B = [np.eye(4), np.eye(4)]
    fro = 4 * (1 - np.cos(np.radians(10)))  # |Rz - I|_F^2
    assert metrics.e_r1(A, B, np.eye(4), np.eye(4)) == pytest.approx(fro / 2)
    assert metrics.e_r2_deg(A, B, np.eye(4), np.eye(4)) == pytest.approx(5.0)
    assert metrics.e_t(A, B, np.eye(4), np.eye(4)) == pytest.approx(2.5)
    assert metrics.e_t(A, B, np.eye(4), np.eye(4), squared=True) == pytest.approx(12.5)
    assert metrics.e_c(A, B, np.eye(4), np.eye(4)) == pytest.approx((fro + 25) / 2)


def test_rrmse_hand_computed():
    K = np.array([[100.0, 0, 50], [0, 100, 50], [0, 0, 1]])
    world = np.array([[0.0, 0, 0], [1, 0, 0]])
    camera_T_world = make_pose(np.eye(3), [0, 0, 10])  # X = Z = I, B = this pose
    px = metrics.project(K, None, camera_T_world, world)
    np.testing.assert_allclose(px, [[50, 50], [60, 50]])
    detected = px + np.array([[3.0, 4.0], [0.0, 0.0]])  # one corner 5 px off
    value = metrics.rrmse(K, None, np.eye(4), np.eye(4), [camera_T_world], [detected], world)
    assert value == pytest.approx(np.sqrt(25 / 2))


def test_ground_truth_errors_hand_computed():
    est = make_pose(_rz(3), [1, 2, 2])
    out = metrics.ground_truth_errors(est, np.eye(4))
    assert out["angle_deg"] == pytest.approx(3.0)
    assert out["e_t"] == pytest.approx(3.0)
    assert out["e_R_frobenius"] == pytest.approx(np.sqrt(4 * (1 - np.cos(np.radians(3)))))


def test_rae_is_zero_with_true_calibration_and_noise_free_corners():
    cfg = RenderConfig(n_stops=8, n_cameras=2, render_images=False, corner_noise_px=0.0, seed=2)
    problem, _ = rendered(cfg)
    gt = problem.ground_truth
    cams = [(c.name, np.asarray(i["K"]), np.asarray(i["dist"]))
            for c, i in zip(problem.cameras, gt["intrinsics"])]
    stops = [type(s)(hand_T_base=np.asarray(b), observations=s.observations)
             for s, b in zip(problem.stops, gt["hand_T_base"])]
    value = metrics.rae(cams, np.asarray(gt["world_T_base"]),
                        [np.asarray(z) for z in gt["camera_T_hand"]], stops,
                        problem.board.world_t_corners())
    assert value < 1e-8


def test_rae_grows_with_a_wrong_calibration():
    cfg = RenderConfig(n_stops=8, n_cameras=1, render_images=False, corner_noise_px=0.0, seed=2)
    problem, _ = rendered(cfg)
    gt = problem.ground_truth
    cams = [("camera0", np.asarray(gt["intrinsics"][0]["K"]),
             np.asarray(gt["intrinsics"][0]["dist"]))]
    stops = [type(s)(hand_T_base=np.asarray(b), observations=s.observations)
             for s, b in zip(problem.stops, gt["hand_T_base"])]
    wrong_z = make_pose(np.eye(3), [2.0, 0, 0]) @ np.asarray(gt["camera_T_hand"][0])
    assert metrics.rae(cams, np.asarray(gt["world_T_base"]), [wrong_z], stops,
                       problem.board.world_t_corners()) > 0.1


def test_rms_each_is_rms_of_each_array():
    rng = np.random.default_rng(3)
    values = [rng.normal(size=k) for k in (3, 0, 5, 1, 0, 7)]
    got = metrics.rms_each(values)
    want = [metrics.rms([v]) for v in values]
    np.testing.assert_allclose(got, want, rtol=1e-15)
    assert np.isnan(got[1]) and np.isnan(got[4])
    assert metrics.rms_each([]) == []

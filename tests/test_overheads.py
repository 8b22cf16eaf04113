"""The batched shortcuts of calibrate()'s stages give what the per-item code gives."""

import dataclasses
from unittest import mock

import numpy as np
import pytest

from rwhe_graph import calibrate
from rwhe_graph.diagnostics import metrics
from rwhe_graph.errors import CalibrationError
from rwhe_graph.estimation.starts import ClosedForm, opencv_robot_world_hand_eye, shah_closed_form
from rwhe_graph.graph.measurements import loops_of
from rwhe_graph.model.geometry import make_pose, random_rotation
from rwhe_graph.model.problem import _checked_pose, _checked_poses
from rwhe_graph.sim.simulate import corner_problem


def _noisy_poses(rng, n):
    return [make_pose(random_rotation(rng) + 1e-7 * rng.normal(size=(3, 3)),
                      100 * rng.normal(size=3)) for _ in range(n)]


def test_checked_poses_snap_like_checked_pose(rng):
    for _ in range(3):
        poses = _noisy_poses(rng, 40)
        batched = _checked_poses(poses, ["pose"] * len(poses))
        for pose, snapped in zip(poses, batched):
            np.testing.assert_array_equal(snapped, _checked_pose(pose, "pose"))
            assert not snapped.flags.writeable


def test_checked_poses_refuse_with_the_single_message(rng):
    poses = _noisy_poses(rng, 5)
    poses[3] = poses[3].copy()
    poses[3][:3, :3] *= -1.0  # a reflection
    with pytest.raises(CalibrationError) as batched:
        _checked_poses(poses, [f"pose {k}" for k in range(5)])
    with pytest.raises(CalibrationError) as single:
        _checked_pose(poses[3], "pose 3")
    assert str(batched.value) == str(single.value)


def test_with_board_poses_equals_replace(rng):
    problem = corner_problem(2, n_stops=8, seed=3)
    camera = problem.camera_names[1]
    stops = problem.corner_stops(camera)[:4]
    poses = {i: make_pose(random_rotation(rng), rng.normal(size=3) * 300) for i in stops}
    fast = problem.with_board_poses(list(problem.cameras), camera, poses)
    new_stops = []
    for i, stop in enumerate(problem.stops):
        seen = dict(stop.observations)
        if i in poses:
            seen[camera] = dataclasses.replace(seen[camera], camera_T_world=poses[i])
        new_stops.append(type(stop)(stop.hand_T_base, seen))
    slow = problem.replace(stops=new_stops)
    for a, b in zip(fast.stops, slow.stops):
        np.testing.assert_array_equal(a.hand_T_base, b.hand_T_base)
        assert set(a.observations) == set(b.observations)
        for name in a.observations:
            np.testing.assert_array_equal(a.observations[name].camera_T_world,
                                          b.observations[name].camera_T_world)


def test_add_by_id_equals_add_at(rng):
    for _ in range(3):
        ids = rng.integers(0, 7, size=50)
        values = rng.normal(size=(50, 3, 3))
        expected, got = np.zeros((7, 3, 3)), np.zeros((7, 3, 3))
        np.add.at(expected, ids, values)
        metrics._add_by_id(got, ids, values)
        np.testing.assert_allclose(got, expected, rtol=1e-13, atol=1e-13)


def test_reprojection_residuals_equal_per_view_projection():
    problem = corner_problem(1, n_stops=6, seed=2)
    cam = problem.cameras[0]
    X = np.asarray(problem.ground_truth["world_T_base"])
    Z = np.asarray(problem.ground_truth["camera_T_hand"][0])
    Bs = [s.hand_T_base for s in problem.stops]
    corners = [s.observations[cam.name].corners for s in problem.stops]
    points = problem.board.world_t_corners()
    batched = metrics.reprojection_residuals(cam.K, cam.dist, X, Z, Bs, corners, points)
    for B, c, r in zip(Bs, corners, batched):
        px = metrics.project(cam.K, cam.dist, metrics.chain_camera_T_world(X, Z, B), points)
        np.testing.assert_allclose(r, np.linalg.norm(px - c, axis=1), rtol=0, atol=1e-9)


def test_one_closed_form_serves_the_checks_and_the_start():
    """calibrate() solves Shah's closed form of the loops once for the preflight's loop test
    and the start (it was remembered by a hash of the inputs; now it is handed over):
    the checks solve only the inverted poses' besides, and the answer is the same as with
    the start solved on its own."""
    from rwhe_graph.estimation import baselines

    problem = corner_problem(1, n_stops=8, seed=4)
    real_shah = baselines.shah
    with mock.patch.object(baselines, "shah", side_effect=real_shah) as spy:
        checked = calibrate(problem, "c2", covariance=False)
    assert spy.call_count == 2  # the poses as given (checks and start), and inverted
    with mock.patch.object(baselines, "shah", side_effect=real_shah) as spy:
        unchecked = calibrate(problem, "c2", covariance=False, checks=False)
    assert spy.call_count == 1
    np.testing.assert_array_equal(checked.X, unchecked.X)


def test_a_closed_form_hands_out_copies(rng):
    problem = corner_problem(1, n_stops=8, seed=4)
    closed = ClosedForm.of(loops_of(problem), 1)
    first = closed.solve()
    first[0][0, 0] = 7.0  # the caller's copy; the solved answer is untouched
    name = problem.camera_names[0]
    A = [problem.stops[i].observations[name].camera_T_world for i in problem.pose_stops(name)]
    B = [problem.stops[i].hand_T_base for i in problem.pose_stops(name)]
    plain = shah_closed_form(A, B)
    for got, want in zip(closed.solve(), plain):
        np.testing.assert_array_equal(got, want)
    np.testing.assert_allclose(opencv_robot_world_hand_eye(A, B)[0], plain[0], atol=1e-9)

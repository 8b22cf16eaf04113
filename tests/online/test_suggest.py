"""Next best stop: the picks teach more than random ones, blind candidates score nothing,
and the online calibrator ranks as the batch state does.  The larger run with the
ground-truth errors: benchmarks/suggest.py."""

import numpy as np
import pytest

from rwhe_graph import CalibrationError, calibrate
from rwhe_graph.model.geometry import make_pose
from rwhe_graph.model.problem import Camera, Observation, Stop
from rwhe_graph.online.calibrator import replay
from rwhe_graph.online.suggest import (
    candidate_views,
    predicted_view,
    rank,
    read_candidates,
    state_of,
)
from rwhe_graph.sim.simulate import (
    RenderConfig,
    corner_problem,
    corners_at,
    rendered,
    workspace_poses,
)
from rwhe_graph.vision.detect import detect


def _log_det_sigma(result, n_cameras):
    """log det of the reported covariance of X and every Z_d (block-diagonal part)."""
    return sum(np.linalg.slogdet(result.covariance.blocks[name])[1]
               for name in ["X"] + [f"Z{d}" for d in range(n_cameras)])


def _scene(seed, n_candidates=30):
    """5 simulated stops, and candidate stops across the workspace: (first problem,
    truth, candidate Stops as the robot reports them and the cameras see them)."""
    rng = np.random.default_rng(100 + seed)
    cfg = RenderConfig(n_stops=5, render_images=False, corner_noise_px=0.3,
                       robot_rotation_noise_deg=0.05, robot_translation_noise_mm=0.5, seed=seed)
    first, _ = rendered(cfg)
    gt = first.ground_truth
    X, Zs = first.mount.truth(gt)
    cams = [Camera(c.name, c.image_size, np.asarray(i["K"]), np.asarray(i["dist"]))
            for c, i in zip(first.cameras, gt["intrinsics"])]
    stops = []
    for true in workspace_poses(rng, first.board, X, Zs, first.mount, n_candidates):
        seen = corners_at(first.board, cams, X, Zs, true, first.mount, 0.3, rng)
        stops.append(Stop(true, {n: Observation(corners=px, point_ids=ids)
                                 for n, (ids, px) in seen.items()}))
    truth = {k: v for k, v in gt.items() if k != "hand_T_base"}
    return first, truth, stops, rng


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_suggested_stops_give_lower_sigma_than_random_ones(seed):
    first, truth, stops, rng = _scene(seed)
    ranking = rank(state_of(detect(first)[0]), [s.hand_T_base for s in stops], 6)
    assert len(ranking.order) == 6 and len(set(ranking.order)) == 6
    # Greedy gains shrink: each pick teaches what the earlier ones did not.
    assert all(a >= b - 1e-9 for a, b in zip(ranking.gain, ranking.gain[1:]))

    def solved(picks):
        problem = first.replace(stops=list(first.stops) + [stops[k] for k in picks],
                                ground_truth=truth)
        return calibrate(problem, "joint")

    chosen = solved(ranking.order)
    mine = _log_det_sigma(chosen, 1)
    visible = [k for k, s in enumerate(stops) if s.observations]
    for _ in range(3):
        other = _log_det_sigma(solved(rng.choice(visible, 6, replace=False)), 1)
        # Even against random stops that all see the board: a clear margin in log det
        # (12 dimensions; 1 nat is a 4 % smaller sigma on average per axis).
        assert mine < other - 1.0, (mine, other)
    # The prediction is the calibration's own: the sigma it expected is the sigma
    # the joint method reports once the stops are there (the noise levels re-estimated).
    # With 11 stops the robot's two levels sit on a ridge the data barely resolve, and
    # where the variance components end on it moves the reported sigma: expected over
    # reported 1.03-1.21 (seeds 0, 1) and 1.03-1.52 (seed 2; 1.40 before joint's robust
    # stage held the intrinsics, the same noise model).
    expected = np.r_[ranking.expected_sigma[-1]["X"], ranking.expected_sigma[-1]["Z0"]]
    reported = np.r_[chosen.covariance.sigma("X"), chosen.covariance.sigma("Z0")]
    assert np.all(expected / reported < 1.6) and np.all(expected / reported > 1 / 1.6), \
        expected / reported


def test_a_candidate_that_sees_nothing_scores_nothing():
    first, _, stops, _ = _scene(0, 8)
    state = state_of(detect(first)[0])
    good = next(s.hand_T_base for s in stops if candidate_views(state, s.hand_T_base))
    # The camera turned half a turn about its own x axis: the board is behind it.
    B = first.mount.robot_pose(good)
    camera_T_hand = state.Zs[0]
    flip = make_pose(np.diag([1.0, -1.0, -1.0]), [0.0, 0.0, 0.0])
    away = first.mount.hand_T_base(np.linalg.inv(camera_T_hand) @ flip @ camera_T_hand @ B)
    A_away = camera_T_hand @ first.mount.robot_pose(away) @ np.linalg.inv(state.X)
    assert predicted_view(state.board, state.cameras[0], A_away) is None
    ranking = rank(state, [away, good, away], 3)
    assert ranking.visible == [[], [0], []]
    assert ranking.first_gain[0] == 0 == ranking.first_gain[2] and ranking.first_gain[1] > 0
    assert ranking.order == [1]


def test_the_online_calibrator_ranks_as_the_batch_state_does():
    problem = corner_problem(1, seed=5, n_stops=14, robot_rotation_noise_deg=0.05,
                             robot_translation_noise_mm=0.5)
    online = replay(problem)
    candidates = [s.hand_T_base for s in corner_problem(1, seed=7, n_stops=20).stops]
    mine = online.suggest(candidates, 5)
    options = {k: v for k, v in online.batch_options().items() if k != "weights"}
    batch = rank(state_of(online.problem, **options), candidates, 5)
    assert mine.order[:3] == batch.order[:3]
    np.testing.assert_allclose(mine.gain, batch.gain, rtol=0.2)
    with pytest.raises(CalibrationError, match="not started"):
        replay(corner_problem(1, seed=5, n_stops=3)).suggest(candidates, 2)


def test_candidates_file_takes_either_convention():
    rng = np.random.default_rng(0)
    poses = [make_pose(np.linalg.qr(rng.normal(size=(3, 3)))[0] * [1, 1, 1], rng.normal(size=3))
             for _ in range(3)]
    poses = [p if np.linalg.det(p[:3, :3]) > 0 else p @ np.diag([-1, 1, 1, 1]) for p in poses]
    as_hand = read_candidates({"hand_T_base": [p.tolist() for p in poses]})
    as_base = read_candidates({"base_T_hand": [np.linalg.inv(p).tolist() for p in poses]})
    for a, b, p in zip(as_hand, as_base, poses):
        np.testing.assert_allclose(a, p, atol=1e-12)
        np.testing.assert_allclose(b, p, atol=1e-9)
    with pytest.raises(CalibrationError, match="one list of poses"):
        read_candidates({"hand_T_base": [], "base_T_hand": []})
    with pytest.raises(CalibrationError, match=r"hand_T_base\[0\]: rotation"):
        read_candidates({"hand_T_base": [np.diag([1.0, 1.0, 2.0, 1.0]).tolist()]})

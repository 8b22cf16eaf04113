"""The joint method: robot poses as variables with the robot's noise, estimated."""

import numpy as np
import pytest

from rwhe_graph import calibrate
from rwhe_graph.sim.faults import wrong_robot_poses
from rwhe_graph.sim.simulate import corner_problem


def _errors(result):
    gt = result.metrics.ground_truth
    return [gt.X] + gt.Z


def test_zero_robot_noise_is_rp1_and_rp2():
    problem = corner_problem(1, seed=2, n_stops=12)
    for refine, method in ((False, "rp1"), (True, "rp2")):
        joint = calibrate(problem, "joint", robot_noise=(0, 0), refine_intrinsics=refine)
        rp = calibrate(problem, method)
        np.testing.assert_allclose(joint.X, rp.X, atol=1e-6)
        np.testing.assert_allclose(joint.Z[0], rp.Z[0], atol=1e-6)


def test_noise_levels_are_estimated():
    """Variance components recover the pixel noise closely and the robot's roughly
    (20 stops carry little information about it)."""
    problem = corner_problem(1, seed=4, pixel_noise=0.5, robot_rotation_noise_deg=0.1,
                             robot_translation_noise_mm=1.0)
    noise = calibrate(problem, "joint").noise
    assert abs(noise.pixel[0] / 0.5 - 1) < 0.1, noise
    # The simulator's rotation noise is an angle about a random axis: per axis / sqrt(3).
    assert 0.4 < np.degrees(noise.robot_rotation) / (0.1 / np.sqrt(3)) < 2.5, noise
    assert 0.4 < noise.robot_translation / 1.0 < 2.5, noise


def test_joint_beats_the_paper_methods_under_robot_noise():
    worst = {m: [] for m in ("joint", "rp1", "rp2", "c2")}
    for seed in range(3):
        problem = corner_problem(1, seed=10 + seed, robot_rotation_noise_deg=0.1,
                                 robot_translation_noise_mm=1.0)
        for m in worst:
            worst[m].append(max(e.e_t for e in _errors(calibrate(problem, m))))
    medians = {m: np.median(v) for m, v in worst.items()}
    assert medians["joint"] < min(medians["rp1"], medians["rp2"], medians["c2"]), medians


def test_wrong_robot_poses_are_flagged_and_left_out():
    problem = corner_problem(1, seed=6, robot_rotation_noise_deg=0.05,
                             robot_translation_noise_mm=0.5)
    clean = calibrate(problem, "joint")
    faulty, bad = wrong_robot_poses(problem, 0.1, "offset", np.random.default_rng(3))
    result = calibrate(faulty, "joint")
    assert list(result.outliers.stops) == bad and result.outliers.dropped
    assert all(e.statistic > e.bound for e in result.outliers.evidence)
    for a, b in zip(_errors(result), _errors(clean)):
        assert a.angle_deg < 2 * b.angle_deg + 0.05 and a.e_t < 2 * b.e_t + 0.5
    doc = result.to_json()
    assert doc["outliers"]["stops"] == bad and "noise" in doc
    # every stop's and image's test, flagged or not (the recording plots them per stop)
    stops = {t.stop for t in result.outliers.tests if t.camera is None}
    images = {t.stop for t in result.outliers.tests if t.camera is not None}
    assert stops == set(range(len(problem.stops))) and len(images) >= len(problem.stops) - 2
    assert set(bad) <= {t.stop for t in result.outliers.tests if t.statistic > t.bound}
    assert len(doc["outliers"]["tests"]) == len(result.outliers.tests)


@pytest.mark.parametrize("mount", ["eye-in-hand", "eye-to-hand"])
def test_two_cameras_both_mounts(mount):
    problem = corner_problem(2, seed=8, robot_rotation_noise_deg=0.05,
                             robot_translation_noise_mm=0.5, mount=mount, miss_fraction=0.2)
    result = calibrate(problem, "joint")
    # As the other methods' tests: eye-to-hand cameras stand about a metre away.
    for e in _errors(result):
        assert e.angle_deg < 1.0 and e.e_t < 8.0
    assert result.covariance is not None and set(result.covariance.blocks) == {"X", "Z0", "Z1"}
    # No other method does better on the worst camera's translation.
    worst = max(e.e_t for e in _errors(result)[1:])
    for method in ("c2", "rp1", "shah"):
        assert worst <= max(e.e_t for e in _errors(calibrate(problem, method))[1:])


def test_partial_views():
    """Views that show only part of the board (point ids) work as whole ones do."""
    import dataclasses

    from rwhe_graph.model.problem import Stop
    from rwhe_graph.vision.detect import detect

    raw = corner_problem(1, seed=9, detected=False, robot_rotation_noise_deg=0.05,
                         robot_translation_noise_mm=0.5)
    rng = np.random.default_rng(0)
    stops = []
    for s in raw.stops:
        obs = s.observations["camera0"]
        keep = np.sort(rng.choice(48, size=30, replace=False))
        stops.append(Stop(s.hand_T_base, {"camera0": dataclasses.replace(
            obs, corners=obs.corners[keep], point_ids=keep)}))
    problem = detect(raw.replace(stops=stops))[0]
    result = calibrate(problem, "joint")
    for e in _errors(result):
        assert e.angle_deg < 0.5 and e.e_t < 3.0


def test_sigmas_cover_the_truth_small_monte_carlo():
    """A small version of benchmarks/trust.py coverage: over 16 seeded problems with robot
    noise, the joint sigma of X and Z puts the truth inside the chi-square(6) 95% bound
    in most trials (the benchmark: 0.92-0.98 over 200)."""
    import gtsam

    from rwhe_graph.estimation.stats import chi2_quantile

    bound = chi2_quantile(0.95, 6)
    inside, trials = 0, 0
    for seed in range(16):
        problem = corner_problem(1, seed=100 + seed, n_stops=12, robot_rotation_noise_deg=0.1,
                                 robot_translation_noise_mm=1.0)
        result = calibrate(problem, "joint")
        truth = [np.asarray(problem.ground_truth["world_T_base"]),
                 np.asarray(problem.ground_truth["camera_T_hand"][0])]
        for name, estimate, true in (("X", result.X, truth[0]), ("Z0", result.Z[0], truth[1])):
            e = gtsam.Pose3.Logmap(gtsam.Pose3(true).inverse() * gtsam.Pose3(estimate))
            inside += float(e @ np.linalg.solve(result.covariance.blocks[name], e)) <= bound
            trials += 1
    assert inside / trials >= 0.8, inside / trials


def test_flipped_board_detection_is_flagged():
    """A board found turned by 180 degrees fits its own PnP, so detection keeps it; the
    joint tests find that its stop does not fit, and the answer stays right."""
    from rwhe_graph.sim.faults import false_detections
    from rwhe_graph.vision.detect import detect

    raw = corner_problem(1, seed=12, detected=False, robot_rotation_noise_deg=0.05,
                         robot_translation_noise_mm=0.5)
    faulty, picks = false_detections(raw, 1, np.random.default_rng(2), "flipped")
    result = calibrate(detect(faulty)[0], "joint")
    (stop, camera), = picks
    assert stop in result.outliers.stops or (stop, camera) in result.outliers.images
    clean = calibrate(detect(raw)[0], "joint")
    for a, b in zip(_errors(result), _errors(clean)):
        assert a.angle_deg < 1.5 * b.angle_deg + 0.05 and a.e_t < 1.5 * b.e_t + 0.5


def test_flipped_detections_do_not_bend_the_intrinsics():
    """Two flipped boards in one of two cameras (benchmarks/trust.py outliers, seed 2):
    refined into K in the robust stage they collapsed its focal length 566 -> 65 px and
    the answer was 10.7 deg off with the right images flagged; the robust stage now holds
    K, and the plain stage refines it without them."""
    from rwhe_graph.sim.faults import false_detections
    from rwhe_graph.vision.detect import detect

    raw = corner_problem(2, seed=2, detected=False)
    faulty, picks = false_detections(raw, 2, np.random.default_rng(1002), "flipped")
    result = calibrate(detect(faulty)[0], "joint")
    assert sorted(map(tuple, result.outliers.images)) == sorted(picks)
    assert result.metrics.ground_truth.X.angle_deg < 0.2
    assert all(z.angle_deg < 0.5 for z in result.metrics.ground_truth.Z)
    focal = result.problem.camera(faulty.camera_names[1]).K[0, 0]
    true_focal = raw.ground_truth["intrinsics"][1]["K"][0][0]
    assert abs(focal / true_focal - 1) < 0.01, (focal, true_focal)


def test_wrong_stops_found_with_intrinsics_held_in_the_robust_stage():
    """20% of the stops swapped, two cameras (trust.py outliers, seed 5): the test after
    the robust stage treats K as held, as that stage solved it (testing with K moved as
    well failed the stops in bulk and dropped none: X 4.5 deg off)."""
    from rwhe_graph.sim.faults import wrong_robot_poses

    clean = corner_problem(2, seed=5, robot_rotation_noise_deg=0.05,
                           robot_translation_noise_mm=0.5)
    faulty, bad = wrong_robot_poses(clean, 0.2, "swap", np.random.default_rng(1005))
    result = calibrate(faulty, "joint")
    assert sorted(result.outliers.stops) == sorted(bad)
    assert result.metrics.ground_truth.X.angle_deg < 0.2


@pytest.mark.parametrize("config, phrase", [
    ({"max_tilt_deg": 3.0, "max_roll_deg": 3.0}, "weakly observable"),
    ({"max_tilt_deg": 1.0, "max_roll_deg": 45.0}, "mostly about one axis"),
])
def test_weak_motions_warn(config, phrase):
    problem = corner_problem(1, seed=7, robot_rotation_noise_deg=0.05,
                             robot_translation_noise_mm=0.5, **config)
    for method in ("joint", "rp1", "c2"):
        result = calibrate(problem, method)
        assert any(phrase in w for w in result.warnings), (method, result.warnings)

"""Stops that disagree with each other, repeated poses and corners off the image: found
before any solve, refused (or flagged with the stops named) through the CLI."""

import dataclasses

import numpy as np
import pytest
from conftest import run_cli

from rwhe_graph.diagnostics.consistency import consistency, diagnose, repeated_poses
from rwhe_graph.io.readers import native
from rwhe_graph.model.problem import Stop
from rwhe_graph.sim.faults import configuration_error, wrong_robot_poses
from rwhe_graph.sim.simulate import corner_problem, shah_protocol


@pytest.fixture(scope="module")
def clean():
    return corner_problem(1, seed=1, n_stops=20, robot_rotation_noise_deg=0.05,
                          robot_translation_noise_mm=0.5, detected=False)


def _written(problem, folder):
    """The problem's corners with the true intrinsics (no board poses: a user's file)."""
    truth = corner_problem(1, seed=1, n_stops=3, detected=False).ground_truth["intrinsics"][0]
    stops = [Stop(s.hand_T_base, {n: dataclasses.replace(o, camera_T_world=None)
                                  for n, o in s.observations.items()}) for s in problem.stops]
    native.write(problem.replace(stops=stops, cameras=[
        dataclasses.replace(c, K=np.asarray(truth["K"]), dist=np.asarray(truth["dist"]))
        for c in problem.cameras], ground_truth=None), folder)
    return folder


def _transposed(problem, every=2):
    stops = []
    for i, s in enumerate(problem.stops):
        h = s.hand_T_base.copy()
        if i % every:
            h[:3, :3] = h[:3, :3].T
        stops.append(Stop(h, dict(s.observations)))
    return problem.replace(stops=stops, ground_truth=None)


def test_a_clean_set_is_consistent(clean, tmp_path):
    code, out, err = run_cli("check", _written(clean, tmp_path / "d"))
    assert code == 0, err
    assert "stop consistency" in out and "every stop's motions agree" in out


@pytest.mark.parametrize("share", [0.33, 0.5])
def test_shuffled_poses_are_refused_naming_the_stops(clean, tmp_path, share):
    faulty, bad = wrong_robot_poses(clean, share, "swap", np.random.default_rng(3))
    folder = _written(faulty.replace(ground_truth=None), tmp_path / "d")
    code, _, err = run_cli("calibrate", folder, "-o", tmp_path / "r.json")
    assert code == 2 and "stop consistency" in err and "other images" in err, err
    assert not (tmp_path / "r.json").exists()
    named = {int(t) for t in err.split("stops (")[1].split(")")[0].replace(",", " ").split()
             if t.isdigit()}
    assert named <= set(bad) and len(named) >= len(bad) // 2, (named, bad)


def test_transposed_rotations_are_refused_with_the_cause(clean, tmp_path):
    folder = _written(_transposed(clean), tmp_path / "d")
    code, _, err = run_cli("calibrate", folder)
    assert code == 2 and "transposed" in err, err


def test_poses_off_by_one_are_refused_with_the_cause(clean, tmp_path):
    shifted = [Stop(clean.stops[i - 1].hand_T_base, dict(s.observations))
               for i, s in enumerate(clean.stops)]
    folder = _written(clean.replace(stops=shifted, ground_truth=None), tmp_path / "d")
    code, _, err = run_cli("calibrate", folder)
    assert code == 2 and "off by one" in err, err


@pytest.mark.parametrize("noise_deg, noise_mm", [(0.0, 0.0), (0.03, 0.2)])
def test_repeated_poses_are_named(tmp_path, noise_deg, noise_mm):
    """3 poses 7 times each: exact copies, and copies with a robot's 0.03 deg / 0.2 mm of
    noise each (those went without a word)."""
    import gtsam

    few = corner_problem(1, seed=2, n_stops=3, detected=False)
    rng = np.random.default_rng(0)

    def jiggled(hand_T_base):  # in the hand frame, RMS over the axes
        xi = np.r_[np.radians(noise_deg) * rng.normal(size=3), noise_mm * rng.normal(size=3)]
        return gtsam.Pose3.Expmap(xi / np.sqrt(3)).inverse().matrix() @ hand_T_base

    stops = [Stop(jiggled(few.stops[i % 3].hand_T_base), dict(few.stops[i % 3].observations))
             for i in range(21)]
    repeated = few.replace(stops=stops, ground_truth=None)
    assert sorted(map(sorted, repeated_poses(repeated))) == [list(range(k, 21, 3))
                                                             for k in range(3)]
    code, out, err = run_cli("calibrate", _written(repeated, tmp_path / "d"))
    assert code == 0 and "repeated stops" in out and "3 distinct poses" in out, (out, err)


def test_corners_outside_the_image_are_refused(clean, tmp_path):
    stops = [Stop(s.hand_T_base, {n: dataclasses.replace(o, corners=-o.corners)
                                  for n, o in s.observations.items()}) for s in clean.stops]
    folder = _written(clean.replace(stops=stops, ground_truth=None), tmp_path / "d")
    code, _, err = run_cli("calibrate", folder)
    assert code == 2 and "outside their image" in err, err
    code, out, _ = run_cli("check", folder)
    assert code == 1 and "outside their image" in out


def test_heavy_random_noise_and_a_smooth_arm_error_are_not_called_inconsistent():
    for seed in range(5):
        assert not diagnose(shah_protocol(25, eta=0.1, seed=seed)).inconsistent
    arm = configuration_error(corner_problem(1, seed=0, n_stops=24), 0.5, 5.0,
                              np.random.default_rng(0))
    assert not consistency(arm).inconsistent


def _with_robot(problem, hand_T_base):
    return problem.replace(stops=[Stop(h, dict(s.observations))
                                  for s, h in zip(problem.stops, hand_T_base)],
                           ground_truth=None)


def _diagnosed(problem):
    """The verdict on a problem after detection (board poses from its corners)."""
    from rwhe_graph.vision.detect import detect
    return diagnose(detect(problem)[0])


def test_poses_in_reverse_order_are_refused_with_the_cause(clean, tmp_path):
    """A log read backwards: every stop wrong alike, so none stands out against the rest
    (before, `rwhe check` said every stop's motions agree and calibrate answered)."""
    reversed_ = _with_robot(clean, [s.hand_T_base for s in clean.stops][::-1])
    assert _diagnosed(reversed_).cause == "reversed"
    code, _, err = run_cli("calibrate", _written(reversed_, tmp_path / "d"))
    assert code == 2 and "reverse order" in err, err


def test_poses_that_do_not_go_with_the_images_are_refused(clean, tmp_path):
    """Poses permuted at random (another recording's order): the robot's turns do not
    follow the camera's, whichever stops one leaves out."""
    order = np.random.default_rng(4).permutation(len(clean.stops))
    permuted = _with_robot(clean, [clean.stops[k].hand_T_base for k in order])
    verdict = _diagnosed(permuted)
    assert len(verdict.inconsistent) > 0.2 * len(clean.stops), verdict
    code, _, err = run_cli("calibrate", _written(permuted, tmp_path / "d"))
    assert code == 2 and "stop consistency" in err, err


@pytest.mark.parametrize("mistake", ["inverted", "transposed"])
def test_a_few_inverted_or_transposed_poses_are_named(clean, mistake):
    """A hand that looks down turns by nearly the same angles with its pose inverted:
    only the pitch of its motions gives it away, on fewer pairs; mended alone, such a stop
    agrees with its partners, and it is named with the cause."""
    from rwhe_graph.diagnostics.consistency import MENDINGS
    bad = [3, 8, 15, 17]
    faulty = _with_robot(clean, [MENDINGS[mistake](s.hand_T_base) if i in bad else s.hand_T_base
                                 for i, s in enumerate(clean.stops)])
    verdict = _diagnosed(faulty)
    assert verdict.inconsistent == bad and verdict.cause == mistake, verdict


def test_one_stop_with_a_wrong_translation_is_named(clean):
    """One number mistyped (the hand 300 mm off, its rotation right): it turns as the
    others do, and only its pitch, on every pair, gives it away (ViSP's 8-stop real set:
    two innocent stops were flagged and X came out 26 deg off)."""
    from rwhe_graph.model.geometry import invert
    poses = [s.hand_T_base for s in clean.stops]
    moved = invert(poses[6])
    moved[0, 3] -= 300.0
    verdict = _diagnosed(_with_robot(clean, [invert(moved) if i == 6 else h
                                             for i, h in enumerate(poses)]))
    assert verdict.inconsistent == [6] and verdict.cause == "translation", verdict

"""The kinematics factor: zero at the forward kinematics, Jacobians against numerical ones
(pure residual and CustomFactor, both robot-pose frames), and LM recovering deviations."""

import math

import gtsam
import numpy as np
import pytest
from factor_checks import check_factor_jacobians, check_factor_matches_residual, random_pose

from factors.kinematics import (
    ROBOT_POSES,
    kinematic_residual,
    make_kinematic_factor,
    make_kinematic_prior,
)
from rwhe_graph.model.geometry import invert
from rwhe_graph.model.kinematics import DHModel

PI = math.pi
ARM = DHModel.from_dict({"model": "dh", "convention": "standard", "units": "mm", "links": [
    {"d": 162.5, "a": 10.0, "alpha": PI / 2, "offset": 0.1},
    {"d": 5.0, "a": -425.0, "alpha": 0.02, "offset": -PI / 2},
    {"d": -3.0, "a": -392.2, "alpha": -0.01, "offset": 0.0},
    {"d": 133.3, "a": 2.0, "alpha": PI / 2, "offset": 0.3},
    {"d": 99.7, "a": -1.0, "alpha": -PI / 2, "offset": 0.0},
    {"d": 99.6, "a": 0.0, "alpha": 0.0, "offset": 0.0}]})


def random_delta(rng, scale=1.0):
    return np.where(ARM.angular, rng.normal(scale=0.01 * scale, size=ARM.n_parameters),
                    rng.normal(scale=1.0 * scale, size=ARM.n_parameters))


def robot_pose_of(frames, base_T_hand):
    return invert(base_T_hand) if frames == "hand_T_base" else base_T_hand


@pytest.mark.parametrize("frames", ROBOT_POSES)
def test_zero_at_the_forward_kinematics(frames, rng):
    for _ in range(3):
        q, delta = rng.uniform(-PI, PI, 6), random_delta(rng)
        robot_pose = robot_pose_of(frames, ARM.base_T_hand(q, delta))
        np.testing.assert_allclose(kinematic_residual(robot_pose, delta, q, ARM.forward, frames),
                                   0, atol=1e-9)


@pytest.mark.parametrize("frames", ROBOT_POSES)
def test_matches_gtsams_pose_prior(frames, rng):
    """The residual is PriorFactorPose3's error with the measurement B_fk."""
    q, delta = rng.uniform(-PI, PI, 6), random_delta(rng)
    robot_fk = gtsam.Pose3(robot_pose_of(frames, ARM.base_T_hand(q, delta)))
    robot_pose = robot_fk.compose(gtsam.Pose3.Expmap(rng.normal(scale=[0.05] * 3 + [3.0] * 3)))
    prior = gtsam.PriorFactorPose3(1, robot_fk, gtsam.noiseModel.Unit.Create(6))
    values = gtsam.Values()
    values.insert(1, robot_pose)
    np.testing.assert_allclose(
        kinematic_residual(robot_pose.matrix(), delta, q, ARM.forward, frames),
        prior.unwhitenedError(values), atol=1e-9)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("frames", ROBOT_POSES)
def test_residual_jacobians_match_numerical(frames, seed):
    rng = np.random.default_rng(seed)
    q, delta = rng.uniform(-PI, PI, 6), random_delta(rng, 3.0)
    # Far from the forward kinematics, so that Log's derivative is far from the identity.
    robot_pose = gtsam.Pose3(robot_pose_of(frames, ARM.base_T_hand(q, delta))).compose(
        gtsam.Pose3.Expmap(rng.normal(scale=[0.4] * 3 + [50.0] * 3)))
    _, d_robot, d_delta = kinematic_residual(robot_pose.matrix(), delta, q, ARM.forward, frames,
                                             jacobians=True)
    step = 1e-6
    numeric_robot = np.column_stack([
        (kinematic_residual(robot_pose.retract(e).matrix(), delta, q, ARM.forward, frames)
         - kinematic_residual(robot_pose.retract(-e).matrix(), delta, q, ARM.forward, frames))
        / (2 * step) for e in np.eye(6) * step])
    numeric_delta = np.column_stack([
        (kinematic_residual(robot_pose.matrix(), delta + e, q, ARM.forward, frames)
         - kinematic_residual(robot_pose.matrix(), delta - e, q, ARM.forward, frames))
        / (2 * step) for e in np.eye(ARM.n_parameters) * step])
    np.testing.assert_allclose(d_robot, numeric_robot, atol=1e-6 * np.abs(numeric_robot).max())
    np.testing.assert_allclose(d_delta, numeric_delta, atol=1e-6 * np.abs(numeric_delta).max())


@pytest.mark.parametrize("frames", ROBOT_POSES)
def test_custom_factor_jacobians_and_residual(frames, rng):
    free = ["joint2.offset", "link2.a", "link3.a", "link4.alpha", "joint5.offset"]
    forward = ARM.forward_function(free)
    for _ in range(3):
        q, delta_free = rng.uniform(-PI, PI, 6), rng.normal(scale=0.5, size=len(free))
        robot_pose = random_pose(rng, 300.0)
        noise = gtsam.noiseModel.Diagonal.Sigmas(np.r_[[0.001] * 3, [0.3] * 3])
        factor = make_kinematic_factor(noise, 1, 2, q, forward, frames)
        values = gtsam.Values()
        values.insert(1, robot_pose)
        values.insert(2, delta_free)
        check_factor_matches_residual(factor, values, kinematic_residual(
            robot_pose.matrix(), delta_free, q, forward, frames))
        check_factor_jacobians(factor, values)


def test_prior_on_the_deviations(rng):
    sigmas = ARM.sigmas(1e-3, 0.5)
    mean = random_delta(rng)
    prior = make_kinematic_prior(7, sigmas, mean)
    values = gtsam.Values()
    values.insert(7, mean + sigmas)
    assert prior.dim() == ARM.n_parameters
    assert prior.error(values) == pytest.approx(0.5 * ARM.n_parameters)
    values.update(7, mean)
    assert make_kinematic_prior(7, sigmas, mean).error(values) == pytest.approx(0.0)


def test_rejects_an_unknown_robot_pose():
    with pytest.raises(ValueError, match="robot_frames must be one of"):
        make_kinematic_factor(gtsam.noiseModel.Unit.Create(6), 1, 2, np.zeros(6), ARM.forward,
                              "world_T_hand")


@pytest.mark.parametrize("frames", ROBOT_POSES)
def test_lm_recovers_the_deviations(frames, rng):
    """Stops whose poses are pinned by priors at the true robot's forward kinematics: LM on
    (B_i, delta) finds the true deviations of the well identified parameters."""
    Q = rng.uniform(-PI, PI, size=(20, 6))
    identifiability = ARM.identifiability(Q)
    # Joints 2-4 are nearly parallel: their d's are identifiable, but barely; held here.
    assert {"link3.d", "link4.d"} <= set(identifiability.weak)
    free = [name for name in identifiability.free if name not in identifiability.weak]
    truth = ARM.expand(rng.normal(scale=0.3, size=len(free)) * np.where(
        ARM.angular[ARM.index(free)], 0.01, 1.0), free)
    forward = ARM.forward_function(free)
    graph, values, key_delta = gtsam.NonlinearFactorGraph(), gtsam.Values(), 100
    robot_noise = gtsam.noiseModel.Diagonal.Sigmas(np.r_[[1e-4] * 3, [0.01] * 3])
    kinematic_noise = gtsam.noiseModel.Diagonal.Sigmas(np.r_[[1e-3] * 3, [0.1] * 3])
    for i, q in enumerate(Q):
        measured = gtsam.Pose3(robot_pose_of(frames, ARM.base_T_hand(q, truth)))
        graph.add(gtsam.PriorFactorPose3(i, measured, robot_noise))
        graph.add(make_kinematic_factor(kinematic_noise, i, key_delta, q, forward, frames))
        values.insert(i, gtsam.Pose3(robot_pose_of(frames, ARM.base_T_hand(q))))
    graph.add(make_kinematic_prior(key_delta, ARM.sigmas(0.1, 10.0)[ARM.index(free)]))
    values.insert(key_delta, np.zeros(len(free)))
    result = gtsam.LevenbergMarquardtOptimizer(graph, values).optimize()
    np.testing.assert_allclose(result.atVector(key_delta), truth[ARM.index(free)], atol=1e-5)

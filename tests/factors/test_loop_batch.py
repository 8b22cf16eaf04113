"""Stacked loop and rotation factors (one per camera) against the per-loop factors."""

import gtsam
import numpy as np
import pytest
from factor_checks import check_factor_jacobians, random_pose

from factors.loop import RESIDUALS
from factors.loop_batch import (
    STACKED,
    STACKED_ROTATION,
    by_board_poses,
    make_stacked_loop_factor,
    make_stacked_rotation_factor,
    stacked_noise,
)
from factors.rotation import ROTATION_RESIDUALS


def _loops(rng, n=9):
    x, z = random_pose(rng).matrix(), random_pose(rng).matrix()
    As = np.array([random_pose(rng).matrix() for _ in range(n)])
    Bs = np.array([random_pose(rng).matrix() for _ in range(n)])
    return x, z, As, Bs


@pytest.mark.parametrize("kind", sorted(RESIDUALS))
def test_stacked_loops_equal_each_loop(rng, kind):
    for _ in range(3):
        x, z, As, Bs = _loops(rng)
        got = STACKED[kind](x, z, As, Bs, jacobians=True)
        want = [RESIDUALS[kind](x, z, a, b, jacobians=True) for a, b in zip(As, Bs)]
        for g, parts in zip(got, zip(*want)):
            w = np.concatenate(parts)
            np.testing.assert_allclose(g, w, rtol=0, atol=1e-12 * max(1.0, np.abs(w).max()))
        np.testing.assert_array_equal(STACKED[kind](x, z, As, Bs), got[0])


@pytest.mark.parametrize("kind", sorted(ROTATION_RESIDUALS))
def test_stacked_rotations_equal_each_loop(rng, kind):
    x, z, As, Bs = _loops(rng)
    got = STACKED_ROTATION[kind](x[:3, :3], z[:3, :3], As[:, :3, :3], Bs[:, :3, :3], True)
    want = [ROTATION_RESIDUALS[kind](x[:3, :3], z[:3, :3], a[:3, :3], b[:3, :3], True)
            for a, b in zip(As, Bs)]
    for g, w in zip(got, zip(*want)):
        np.testing.assert_allclose(g, np.concatenate(w), atol=1e-13)


@pytest.mark.parametrize("kind", sorted(RESIDUALS))
def test_stacked_factor_jacobians(rng, kind):
    x, z, As, Bs = _loops(rng, 5)
    per_loop = gtsam.noiseModel.Diagonal.Sigmas(np.r_[[0.01] * 3, [2.0] * 3]) \
        if kind == "geodesic" else gtsam.noiseModel.Isotropic.Sigma(12, 0.5)
    factor = make_stacked_loop_factor(kind, stacked_noise(per_loop, len(As)), 1, 2, As, Bs)
    values = gtsam.Values()
    values.insert(1, gtsam.Pose3(x))
    values.insert(2, gtsam.Pose3(z))
    check_factor_jacobians(factor, values, delta=1e-6, rtol=1e-5)
    assert factor.dim() == per_loop.dim() * len(As)


def test_stacked_rotation_factor_jacobians(rng):
    x, z, As, Bs = _loops(rng, 5)
    factor = make_stacked_rotation_factor("c2", gtsam.noiseModel.Isotropic.Sigma(45, 1.0), 1, 2,
                                          As[:, :3, :3], Bs[:, :3, :3])
    values = gtsam.Values()
    values.insert(1, gtsam.Rot3(x[:3, :3]))
    values.insert(2, gtsam.Rot3(z[:3, :3]))
    check_factor_jacobians(factor, values, delta=1e-6, rtol=1e-6)


def test_stacked_noise_refuses_what_it_cannot_stack():
    with pytest.raises(TypeError):
        stacked_noise(gtsam.noiseModel.Gaussian.Covariance(np.eye(6) + 0.1), 3)


@pytest.mark.parametrize("kind", sorted(RESIDUALS))
def test_residual_by_board_pose_is_the_numerical_one(rng, kind):
    """Each loop's residual by a left perturbation of its A_i equals central differences
    (the carry's derivative of the loop methods through their board poses)."""
    x, z, As, Bs = _loops(rng, n=4)
    analytic = by_board_poses(kind, x, z, As, Bs)
    rows = analytic.shape[1]
    h = 1e-6
    for j in range(6):
        xi = np.zeros(6)
        xi[j] = h
        plus = np.array([gtsam.Pose3.Expmap(xi).matrix() @ a for a in As])
        minus = np.array([gtsam.Pose3.Expmap(-xi).matrix() @ a for a in As])
        numeric = (STACKED[kind](x, z, plus, Bs) - STACKED[kind](x, z, minus, Bs)) / (2 * h)
        np.testing.assert_allclose(analytic[:, :, j], numeric.reshape(-1, rows), rtol=1e-5,
                                   atol=1e-6 * max(1.0, np.abs(numeric).max()))
    np.testing.assert_allclose(by_board_poses(kind, x, z, As, Bs, STACKED[kind](x, z, As, Bs)),
                               analytic, rtol=0, atol=0)

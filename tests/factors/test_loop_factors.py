import gtsam
import numpy as np
import pytest
from factor_checks import check_factor_matches_residual, check_pose_pair_jacobians, random_pose

from factors.loop import RESIDUALS, make_loop_factor


@pytest.mark.parametrize("kind", sorted(RESIDUALS))
def test_jacobians_match_numerical(kind, rng):
    for _ in range(5):
        x, z, a, b = (random_pose(rng) for _ in range(4))
        check_pose_pair_jacobians(RESIDUALS[kind], x, z, a.matrix(), b.matrix())


@pytest.mark.parametrize("kind", sorted(RESIDUALS))
def test_zero_residual_on_consistent_loop(kind, rng):
    for _ in range(3):
        x, z, a = (random_pose(rng).matrix() for _ in range(3))
        b = np.linalg.inv(z) @ a @ x  # B = Z^-1 A X
        np.testing.assert_allclose(RESIDUALS[kind](x, z, a, b), 0, atol=1e-9)


@pytest.mark.parametrize("kind", sorted(RESIDUALS))
def test_custom_factor_wraps_residual(kind, rng):
    x, z, a, b = (random_pose(rng) for _ in range(4))
    dim = 6 if kind == "geodesic" else 12
    factor = make_loop_factor(kind, gtsam.noiseModel.Unit.Create(dim), 1, 2, a.matrix(), b.matrix())
    values = gtsam.Values()
    values.insert(1, x)
    values.insert(2, z)
    check_factor_matches_residual(factor, values, RESIDUALS[kind](x.matrix(), z.matrix(),
                                                                  a.matrix(), b.matrix()))
    # The factor's own Jacobians (through gtsam) equal the pure function's.
    jac = factor.linearize(values).jacobian()[0]
    _, d_x, d_z = RESIDUALS[kind](x.matrix(), z.matrix(), a.matrix(), b.matrix(), jacobians=True)
    np.testing.assert_allclose(jac, np.hstack([d_x, d_z]), atol=1e-9)


def test_c1_c2_shapes(rng):
    x, z, a, b = (random_pose(rng).matrix() for _ in range(4))
    for kind in ("c1", "c2"):
        r, d_x, d_z = RESIDUALS[kind](x, z, a, b, jacobians=True)
        assert r.shape == (12,) and d_x.shape == (12, 6) and d_z.shape == (12, 6)

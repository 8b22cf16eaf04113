"""Shared checks for factors: analytic vs numerical Jacobians, zero residual at truth."""

import gtsam
import numpy as np
from gtsam.utils.numerical_derivative import numericalDerivative21, numericalDerivative22


def random_pose(rng, translation_scale=100.0) -> gtsam.Pose3:
    return gtsam.Pose3.Expmap(np.r_[rng.normal(size=3), rng.normal(scale=translation_scale,
                                                                      size=3)])


def check_pose_pair_jacobians(residual_fn, world_T_base, camera_T_hand, *measurements, rtol=1e-6):
    """Compare ``residual_fn(X, Z, *measurements, jacobians=True)`` with central differences."""
    def f(x, z):
        return residual_fn(x.matrix(), z.matrix(), *measurements)

    _, d_x, d_z = residual_fn(world_T_base.matrix(), camera_T_hand.matrix(), *measurements,
                              jacobians=True)
    num_x = numericalDerivative21(f, world_T_base, camera_T_hand, delta=1e-6)
    num_z = numericalDerivative22(f, world_T_base, camera_T_hand, delta=1e-6)
    scale = max(1.0, np.abs(num_x).max(), np.abs(num_z).max())
    np.testing.assert_allclose(d_x, num_x, atol=rtol * scale)
    np.testing.assert_allclose(d_z, num_z, atol=rtol * scale)


def check_factor_matches_residual(factor, values, residual):
    """The CustomFactor's unwhitened error equals the pure residual, and it linearises to
    the whitened residual (b = -whitened error) with the factor's dimension."""
    np.testing.assert_allclose(factor.unwhitenedError(values), residual, atol=1e-9)
    A, b = factor.linearize(values).jacobian()
    assert A.shape[0] == b.shape[0] == len(residual) == factor.dim()
    np.testing.assert_allclose(b, -factor.whitenedError(values), atol=1e-9)
    np.testing.assert_allclose(0.5 * b @ b, factor.error(values), rtol=1e-9)


def _dim_of(values, key):
    for read in (values.atPose3, values.atRot3, values.atCal3DS2, values.atCal3_S2):
        try:
            return read(key).dim() if hasattr(read(key), "dim") else 6
        except RuntimeError:
            continue
    try:
        return values.atVector(key).size
    except RuntimeError:
        raise TypeError(key) from None


def check_factor_jacobians(factor, values, delta=1e-6, rtol=1e-6):
    """Every block of the factor's linearisation equals central differences of its
    unwhitened error under ``values.retract`` of that key alone (any factor, any keys)."""
    keys = list(factor.keys())
    A, _ = factor.linearize(values).jacobian()
    sqrt_info = factor.noiseModel().R() if hasattr(factor.noiseModel(), "R") else None
    column = 0
    for key in keys:
        dim = _dim_of(values, key)
        numeric = np.empty((factor.dim(), dim))
        for j in range(dim):
            plus, minus = gtsam.VectorValues(), gtsam.VectorValues()
            for other in keys:
                d = np.zeros(_dim_of(values, other))
                if other == key:
                    d[j] = delta
                plus.insert(other, d)
                minus.insert(other, -d)
            numeric[:, j] = (factor.unwhitenedError(values.retract(plus))
                             - factor.unwhitenedError(values.retract(minus))) / (2 * delta)
        analytic = A[:, column:column + dim]
        if sqrt_info is not None:
            numeric = sqrt_info @ numeric
        scale = max(1.0, np.abs(numeric).max())
        np.testing.assert_allclose(analytic, numeric, atol=rtol * scale, err_msg=f"key {key}")
        column += dim

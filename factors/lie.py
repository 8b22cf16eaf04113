"""Lie-group helpers the factors share (public: the package and its users use them too):
se(3) and so(3) generators in gtsam's tangent order (rotation first), the rigid inverse."""

import numpy as np


def invert(a_T_b: np.ndarray) -> np.ndarray:
    """Exact inverse b_T_a of a (4, 4) rigid transform, or of each of (..., 4, 4) (the
    one implementation; geometry re-exports it)."""
    a_T_b = np.asarray(a_T_b)
    if a_T_b.ndim == 2:
        b_T_a = np.eye(4)
        b_T_a[:3, :3] = a_T_b[:3, :3].T
        b_T_a[:3, 3] = -a_T_b[:3, :3].T @ a_T_b[:3, 3]
        return b_T_a
    rotation_T = np.swapaxes(a_T_b[..., :3, :3], -1, -2)
    b_T_a = np.zeros(a_T_b.shape)
    b_T_a[..., :3, :3] = rotation_T
    b_T_a[..., :3, 3] = -np.einsum("...ij,...j->...i", rotation_T, a_T_b[..., :3, 3])
    b_T_a[..., 3, 3] = 1.0
    return b_T_a


def skew(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


#: (3, 3, 3): SO3_GENERATORS[k] = [e_k]_x, so Rot3.retract(w) ~ R (I + sum w_k G_k).
SO3_GENERATORS = np.stack([skew(e) for e in np.eye(3)])

#: (6, 4, 4): hat of the unit tangent vectors [w, v]; Pose3.retract(xi) ~ T (I + sum xi_k G_k).
SE3_GENERATORS = np.zeros((6, 4, 4))
SE3_GENERATORS[:3, :3, :3] = SO3_GENERATORS
SE3_GENERATORS[3:, :3, 3] = np.eye(3)


def columns(products: np.ndarray, rows: int = 3) -> np.ndarray:
    """Stack (6, 4, 4) perturbed products into a (4*rows... ) Jacobian: one column per generator.

    Takes the top ``rows`` rows of each 4x4, flattened row-major, so the
    residual ordering matches ``matrix[:rows].ravel()``.
    """
    k = products.shape[0]
    return products[:, :rows].reshape(k, -1).T

"""Covariance of the unknowns at a solution, as its own step after any solver."""

from __future__ import annotations

import gtsam
import numpy as np

from .errors import CalibrationError


def pose_covariances(graph, values, keys, residual_dim: int, extra_params: int = 0) -> dict:
    """Marginal 6x6 covariances ([rot rad, trans] tangent) of ``keys``, scaled by the
    residual variance ``2 * error / (residual_dim - parameters)``.

    Computed from the dense Gauss-Newton Hessian with an eigen-decomposition
    rather than gtsam.Marginals: mm translations next to radian rotations make the
    Hessian badly scaled, and Marginals' Cholesky then fails on problems that are
    well observable.  A (relatively) zero eigenvalue means the data leave a
    direction unobservable.  ``extra_params``: 9-parameter calibrations also solved.

    Returns ``{"variance_scale": float, "blocks": [(6, 6) per key]}``.
    """
    n_params = 6 * len(keys) + 9 * extra_params
    dof = residual_dim - n_params
    variance = 2.0 * graph.error(values) / dof if dof > 0 else float("nan")
    ordering = gtsam.Ordering()
    all_keys = list(keys) + [k for k in gtsam.KeyVector(values.keys()) if k not in keys]
    for k in all_keys:
        ordering.push_back(k)
    hessian, _ = graph.linearize(values).hessian(ordering)
    # Jacobi scaling: the eigenvalue test must not depend on units.
    scale = 1.0 / np.sqrt(np.maximum(np.diag(hessian), 1e-300))
    scaled = hessian * np.outer(scale, scale)
    eigvals, eigvecs = np.linalg.eigh(scaled)
    if eigvals[0] <= 1e-10 * eigvals[-1]:
        raise CalibrationError(
            "the robot motions leave the calibration unobservable (the information matrix is"
            f" singular, condition {eigvals[-1] / max(eigvals[0], 1e-300):.1e}); use stops with"
            " rotations about at least two different axes")
    covariance = (eigvecs / eigvals) @ eigvecs.T * np.outer(scale, scale)
    blocks = [covariance[6 * i:6 * i + 6, 6 * i:6 * i + 6] * variance for i in range(len(keys))]
    return {"variance_scale": variance, "blocks": blocks}

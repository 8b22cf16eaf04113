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


def intrinsics_covariance(problem, camera: str, pixel_sigma: float) -> np.ndarray:
    """(9, 9) covariance of a camera's calibrateCamera intrinsics [fx, fy, s, u0, v0, k1,
    k2, p1, p2] (skew and k3 held: zero rows), from its views in ``problem``.

    calibrateCamera solves K with a free pose per view; its information is that
    bundle's, the poses eliminated (Schur complement), at ``pixel_sigma`` per coordinate.
    The views are the problem's (extra intrinsics-only images are not kept after
    detection), so this errs on the large side when there were any.
    """
    from factors.reprojection import intrinsics_vector, project_with_jacobians

    from .builders import calibration_of

    cam = problem.camera(camera)
    cal, k3 = calibration_of(cam.K, cam.dist)
    k = intrinsics_vector(cal)
    free = [0, 1, 3, 4, 5, 6, 7, 8]
    information = np.zeros((8, 8))
    points = problem.board.points
    for i in problem.corner_stops(camera):
        obs = problem.stops[i].observations[camera]
        if obs.camera_T_world is None:
            continue
        R, t = obs.camera_T_world[:3, :3], obs.camera_T_world[:3, 3]
        board_t = points[obs.point_ids]
        camera_t = board_t @ R.T + t
        _, d_point, d_k = project_with_jacobians(k, camera_t, k3)
        # camera_T_world Exp(xi): a point moves by R (w x p + v).
        d_pose = np.concatenate([-np.einsum("mij,jk->mik", d_point @ R, _skews(board_t)),
                                 d_point @ R], axis=2).reshape(-1, 6)
        d_k = d_k.reshape(-1, 9)[:, free]
        Jpp, Jpk, Jkk = d_pose.T @ d_pose, d_pose.T @ d_k, d_k.T @ d_k
        information += Jkk - Jpk.T @ np.linalg.solve(Jpp, Jpk)
    covariance = np.zeros((9, 9))
    scale = 1.0 / np.sqrt(np.maximum(np.diag(information), 1e-300))
    try:
        inverse = np.linalg.inv(information * np.outer(scale, scale)) * np.outer(scale, scale)
    except np.linalg.LinAlgError:
        raise CalibrationError(f"camera {camera}: its views do not determine its intrinsics"
                               " (too few or too alike)") from None
    covariance[np.ix_(free, free)] = inverse * pixel_sigma ** 2
    return covariance


def _skews(points: np.ndarray) -> np.ndarray:
    """(m, 3, 3) [p]x of each point."""
    out = np.zeros((len(points), 3, 3))
    out[:, 0, 1], out[:, 0, 2] = -points[:, 2], points[:, 1]
    out[:, 1, 0], out[:, 1, 2] = points[:, 2], -points[:, 0]
    out[:, 2, 0], out[:, 2, 1] = -points[:, 1], points[:, 0]
    return out

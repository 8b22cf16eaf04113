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
    error = graph.error(values)
    if not np.isfinite(error):
        raise CalibrationError(f"the residuals overflow at the solution (error {error}): {_SCALE}")
    variance = 2.0 * error / dof if dof > 0 else float("nan")
    ordering = gtsam.Ordering()
    all_keys = list(keys) + [k for k in gtsam.KeyVector(values.keys()) if k not in keys]
    for k in all_keys:
        ordering.push_back(k)
    hessian, _ = graph.linearize(values).hessian(ordering)
    diag = np.diag(hessian)
    if not np.all(np.isfinite(hessian)):
        raise CalibrationError(f"the information matrix overflows: {_SCALE}")
    if not diag.max() > 1e-300:
        raise CalibrationError(
            "the data carry no information about X and Z (the information matrix is zero):"
            " the noise sigmas are too large or infinite; give finite, sensible sigmas")
    # Jacobi scaling: the eigenvalue test must not depend on units.
    scale = 1.0 / np.sqrt(np.maximum(diag, 1e-300))
    scaled = hessian * np.outer(scale, scale)
    try:
        eigvals, eigvecs = np.linalg.eigh(scaled)
    except np.linalg.LinAlgError:
        raise CalibrationError(f"the information matrix cannot be decomposed: {_SCALE}") from None
    if eigvals[0] <= 1e-10 * eigvals[-1]:
        raise CalibrationError(_unobservable(eigvals, eigvecs[:, 0], _coordinates(all_keys, values),
                                             diag, values))
    covariance = (eigvecs / eigvals) @ eigvecs.T * np.outer(scale, scale)
    blocks = [covariance[6 * i:6 * i + 6, 6 * i:6 * i + 6] * variance for i in range(len(keys))]
    return {"variance_scale": variance, "blocks": blocks}


_SCALE = ("the data's scales are out of range (translations far larger than the board, or"
          " sigmas near 0); check the units of the poses and the sigmas")
_AXES = ("rx", "ry", "rz", "tx", "ty", "tz")
_CALIBRATION = ("fx", "fy", "skew", "cx", "cy", "k1", "k2", "p1", "p2")


def _coordinates(keys, values) -> list[tuple[str, str, int]]:
    """(unknown, axis, key) per tangent coordinate of ``keys`` in order: ``("X", "tx",
    key)``, ``("K0", "fx", key)``."""
    out = []
    for key in keys:
        symbol = gtsam.Symbol(key)
        label = f"{chr(symbol.chr()).upper()}{symbol.index()}"
        dim = _dim(values, key)
        axes = _AXES if dim == 6 else _CALIBRATION if dim == 9 else \
            tuple(str(i) for i in range(dim))
        out += [("X" if label == "X0" else label, axis, key) for axis in axes]
    return out


def _dim(values, key) -> int:
    for getter, dim in (("atPose3", 6), ("atCal3DS2", 9), ("atRot3", 3), ("atCal3_S2", 5)):
        try:
            getattr(values, getter)(key)
            return dim
        except RuntimeError:
            continue
    return 6


def _unobservable(eigvals, direction, coordinates, diag, values) -> str:
    """Which unknowns the weakest direction moves, and what that usually means."""
    condition = eigvals[-1] / max(eigvals[0], 1e-300)
    weight = direction ** 2
    involved = [coordinates[i] for i in np.argsort(-weight) if weight[i] > 0.1][:4] \
        if len(coordinates) == len(weight) else []
    parts = ["the data leave part of the calibration undetermined (the information matrix is"
             f" singular, condition {condition:.1e})"]
    if involved:
        parts.append("the free direction moves " + ", ".join(f"{u} {a}" for u, a, _ in involved))
    axes = {a for _, a, _ in involved}
    spread = diag.max() / max(diag.min(), 1e-300)
    if axes & set(_CALIBRATION):
        focal = [f"{u} fx = {values.atCal3DS2(k).fx():.4g} px" for u, a, k in involved
                 if a in _CALIBRATION and _dim(values, k) == 9]
        parts.append("these views do not fix the camera intrinsics"
                     + (f" ({', '.join(dict.fromkeys(focal))})" if focal else "")
                     + "; check K (focal lengths in pixels) or keep the intrinsics fixed (rp1)")
    elif spread > 1e16:
        parts.append(f"the problem is badly scaled (its information spans {spread:.0e}):"
                     f" {_SCALE}")
    elif axes <= {"rx", "ry", "rz"}:
        parts.append("use stops with rotations about at least two different axes")
    else:
        parts.append("add stops with varied rotations and positions, or check the poses and"
                     " the units")
    return "; ".join(parts)

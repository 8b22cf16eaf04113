"""Covariance of the unknowns at a solution, as its own step after any solver."""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from factors.reprojection import intrinsics_vector
from factors.reprojection_batch import CHUNK_CORNERS
from factors.reprojection_stack import ImageBlocks, ImageStack, image_blocks

from ..errors import CalibrationError
from ..graph.builders import calibration_of

#: The c1 / c2 residual is the top 3x4 block of the loop error, row-major: these rows are
#: its translation, the other nine its rotation (unitless); geodesic: [rot, trans].
LOOP_ROWS = {"c1": ([0, 1, 2, 4, 5, 6, 8, 9, 10], [3, 7, 11]),
             "c2": ([0, 1, 2, 4, 5, 6, 8, 9, 10], [3, 7, 11]),
             "geodesic": ([0, 1, 2], [3, 4, 5])}


def pose_covariances(graph, values, keys, residual_dim: int, extra_params: int = 0,
                     groups: tuple[list[int], list[int]] | None = None,
                     clusters: list[np.ndarray] | None = None) -> dict:
    """Marginal 6x6 covariances ([rot rad, trans] tangent) of ``keys``, scaled by the
    residual variance ``2 * error / (residual_dim - parameters)``.

    ``groups``: the rotation rows and the translation rows of every factor (the loop
    methods, :data:`LOOP_ROWS`).  Their residuals have variances of their own (unitless
    against dataset units); each is estimated from its residuals and redundancy, and
    the covariance is the sandwich H^-1 (sum_g s_g J_g^T J_g) H^-1 of the estimator's
    own weighting (the paper's cost weighs all entries alike; its answer stays the
    paper's, only its uncertainty is told right).  ``variance_components`` then holds
    s_rotation and s_translation.

    ``clusters``: per factor (the first ``len(clusters)`` of the graph), the cluster of each
    residual row (a stop: its images share its robot pose error; factors beyond get one
    cluster each): the cluster-robust sandwich H^-1 (sum_c J_c^T r_c r_c^T J_c) H^-1 x
    (G - 1) / G over the G clusters, each residual jackknifed (CR3): it holds whatever
    that shared error is.  The blocks are the larger of it and the model-based ones.

    ``groups`` are rows of one loop; a factor stacking several loops repeats them.

    Computed from the dense Gauss-Newton Hessian with an eigen-decomposition
    rather than gtsam.Marginals: mm translations next to radian rotations make the
    Hessian badly scaled, and Marginals' Cholesky then fails on problems that are
    well observable.  A (relatively) zero eigenvalue means the data leave a
    direction unobservable.  ``extra_params``: 9-parameter calibrations also solved.

    Returns ``{"variance_scale": float, "blocks": [(6, 6) per key], "full": the joint
    covariance of every variable, "full_keys": their keys (``keys`` first), "full_dims"}``.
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
    linear = graph.linearize(values)
    hessian, _ = linear.hessian(ordering)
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
    if groups is not None:
        doc = _grouped(linear, all_keys, keys, covariance, groups, variance)
    elif clusters is not None:
        doc = _clustered(linear, values, all_keys, keys, covariance, variance, clusters,
                         hessian)
    else:
        blocks = [covariance[6 * i:6 * i + 6, 6 * i:6 * i + 6] * variance
                  for i in range(len(keys))]
        doc = {"variance_scale": variance, "blocks": blocks, "full": covariance * variance,
               "basis": "information inverse x residual variance (one noise level)"}
    return doc | {"full_keys": all_keys, "full_dims": [_dim(values, k) for k in all_keys]}


def _clustered(linear, values, all_keys, keys, h_inverse, variance, labels, hessian) -> dict:
    """The cluster-robust sandwich over row clusters (see pose_covariances); ``linear``:
    the graph linearised at ``values``, ``hessian`` its information (``h_inverse``'s
    inverse)."""
    column, n = {}, 0
    for key in all_keys:
        column[key] = n
        n += _dim(values, key)
    # Per cluster, M = J^T J and v = J^T b summed over its rows, each factor's rows
    # scattered into its own columns (no dense row x parameter matrix: 4 cameras x 1000
    # stops of rp2 would need 200 MB per copy).
    clusters_of: dict = {}
    M_list, v_list = [], []
    for f in range(linear.size()):
        factor = linear.at(f)
        A, b = factor.jacobian()
        if not np.any(b):
            continue
        cols = np.concatenate([np.arange(column[key], column[key] + _dim(values, key))
                               for key in factor.keys()])
        if f < len(labels):
            # Each cluster's rows: a stable sort by label, cut where it changes.
            label_of = np.asarray(labels[f])
            order = np.argsort(label_of, kind="stable")
            names, starts = np.unique(label_of[order], return_index=True)
            pieces = [(int(label), rows) for label, rows in zip(names, np.split(order, starts[1:]))]
        else:
            pieces = [(("factor", f), slice(None))]
        block = np.ix_(cols, cols)
        for label, rows in pieces:
            if label not in clusters_of:
                clusters_of[label] = len(M_list)
                M_list.append(np.zeros((n, n)))
                v_list.append(np.zeros(n))
            g = clusters_of[label]
            A_c, b_c = A[rows], b[rows]
            M_list[g][block] += A_c.T @ A_c
            v_list[g][cols] += A_c.T @ b_c
    # The cluster's residual as if it had been left out (jackknife, "CR3"): a few
    # clusters (20 stops) leave the plain sandwich far too small.
    scores = left_out_scores(hessian, np.array(M_list).reshape(-1, n, n),
                             np.array(v_list).reshape(-1, n))
    meat = scores.T @ scores  # sum of the clusters' score outer products
    clusters = len(M_list)
    covariance = h_inverse @ meat @ h_inverse * (clusters - 1) / max(clusters, 1)
    offsets = [column[k] for k in keys]
    # A dozen clusters estimate the sandwich poorly where the model holds (no shared
    # error): take, direction by direction, the larger of it and the model-based one.
    blocks = [larger(h_inverse[o:o + 6, o:o + 6] * variance, covariance[o:o + 6, o:o + 6])
              for o in offsets]
    return {"variance_scale": variance, "blocks": blocks,
            "full": larger(h_inverse * variance, covariance),
            "basis": "larger of the model-based and the cluster-robust sandwich"
                     " (one cluster a stop, CR3)"}


def left_out_scores(information: np.ndarray, M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Per cluster c, J_c^T (I - J_c H^-1 J_c^T)^-1 b_c: its score with its residuals as
    if it had been left out (CR3), from M_c = J_c^T J_c (C, p, p), v_c = J_c^T b_c (C, p)
    and H = ``information``.  By Woodbury it is v + M (H - M)^-1 v: a solve in the
    parameters, not in the cluster's rows.  A cluster that alone determines a direction
    cannot be left out: its plain score v."""
    M = np.array(M, float)
    unit = 1.0 / np.sqrt(np.maximum(np.diag(information), 1e-300))  # Jacobi scaling
    systems = (information - M) * np.outer(unit, unit)
    try:
        x = np.linalg.solve(systems, (v * unit)[..., None])[..., 0] * unit
    except np.linalg.LinAlgError:
        x = np.zeros_like(v)
        for j in range(len(v)):
            try:
                x[j] = np.linalg.solve(systems[j], v[j] * unit) * unit
            except np.linalg.LinAlgError:
                M[j] = 0.0
    return v + (M @ x[..., None])[..., 0]


def larger(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest covariance at least ``a`` and ``b`` along the eigen-directions of
    ``b`` whitened by ``a``: a^1/2 V max(W, 1) V^T a^1/2 with b = a^1/2 V W V^T a^1/2."""
    try:
        root = np.linalg.cholesky(a)
    except np.linalg.LinAlgError:
        return b
    whitened = np.linalg.solve(root, np.linalg.solve(root, b).T)
    w, v = np.linalg.eigh(0.5 * (whitened + whitened.T))
    grown = root @ (v * np.maximum(w, 1.0)) @ v.T @ root.T
    return 0.5 * (grown + grown.T)


def _grouped(linear, all_keys, keys, h_inverse, groups, variance) -> dict:
    """The sandwich covariance with one variance per row group (see pose_covariances);
    ``linear``: the graph linearised at the solution."""
    column = {}
    for key in all_keys:
        column[key] = 6 * len(column)
    n = 6 * len(all_keys)
    parts = {name: [np.zeros((n, n)), 0.0, 0] for name in ("rotation", "translation")}
    period = len(groups[0]) + len(groups[1])
    for f in range(linear.size()):
        factor = linear.at(f)
        A, b = factor.jacobian()
        J = np.zeros((A.shape[0], n))
        for k, key in enumerate(factor.keys()):
            J[:, column[key]:column[key] + 6] = A[:, 6 * k:6 * k + 6]
        for name, group in zip(("rotation", "translation"), groups):
            rows = np.flatnonzero(np.isin(np.arange(len(b)) % period, group))
            info, _, _ = parts[name]
            info += J[rows].T @ J[rows]
            parts[name][1] += float(b[rows] @ b[rows])
            parts[name][2] += len(rows)
    components, meat = {}, np.zeros((n, n))
    for name, (info, ee, rows) in parts.items():
        redundancy = rows - float(np.sum(h_inverse * info))
        components[name] = ee / redundancy if redundancy > 0 else float("nan")
        meat += components[name] * info
    covariance = h_inverse @ meat @ h_inverse
    blocks = [covariance[6 * i:6 * i + 6, 6 * i:6 * i + 6] for i in range(len(keys))]
    return {"variance_scale": variance, "variance_components": components, "blocks": blocks,
            "full": covariance,
            "basis": "sandwich, rotation and translation residual variances estimated apart"}


#: Every Cal3DS2 parameter but the skew (OpenCV's model has none).
FREE_INTRINSICS = [0, 1, 3, 4, 5, 6, 7, 8]


@dataclass
class ViewBlocks:
    """A camera's views (board corners and a board pose) as its own calibrateCamera
    bundle sees them: the stops, their camera_T_world (n, 4, 4), the intrinsics vector k
    and k3, and per view the normal-equation pieces of its corners by a left perturbation
    of its pose and by k (:class:`factors.reprojection_stack.ImageBlocks`, in the views'
    order), with the views' residual rows."""

    stops: list[int]
    camera_T_world: np.ndarray
    k: np.ndarray
    blocks: object
    rows: int


def view_blocks(problem, camera: str) -> ViewBlocks:
    """:class:`ViewBlocks` of ``camera`` in ``problem``, from one vectorised pass."""

    cam = problem.camera(camera)
    cal, k3 = calibration_of(cam.K, cam.dist)
    k = intrinsics_vector(cal)
    points = problem.board.points
    views = [(i, problem.stops[i].observations[camera]) for i in problem.corner_stops(camera)]
    views = [(i, obs) for i, obs in views if obs.camera_T_world is not None]
    poses = np.array([obs.camera_T_world for _, obs in views]).reshape(-1, 4, 4)
    if not views:
        return ViewBlocks([], poses, k, None, 0)
    stack = ImageStack([points[obs.point_ids] for _, obs in views],
                       [obs.corners for _, obs in views])
    # The chain Z B X^-1 with X = Z = I and B = camera_T_world: each view's own pose; in
    # cache-sized pieces.
    ordered = poses[stack.order]
    blocks = ImageBlocks.concatenate([
        image_blocks(np.eye(4), np.eye(4), k, ordered[images], sub, k3, intrinsics=True)
        for images, sub in stack.chunks(CHUNK_CORNERS)])
    back = np.argsort(stack.order)  # internal order -> the views' order
    for name in ("G", "g", "P", "Q", "q", "ad", "behind", "ee"):
        setattr(blocks, name, getattr(blocks, name)[back])
    return ViewBlocks([i for i, _ in views], poses, k, blocks, stack.rows)


def intrinsics_covariance(problem, camera: str, pixel_sigma: float | None = None,
                          views: ViewBlocks | None = None) -> np.ndarray:
    """(9, 9) covariance of a camera's calibrateCamera intrinsics [fx, fy, s, u0, v0, k1,
    k2, p1, p2] (skew and k3 held: zero rows), from its views in ``problem``.

    calibrateCamera solves K with a free pose per view; its information is that
    bundle's, the poses eliminated (Schur complement, 6x6 per view), at ``pixel_sigma``
    per coordinate (default: the views' own residuals over their redundancy).  The views
    are the problem's (extra intrinsics-only images are not kept after detection), so
    this errs on the large side when there were any.  ``views``: the camera's
    :func:`view_blocks`, when the caller has them already.
    """
    free = FREE_INTRINSICS
    views = view_blocks(problem, camera) if views is None else views
    information = np.zeros((8, 8))
    if views.blocks is not None:
        b = views.blocks
        P = b.P[:, free]  # (n, 8, 6): d_k^T J_pose per view
        information = b.Q[:, free][:, :, free].sum(0) - \
            (P @ np.linalg.solve(b.G, P.transpose(0, 2, 1))).sum(0)
    if pixel_sigma is None:
        n_views = len(views.stops)
        pixel_sigma = np.sqrt((views.blocks.total if n_views else 0.0)
                              / max(views.rows - 6 * n_views - 8, 1))
    covariance = np.zeros((9, 9))
    scale = 1.0 / np.sqrt(np.maximum(np.diag(information), 1e-300))
    try:
        inverse = np.linalg.inv(information * np.outer(scale, scale)) * np.outer(scale, scale)
    except np.linalg.LinAlgError:
        raise CalibrationError(f"camera {camera}: its views do not determine its intrinsics"
                               " (too few or too alike)") from None
    covariance[np.ix_(free, free)] = inverse * pixel_sigma ** 2
    return covariance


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
    focal_lengths = [f"{u} fx = {values.atCal3DS2(k).fx():.4g} px" for u, _, k in
                     dict.fromkeys((u, "", k) for u, _, k in coordinates) if _dim(values, k) == 9]
    if len(coordinates) == len(diag) and diag.min() <= 0:
        # Points behind a camera give no information (cheirality): the solution left the
        # board out of sight, which a wrong K or wrong poses cause.
        blind = sorted({u for (u, _, _), d in zip(coordinates, diag) if d <= 0})
        parts.append(f"{', '.join(blind)} get no information at the solution (the board ends"
                     " up behind a camera); check the intrinsics"
                     + (f" ({', '.join(focal_lengths)})" if focal_lengths else "")
                     + " and the robot poses")
    elif axes & set(_CALIBRATION):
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

"""The paper's error metrics (Sect. 3.2, 4.1) and ground-truth errors.

Arrays: ``camera_T_worlds`` (n, 4, 4) are the A_i, ``hand_T_bases`` (n, 4, 4)
the B_i, ``world_T_base`` X and ``camera_T_hand`` Z - (4, 4), or (n, 4, 4) to give
each loop its own camera's Z (several cameras) - all in dataset units.

Where the paper's formulas square a norm that its prose calls a distance
(Eq. 27 e_t, Eq. 31 rae), the default here is the unsquared distance, in
millimetres, which is what the paper's tables evidently report (their e_t and
rae are of the size of the corner errors, not of their squares); pass
``squared=True`` for the formula as printed.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import cv2
import numpy as np

from factors.reprojection_batch import CHUNK_CORNERS
from factors.reprojection_stack import pieces

from ..model.geometry import invert, rotation_angle_deg

#: What each metric measures, in which unit (for --help, the summary and the README).
UNITS = {
    "rrmse_px": "reprojection RMSE through the calibrated chain Z B_i X^-1 (Eq. 29), pixels",
    "e_R1": "mean ||R_A R_X - R_Z R_B||_F^2 over loops (Eq. 24), no unit",
    "e_R2_deg": "mean rotation angle of the loop error (Eq. 25-26), degrees",
    "e_t": "mean translation of the loop error (Eq. 27), dataset units",
    "e_C": "mean ||A X - Z B||_F^2 (Eq. 28), mixes units as the paper does",
    "rae": "mean distance of triangulated board points to the true ones (Eq. 30-31),"
           " dataset units",
}


def _loops(camera_T_worlds, hand_T_bases, world_T_base, camera_T_hand):
    a = np.asarray(camera_T_worlds, dtype=float)
    b = np.asarray(hand_T_bases, dtype=float)
    return a @ world_T_base, camera_T_hand @ b


def e_r1(camera_T_worlds, hand_T_bases, world_T_base, camera_T_hand) -> float:
    """Eq. 24: mean ||R_A R_X - R_Z R_B||_F^2 (no unit)."""
    left, right = _loops(camera_T_worlds, hand_T_bases, world_T_base, camera_T_hand)
    return float(np.mean(np.sum((left[:, :3, :3] - right[:, :3, :3]) ** 2, axis=(1, 2))))


def e_r2_deg(camera_T_worlds, hand_T_bases, world_T_base, camera_T_hand) -> float:
    """Eq. 25-26: mean angle of (R_Z R_B)^T R_A R_X, degrees."""
    left, right = _loops(camera_T_worlds, hand_T_bases, world_T_base, camera_T_hand)
    return float(np.mean(_angles_deg(np.swapaxes(right[:, :3, :3], 1, 2) @ left[:, :3, :3])))


def _angles_deg(rotations: np.ndarray) -> np.ndarray:
    """rotation_angle_deg of each of (n, 3, 3) rotations."""
    R = rotations
    cos = np.clip((np.trace(R, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    sin = np.linalg.norm(np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0],
                                   R[:, 1, 0] - R[:, 0, 1]], axis=1), axis=1) / 2.0
    return np.degrees(np.arctan2(sin, cos))


def e_t(camera_T_worlds, hand_T_bases, world_T_base, camera_T_hand, squared=False) -> float:
    """Eq. 27: mean ||(R_A t_X + t_A) - (R_Z t_B + t_Z)||, dataset units (squared on request)."""
    left, right = _loops(camera_T_worlds, hand_T_bases, world_T_base, camera_T_hand)
    d = np.linalg.norm(left[:, :3, 3] - right[:, :3, 3], axis=1)
    return float(np.mean(d ** 2 if squared else d))


def loop_errors(camera_T_worlds, hand_T_bases, world_T_base, camera_T_hand):
    """Per loop, (rotation deg, translation in dataset units) of (A_i X)^-1 Z B_i (Z one
    (4, 4), or one per loop (n, 4, 4))."""
    left, right = _loops(camera_T_worlds, hand_T_bases, world_T_base, camera_T_hand)
    if not len(left):
        return []
    R_t = np.swapaxes(left[:, :3, :3], 1, 2)
    inverse = np.zeros_like(left)
    inverse[:, :3, :3] = R_t
    inverse[:, :3, 3] = -(R_t @ left[:, :3, 3:])[..., 0]
    inverse[:, 3, 3] = 1.0
    error = inverse @ right
    angles = _angles_deg(error[:, :3, :3])
    distances = np.linalg.norm(error[:, :3, 3], axis=1)
    return [(float(r), float(t)) for r, t in zip(angles, distances)]


def e_c(camera_T_worlds, hand_T_bases, world_T_base, camera_T_hand) -> float:
    """Eq. 28: mean ||A X - Z B||_F^2 (mixes units, as in the paper)."""
    left, right = _loops(camera_T_worlds, hand_T_bases, world_T_base, camera_T_hand)
    return float(np.mean(np.sum((left - right) ** 2, axis=(1, 2))))


def project(K, dist, camera_T_world, world_t_points) -> np.ndarray:
    """(m, 2) pixels with OpenCV's camera model."""
    rvec, _ = cv2.Rodrigues(np.ascontiguousarray(camera_T_world[:3, :3]))
    px, _ = cv2.projectPoints(np.asarray(world_t_points, float).reshape(-1, 1, 3), rvec,
                              np.ascontiguousarray(camera_T_world[:3, 3]), K,
                              np.zeros(5) if dist is None else dist)
    return px.reshape(-1, 2)


def chain_camera_T_world(world_T_base, camera_T_hand, hand_T_base) -> np.ndarray:
    """The calibrated chain Z B X^-1 (paper Eq. 13); ``hand_T_base`` one (4, 4) or
    (n, 4, 4), X inverted once."""
    return camera_T_hand @ hand_T_base @ invert(world_T_base)


def reprojection_residuals(K, dist, world_T_base, camera_T_hand, hand_T_bases, corner_sets,
                           world_t_corners) -> list[np.ndarray]:
    """Per view, the (k,) pixel distances between detected corners and the chain's
    reprojections.  ``world_t_corners``: one (m, 3) array for every view, or a list of
    each view's (k, 3) points (partial views)."""
    per_view = isinstance(world_t_corners, (list, tuple))
    views = list(zip(hand_T_bases, corner_sets))
    if not views:
        return []
    points = [np.asarray(world_t_corners[v] if per_view else world_t_corners,
                         float).reshape(-1, 3) for v in range(len(views))]
    counts = [len(p) for p in points]
    corner_sets = [np.asarray(c, float).reshape(-1, 2) for _, c in views]
    if [len(c) for c in corner_sets] != counts:
        raise ValueError("each view needs one corner per point")
    chains = chain_camera_T_world(world_T_base, camera_T_hand, np.array([B for B, _ in views]))
    distances = []
    # Each piece of views' points in their cameras, projected in one call (rvec = tvec = 0).
    for views_ in pieces(counts, CHUNK_CORNERS):
        n = [counts[v] for v in views_]
        R = np.repeat(chains[views_, :3, :3], n, axis=0)
        in_camera = (R @ np.concatenate([points[v] for v in views_])[..., None])[..., 0] \
            + np.repeat(chains[views_, :3, 3], n, axis=0)
        px, _ = cv2.projectPoints(in_camera.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K,
                                  np.zeros(5) if dist is None else dist)
        corners = np.concatenate([corner_sets[v] for v in views_])
        distances.append(np.linalg.norm(px.reshape(-1, 2) - corners, axis=1))
    return np.split(np.concatenate(distances), np.cumsum(counts)[:-1])


def rms(values) -> float:
    """Root mean square over arrays of any lengths (NaN when empty)."""
    flat = np.concatenate([np.ravel(v) for v in values]) if len(values) else np.zeros(0)
    return float(np.sqrt(np.mean(flat ** 2))) if flat.size else float("nan")


def rms_each(values) -> list[float]:
    """:func:`rms` of each array (NaN for an empty one), in one pass."""
    lengths = np.array([np.size(v) for v in values])
    if not len(lengths):
        return []
    sums = np.zeros(len(lengths))
    full = lengths > 0
    if full.any():
        squares = np.concatenate([np.ravel(v) for v in values]) ** 2
        sums[full] = np.add.reduceat(squares, np.r_[0, np.cumsum(lengths)[:-1]][full])
    with np.errstate(invalid="ignore", divide="ignore"):
        return [float(x) for x in np.where(full, np.sqrt(sums / np.maximum(lengths, 1)),
                                           np.nan)]


def rrmse(K, dist, world_T_base, camera_T_hand, hand_T_bases, corner_sets,
          world_t_corners) -> float:
    """Eq. 29: reprojection RMS error through the calibrated chain, pixels."""
    return rms(reprojection_residuals(K, dist, world_T_base, camera_T_hand, hand_T_bases,
                                      corner_sets, world_t_corners))


#: A point whose triangulation is worse conditioned than this is left out (and counted).
MAX_TRIANGULATION_CONDITION = 1e12


def triangulate_views(views, n_points: int | None = None) -> np.ndarray:
    """Least-squares 3-D points (n, 3) from ``views`` = [(K, dist, camera_T_world, (k, 2)
    pixels[, (k,) point ids])]; without ids every view sees the same n points in order.

    Linear (DLT on undistorted rays) then Gauss-Newton on the pixel error, i.e. the
    minimiser of the paper's Eq. 30 for each point; vectorised over the points and the
    views, one OpenCV call per lens (consecutive views with the same K and dist) and
    iteration.  A view adds nothing to a point it did not see, so a point seen by fewer
    than two views comes out NaN.

    Never raises on bad geometry: the world is centred and scaled on the cameras first
    (Hartley's normalisation, so that mm translations next to unit rays stay well
    conditioned), each point's DLT is a 4x4 normal matrix (memory linear in the points)
    solved by an eigen-decomposition, and a point whose DLT or Gauss-Newton system is
    singular or conditioned worse than MAX_TRIANGULATION_CONDITION (parallel rays, one
    bad pose, a wrong image size) comes out NaN as well; :func:`left_out` counts them.
    """
    views = [v if len(v) == 5 else (*v, np.arange(len(v[3]))) for v in views]
    if n_points is None:
        n_points = max((int(v[4].max()) + 1 for v in views if len(v[4])), default=0)
    n = n_points
    points = np.full((n, 3), np.nan)
    finite = np.isfinite(np.array([v[2] for v in views], float)).all(axis=(1, 2)) \
        if views else []
    usable = [v for v, ok in zip(views, finite) if ok and len(v[4])]
    if n == 0 or len(usable) < 2:
        return points
    centres = np.array([-v[2][:3, :3].T @ v[2][:3, 3] for v in usable])
    centre = centres.mean(axis=0)
    spread = float(np.sqrt(np.mean(np.sum((centres - centre) ** 2, axis=1))))
    scale = spread if spread > 0 else max(1.0, float(np.linalg.norm(centre)))
    # world = centre + scale * normalised: P_n = P [[scale I, centre], [0, 1]]
    to_world = np.eye(4)
    to_world[:3, :3] *= scale
    to_world[:3, 3] = centre
    normal = np.zeros((n, 4, 4))
    seen = np.zeros(n, int)
    groups = [(K, dist, _rows_of([members[v] for v in piece]))
              for K, dist, members in _lens_groups(usable)
              for piece in pieces([len(m[4]) for m in members], CHUNK_CORNERS)]
    for K, dist, rows in groups:
        try:
            rays = cv2.undistortPoints(rows.pixels.reshape(-1, 1, 2), K,
                                       np.zeros(5) if dist is None else dist).reshape(-1, 2)
        except cv2.error:
            continue
        P = (rows.poses @ to_world)[:, :3][rows.view]
        # Each corner's two DLT rows (m, 2, 4), normalised (a zero or non-finite row adds
        # nothing); their products summed per point.
        raw = rays[:, :, None] * P[:, 2:3] - P[:, :2]
        norms = np.linalg.norm(raw, axis=2)
        good = np.isfinite(norms) & (norms > 0)
        unit = np.where(good[..., None], raw / np.where(good, norms, 1.0)[..., None], 0.0)
        _add_by_id(normal, rows.ids, unit.transpose(0, 2, 1) @ unit)
        np.add.at(seen, rows.ids[np.all(np.isfinite(rays), axis=1)], 1)
    enough = np.flatnonzero(seen >= 2)
    if not enough.size:
        return points
    eigvals, eigvecs = np.linalg.eigh(normal[enough])
    homogeneous = eigvecs[:, :, 0]
    # A unique point needs the other three directions well determined, and a finite w.
    unique = eigvals[:, 1] > eigvals[:, 3] / MAX_TRIANGULATION_CONDITION
    finite_w = np.abs(homogeneous[:, 3]) > 1e-12 * np.linalg.norm(homogeneous, axis=1)
    keep = unique & finite_w
    enough = enough[keep]
    normalised = homogeneous[keep, :3] / homogeneous[keep, 3:]
    points[enough] = centre + scale * normalised
    stacks = [(K, dist, rows, rows.poses[:, :3, :3][rows.view], rows.poses[:, :3, 3][rows.view])
              for K, dist, rows in groups]
    for _ in range(5):
        JtJ, Jtr = np.zeros((n, 3, 3)), np.zeros((n, 3))
        for K, dist, rows, rotations, translations in stacks:
            good = np.isfinite(points[rows.ids, 0])
            if not good.any():
                continue
            R, t = (rotations, translations) if good.all() else (rotations[good],
                                                                  translations[good])
            in_camera = (R @ points[rows.ids[good]][..., None])[..., 0] + t
            # Projected from the camera frame (rvec = tvec = 0): the tvec columns of the
            # Jacobian are d(pixel)/d(camera point); times R for a point in the world frame.
            proj, d = cv2.projectPoints(in_camera.reshape(-1, 1, 3), np.zeros(3), np.zeros(3),
                                        K, np.zeros(5) if dist is None else dist)
            J = d[:, 3:6].reshape(-1, 2, 3) @ R
            r = proj.reshape(-1, 2) - rows.pixels[good]
            fine = np.isfinite(J).all(axis=(1, 2)) & np.isfinite(r).all(axis=1)
            ids = rows.ids[good]
            if not fine.all():
                ids, J, r = ids[fine], J[fine], r[fine]
            # Per corner J^T J and J^T r written out (tiny batched products are slow).
            _add_by_id(JtJ, ids, J[:, 0, :, None] * J[:, 0, None, :]
                       + J[:, 1, :, None] * J[:, 1, None, :])
            _add_by_id(Jtr, ids, J[:, 0] * r[:, :1] + J[:, 1] * r[:, 1:])
        active = np.flatnonzero(np.isfinite(points[:, 0]))
        if not active.size:
            break
        lam = np.linalg.eigvalsh(JtJ[active])
        solvable = (lam[:, 0] > lam[:, 2] / MAX_TRIANGULATION_CONDITION) & \
            np.all(np.isfinite(lam), axis=1)
        points[active[~solvable]] = np.nan
        active = active[solvable]
        step = np.linalg.solve(JtJ[active], -Jtr[active][..., None])[..., 0]
        points[active] = points[active] + step
        # Converged when a step moves no point by more than 1e-7 of the cameras' spread
        # (Gauss-Newton's next step is then ~1e-12 of it: the DLT start is close).
        if not step.size or np.abs(step).max() < 1e-7 * scale:
            break
    return points


def _add_by_id(target: np.ndarray, ids: np.ndarray, values: np.ndarray) -> None:
    """``target[ids] += values`` with repeated ids (np.add.at's sum to rounding), by a
    stable sort and one reduceat."""
    if not len(ids):
        return
    order = np.argsort(ids, kind="stable")
    ordered = ids[order]
    starts = np.flatnonzero(np.r_[True, ordered[1:] != ordered[:-1]])
    target[ordered[starts]] += np.add.reduceat(values[order], starts, axis=0)


@dataclass(frozen=True)
class _Rows:
    """Every corner of a group of views, one row each: pixels (m, 2), point ids (m,),
    the index of its view (m,) into poses (v, 4, 4) camera_T_world."""

    pixels: np.ndarray
    ids: np.ndarray
    view: np.ndarray
    poses: np.ndarray


def _lens_groups(views):
    """Consecutive views through the same K and dist, as [(K, dist, [views])]."""
    groups = []
    for v in views:
        if groups and groups[-1][0] is v[0] and groups[-1][1] is v[1]:
            groups[-1][2].append(v)
        else:
            groups.append((v[0], v[1], [v]))
    return groups


def _rows_of(views) -> _Rows:
    return _Rows(np.concatenate([np.asarray(v[3], float).reshape(-1, 2) for v in views]),
                 np.concatenate([np.asarray(v[4]) for v in views]),
                 np.repeat(np.arange(len(views)), [len(v[4]) for v in views]),
                 np.array([v[2] for v in views], float))


def left_out(views_per_point: np.ndarray, points: np.ndarray) -> int:
    """How many points seen by two views or more could not be triangulated."""
    return int(np.sum((views_per_point >= 2) & ~np.all(np.isfinite(points), axis=1)))


def triangulated_corners(cameras, world_T_base, camera_T_hands, stops, n_corners) -> np.ndarray:
    """(n, 3) target points triangulated through the calibrated chain (paper Eq. 30); NaN
    for points fewer than two views saw.  Arguments as for :func:`rae`."""
    robot = np.array([stop.hand_T_base for stop in stops]).reshape(-1, 4, 4)
    views = []
    for d, (name, K, dist) in enumerate(cameras):
        chains = chain_camera_T_world(world_T_base, camera_T_hands[d], robot)
        views += [(K, dist, chain, obs.corners, obs.point_ids if obs.point_ids is not None
                   else np.arange(len(obs.corners)))
                  for stop, chain in zip(stops, chains)
                  for obs in [stop.observations.get(name)]
                  if obs is not None and obs.corners is not None]
    if len(views) < 2:
        return np.full((n_corners, 3), np.nan)
    return triangulate_views(views, n_corners)


def rae(cameras, world_T_base, camera_T_hands, stops, world_t_corners, squared=False) -> float:
    """Eq. 30-31: triangulate each corner from every (stop, camera) that saw it through
    the calibrated chain; mean distance to the true corner, dataset units.

    ``cameras``: list of (name, K, dist); ``stops``: the problem's stops (with corners).
    """
    points = triangulated_corners(cameras, world_T_base, camera_T_hands, stops,
                                  len(world_t_corners))
    return rae_of_points(points, world_t_corners, squared)


def rae_of_points(points, world_t_corners, squared=False) -> float:
    """Eq. 31 from already triangulated corners (NaN rows skipped)."""
    dist = np.linalg.norm(points - world_t_corners, axis=1)
    dist = dist[np.isfinite(dist)]
    if not dist.size:
        return float("nan")
    return float(np.mean(dist ** 2 if squared else dist))


def ground_truth_errors(estimate_T, true_T) -> dict:
    """Eq. 33-34 for one transform: Frobenius rotation error, translation error, angle (deg)."""
    estimate_T, true_T = np.asarray(estimate_T), np.asarray(true_T)
    return {"e_R_frobenius": float(np.linalg.norm(estimate_T[:3, :3] - true_T[:3, :3])),
            "e_t": float(np.linalg.norm(estimate_T[:3, 3] - true_T[:3, 3])),
            "angle_deg": rotation_angle_deg(estimate_T[:3, :3].T @ true_T[:3, :3])}


@dataclass(frozen=True)
class PoseError:
    """One estimated transform against the truth (paper Eq. 33-34).

    e_R_frobenius : ||R - R_true||_F, no unit; e_t : ||t - t_true||, dataset units;
    angle_deg : angle of R^T R_true, degrees.
    """

    e_R_frobenius: float
    e_t: float
    angle_deg: float


@dataclass(frozen=True)
class GroundTruthErrors:
    """Errors of the paper's X and of each Z_d against ``ground_truth.json``; None where
    it does not know that one."""

    X: PoseError | None
    Z: list[PoseError | None]

    def to_dict(self) -> dict:
        return {"X": None if self.X is None else asdict(self.X),
                "Z": [None if z is None else asdict(z) for z in self.Z]}


@dataclass(frozen=True)
class Metrics:
    """The paper's metrics of one calibration (units in :data:`UNITS`).

    rrmse_px : per camera, None without corners; rrmse_per_stop_px : per camera
    {stop: px}; e_R1, e_R2_deg, e_t, e_C : loop errors over every loop; rae : None
    without corners (or when no point could be triangulated); ground_truth : when the
    dataset has one; loop_error_per_stop : per camera {stop: (rotation deg, translation
    in dataset units)} of (A_i X)^-1 Z B_i; rae_left_out : points seen twice or more
    that could not be triangulated (singular or ill-conditioned), not in rae.
    """

    rrmse_px: list
    rrmse_per_stop_px: list
    e_R1: float
    e_R2_deg: float
    e_t: float
    e_C: float
    rae: float | None
    ground_truth: GroundTruthErrors | None = None
    loop_error_per_stop: list = field(default_factory=list)
    #: target points seen by two views or more that rae left out (ill-conditioned)
    rae_left_out: int = 0
    #: per camera, the reprojection RMSE through the robot poses the method estimated
    #: (joint), px; None for methods that take the robot's poses as they are
    rrmse_estimated_robot_px: list | None = None

    def to_dict(self) -> dict:
        out = {"rrmse_px": self.rrmse_px, "rrmse_per_stop_px": self.rrmse_per_stop_px,
               "e_R1": self.e_R1, "e_R2_deg": self.e_R2_deg, "e_t": self.e_t, "e_C": self.e_C,
               "rae": self.rae, "rae_left_out": self.rae_left_out,
               "rrmse_estimated_robot_px": self.rrmse_estimated_robot_px,
               "loop_error_per_stop": [{i: {"rotation_deg": r, "translation": t}
                                        for i, (r, t) in per.items()}
                                       for per in self.loop_error_per_stop]}
        if self.ground_truth is not None:
            out["ground_truth"] = self.ground_truth.to_dict()
        return out


def pose_error(estimate_T, true_T) -> PoseError:
    return PoseError(**ground_truth_errors(estimate_T, true_T))


def evaluate(problem, X, Zs, estimated_robot: dict | None = None):
    """Metrics of the calibration (X, [Z_d]) (paper symbols) on ``problem``.

    ``estimated_robot``: {stop: B_i} the method estimated (joint); the reprojection RMSE
    through them is reported beside the one through the robot's own poses.

    Returns (Metrics, (n, 3) triangulated target points or None).
    """
    robot = [problem.mount.robot_pose(s.hand_T_base) for s in problem.stops]
    a_all, b_all, z_all = [], [], []
    rrmse_px, per_stop, loop_per_stop, through_estimate = [], [], [], []
    has_corners = any(problem.corner_stops(c.name) for c in problem.cameras)
    points = problem.board.points if has_corners else None  # pose-only data: never built
    for d, cam in enumerate(problem.cameras):
        idx = problem.pose_stops(cam.name)
        for i in idx:
            a_all.append(problem.stops[i].observations[cam.name].camera_T_world)
            b_all.append(robot[i])
            z_all.append(Zs[d])
        loop_per_stop.append(dict(zip(idx, loop_errors(
            [problem.stops[i].observations[cam.name].camera_T_world for i in idx],
            [robot[i] for i in idx], X, Zs[d]))))
        idx = problem.corner_stops(cam.name)
        if idx and cam.K is not None:
            seen = [problem.stops[i].observations[cam.name] for i in idx]
            res = reprojection_residuals(cam.K, cam.dist, X, Zs[d], [robot[i] for i in idx],
                                         [o.corners for o in seen],
                                         [points[o.point_ids] for o in seen])
            rrmse_px.append(rms(res))
            per_stop.append(dict(zip(map(int, idx), rms_each(res))))
            if estimated_robot is not None:
                through_estimate.append(rms(reprojection_residuals(
                    cam.K, cam.dist, X, Zs[d], [estimated_robot[i] for i in idx],
                    [o.corners for o in seen], [points[o.point_ids] for o in seen])))
        else:
            rrmse_px.append(None)
            per_stop.append({})
            through_estimate.append(None)
    # Per-loop Z (n, 4, 4): each loop with its own camera's Z (Eq. 22's sum over d).
    loops = (np.array(a_all), np.array(b_all), X, np.array(z_all))
    triangulated, rae_value, missed = None, None, 0
    if has_corners and all(c.K is not None for c in problem.cameras):
        chain_stops = [type(s)(B, s.observations) for B, s in zip(robot, problem.stops)]
        triangulated = triangulated_corners([(c.name, c.K, c.dist) for c in problem.cameras], X,
                                            Zs, chain_stops, problem.board.n_points)
        rae_value = rae_of_points(triangulated, points)
        if not np.isfinite(rae_value):
            rae_value = None
        views = np.zeros(problem.board.n_points, int)
        for s in problem.stops:
            for o in s.observations.values():
                if o.corners is not None:
                    views[o.point_ids] += 1
        missed = left_out(views, triangulated)
    truth = problem.mount.partial_truth(problem.ground_truth)
    gt = None if truth is None else GroundTruthErrors(
        None if truth[0] is None else pose_error(X, truth[0]),
        [None if t is None else pose_error(z, t) for z, t in zip(Zs, truth[1])])
    return Metrics(rrmse_px, per_stop, e_r1(*loops), e_r2_deg(*loops), e_t(*loops),
                   e_c(*loops), rae_value, gt, loop_per_stop, missed,
                   through_estimate if estimated_robot is not None else None), triangulated

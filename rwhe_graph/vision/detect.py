"""Target detection, intrinsic calibration and PnP with OpenCV, on any target.

Distortion model: OpenCV's k1 k2 p1 p2 with k3 held at 0 by default, which is
exactly gtsam's ``Cal3DS2`` (zero skew), so the reprojection factors use the
very model that calibrated the camera.  ``--distortion k1k2p1p2k3`` frees k3.
Every view may see any subset of the target's points (its observation's ``point_ids``).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..errors import CalibrationError
from ..model.geometry import make_pose
from ..model.limits import MAX_TRANSLATION
from ..model.problem import MIN_STOPS, Camera, Problem, Stop
from .find import common_image_size, cv_message, search_all

DISTORTION_MODELS = {
    "k1k2p1p2": cv2.CALIB_FIX_K3,
    "k1k2p1p2k3": 0,
}
#: A detection must fit its own PnP (or calibrateCamera's view pose): its reprojection
#: RMSE may not exceed max(FLOOR, FACTOR x the camera's median), else it is rejected as
#: a false board.  Real views fit to 0.1-0.4 px; a board "found" in clutter does not.
FIT_FLOOR_PX = 1.0
FIT_FACTOR = 5.0


@dataclass
class CameraReport:
    """What detection found for one camera."""

    name: str
    found: list[int] = field(default_factory=list)           # stops with the board
    missing: list[str] = field(default_factory=list)         # image files without it
    internal_found: int = 0
    calibration_rms_px: float | None = None
    intrinsics_from: str = "file"                            # "file" or "calibrateCamera"
    #: detections that did not fit their own pose: {"image", "rms_px", "reason"}
    rejected: list[dict] = field(default_factory=list)
    #: PnP reprojection RMSE of each kept view, by stop
    pnp_rms_px: dict[int, float] = field(default_factory=dict)
    #: the views of its images for intrinsics only: [((k, 3) points, (k, 2) pixels)]
    internal_views: list = field(default_factory=list, repr=False)


@dataclass
class DetectionReport:
    cameras: list[CameraReport]
    detection_s: float = 0.0
    intrinsics_s: float = 0.0


def solve_pnp(board_t_points, pixels, K, dist) -> np.ndarray:
    """camera_T_world (4, 4) of a planar target from (k, 3) points and their (k, 2) pixels
    (IPPE, then LM refinement); dataset units."""
    obj = np.asarray(board_t_points, np.float64).reshape(-1, 1, 3)
    img = np.asarray(pixels, np.float64).reshape(-1, 1, 2)
    if len(obj) < 4:
        raise CalibrationError(f"PnP needs at least 4 points, got {len(obj)}")
    try:
        ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_IPPE)
        if not ok:
            ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_ITERATIVE)
        if not ok:
            raise CalibrationError("PnP found no pose")
        rvec, tvec = cv2.solvePnPRefineLM(obj, img, K, dist, rvec, tvec)
    except cv2.error as exc:
        raise CalibrationError(f"PnP failed ({cv_message(exc)})") from None
    if not (np.all(np.isfinite(rvec)) and np.all(np.isfinite(tvec))):
        raise CalibrationError("PnP gave a pose with NaN or infinite entries")
    camera_T_world = make_pose(cv2.Rodrigues(rvec)[0], tvec)
    if np.abs(camera_T_world[:3, 3]).max() > MAX_TRANSLATION:
        raise CalibrationError(f"PnP put the board {np.abs(tvec).max():.3g} units away")
    return camera_T_world


def view_rms(board_t_points, pixels, K, dist, camera_T_world) -> float:
    """Reprojection RMSE (pixels) of one view through its own pose."""
    rvec, _ = cv2.Rodrigues(np.ascontiguousarray(camera_T_world[:3, :3]))
    projected, _ = cv2.projectPoints(np.asarray(board_t_points, float).reshape(-1, 1, 3), rvec,
                                     np.ascontiguousarray(camera_T_world[:3, 3]), K, dist)
    return float(np.sqrt(np.mean(np.sum((projected.reshape(-1, 2) - pixels) ** 2, axis=1))))


def fit_bound(rms_values) -> float:
    """The largest reprojection RMSE a view of this camera may have (see FIT_FLOOR_PX)."""
    return max(FIT_FLOOR_PX, FIT_FACTOR * float(np.median(rms_values)))


def calibrate_intrinsics(views, image_size, distortion="k1k2p1p2"):
    """OpenCV's calibrateCamera (Zhang) over ``views`` = [((k, 3) board points, (k, 2)
    pixels)]; returns (K (3, 3), dist (5,), rms_px, [per-view RMSE px])."""
    obj = [np.asarray(points, np.float32) for points, _ in views]
    img = [np.asarray(pixels, np.float32).reshape(-1, 1, 2) for _, pixels in views]
    try:
        rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(obj, img, tuple(image_size), None, None,
                                                         flags=DISTORTION_MODELS[distortion])
    except cv2.error as exc:
        raise CalibrationError(f"calibrateCamera failed ({cv_message(exc)})") from None
    if not (np.all(np.isfinite(K)) and np.all(np.isfinite(dist)) and np.isfinite(rms)):
        raise CalibrationError("calibrateCamera gave NaN or infinite intrinsics")
    per_view = [view_rms(points, pixels, K, dist, make_pose(cv2.Rodrigues(r)[0], t))
                for (points, pixels), r, t in zip(views, rvecs, tvecs)]
    return K, dist.ravel()[:5], float(rms), per_view


def detect(problem: Problem, distortion: str = "k1k2p1p2", progress=None,
           jobs: int | None = None) -> tuple[Problem, DetectionReport]:
    """Fill corners, intrinsics and camera_T_world for every image of ``problem``.

    Returns a new problem (the given one is not changed) and what was found.
    Observations that already carry a pose and no image are kept as they are.
    ``jobs``: processes that search the images (None: every core; see
    :mod:`.search`); ``progress(done, total)`` is called as images finish.
    Raises CalibrationError when a camera ends with fewer than 3 usable stops, or
    when one camera's images differ in size.
    """
    if distortion not in DISTORTION_MODELS:
        raise CalibrationError(f"unknown distortion model {distortion!r};"
                               f" use one of {sorted(DISTORTION_MODELS)}")
    target = problem.board
    points = target.points
    observations = [dict(s.observations) for s in problem.stops]
    t0 = time.perf_counter()
    searched = search_all(problem, observations, jobs, progress)
    t_detect, t_intr = time.perf_counter() - t0, 0.0
    cameras, reports = [], []
    for cam in problem.cameras:
        report = CameraReport(cam.name)
        image_size = common_image_size(problem, cam, searched.sizes(cam.name))
        for i, path, found in searched.stops(cam.name):
            obs = observations[i][cam.name]
            if found.detection is None:
                seen_obs = dataclasses.replace(obs, searched=True)
                if found.rejected:
                    report.rejected.append({"stop": i, "image": str(path), "rms_px": None,
                                            "reason": found.rejected})
                else:
                    report.missing.append(str(path))
            else:
                seen_obs = dataclasses.replace(obs, searched=True,
                                               corners=found.detection.pixels,
                                               point_ids=found.detection.ids)
                report.found.append(i)
            observations[i][cam.name] = seen_obs
        internal = []
        for path, found in searched.internal(cam.name):
            if found.detection is None:
                report.missing.append(str(path))
            else:
                internal.append((points[found.detection.ids], found.detection.pixels))
        report.internal_found = len(internal)
        report.internal_views = internal
        with_corners = [i for i, seen in enumerate(observations)
                        if cam.name in seen and seen[cam.name].corners is not None]
        with_pose = [i for i, seen in enumerate(observations)
                     if cam.name in seen and seen[cam.name].camera_T_world is not None]
        _distinct_views(problem, cam.name, observations, with_corners)
        if not with_corners and not with_pose:
            raise CalibrationError(
                f"{problem.source}: camera {cam.name}: the {target.describe()} was found in none"
                " of its images; check the board size in the dataset (inner corners, cols x"
                " rows) and the images")
        t0 = time.perf_counter()
        _check_corner_order(problem, cam.name, observations, with_corners)
        K, dist = cam.K, cam.dist
        if with_corners and K is None:
            if image_size is None:
                raise CalibrationError(
                    f"{problem.source}: camera {cam.name}: corners without K or images;"
                    " give the camera's K (and dist), or its image_size to calibrate it")
            try:
                K, dist = _intrinsics(problem, cam.name, observations, with_corners, internal,
                                      points, image_size, distortion, report)
            except CalibrationError as exc:
                if str(exc).startswith(problem.source):
                    raise
                raise CalibrationError(f"{problem.source}: camera {cam.name}: {exc}; check the"
                                       " images and the board size") from None
            with_corners = [i for i in with_corners if observations[i][cam.name].corners
                            is not None]
        if K is not None and dist is None:
            dist = np.zeros(5)
        fits = {}
        for i in with_corners:
            obs = observations[i][cam.name]
            try:
                pose = solve_pnp(*_view(obs, points), K, dist)
            except CalibrationError as exc:
                given = "calibrateCamera's" if report.intrinsics_from != "file" else \
                    "the dataset's"
                raise CalibrationError(
                    f"{problem.source}: camera {cam.name}, stop {i}: {exc} with {given} K ="
                    f" {np.round(K, 3).tolist()} and dist = {np.round(dist, 6).tolist()};"
                    " check the camera's K and dist and the corners") from None
            fits[i] = view_rms(*_view(obs, points), K, dist, pose)
            observations[i][cam.name] = dataclasses.replace(obs, camera_T_world=pose)
        if fits:
            bound = fit_bound(list(fits.values()))
            for i, rms in fits.items():
                if rms > bound:
                    _reject(observations, i, cam.name, report, rms,
                            f"does not fit its own PnP pose ({rms:.2f} px RMSE > {bound:.2f} px)")
                else:
                    report.pnp_rms_px[i] = rms
            with_corners = [i for i in with_corners if i in report.pnp_rms_px]
        t_intr += time.perf_counter() - t0
        usable = sum(cam.name in seen and seen[cam.name].camera_T_world is not None
                     for seen in observations)
        if usable < MIN_STOPS:
            raise CalibrationError(
                f"{problem.source}: camera {cam.name}: only {usable} usable stops (board not"
                f" found in {len(report.missing)} images); at least {MIN_STOPS} are needed")
        cameras.append(Camera(cam.name, image_size, K, dist,
                              "calibrateCamera" if report.intrinsics_from == "calibrateCamera"
                              else cam.intrinsics_from))
        reports.append(report)
    stops = [Stop(s.hand_T_base, seen, s.joints) for s, seen in zip(problem.stops, observations)]
    return problem.replace(cameras=cameras, stops=stops), DetectionReport(reports, t_detect,
                                                                          t_intr)


def _check_corner_order(problem, camera, observations, stops) -> None:
    """Refuse corners a user gave in another order than the board's: a view in clutter
    is one view that does not fit (rejected below), a convention is most of them."""
    given = [observations[i][camera] for i in stops if observations[i][camera].image is None]
    wrong = [w for w in (problem.board.order_problem(o.corners, o.point_ids) for o in given)
             if w is not None]
    if len(wrong) >= max(2, len(given) / 2):
        raise CalibrationError(f"{problem.source}: camera {camera}: in {len(wrong)} of the"
                               f" {len(given)} views given as corners, {wrong[0]}")


def _distinct_views(problem, camera: str, observations, stops: list[int]) -> None:
    """CalibrationError when a camera's detections are the same at every stop but at
    most two: copies of one image (OpenCV's closed form then ended in "determinant(R) is
    null"), or a camera that did not move relative to the board."""
    if len(stops) < MIN_STOPS:
        return
    seen: dict[bytes, list[int]] = {}
    for i in stops:
        obs = observations[i][camera]
        key = np.round(obs.corners, 3).tobytes() + np.asarray(obs.point_ids).tobytes()
        seen.setdefault(key, []).append(i)
    if len(seen) >= MIN_STOPS:
        return
    same = max(seen.values(), key=len)
    names = ", ".join(Path(observations[i][camera].image).name for i in same[:4])
    raise CalibrationError(
        f"{problem.source}: camera {camera}: the board is at the same pixels in {len(same)} of"
        f" its {len(stops)} images ({names}{', ...' if len(same) > 4 else ''}); they are copies"
        f" of one image, or the camera did not move relative to the board: give each stop its"
        f" own image (at least {MIN_STOPS} different views are needed)")


def _view(obs, points):
    """((k, 3) board points, (k, 2) pixels) of one observation."""
    return points[obs.point_ids], obs.corners


def _reject(observations, i, camera, report, rms, reason):
    obs = observations[i][camera]
    observations[i][camera] = dataclasses.replace(obs, corners=None, point_ids=None,
                                                  camera_T_world=None)
    if i in report.found:
        report.found.remove(i)
    report.rejected.append({"stop": i, "image": str(obs.image), "rms_px": rms,
                            "reason": reason})


def _intrinsics(problem, camera, observations, stops, internal, points, image_size, distortion,
                report):
    """calibrateCamera over the camera's views; views that do not fit their own pose are
    rejected and the camera calibrated again without them."""
    views = [_view(observations[i][camera], points) for i in stops] + internal
    if len(views) < 3:
        raise CalibrationError(
            f"{problem.source}: camera {camera}: board found in only {len(views)}"
            " images; calibrating intrinsics needs at least 3")
    K, dist, rms, per_view = calibrate_intrinsics(views, image_size, distortion)
    bound = fit_bound(per_view)
    bad = [k for k, value in enumerate(per_view[:len(stops)]) if value > bound]
    if bad and len(views) - len(bad) >= 3:
        for k in bad:
            _reject(observations, stops[k], camera, report, per_view[k],
                    f"does not fit calibrateCamera's view pose ({per_view[k]:.2f} px RMSE >"
                    f" {bound:.2f} px)")
        kept = [_view(observations[i][camera], points) for i in stops
                if observations[i][camera].corners is not None] + internal
        K, dist, rms, _ = calibrate_intrinsics(kept, image_size, distortion)
    report.calibration_rms_px = rms
    report.intrinsics_from = "calibrateCamera"
    return K, dist


def needs_detection(problem: Problem) -> bool:
    """Whether some image is still unsearched, or a camera with corners lacks intrinsics."""
    return any((o.image is not None and not o.searched and
                (o.corners is None or o.camera_T_world is None)) or
               (o.corners is not None and o.camera_T_world is None)
               for s in problem.stops for o in s.observations.values()) or \
        any(c.K is None for c in problem.cameras if problem.corner_stops(c.name))

"""Board detection, intrinsic calibration and PnP with OpenCV.

Distortion model: OpenCV's k1 k2 p1 p2 with k3 held at 0 by default, which is
exactly gtsam's ``Cal3DS2`` (zero skew), so the reprojection factors use the
very model that calibrated the camera.  ``--distortion k1k2p1p2k3`` frees k3.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from .errors import CalibrationError
from .geometry import make_pose
from .problem import MIN_STOPS, Board, Camera, Observation, Problem, Stop

DISTORTION_MODELS = {
    "k1k2p1p2": cv2.CALIB_FIX_K3,
    "k1k2p1p2k3": 0,
}
SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)


@dataclass
class CameraReport:
    """What detection found for one camera."""

    name: str
    found: list[int] = field(default_factory=list)           # stops with the board
    missing: list[str] = field(default_factory=list)         # image files without it
    internal_found: int = 0
    calibration_rms_px: float | None = None
    intrinsics_from: str = "file"                            # "file" or "calibrateCamera"


@dataclass
class DetectionReport:
    cameras: list[CameraReport]
    detection_s: float = 0.0
    intrinsics_s: float = 0.0


def order_corners(corners: np.ndarray, gray: np.ndarray | None = None,
                  board: Board | None = None) -> np.ndarray:
    """Put OpenCV's corners in board order; it may return them turned by 180 degrees.

    "paper" rule (default): corner 0 below the last one in the image, as the
    paper's program does; right while the camera rolls less than 90 degrees
    relative to the board.  "black-corner" rule (boards with rows + cols odd):
    corner 0 is the one diagonally next to a black outer corner square, judged
    from the image itself, so any roll works.
    """
    if board is not None and board.corner_order == "black-corner" and gray is not None:
        near_first, near_last = _outer_square_intensities(corners, gray, board)
        if near_first is not None:
            return corners[::-1].copy() if near_first > near_last else corners
    return corners[::-1].copy() if corners[0, 1] < corners[-1, 1] else corners


def _outer_square_intensities(corners, gray, board):
    """Mean grey level of the outer squares diagonal to the first and the last corner."""
    r, c = np.divmod(np.arange(board.n_corners), board.cols)
    grid = np.column_stack([c, r]).astype(np.float64)
    H, _ = cv2.findHomography(grid, corners.astype(np.float64))
    if H is None:
        return None, None
    offsets = np.array([[dx, dy] for dx in (-0.25, 0, 0.25) for dy in (-0.25, 0, 0.25)])
    values = []
    for center in ((-0.5, -0.5), (board.cols - 0.5, board.rows - 0.5)):
        pts = cv2.perspectiveTransform((np.asarray(center) + offsets).reshape(-1, 1, 2), H)
        pts = np.rint(pts.reshape(-1, 2)).astype(int)
        inside = (pts[:, 0] >= 0) & (pts[:, 0] < gray.shape[1]) & (pts[:, 1] >= 0) \
            & (pts[:, 1] < gray.shape[0])
        if not inside.all():
            return None, None
        values.append(float(gray[pts[:, 1], pts[:, 0]].mean()))
    return values


def find_corners(image_path: Path, board: Board) -> tuple[np.ndarray | None, tuple]:
    """(m, 2) sub-pixel corners in board order, or None; and the image (w, h)."""
    pattern_size = board.pattern_size
    gray = cv2.imread(str(image_path), cv2.IMREAD_GRAYSCALE)
    if gray is None:
        raise CalibrationError(f"{image_path}: cannot read the image (missing or not an image)")
    size = (gray.shape[1], gray.shape[0])
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(gray, pattern_size, flags=flags)
    if not found:
        found, corners = cv2.findChessboardCornersSB(gray, pattern_size,
                                                     flags=cv2.CALIB_CB_EXHAUSTIVE)
        if not found:
            return None, size
    else:
        corners = cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1), SUBPIX_CRITERIA)
    return order_corners(corners.reshape(-1, 2).astype(float), gray, board), size


def solve_pnp(world_t_corners, corners, K, dist) -> np.ndarray:
    """camera_T_world (4, 4) of a planar board from its corners (IPPE, then LM refinement)."""
    obj = world_t_corners.reshape(-1, 1, 3).astype(np.float64)
    img = corners.reshape(-1, 1, 2).astype(np.float64)
    ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_ITERATIVE)
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, K, dist, rvec, tvec)
    return make_pose(cv2.Rodrigues(rvec)[0], tvec)


def calibrate_intrinsics(world_t_corners, corner_sets, image_size, distortion="k1k2p1p2"):
    """OpenCV's calibrateCamera (Zhang) over all views; returns (K, dist, rms_px)."""
    obj = [world_t_corners.astype(np.float32)] * len(corner_sets)
    img = [c.astype(np.float32).reshape(-1, 1, 2) for c in corner_sets]
    rms, K, dist, _, _ = cv2.calibrateCamera(obj, img, tuple(image_size), None, None,
                                             flags=DISTORTION_MODELS[distortion])
    return K, dist.ravel()[:5], float(rms)


def detect(problem: Problem, distortion: str = "k1k2p1p2", progress=None) -> tuple[Problem, DetectionReport]:
    """Fill corners, intrinsics and camera_T_world for every image of ``problem``.

    Observations that already carry a pose and no image are kept as they are.
    Raises CalibrationError when a camera ends with fewer than 3 usable stops.
    """
    if distortion not in DISTORTION_MODELS:
        raise CalibrationError(f"unknown distortion model {distortion!r};"
                               f" use one of {sorted(DISTORTION_MODELS)}")
    world_t_corners = problem.board.world_t_corners()
    stops = [Stop(hand_T_base=s.hand_T_base,
                  observations={k: Observation(o.image, o.corners, o.camera_T_world, o.searched)
                                for k, o in s.observations.items()}) for s in problem.stops]
    cameras, reports = [], []
    t_detect = t_intr = 0.0
    for cam in problem.cameras:
        report = CameraReport(cam.name)
        t0 = time.perf_counter()
        image_size = cam.image_size
        for i, stop in enumerate(stops):
            obs = stop.observations.get(cam.name)
            if obs is None or obs.image is None or obs.corners is not None or obs.searched:
                continue
            corners, image_size = find_corners(obs.image, problem.board)
            obs.searched = True
            if corners is None:
                report.missing.append(str(obs.image))
            else:
                obs.corners = corners
                report.found.append(i)
            if progress:
                progress(cam.name, i)
        internal = []
        for path in problem.internal_images.get(cam.name, []):
            corners, image_size = find_corners(path, problem.board)
            if corners is None:
                report.missing.append(str(path))
            else:
                internal.append(corners)
        report.internal_found = len(internal)
        t_detect += time.perf_counter() - t0
        with_corners = [i for i, s in enumerate(stops)
                        if cam.name in s.observations and s.observations[cam.name].corners is not None]
        with_pose = [i for i, s in enumerate(stops) if cam.name in s.observations
                     and s.observations[cam.name].camera_T_world is not None]
        if not with_corners and not with_pose:
            raise CalibrationError(
                f"{problem.source}: camera {cam.name}: the {problem.board.cols}x"
                f"{problem.board.rows} chessboard was found in none of its images; check the"
                " board size in the dataset (inner corners, cols x rows) and the images")
        t0 = time.perf_counter()
        K, dist = cam.K, cam.dist
        if with_corners and K is None:
            sets = [stops[i].observations[cam.name].corners for i in with_corners] + internal
            if len(sets) < 3:
                raise CalibrationError(
                    f"{problem.source}: camera {cam.name}: board found in only {len(sets)} images;"
                    " calibrating intrinsics needs at least 3")
            K, dist, report.calibration_rms_px = calibrate_intrinsics(
                world_t_corners, sets, image_size, distortion)
            report.intrinsics_from = "calibrateCamera"
        if K is not None and dist is None:
            dist = np.zeros(5)
        for i in with_corners:
            obs = stops[i].observations[cam.name]
            obs.camera_T_world = solve_pnp(world_t_corners, obs.corners, K, dist)
        t_intr += time.perf_counter() - t0
        usable = len(set(with_corners) | set(with_pose))
        if usable < MIN_STOPS:
            raise CalibrationError(
                f"{problem.source}: camera {cam.name}: only {usable} usable stops (board not"
                f" found in {len(report.missing)} images); at least {MIN_STOPS} are needed")
        cameras.append(Camera(cam.name, image_size, K, dist))
        reports.append(report)
    detected = problem.replace(cameras=cameras, stops=stops)
    return detected, DetectionReport(reports, t_detect, t_intr)

"""What the online calibrator takes in: each stop's pose and views, checked and detected.

:class:`Intake` holds the stops so far: the robot's poses, per camera the detected
points with their PnP board pose (once the camera has intrinsics, calibrated by
OpenCV's calibrateCamera from the first views where none were given), and the
detections it rejected.  It knows nothing of the estimate.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ..errors import CalibrationError
from ..graph.builders import ImageCorners
from ..model import checks
from ..model.frames import Mount, reframe
from ..model.geometry import orthonormalize, rotation_problem
from ..model.problem import MIN_STOPS, Camera, Observation, Problem, Stop
from ..model.targets import Detection, Target
from ..vision.detect import calibrate_intrinsics, fit_bound, solve_pnp, view_rms
from ..vision.find import find_target


def checked_pose(matrix, what: str) -> np.ndarray:
    """A (4, 4) rigid transform from the user, checked and orthonormalised."""
    matrix = checks.array(matrix, what, (4, 4), "a numeric 4x4 matrix")
    problem = rotation_problem(matrix)
    if problem:
        raise CalibrationError(f"{what}: {problem}")
    checks.check_translation(matrix, what)
    return orthonormalize(matrix)


def _gray(image, where: str) -> np.ndarray:
    array = np.asarray(image)
    if array.dtype != np.uint8 or array.ndim not in (2, 3):
        raise CalibrationError(f"{where}: expected a (H, W) or (H, W, 3) uint8 image, got"
                               f" {array.dtype} {array.shape}")
    if array.ndim == 3:
        if array.shape[2] not in (3, 4):
            raise CalibrationError(f"{where}: expected 3 (BGR) or 4 (BGRA) channels, got"
                                   f" {array.shape[2]}")
        code = cv2.COLOR_BGR2GRAY if array.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
        array = cv2.cvtColor(array, code)
    return array


class Intake:
    """The stops so far, as they arrived.

    Parameters
    ----------
    board, cameras, mount, units, source : as :class:`~.calibrator.OnlineCalibrator`'s
    distortion : calibrateCamera's lens model
    intrinsics_views : board views per camera before calibrateCamera runs
    intrinsics_images : {camera name: [image paths]} - views for calibrateCamera only
    """

    def __init__(self, board: Target, cameras: list[Camera], mount: Mount, units: str,
                 source: str, distortion: str, intrinsics_views: int,
                 intrinsics_images: dict | None = None):
        self.board, self.cameras, self.mount = board, cameras, mount
        self.units, self.source, self.distortion = units, source, distortion
        self.intrinsics_views = intrinsics_views
        self.hand_T_bases: list[np.ndarray] = []
        self.observations: list[dict[str, Observation]] = []
        self.rejected: list[dict] = []
        self._fits: dict[str, list[float]] = {c.name: [] for c in cameras}
        self._extra_views: dict[str, list] = {c.name: [] for c in cameras}
        self._sizes: dict[str, tuple[int, int] | None] = {c.name: c.image_size
                                                           for c in cameras}
        for name, paths in (intrinsics_images or {}).items():
            for path in paths:
                found = self._detect_image(name, path, f"camera {name}, intrinsics image")
                if found is not None:
                    self._extra_views[name].append((board.points[found.ids], found.pixels))

    @property
    def camera_names(self) -> list[str]:
        return [c.name for c in self.cameras]

    def add(self, hand_T_base, base_T_hand, images: dict, corners: dict) -> tuple[int, list]:
        """Take one stop (its robot pose in either direction, its images or corners per
        camera); returns its index and notes on what was not usable."""
        index = len(self.hand_T_bases)
        where = f"{self.source}: stop {index}"
        if (hand_T_base is None) == (base_T_hand is None):
            raise CalibrationError(f"{where}: give hand_T_base or base_T_hand (one of them)")
        hand_T_base = checked_pose(hand_T_base, f"{where}: hand_T_base") \
            if base_T_hand is None else reframe(
                checked_pose(base_T_hand, f"{where}: base_T_hand"), ("base", "hand"),
                ("hand", "base"))
        observations, notes = self._observe(index, images, corners, where)
        self.hand_T_bases.append(hand_T_base)
        self.observations.append(observations)
        return index, notes

    def _camera_index(self, key) -> int:
        if isinstance(key, (int, np.integer)) and not isinstance(key, bool):
            if 0 <= key < len(self.cameras):
                return int(key)
        elif key in self.camera_names:
            return self.camera_names.index(key)
        raise CalibrationError(f"{self.source}: unknown camera {key!r} (cameras:"
                               f" {self.camera_names})")

    def _detect_image(self, name: str, image, where: str) -> Detection | None:
        if isinstance(image, (str, Path)):
            found, size = find_target(Path(image), self.board)
        else:
            gray = _gray(image, where)
            size = (gray.shape[1], gray.shape[0])
            try:
                found = self.board.detect(gray)
            except cv2.error as exc:
                raise CalibrationError(f"{where}: the {self.board.describe()} detector"
                                       f" failed ({exc})") from None
        known = self._sizes.get(name)
        if known is not None and tuple(known) != tuple(size):
            raise CalibrationError(f"{where}: image of {size[0]}x{size[1]} px, but camera"
                                   f" {name}'s are {known[0]}x{known[1]}")
        self._sizes[name] = tuple(size)
        if found is not None and self.board.check(found) is not None:
            return None
        return found

    def _observe(self, index, images, corners, where):
        """{camera: Observation} of one stop (detected, with a board pose where the camera
        has intrinsics), and notes on what was not usable."""
        found: dict[str, tuple[Detection | None, Path | None]] = {}
        for key, image in images.items():
            name = self.camera_names[self._camera_index(key)]
            path = Path(image) if isinstance(image, (str, Path)) else None
            found[name] = (self._detect_image(name, image, f"{where}, camera {name}"), path)
        for key, value in corners.items():
            name = self.camera_names[self._camera_index(key)]
            if name in found:
                raise CalibrationError(f"{where}: camera {name} has both an image and corners")
            found[name] = (self._detection(value, f"{where}, camera {name}: corners"), None)
        observations, notes = {}, []
        for name, (detection, path) in found.items():
            if detection is None:
                observations[name] = Observation(image=path, searched=True)
                notes.append(f"{name}: no board")
                continue
            obs = Observation(image=path, corners=detection.pixels, point_ids=detection.ids,
                              searched=True)
            d = self.camera_names.index(name)
            if self.cameras[d].K is not None:
                obs, note = self._posed(d, index, obs)
                if note:
                    notes.append(note)
            observations[name] = obs
        return observations, notes

    def _detection(self, value, where) -> Detection:
        if isinstance(value, Detection):
            pixels, ids = value.pixels, value.ids
        elif isinstance(value, tuple) and len(value) == 2:
            pixels, ids = value
        else:
            pixels, ids = value, None
        pixels = checks.array(pixels, where, (None, 2), "a list of [x, y] pixel positions")
        n = self.board.n_points
        ids = np.arange(n) if ids is None else np.asarray(ids).ravel()
        if ids.shape != (len(pixels),) or not np.issubdtype(ids.dtype, np.integer) or \
                (ids.size and (ids.min() < 0 or ids.max() >= n)) or \
                len(np.unique(ids)) != ids.size:
            raise CalibrationError(f"{where}: expected {n} corners in order, or point ids (0.."
                                   f"{n - 1}, distinct) beside them")
        detection = Detection(ids.astype(int), pixels)
        reason = self.board.check(detection)
        if reason:
            raise CalibrationError(f"{where}: {reason}")
        return detection

    def _posed(self, d: int, index: int, obs: Observation):
        """The observation with its PnP board pose, or without corners when the detection
        does not fit its own pose (as batch detection rejects it)."""
        cam = self.cameras[d]
        points = self.board.points[obs.point_ids]
        pose = solve_pnp(points, obs.corners, cam.K, cam.dist)
        rms = view_rms(points, obs.corners, cam.K, cam.dist, pose)
        fits = self._fits[cam.name]
        bound = fit_bound(fits) if fits else fit_bound([rms])
        if rms > bound:
            self.rejected.append({"stop": index, "camera": cam.name, "rms_px": rms,
                                  "reason": f"does not fit its own PnP pose ({rms:.2f} px"
                                            f" RMSE > {bound:.2f} px)"})
            return Observation(image=obs.image, searched=True), \
                f"{cam.name}: detection rejected ({rms:.2f} px from its own pose)"
        fits.append(rms)
        return Observation(image=obs.image, corners=obs.corners, point_ids=obs.point_ids,
                           camera_T_world=pose, searched=True), None

    def views_for_intrinsics(self, name: str) -> int:
        """Board views camera ``name`` has for calibrateCamera so far."""
        return sum(name in seen and seen[name].corners is not None
                   for seen in self.observations) + len(self._extra_views[name])

    def calibrate_cameras(self) -> list[str]:
        """calibrateCamera on each camera without intrinsics once it has enough views."""
        notes = []
        for d, cam in enumerate(self.cameras):
            if cam.K is not None:
                continue
            stops = [i for i, seen in enumerate(self.observations)
                     if cam.name in seen and seen[cam.name].corners is not None]
            views = [(self.board.points[self.observations[i][cam.name].point_ids],
                      self.observations[i][cam.name].corners) for i in stops]
            views += self._extra_views[cam.name]
            if len(views) < self.intrinsics_views:
                continue
            size = self._sizes.get(cam.name)
            if size is None:
                raise CalibrationError(f"{self.source}: camera {cam.name}: corners without K or"
                                       " images; give the camera's K (and dist), or its"
                                       " image_size to calibrate it")
            K, dist, rms, _ = calibrate_intrinsics(views, size, self.distortion)
            self.cameras[d] = Camera(cam.name, size, K, dist, "calibrateCamera")
            for i in stops:
                self.observations[i][cam.name], note = self._posed(
                    d, i, self.observations[i][cam.name])
                if note:
                    notes.append(f"stop {i} {note}")
            notes.append(f"{cam.name}: intrinsics calibrated from {len(views)} views"
                         f" ({rms:.3f} px RMS)")
        return notes

    # -- the stops as a problem ---------------------------------------------------------

    def current_cameras(self, intrinsics=None) -> list[Camera]:
        """The cameras with their image sizes (and ``intrinsics``, [(K, dist)], if given)."""
        return [Camera(c.name, self._sizes.get(c.name) or c.image_size,
                       *(intrinsics[d] if intrinsics is not None else (c.K, c.dist)),
                       c.intrinsics_from) for d, c in enumerate(self.cameras)]

    def problem(self, stops: list[int] | None = None) -> Problem:
        """The stops (all, or ``stops``, renumbered 0..) as a Problem."""
        picked = range(len(self.hand_T_bases)) if stops is None else stops
        return Problem(self.board, self.current_cameras(),
                       [Stop(self.hand_T_bases[i], dict(self.observations[i])) for i in picked],
                       self.mount, self.units, self.source)

    def posed_stops(self) -> list[int]:
        """The stops where some camera has a board pose."""
        return [i for i, seen in enumerate(self.observations)
                if any(o.camera_T_world is not None for o in seen.values())]

    def sightings(self, name: str, stops: list[int]) -> int:
        """How many of ``stops`` camera ``name`` has a board pose at."""
        return sum(self.observations[i].get(name) is not None and
                   self.observations[i][name].camera_T_world is not None for i in stops)

    def images(self, stops) -> list[ImageCorners]:
        """The posed images of ``stops``, in the paper's symbols."""
        out = []
        points = self.board.points
        for i in stops:
            B = self.mount.robot_pose(self.hand_T_bases[i])
            for d, name in enumerate(self.camera_names):
                obs = self.observations[i].get(name)
                if obs is not None and obs.camera_T_world is not None:
                    out.append(ImageCorners(d, B, obs.corners, points[obs.point_ids], i))
        return out

    def min_stops_problem(self) -> None:
        if len(self.hand_T_bases) < MIN_STOPS:
            raise CalibrationError(f"{self.source}: {len(self.hand_T_bases)} stops so far; a"
                                   f" problem needs {MIN_STOPS}")

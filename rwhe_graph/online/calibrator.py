"""Calibration while collecting: the joint method, updated stop by stop with ISAM2.

:class:`OnlineCalibrator` takes one robot stop at a time (its pose, and per camera an
image or detected corners) and keeps a ``gtsam.ISAM2`` estimate of the paper's X, every
Z_d, each stop's robot pose B_i and, refined, each camera's intrinsics: the joint
method's graph (:mod:`rwhe_graph.methods.joint`), grown one stop at a time.

Phases:

1. *Waiting.*  Until every camera has intrinsics (given, or calibrated by OpenCV's
   calibrateCamera once ``intrinsics_views`` views of the board have arrived), enough
   stops have arrived to estimate the noise levels (``min_stops``), every camera has
   seen the board at 3 stops and the robot's rotations make X and Z observable
   (:func:`~rwhe_graph.diagnostics.observability.check_motions`), each update says what it waits
   for and estimates nothing.
2. *Start.*  Then a batch joint solve on the stops so far (closed-form start -> c2 ->
   joint, noise levels by variance components unless given) seeds ISAM2, and fixes the
   noise levels: pixels per camera, the robot's rotation and translation.
3. *Tracking.*  From then on every stop adds its own factors (a prior on its robot pose
   and one reprojection factor per image) to ISAM2 with those noise levels held, and one
   ISAM2 update gives the estimate, its covariance (the marginal of X and each Z_d) and
   the stop's residuals.  The work per stop does not grow with the stops: the stop's
   pose is a leaf of the Bayes tree whose root holds X, the Z_d and the intrinsics, and
   the globals are relinearised only when they have moved past fixed thresholds
   (:data:`RELINEARIZE`; then all factors are relinearised, rarely).

What differs from the batch method:

- Camera weights (paper Eq. 23, ``w_d = min_s / |S_d|``) change with every stop; the
  online graph has none (``weights=False``).  With the pixel noise estimated per camera
  by variance components they do not change the batch estimate either.
- The robust kernel (Cauchy by default, on the robot priors) stays on while collecting,
  so that one wrong robot pose does not drag the running estimate; outlier *dropping*
  (Baarda's tests and a clean re-solve) is a batch feature.
- :meth:`OnlineCalibrator.finish` gives the final estimate: one batch Levenberg-Marquardt
  solve of the plain (Gaussian) graph, started from the ISAM2 estimate - the model the
  batch joint solves last when nothing is dropped.  It equals
  ``calibrate(online.problem, "joint", robot_noise=..., pixel_noise=..., weights=False,
  drop_outliers=False)`` with the held levels (:meth:`OnlineCalibrator.batch_options`).
- Held intrinsics are taken as exact in the online covariance (the batch carries
  calibrateCamera's own uncertainty into its sigmas).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import gtsam
import numpy as np

from ..model import checks
from ..graph.builders import (ImageCorners, add_joint_reprojection_factors, add_robot_priors,
                              add_skew_priors, calibration_of)
from ..vision.detect import (DISTORTION_MODELS, calibrate_intrinsics, fit_bound, solve_pnp,
                             view_rms)
from ..errors import CalibrationError
from ..model.frames import Mount, mount as mount_named, reframe
from ..model.geometry import orthonormalize, rotation_problem
from ..estimation.information import covariances, linearise
from ..graph.keys import KEYS
from ..methods.joint import pixel_noise_per_camera
from ..diagnostics.metrics import chain_camera_T_world, project
from ..model.problem import MIN_STOPS, Camera, Observation, Problem, Stop
from ..vision.find import find_target
from ..estimation.lm import levenberg_marquardt
from ..model.targets import Detection, Target

#: Stops with the board before the first solve when a noise level is estimated (the batch
#: joint's own advice); 3 when both the robot's and the corners' noise are given.
DEFAULT_MIN_STOPS = 10
#: Board views per camera before calibrateCamera runs on a camera without intrinsics.
INTRINSICS_VIEWS = 10
#: Stops whose poses stay variables in ISAM2 (see ``window``).
WINDOW = 10
#: ISAM2 relinearises a variable once its step from the linearisation point exceeds
#: these (per tangent axis).  Poses: rad for rotations; translations in board squares
#: (multiplied by the board's square).  A pose 1e-3 rad off its linearisation point
#: moves a corner by about f * 1e-6 px through the second-order terms: nothing the
#: estimate can see.  Intrinsics: [fx, fy, s, u0, v0] px, [k1, k2], [p1, p2].
RELINEARIZE = {"rotation": 1e-3, "translation_squares": 0.04,
               "intrinsics": (1.0, 1.0, 1.0, 1.0, 1.0, 0.05, 0.05, 1e-3, 1e-3)}


@dataclass(frozen=True)
class Noise:
    """The noise levels the online graph is weighted with, held after the start.

    pixel : per camera, px per image coordinate; rotation : the robot's, rad per axis;
    translation : the robot's, dataset units per axis (both in the hand frame, as
    :meth:`~rwhe_graph.model.frames.Mount.robot_noise_whitening`); robot_estimated,
    pixel_estimated : by the start's variance components (False: given).
    """

    pixel: tuple[float, ...]
    rotation: float
    translation: float
    robot_estimated: bool = True
    pixel_estimated: bool = True

    @property
    def estimated(self) -> bool:
        return self.robot_estimated or self.pixel_estimated

    def to_dict(self) -> dict:
        return {"pixel_px": [float(p) for p in self.pixel],
                "robot_rotation_deg": float(np.degrees(self.rotation)),
                "robot_translation": float(self.translation),
                "robot_estimated": self.robot_estimated, "pixel_estimated": self.pixel_estimated,
                "meaning": "1-sigma per image coordinate (pixels), and per axis of the robot's"
                           " pose error in the hand frame (rotation deg, translation in"
                           " dataset units), held from the start on"}


@dataclass(frozen=True)
class Estimate:
    """The calibration at one moment, in the paper's symbols.

    Attributes
    ----------
    X : (4, 4) array - the paper's X (eye-in-hand world_T_base), dataset units
    Zs : list of (4, 4) arrays - each Z_d (eye-in-hand camera_T_hand), dataset units
    intrinsics : [(K (3, 3), dist (5,))] per camera, pixels
    covariance : {"X": (6, 6), "Z0": (6, 6), ...} - marginals in the right-perturbation
        tangent ``[rx, ry, rz (rad), tx, ty, tz (dataset units)]``
    mount : which frames X and Z are
    """

    X: np.ndarray
    Zs: list[np.ndarray]
    intrinsics: list[tuple[np.ndarray, np.ndarray]]
    covariance: dict[str, np.ndarray]
    mount: Mount

    def sigma(self, name: str) -> np.ndarray:
        """(6,) one-sigma per axis of "X", "Z0", ...: rad x3, then dataset units x3."""
        return np.sqrt(np.maximum(np.diag(self.covariance[name]), 0.0))

    def frames(self) -> dict:
        """The unknowns by name (``world_T_base`` and ``camera_T_hand`` eye-in-hand)."""
        return {self.mount.x_name: self.mount.named_x(self.X),
                self.mount.z_name: [self.mount.named_z(z) for z in self.Zs]}

    def to_dict(self) -> dict:
        doc = self.mount.unknowns_document(self.X, self.Zs)
        doc["sigma"] = {name: self.sigma(name).tolist() for name in self.covariance}
        doc["intrinsics"] = [{"K": K.tolist(), "dist": dist.tolist()}
                             for K, dist in self.intrinsics]
        return doc


@dataclass(frozen=True)
class StopUpdate:
    """What one :meth:`OnlineCalibrator.add_stop` did.

    Attributes
    ----------
    stop : the stop's index (order of arrival)
    initialised : whether an estimate exists after this stop
    message : what happened, or what the calibrator still waits for
    estimate : the current :class:`Estimate` (None while waiting)
    residuals : the stop's fit to the current estimate: per camera ``rmse_px`` through
        the stop's estimated robot pose and ``rmse_robot_px`` through the robot's own;
        ``robot``: the estimated pose against the robot's (``rotation_deg``,
        ``translation``, ``chi2`` of the prior, 6 degrees of freedom)
    seconds : wall time of the call (``solve_seconds``: the ISAM2 update with the
        covariance and residuals; detection and PnP excluded)
    relinearized : variables ISAM2 relinearised in this update (all of them when X, a
        Z_d or the intrinsics crossed a threshold of :data:`RELINEARIZE`)
    """

    stop: int
    initialised: bool
    message: str
    estimate: Estimate | None = None
    residuals: dict = field(default_factory=dict)
    seconds: float = 0.0
    solve_seconds: float = 0.0
    relinearized: int = 0

    def to_dict(self) -> dict:
        doc = {"stop": self.stop, "initialised": self.initialised, "message": self.message,
               "seconds": self.seconds, "solve_seconds": self.solve_seconds,
               "relinearized": self.relinearized}
        if self.estimate is not None:
            doc.update(self.estimate.to_dict())
        if self.residuals:
            doc["residuals"] = self.residuals
        return doc


def _pose(matrix, what: str) -> np.ndarray:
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


class OnlineCalibrator:
    """The joint calibration, updated with ISAM2 as each robot stop arrives.

    Parameters
    ----------
    board : Target - the calibration target (e.g. ``Chessboard(rows, cols, square)``)
    cameras : list of Camera or of camera names - a Camera's ``K`` / ``dist`` (pixels)
        are used as given; cameras without K are calibrated from the first
        ``intrinsics_views`` views of the board (OpenCV's calibrateCamera)
    mount : "eye-in-hand" (default) or "eye-to-hand"
    units : the unit of every translation (robot poses, board), e.g. "mm"
    robot_noise : (rotation deg, translation units) per axis of the robot's pose error in
        the hand frame, both positive; None: estimated at the start by variance components
    pixel_noise : px per coordinate, one number or one per camera; None: estimated
    refine_intrinsics : solve each camera's intrinsics with the rest (the batch default)
    robust, robust_threshold : kernel on the robot priors while collecting ("cauchy",
        "huber" or "none") and its threshold in sigmas
    min_stops : stops with the board before the start (default 10 when a noise level is
        estimated, else 3)
    intrinsics_views : board views per camera before calibrateCamera runs
    distortion : calibrateCamera's lens model, "k1k2p1p2" (= Cal3DS2) or "k1k2p1p2k3"
    intrinsics_images : {camera name: [image paths]} - extra views for calibrateCamera
        only (the paper's ``internal_images``)
    window : the newest stops whose robot poses stay ISAM2 variables; older ones are
        marginalised into a linear factor on X, the Z_d and the intrinsics (what keeps
        the update time flat); None keeps every stop
    source : a name for messages

    Examples
    --------
    >>> online = OnlineCalibrator(Chessboard(rows=6, cols=8, square=25.0),  # doctest: +SKIP
    ...                           [Camera("camera0", K=K, dist=dist)])
    >>> update = online.add_stop(hand_T_base=B, images={"camera0": "stop0.png"})
    >>> print(update.message)                      # what it waits for, or what it did
    >>> final = online.finish()                    # the batch-equal final estimate
    """

    def __init__(self, board: Target, cameras, mount: str | Mount = "eye-in-hand",
                 units: str = "mm", *, robot_noise=None, pixel_noise=None,
                 refine_intrinsics: bool = True, robust: str = "cauchy",
                 robust_threshold: float = 3.0, min_stops: int | None = None,
                 intrinsics_views: int = INTRINSICS_VIEWS, distortion: str = "k1k2p1p2",
                 intrinsics_images: dict | None = None, window: int | None = WINDOW,
                 source: str = "online"):
        from ..pipeline import method_options

        if not isinstance(board, Target):
            raise CalibrationError(f"board must be a calibration target, got"
                                   f" {type(board).__name__}")
        self.board = board
        self.mount = mount_named(mount)
        self.units = units
        self.source = source
        self.cameras = [c if isinstance(c, Camera) else Camera(str(c)) for c in cameras]
        if not self.cameras:
            raise CalibrationError("the online calibrator needs at least one camera")
        names = [c.name for c in self.cameras]
        if len(set(names)) != len(names):
            raise CalibrationError(f"camera names repeat: {names}")
        if distortion not in DISTORTION_MODELS:
            raise CalibrationError(f"unknown distortion model {distortion!r};"
                                   f" use one of {sorted(DISTORTION_MODELS)}")
        self.distortion = distortion
        # The joint method's own checks of the options it shares with this class.
        self.options = method_options("joint", {
            "robot_noise": robot_noise, "pixel_noise": pixel_noise,
            "refine_intrinsics": refine_intrinsics, "robust": robust,
            "robust_threshold": robust_threshold})
        if self.options["robot_noise"] is not None and self.options["robot_noise"][0] == 0:
            raise CalibrationError("the online mode is the joint method, with the robot's poses"
                                   " as variables: give a positive robot noise (or None to"
                                   " estimate it); for exact poses use the batch rp1 / rp2")
        self.pixel_noise = None if pixel_noise is None else \
            pixel_noise_per_camera(self.options["pixel_noise"], len(self.cameras))
        given = self.options["robot_noise"] is not None and pixel_noise is not None
        self.min_stops = max(MIN_STOPS, min_stops if min_stops is not None else
                             (MIN_STOPS if given else DEFAULT_MIN_STOPS))
        self.intrinsics_views = max(3, int(intrinsics_views))
        self.noise: Noise | None = None
        self.updates: list[StopUpdate] = []
        #: index of the stop at which the calibration started (None while waiting)
        self.started_at: int | None = None
        self.final: Estimate | None = None
        self._hand_T_bases: list[np.ndarray] = []
        self._observations: list[dict[str, Observation]] = []
        self._rejected: list[dict] = []
        self._fits: dict[str, list[float]] = {c.name: [] for c in self.cameras}
        self._extra_views: dict[str, list] = {c.name: [] for c in self.cameras}
        self._sizes: dict[str, tuple[int, int] | None] = {c.name: c.image_size
                                                           for c in self.cameras}
        for name, paths in (intrinsics_images or {}).items():
            for path in paths:
                found = self._detect_image(name, path, f"camera {name}, intrinsics image")
                if found is not None:
                    self._extra_views[name].append((board.points[found.ids], found.pixels))
        self.window = None if window is None else max(1, int(window))
        self._active: list[int] = []
        self._marginalised: dict[int, np.ndarray] = {}
        self._isam: gtsam.ISAM2 | None = None
        self._calibrations: list | None = None
        self._start_solution = None

    @classmethod
    def from_problem(cls, problem: Problem, **options) -> OnlineCalibrator:
        """A calibrator for a dataset's board, cameras (their K where given), mount and
        units, with no stops yet; ``options`` as the constructor's."""
        cameras = [Camera(c.name, c.image_size, c.K, c.dist, c.intrinsics_from)
                   for c in problem.cameras]
        options.setdefault("intrinsics_images", problem.internal_images or None)
        return cls(problem.board, cameras, problem.mount, problem.units,
                   source=problem.source, **options)

    # -- adding stops ------------------------------------------------------------------

    @property
    def camera_names(self) -> list[str]:
        return [c.name for c in self.cameras]

    @property
    def initialised(self) -> bool:
        return self._isam is not None

    def add_stop(self, hand_T_base=None, *, base_T_hand=None, images: dict | None = None,
                 corners: dict | None = None) -> StopUpdate:
        """Add one robot stop and update the calibration.

        Parameters
        ----------
        hand_T_base : (4, 4) array - the robot's pose (robot base -> hand), dataset units;
            or ``base_T_hand`` (its inverse, what controllers usually report)
        images : {camera name or index: image path or (H, W[, 3]) uint8 array} - the
            board is detected in each
        corners : {camera name or index: (k, 2) pixels of all the board's points in order,
            or (pixels, point ids), or a :class:`~rwhe_graph.model.targets.Detection`} - already
            detected points

        Returns
        -------
        StopUpdate - the estimate and its covariance after this stop (None while the
        calibrator waits, and ``message`` says for what) and the stop's residuals.
        Raises CalibrationError on bad input (a non-rotation, an unknown camera...).
        """
        t0 = time.perf_counter()
        index = len(self._hand_T_bases)
        where = f"{self.source}: stop {index}"
        if (hand_T_base is None) == (base_T_hand is None):
            raise CalibrationError(f"{where}: give hand_T_base or base_T_hand (one of them)")
        hand_T_base = _pose(hand_T_base, f"{where}: hand_T_base") if base_T_hand is None \
            else reframe(_pose(base_T_hand, f"{where}: base_T_hand"), ("base", "hand"),
                         ("hand", "base"))
        observations, notes = self._observe(index, images or {}, corners or {}, where)
        self._hand_T_bases.append(hand_T_base)
        self._observations.append(observations)
        t_solve = time.perf_counter()
        if self._isam is None:
            notes += self._calibrate_cameras()
            update = self._try_start(index, notes)
        else:
            update = self._track(index, notes)
        now = time.perf_counter()
        update = StopUpdate(update.stop, update.initialised, update.message, update.estimate,
                            update.residuals, now - t0, now - t_solve, update.relinearized)
        self.updates.append(update)
        return update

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
            self._rejected.append({"stop": index, "camera": cam.name, "rms_px": rms,
                                   "reason": f"does not fit its own PnP pose ({rms:.2f} px"
                                             f" RMSE > {bound:.2f} px)"})
            return Observation(image=obs.image, searched=True), \
                f"{cam.name}: detection rejected ({rms:.2f} px from its own pose)"
        fits.append(rms)
        return Observation(image=obs.image, corners=obs.corners, point_ids=obs.point_ids,
                           camera_T_world=pose, searched=True), None

    def _calibrate_cameras(self) -> list[str]:
        """calibrateCamera on each camera without intrinsics once it has enough views."""
        notes = []
        for d, cam in enumerate(self.cameras):
            if cam.K is not None:
                continue
            stops = [i for i, seen in enumerate(self._observations)
                     if cam.name in seen and seen[cam.name].corners is not None]
            views = [(self.board.points[self._observations[i][cam.name].point_ids],
                      self._observations[i][cam.name].corners) for i in stops]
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
                self._observations[i][cam.name], note = self._posed(
                    d, i, self._observations[i][cam.name])
                if note:
                    notes.append(f"stop {i} {note}")
            notes.append(f"{cam.name}: intrinsics calibrated from {len(views)} views"
                         f" ({rms:.3f} px RMS)")
        return notes

    # -- the problem so far ------------------------------------------------------------

    @property
    def problem(self) -> Problem:
        """The stops so far as a :class:`~rwhe_graph.model.problem.Problem` (cameras with the
        intrinsics in use; observations with corners and board poses), e.g. for
        ``calibrate(online.problem, "joint", **online.batch_options())``."""
        cameras = [Camera(c.name, self._sizes.get(c.name) or c.image_size, c.K, c.dist,
                          c.intrinsics_from) for c in self.cameras]
        stops = [Stop(B, dict(obs)) for B, obs in zip(self._hand_T_bases, self._observations)]
        if len(stops) < MIN_STOPS:
            raise CalibrationError(f"{self.source}: {len(stops)} stops so far; a problem needs"
                                   f" {MIN_STOPS}")
        return Problem(self.board, cameras, stops, self.mount, self.units, self.source)

    def _posed_stops(self) -> list[int]:
        return [i for i, seen in enumerate(self._observations)
                if any(o.camera_T_world is not None for o in seen.values())]

    def _images(self, stops) -> list[ImageCorners]:
        out = []
        points = self.board.points
        for i in stops:
            B = self.mount.robot_pose(self._hand_T_bases[i])
            for d, name in enumerate(self.camera_names):
                obs = self._observations[i].get(name)
                if obs is not None and obs.camera_T_world is not None:
                    out.append(ImageCorners(d, B, obs.corners, points[obs.point_ids], i))
        return out

    # -- the start ---------------------------------------------------------------------

    def _waiting(self, index, text, notes) -> StopUpdate:
        return StopUpdate(index, False, "; ".join(notes + [f"waiting: {text}"]))

    def _try_start(self, index: int, notes: list[str]) -> StopUpdate:
        from ..diagnostics.observability import check_motions

        for cam in self.cameras:
            if cam.K is None:
                views = sum(cam.name in seen and seen[cam.name].corners is not None
                            for seen in self._observations) + len(self._extra_views[cam.name])
                return self._waiting(index, f"camera {cam.name} has {views} of the"
                                     f" {self.intrinsics_views} board views its intrinsics are"
                                     " calibrated from (or give its K)", notes)
        posed = self._posed_stops()
        if len(posed) < self.min_stops:
            why = "to estimate the noise levels (give robot_noise and pixel_noise to start at" \
                f" {MIN_STOPS})" if self.min_stops > MIN_STOPS else "to start"
            return self._waiting(index, f"{len(posed)} of {self.min_stops} stops with the board"
                                 f" {why}", notes)
        for name in self.camera_names:
            seen = sum(self._observations[i].get(name) is not None and
                       self._observations[i][name].camera_T_world is not None for i in posed)
            if seen < MIN_STOPS:
                return self._waiting(index, f"camera {name} has seen the board at {seen} stops;"
                                     f" {MIN_STOPS} are needed", notes)
        problem = self._start_problem(posed)
        try:
            check_motions(problem)
            solution = self._batch(problem)
        except CalibrationError as exc:
            return self._waiting(index, str(exc).removeprefix(f"{self.source}: "), notes)
        if solution.noise is None:
            return self._waiting(index, "the stops so far cannot tell the robot's noise from"
                                 " the calibration (give robot_noise, or add stops with"
                                 " varied rotations)", notes)
        self._start(problem, posed, solution)
        self.started_at = index
        update = self._current(index)
        flagged = (solution.outliers or {}).get("stops") or []
        text = [f"started at stop {index} from a batch joint solve on {len(posed)} stops"
                f" (noise {self._noise_text()})"]
        if flagged:
            text.append(f"the start flagged stops {[posed[k] for k in flagged]}: their priors"
                        " stay in the online graph (outlier dropping is a batch feature)")
        return StopUpdate(index, True, "; ".join(notes + text), update.estimate,
                          update.residuals)

    def _noise_text(self) -> str:
        n = self.noise
        return ", ".join(f"{p:.3f} px" for p in n.pixel) + \
            f"; robot {np.degrees(n.rotation):.4f} deg, {n.translation:.4f} {self.units}" + \
            (" (estimated)" if n.estimated else " (given)")

    def _start_problem(self, posed: list[int]) -> Problem:
        """The posed stops as a problem (indices renumbered 0..)."""
        cameras = [Camera(c.name, self._sizes.get(c.name) or c.image_size, c.K, c.dist,
                          c.intrinsics_from) for c in self.cameras]
        stops = [Stop(self._hand_T_bases[i], dict(self._observations[i])) for i in posed]
        return Problem(self.board, cameras, stops, self.mount, self.units, self.source)

    def _batch(self, problem: Problem):
        """The batch joint solve the start takes its values and noise levels from."""
        from ..pipeline import method_options
        from ..estimation.starts import starting_point
        from ..graph.measurements import loops_of
        from ..methods import METHODS, MethodInput

        loops = loops_of(problem)
        start = starting_point(loops, len(problem.cameras), "closed-form")
        return METHODS["joint"].solve(MethodInput(problem, loops, start, False,
                                                  method_options("joint", self.options),
                                                  covariance=False))

    def _start(self, problem: Problem, posed: list[int], solution) -> None:
        doc = solution.noise
        self.noise = Noise(tuple(doc["pixel_px"]), np.radians(doc["robot_rotation_deg"]),
                           doc["robot_translation"], bool(doc["robot_estimated"]),
                           bool(doc["pixel_estimated"]))
        refine = self.options["refine_intrinsics"]
        self._calibrations = [calibration_of(c.K, c.dist) for c in self.cameras]
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(self._thresholds())
        params.relinearizeSkip = 1
        self._isam = gtsam.ISAM2(params)
        values = gtsam.Values()
        values.insert(KEYS.x, gtsam.Pose3(solution.X))
        for d, Z in enumerate(solution.Zs):
            values.insert(KEYS.z(d), gtsam.Pose3(Z))
        if refine:
            cals = solution.calibrations or [cal for cal, _ in self._calibrations]
            for d, cal in enumerate(cals):
                values.insert(KEYS.k(d), cal)
        graph = gtsam.NonlinearFactorGraph()
        if refine:
            add_skew_priors(graph, self._calibrations)
        for k, i in enumerate(posed):
            graph.push_back(self._stop_factors(i, robust=True))
            values.insert(KEYS.b(i), gtsam.Pose3(solution.robot_poses[k]))
        self._isam.update(graph, values)
        self._active = list(posed)
        self._marginalise_old()
        self._start_solution = solution

    def _thresholds(self) -> gtsam.ISAM2ThresholdMap:
        pose = np.r_[[RELINEARIZE["rotation"]] * 3,
                     [RELINEARIZE["translation_squares"] * self.board.scale] * 3]
        thresholds = gtsam.ISAM2ThresholdMap()
        for key in (KEYS.x, KEYS.z(0), KEYS.b(0)):
            thresholds.insert((chr(gtsam.Symbol(key).chr()), pose))
        thresholds.insert((chr(gtsam.Symbol(KEYS.k(0)).chr()),
                           np.asarray(RELINEARIZE["intrinsics"], float)))
        return thresholds

    def _stop_factors(self, i: int, robust: bool) -> gtsam.NonlinearFactorGraph:
        """One stop's factors at the held noise levels: a prior on its robot pose and a
        reprojection factor per image (with the robust kernel on the prior if ``robust``)."""
        graph = gtsam.NonlinearFactorGraph()
        images = self._images([i])
        refine = self.options["refine_intrinsics"]
        add_joint_reprojection_factors(graph, images, self._calibrations,
                                       list(self.noise.pixel), refine)
        kernel = self.options["robust"] if robust else None
        add_robot_priors(graph, {i: self.mount.robot_pose(self._hand_T_bases[i])},
                         self.noise.rotation, self.noise.translation, self.mount,
                         kernel=kernel, threshold=self.options["robust_threshold"])
        return graph

    # -- tracking ----------------------------------------------------------------------

    def _track(self, index: int, notes: list[str]) -> StopUpdate:
        if not any(o.camera_T_world is not None for o in self._observations[index].values()):
            current = self.updates[-1].estimate if self.updates else None
            return StopUpdate(index, True, "; ".join(notes + [
                "no camera saw the board: the stop adds nothing"]), current)
        values = gtsam.Values()
        values.insert(KEYS.b(index), gtsam.Pose3(self._settled_pose(index)))
        result = self._isam.update(self._stop_factors(index, robust=True), values)
        relinearized = result.getVariablesRelinearized()
        self._active.append(index)
        if self._drifted():
            relinearized = self._relinearise_all()
        else:
            self._marginalise_old()
        update = self._current(index)
        return StopUpdate(index, True, "; ".join(notes + ["updated"]), update.estimate,
                          update.residuals, relinearized=relinearized)

    def _drifted(self) -> bool:
        """Whether X, a Z_d or the intrinsics have moved past :data:`RELINEARIZE` from the
        point the marginalised stops were linearised at."""
        if not self._marginalised:
            return False
        delta = self._isam.getDelta()
        pose = np.r_[[RELINEARIZE["rotation"]] * 3,
                     [RELINEARIZE["translation_squares"] * self.board.scale] * 3]
        limits = [(k, pose) for k in self._global_keys()]
        if self.options["refine_intrinsics"]:
            limits += [(KEYS.k(d), np.asarray(RELINEARIZE["intrinsics"]))
                       for d in range(len(self.cameras))]
        return any(np.any(np.abs(delta.at(k)) > limit) for k, limit in limits)

    def _relinearise_all(self) -> int:
        """A new ISAM2 from the current estimate: every stop's factors linearised again
        (two updates, so that the stops' poses settle too), then the old stops
        marginalised again.  O(stops), and rare: the estimate moves less with every stop.
        Returns the number of variables relinearised."""
        graph, values = self.graph(robust=True)
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(self._thresholds())
        params.relinearizeSkip = 1
        self._isam = gtsam.ISAM2(params)
        self._isam.update(graph, values)
        self._isam.update()
        self._active = self._posed_stops()
        self._marginalised = {}
        self._marginalise_old()
        return values.size()

    def _marginalise_old(self) -> None:
        """Keep the ``window`` newest stops' poses in ISAM2; older ones are marginalised
        (their estimate kept for :meth:`finish`)."""
        if self.window is None or len(self._active) <= self.window:
            return
        old = self._active[:len(self._active) - self.window]
        keys = gtsam.KeyList()
        for i in old:
            keys.push_back(KEYS.b(i))
        estimates = {i: self._isam.calculateEstimatePose3(KEYS.b(i)).matrix() for i in old}
        try:
            self._isam.marginalizeLeaves(keys)
        except RuntimeError:
            return  # not leaves of the Bayes tree yet; a later update makes them so
        self._marginalised.update(estimates)
        self._active = self._active[len(old):]

    def _settled_pose(self, i: int, iterations: int = 10) -> np.ndarray:
        """B_i at the optimum of its own (plain) factors with X, the Z_d and the intrinsics
        held at the current estimate: Gauss-Newton on its 6 parameters from the robot's
        pose, converging in 2-3 steps.

        ISAM2 linearises the new stop there, and its robust kernel weighs the prior by
        the stop's fit.  (The chain start Z^-1 A_i X is further off: a single view's
        PnP depth errs by millimetres.)
        """
        factors = self._stop_factors(i, robust=False)
        values = gtsam.Values()
        estimate = [KEYS.x] + [KEYS.z(d) for d in range(len(self.cameras))]
        for key in estimate:
            values.insert(key, self._isam.calculateEstimatePose3(key))
        if self.options["refine_intrinsics"]:
            for d in range(len(self.cameras)):
                values.insert(KEYS.k(d), self._isam.calculateEstimateCal3DS2(KEYS.k(d)))
        key = KEYS.b(i)
        values.insert(key, gtsam.Pose3(self.mount.robot_pose(self._hand_T_bases[i])))
        intrinsic = {KEYS.k(d) for d in range(len(self.cameras))}
        for _ in range(iterations):
            linear = factors.linearize(values)
            H, g = np.zeros((6, 6)), np.zeros(6)
            for f in range(linear.size()):
                A, b = linear.at(f).jacobian()
                column = 0
                for k in linear.at(f).keys():
                    if k == key:
                        J = A[:, column:column + 6]
                        H += J.T @ J
                        g += J.T @ b
                    column += 9 if k in intrinsic else 6
            step = np.linalg.solve(H, g)
            values.update(key, values.atPose3(key).retract(step))
            if np.abs(step).max() < 1e-6:
                break
        return values.atPose3(key).matrix()

    def _global_keys(self) -> list[int]:
        return [KEYS.x] + [KEYS.z(d) for d in range(len(self.cameras))]

    def _intrinsics_now(self) -> list[tuple[np.ndarray, np.ndarray]]:
        out = []
        for d, (held, k3) in enumerate(self._calibrations):
            cal = self._isam.calculateEstimateCal3DS2(KEYS.k(d)) \
                if self.options["refine_intrinsics"] else held
            out.append((cal.K(), np.r_[cal.k(), k3]))
        return out

    def _current(self, index: int) -> StopUpdate:
        """The ISAM2 estimate, its marginal covariance and stop ``index``'s residuals."""
        keys = self._global_keys()
        X = self._isam.calculateEstimatePose3(KEYS.x).matrix()
        Zs = [self._isam.calculateEstimatePose3(k).matrix() for k in keys[1:]]
        joint = self._isam.jointMarginalCovariance(keys)
        names = ["X"] + [f"Z{d}" for d in range(len(Zs))]
        covariance = {name: joint.at(k, k) for name, k in zip(names, keys)}
        estimate = Estimate(X, Zs, self._intrinsics_now(), covariance, self.mount)
        if not any(o.camera_T_world is not None for o in self._observations[index].values()):
            return StopUpdate(index, True, "", estimate)
        B = self._isam.calculateEstimatePose3(KEYS.b(index)).matrix()
        return StopUpdate(index, True, "", estimate, self._residuals(index, estimate, B))

    def _residuals(self, i: int, estimate: Estimate, B: np.ndarray | None) -> dict:
        measured = self.mount.robot_pose(self._hand_T_bases[i])
        cameras = {}
        for d, name in enumerate(self.camera_names):
            obs = self._observations[i].get(name)
            if obs is None or obs.camera_T_world is None:
                continue
            K, dist = estimate.intrinsics[d]
            points = self.board.points[obs.point_ids]
            entry = {}
            for key, pose in (("rmse_px", B), ("rmse_robot_px", measured)):
                px = project(K, dist, chain_camera_T_world(estimate.X, estimate.Zs[d], pose),
                             points)
                entry[key] = float(np.sqrt(np.mean(np.sum((px - obs.corners) ** 2, axis=1))))
            cameras[name] = entry
        error = gtsam.Pose3.Logmap(gtsam.Pose3(measured).between(gtsam.Pose3(B)))
        whitened = self.mount.robot_noise_whitening(measured, self.noise.rotation,
                                                    self.noise.translation) @ error
        # The robot's error in its own (hand) frame, whatever the paper's B is.
        # base_T_hand_measured = base_T_hand @ Exp(xi): xi = hand_T_base @ base_T_hand_measured.
        in_hand = gtsam.Pose3(reframe(B, self.mount.B, ("hand", "base"))
                              @ reframe(measured, self.mount.B, ("base", "hand")))
        xi = gtsam.Pose3.Logmap(in_hand)
        return {"cameras": cameras,
                "robot": {"rotation_deg": float(np.degrees(np.linalg.norm(xi[:3]))),
                          "translation": float(np.linalg.norm(in_hand.translation())),
                          "chi2": float(whitened @ whitened)}}

    @property
    def estimate(self) -> Estimate | None:
        """The latest estimate (None while waiting)."""
        for update in reversed(self.updates):
            if update.estimate is not None:
                return update.estimate
        return None

    # -- where next --------------------------------------------------------------------

    def suggestion_state(self):
        """The calibration so far for :func:`rwhe_graph.online.suggest.rank`: the ISAM2 estimate,
        the held noise levels and the information of X, the Z_d and (refined) the
        intrinsics - the inverse of ISAM2's joint marginal covariance (every stop's pose,
        marginalised ones included, eliminated; the skew, held by its prior, dropped)."""
        from ..estimation.covariance import FREE_INTRINSICS
        from .suggest import CalibrationState, _inverse

        if self._isam is None:
            raise CalibrationError(f"{self.source}: the online calibration has not started"
                                   " yet: " + (self.updates[-1].message if self.updates
                                               else "no stops"))
        refine = self.options["refine_intrinsics"]
        n = len(self.cameras)
        keys = self._global_keys() + ([KEYS.k(d) for d in range(n)] if refine else [])
        joint = self._isam.jointMarginalCovariance(keys)
        dims = [6] * (1 + n) + ([9] * n if refine else [])
        blocks = [[joint.at(a, b) for b in keys] for a in keys]
        full = np.block(blocks)
        keep = np.r_[np.arange(6 * (1 + n)), [6 * (1 + n) + 9 * d + j for d in range(n)
                                              for j in FREE_INTRINSICS]] \
            if refine else np.arange(sum(dims))
        covariance = full[np.ix_(keep, keep)]
        cameras = [Camera(c.name, self._sizes.get(c.name) or c.image_size, K, dist,
                          c.intrinsics_from)
                   for c, (K, dist) in zip(self.cameras, self._intrinsics_now())]
        X = self._isam.calculateEstimatePose3(KEYS.x).matrix()
        Zs = [self._isam.calculateEstimatePose3(KEYS.z(d)).matrix() for d in range(n)]
        return CalibrationState(self.board, self.mount, cameras, X, Zs, list(self.noise.pixel),
                                self.noise.rotation, self.noise.translation, refine,
                                _inverse(covariance))

    def suggest(self, candidates, count: int, criterion: str = "d-optimal"):
        """Rank candidate robot poses (a sequence of hand_T_base (4, 4), dataset units) by
        what they would add to the calibration so far, greedily for ``count`` picks:
        :func:`rwhe_graph.online.suggest.rank` on :meth:`suggestion_state`."""
        from .suggest import rank

        return rank(self.suggestion_state(), [_pose(c, f"candidate {k}")
                                              for k, c in enumerate(candidates)],
                    count, criterion)

    # -- the end -----------------------------------------------------------------------

    def batch_options(self) -> dict:
        """The options under which ``calibrate(online.problem, "joint", **options)`` solves
        the graph :meth:`finish` solves: the held noise levels, no camera weights, nothing
        dropped."""
        if self.noise is None:
            raise CalibrationError("the online calibration has not started yet")
        pixel = list(self.noise.pixel)
        return {"robot_noise": (float(np.degrees(self.noise.rotation)),
                                float(self.noise.translation)),
                "pixel_noise": pixel[0] if len(set(pixel)) == 1 else pixel,
                "weights": False, "drop_outliers": False,
                "refine_intrinsics": self.options["refine_intrinsics"],
                "robust": self.options["robust"],
                "robust_threshold": self.options["robust_threshold"]}

    def graph(self, robust: bool = False) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
        """The whole online graph (plain unless ``robust``) and the ISAM2 estimate."""
        if self._isam is None:
            raise CalibrationError("the online calibration has not started yet")
        graph = gtsam.NonlinearFactorGraph()
        if self.options["refine_intrinsics"]:
            add_skew_priors(graph, self._calibrations)
        for i in self._posed_stops():
            graph.push_back(self._stop_factors(i, robust))
        values = self._isam.calculateEstimate()
        for i, B in self._marginalised.items():
            values.insert(KEYS.b(i), gtsam.Pose3(B))
        return graph, values

    def finish(self) -> Estimate:
        """The final estimate: a batch Levenberg-Marquardt solve of the plain graph (the
        held noise levels, no robust kernel, nothing dropped) from the ISAM2 estimate,
        with the covariance at its optimum.  It equals the batch joint method with
        :meth:`batch_options`.  ISAM2 itself is left as it was: stops may still follow."""
        graph, values = self.graph(robust=False)
        report = levenberg_marquardt(graph, values)
        values = report.values
        n = len(self.cameras)
        refine = self.options["refine_intrinsics"]
        keys = self._global_keys() + ([KEYS.k(d) for d in range(n)] if refine else [])
        stops = self._posed_stops()
        dims = dict.fromkeys(keys, 6) | {KEYS.b(i): 6 for i in stops}
        if refine:
            dims |= {KEYS.k(d): 9 for d in range(n)}
        cov = covariances(linearise(graph, values, dims), keys, dims,
                          {KEYS.b(i) for i in stops})
        intrinsics = []
        for d, (held, k3) in enumerate(self._calibrations):
            cal = values.atCal3DS2(KEYS.k(d)) if refine else held
            intrinsics.append((cal.K(), np.r_[cal.k(), k3]))
        names = ["X"] + [f"Z{d}" for d in range(n)]
        self.final = Estimate(values.atPose3(KEYS.x).matrix(),
                              [values.atPose3(KEYS.z(d)).matrix() for d in range(n)],
                              intrinsics, {name: cov.block(k) for name, k in zip(names, keys)},
                              self.mount)
        self.final_iterations = report.iterations
        self._final_values = values
        return self.final

    def robot_poses(self) -> dict[int, np.ndarray]:
        """{stop: B_i} of the final solve (:meth:`finish`), the paper's symbols."""
        if self.final is None:
            return {}
        return {i: self._final_values.atPose3(KEYS.b(i)).matrix() for i in self._posed_stops()}

    def history(self) -> list[dict]:
        """Every update as a document (result.json's ``online`` list)."""
        return [u.to_dict() for u in self.updates]

    def summary_document(self) -> dict:
        """How the online run went (result.json's ``online_mode``)."""
        tracked = [u.solve_seconds for u in self.updates[(self.started_at or 0) + 1:]]
        return {"started_at": self.started_at,
                "noise": None if self.noise is None else self.noise.to_dict(),
                "window": self.window,
                "final": "one batch Levenberg-Marquardt solve of the plain graph (held noise"
                         " levels, no robust kernel, nothing dropped) from the ISAM2 estimate",
                "final_iterations": getattr(self, "final_iterations", None),
                "update_ms_median": float(np.median(tracked) * 1000) if tracked else None,
                "rejected_detections": list(self._rejected),
                "batch_options": self.batch_options() if self.noise is not None else None}

    def result(self, ground_truth: dict | None = None, start_time: float | None = None):
        """The final estimate (:meth:`finish`, run if needed) as a
        :class:`~rwhe_graph.result.Result` of the joint method, with its metrics;
        ``ground_truth`` (a dataset's, one entry per stop) adds errors against it."""
        from ..diagnostics.metrics import evaluate
        from ..diagnostics.observability import weak_directions
        from ..result import Covariance, OptimizerReport, Result, Timing

        if self.noise is None:
            raise CalibrationError(
                f"{self.source}: the online calibration never started: "
                + (self.updates[-1].message if self.updates else "no stops"))
        t0 = time.perf_counter()
        final = self.final or self.finish()
        finish_s = time.perf_counter() - t0
        problem = self.problem
        refine = self.options["refine_intrinsics"]
        problem = problem.replace(cameras=[
            Camera(c.name, c.image_size, K, dist, "refined" if refine else c.intrinsics_from)
            for c, (K, dist) in zip(problem.cameras, final.intrinsics)],
            ground_truth=ground_truth)
        metrics, triangulated = evaluate(problem, final.X, final.Zs, self.robot_poses())
        covariance = Covariance(dict(final.covariance), 1.0)
        warnings = weak_directions(covariance.blocks, problem.board.scale, problem.units)
        warnings += [f"stop {r['stop']} {r['camera']}: detection rejected: {r['reason']}"
                     for r in self._rejected]
        solve = sum(u.solve_seconds for u in self.updates) + finish_s
        total = sum(u.seconds for u in self.updates) + finish_s
        timing = Timing(detection=total - solve, intrinsics=0.0, solve=solve,
                        total=(time.perf_counter() - start_time) if start_time else total,
                        solve_stages={"online_updates": solve - finish_s, "finish": finish_s})
        outliers = {"stops": [], "images": [], "dropped": False, "evidence": [],
                    "note": "outlier dropping is a batch feature: the online graph keeps every"
                            " stop (with the robust kernel on its prior while collecting)"}
        return Result("joint", problem, final.X, final.Zs, metrics, covariance, timing,
                      OptimizerReport(self.final_iterations), None, "closed-form",
                      triangulated, warnings, self.noise.to_dict(), outliers)


def replay(problem: Problem, progress=None, **options) -> OnlineCalibrator:
    """Feed a dataset's stops, in order, through an :class:`OnlineCalibrator`.

    Each stop gives its images (detected one by one) or, without images, its corners;
    the dataset's intrinsics are used where it has them.  ``options``: the calibrator's.
    ``progress(update)`` is called after each stop.
    """
    online = OnlineCalibrator.from_problem(problem, **options)
    if not any(o.image is not None or o.corners is not None
               for s in problem.stops for o in s.observations.values()):
        raise CalibrationError(f"{problem.source}: the online mode needs images or corners;"
                               " this dataset has board poses only")
    for stop in problem.stops:
        images, corners = {}, {}
        for name, obs in stop.observations.items():
            if obs.image is not None and obs.corners is None:
                images[name] = obs.image
            elif obs.corners is not None:
                corners[name] = (obs.corners, obs.point_ids)
        update = online.add_stop(stop.hand_T_base, images=images, corners=corners)
        if progress is not None:
            progress(update)
    return online


__all__ = ["DEFAULT_MIN_STOPS", "INTRINSICS_VIEWS", "RELINEARIZE", "Estimate", "Noise",
           "OnlineCalibrator", "StopUpdate", "replay"]

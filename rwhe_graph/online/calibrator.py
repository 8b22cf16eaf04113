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
   (:data:`~.tracking.RELINEARIZE`; then all factors are relinearised, rarely).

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

import gtsam
import numpy as np

from ..diagnostics.metrics import chain_camera_T_world, project
from ..diagnostics.observability import check_motions
from ..errors import CalibrationError
from ..estimation.covariance import FREE_INTRINSICS
from ..estimation.estimates import Covariance, NoiseLevels, Outliers
from ..graph.keys import KEYS
from ..methods import METHODS
from ..methods.joint import pixel_noise_per_camera, solve_batch
from ..model.frames import Mount, reframe
from ..model.frames import mount as mount_named
from ..model.problem import MIN_STOPS, Camera, Problem
from ..model.targets import Target
from ..pipeline import StageClock, assemble
from ..result import OptimizerReport, Timing
from ..vision.detect import DISTORTION_MODELS
from .estimate import Estimate, StopUpdate
from .intake import Intake, checked_pose
from .suggest import CalibrationState, inverse, rank
from .tracking import RELINEARIZE, Tracker

#: Stops with the board before the first solve when a noise level is estimated (the batch
#: joint's own advice); 3 when both the robot's and the corners' noise are given.
DEFAULT_MIN_STOPS = 10
#: Board views per camera before calibrateCamera runs on a camera without intrinsics.
INTRINSICS_VIEWS = 10
#: Stops whose poses stay variables in ISAM2 (see ``window``).
WINDOW = 10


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
        if not isinstance(board, Target):
            raise CalibrationError(f"board must be a calibration target, got"
                                   f" {type(board).__name__}")
        self.board = board
        self.mount = mount_named(mount)
        self.units = units
        self.source = source
        cameras = [c if isinstance(c, Camera) else Camera(str(c)) for c in cameras]
        if not cameras:
            raise CalibrationError("the online calibrator needs at least one camera")
        names = [c.name for c in cameras]
        if len(set(names)) != len(names):
            raise CalibrationError(f"camera names repeat: {names}")
        if distortion not in DISTORTION_MODELS:
            raise CalibrationError(f"unknown distortion model {distortion!r};"
                                   f" use one of {sorted(DISTORTION_MODELS)}")
        # The joint method's own checks of the options it shares with this class.
        self.options = METHODS["joint"].checked_options({
            "robot_noise": robot_noise, "pixel_noise": pixel_noise,
            "refine_intrinsics": refine_intrinsics, "robust": robust,
            "robust_threshold": robust_threshold})
        if self.options["robot_noise"] is not None and self.options["robot_noise"][0] == 0:
            raise CalibrationError("the online mode is the joint method, with the robot's poses"
                                   " as variables: give a positive robot noise (or None to"
                                   " estimate it); for exact poses use the batch rp1 / rp2")
        if pixel_noise is not None:
            pixel_noise_per_camera(self.options["pixel_noise"], len(cameras))
        given = self.options["robot_noise"] is not None and pixel_noise is not None
        self.min_stops = max(MIN_STOPS, min_stops if min_stops is not None else
                             (MIN_STOPS if given else DEFAULT_MIN_STOPS))
        self.intake = Intake(board, cameras, self.mount, units, source, distortion,
                             max(3, int(intrinsics_views)), intrinsics_images)
        self.window = None if window is None else max(1, int(window))
        #: the noise levels held from the start (None while waiting)
        self.noise: NoiseLevels | None = None
        self.updates: list[StopUpdate] = []
        #: index of the stop at which the calibration started (None while waiting)
        self.started_at: int | None = None
        self.final: Estimate | None = None
        self.final_iterations: int | None = None
        self._tracker: Tracker | None = None
        self._final_values: gtsam.Values | None = None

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
    def cameras(self) -> list[Camera]:
        """The cameras, with the intrinsics in use (calibrated ones once they are)."""
        return self.intake.cameras

    @property
    def camera_names(self) -> list[str]:
        return self.intake.camera_names

    @property
    def initialised(self) -> bool:
        return self._tracker is not None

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
            or (pixels, point ids), or a :class:`~rwhe_graph.model.targets.Detection`} -
            already detected points

        Returns
        -------
        StopUpdate - the estimate and its covariance after this stop (None while the
        calibrator waits, and ``message`` says for what) and the stop's residuals.
        Raises CalibrationError on bad input (a non-rotation, an unknown camera...).
        """
        t0 = time.perf_counter()
        index, notes = self.intake.add(hand_T_base, base_T_hand, images or {}, corners or {})
        t_solve = time.perf_counter()
        if self._tracker is None:
            notes += self.intake.calibrate_cameras()
            update = self._try_start(index, notes)
        else:
            update = self._track(index, notes)
        now = time.perf_counter()
        update = StopUpdate(update.stop, update.initialised, update.message, update.estimate,
                            update.residuals, now - t0, now - t_solve, update.relinearized)
        self.updates.append(update)
        return update

    @property
    def problem(self) -> Problem:
        """The stops so far as a :class:`~rwhe_graph.model.problem.Problem` (cameras with
        the intrinsics in use; observations with corners and board poses), e.g. for
        ``calibrate(online.problem, "joint", **online.batch_options())``."""
        self.intake.min_stops_problem()
        return self.intake.problem()

    # -- the start ---------------------------------------------------------------------

    def _waiting(self, index, text, notes) -> StopUpdate:
        return StopUpdate(index, False, "; ".join(notes + [f"waiting: {text}"]))

    def _try_start(self, index: int, notes: list[str]) -> StopUpdate:
        for cam in self.cameras:
            if cam.K is None:
                return self._waiting(index, f"camera {cam.name} has"
                                     f" {self.intake.views_for_intrinsics(cam.name)} of the"
                                     f" {self.intake.intrinsics_views} board views its"
                                     " intrinsics are calibrated from (or give its K)", notes)
        posed = self.intake.posed_stops()
        if len(posed) < self.min_stops:
            why = "to estimate the noise levels (give robot_noise and pixel_noise to start at" \
                f" {MIN_STOPS})" if self.min_stops > MIN_STOPS else "to start"
            return self._waiting(index, f"{len(posed)} of {self.min_stops} stops with the board"
                                 f" {why}", notes)
        for name in self.camera_names:
            seen = self.intake.sightings(name, posed)
            if seen < MIN_STOPS:
                return self._waiting(index, f"camera {name} has seen the board at {seen} stops;"
                                     f" {MIN_STOPS} are needed", notes)
        problem = self.intake.problem(posed)
        try:
            check_motions(problem)
            solution = solve_batch(problem, **self.options)
        except CalibrationError as exc:
            return self._waiting(index, str(exc).removeprefix(f"{self.source}: "), notes)
        if solution.noise is None:
            return self._waiting(index, "the stops so far cannot tell the robot's noise from"
                                 " the calibration (give robot_noise, or add stops with"
                                 " varied rotations)", notes)
        self.noise = solution.noise.replace(held=True)
        self._tracker = Tracker(self.intake, self.noise, self.options["refine_intrinsics"],
                                self.options["robust"], self.options["robust_threshold"],
                                self.window)
        self._tracker.start(posed, solution)
        self.started_at = index
        update = self._current(index)
        text = [f"started at stop {index} from a batch joint solve on {len(posed)} stops"
                f" (noise {self.noise.text(self.units)}"
                f"{' (estimated)' if self.noise.estimated else ' (given)'})"]
        if solution.outliers.stops:
            text.append(f"the start flagged stops {[posed[k] for k in solution.outliers.stops]}:"
                        " their priors stay in the online graph (outlier dropping is a batch"
                        " feature)")
        return StopUpdate(index, True, "; ".join(notes + text), update.estimate,
                          update.residuals)

    # -- tracking ----------------------------------------------------------------------

    def _track(self, index: int, notes: list[str]) -> StopUpdate:
        if not any(o.camera_T_world is not None
                   for o in self.intake.observations[index].values()):
            current = self.updates[-1].estimate if self.updates else None
            return StopUpdate(index, True, "; ".join(notes + [
                "no camera saw the board: the stop adds nothing"]), current)
        relinearized = self._tracker.track(index)
        update = self._current(index)
        return StopUpdate(index, True, "; ".join(notes + ["updated"]), update.estimate,
                          update.residuals, relinearized=relinearized)

    def _current(self, index: int) -> StopUpdate:
        """The ISAM2 estimate, its marginal covariance and stop ``index``'s residuals."""
        estimate = Estimate(*self._tracker.estimate(), self.mount)
        if not any(o.camera_T_world is not None
                   for o in self.intake.observations[index].values()):
            return StopUpdate(index, True, "", estimate)
        B = self._tracker.isam.calculateEstimatePose3(KEYS.b(index)).matrix()
        return StopUpdate(index, True, "", estimate, self._residuals(index, estimate, B))

    def _residuals(self, i: int, estimate: Estimate, B: np.ndarray) -> dict:
        measured = self.mount.robot_pose(self.intake.hand_T_bases[i])
        cameras = {}
        for d, name in enumerate(self.camera_names):
            obs = self.intake.observations[i].get(name)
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
        whitened = self.mount.robot_noise_whitening(measured, self.noise.robot_rotation,
                                                    self.noise.robot_translation) @ error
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

    def _not_started(self) -> CalibrationError:
        return CalibrationError(f"{self.source}: the online calibration has not started"
                                " yet: " + (self.updates[-1].message if self.updates
                                            else "no stops"))

    def suggestion_state(self) -> CalibrationState:
        """The calibration so far for :func:`rwhe_graph.online.suggest.rank`: the ISAM2
        estimate, the held noise levels and the information of X, the Z_d and (refined)
        the intrinsics - the inverse of ISAM2's joint marginal covariance (every stop's
        pose, marginalised ones included, eliminated; the skew, held by its prior,
        dropped)."""
        if self._tracker is None:
            raise self._not_started()
        tracker, refine = self._tracker, self.options["refine_intrinsics"]
        n = len(self.cameras)
        keys = tracker.global_keys + (tracker.k_keys if refine else [])
        joint = tracker.isam.jointMarginalCovariance(keys)
        dims = [6] * (1 + n) + ([9] * n if refine else [])
        full = np.block([[joint.at(a, b) for b in keys] for a in keys])
        keep = np.r_[np.arange(6 * (1 + n)), [6 * (1 + n) + 9 * d + j for d in range(n)
                                              for j in FREE_INTRINSICS]] \
            if refine else np.arange(sum(dims))
        X, Zs, intrinsics, _ = tracker.estimate()
        return CalibrationState(self.board, self.mount,
                                self.intake.current_cameras(intrinsics), X, Zs,
                                list(self.noise.pixel), self.noise.robot_rotation,
                                self.noise.robot_translation, refine,
                                inverse(full[np.ix_(keep, keep)]))

    def suggest(self, candidates, count: int, criterion: str = "d-optimal"):
        """Rank candidate robot poses (a sequence of hand_T_base (4, 4), dataset units) by
        what they would add to the calibration so far, greedily for ``count`` picks:
        :func:`rwhe_graph.online.suggest.rank` on :meth:`suggestion_state`."""
        return rank(self.suggestion_state(), [checked_pose(c, f"candidate {k}")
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
        return {"robot_noise": self.noise.robot_option(),
                "pixel_noise": pixel[0] if len(set(pixel)) == 1 else pixel,
                "weights": False, "drop_outliers": False,
                "refine_intrinsics": self.options["refine_intrinsics"],
                "robust": self.options["robust"],
                "robust_threshold": self.options["robust_threshold"]}

    def graph(self, robust: bool = False) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
        """The whole online graph (plain unless ``robust``) and the ISAM2 estimate."""
        if self._tracker is None:
            raise CalibrationError("the online calibration has not started yet")
        return self._tracker.graph(robust)

    def finish(self) -> Estimate:
        """The final estimate: a batch Levenberg-Marquardt solve of the plain graph (the
        held noise levels, no robust kernel, nothing dropped) from the ISAM2 estimate,
        with the covariance at its optimum.  It equals the batch joint method with
        :meth:`batch_options`.  ISAM2 itself is left as it was: stops may still follow."""
        if self._tracker is None:
            raise CalibrationError("the online calibration has not started yet")
        report, cov, keys = self._tracker.final_solve()
        values, n = report.values, len(self.cameras)
        intrinsics = []
        for d, (held, k3) in enumerate(self._tracker.calibrations):
            cal = values.atCal3DS2(KEYS.k(d)) if self.options["refine_intrinsics"] else held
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
        return {i: self._final_values.atPose3(KEYS.b(i)).matrix()
                for i in self.intake.posed_stops()}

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
                "final_iterations": self.final_iterations,
                "update_ms_median": float(np.median(tracked) * 1000) if tracked else None,
                "rejected_detections": list(self.intake.rejected),
                "batch_options": self.batch_options() if self.noise is not None else None}

    def result(self, ground_truth: dict | None = None, start_time: float | None = None):
        """The final estimate (:meth:`finish`, run if needed) as a
        :class:`~rwhe_graph.result.Result` of the joint method, with its metrics;
        ``ground_truth`` (a dataset's, one entry per stop) adds errors against it."""
        if self.noise is None:
            raise CalibrationError(
                f"{self.source}: the online calibration never started: "
                + (self.updates[-1].message if self.updates else "no stops"))
        t0 = time.perf_counter()
        final = self.final or self.finish()
        finish_s = time.perf_counter() - t0
        refine = self.options["refine_intrinsics"]
        problem = self.problem
        problem = problem.replace(cameras=[
            Camera(c.name, c.image_size, K, dist, "refined" if refine else c.intrinsics_from)
            for c, (K, dist) in zip(problem.cameras, final.intrinsics)],
            ground_truth=ground_truth)
        solve = sum(u.solve_seconds for u in self.updates) + finish_s
        total = sum(u.seconds for u in self.updates) + finish_s

        def timing(_, stages):
            return Timing(detection=total - solve, intrinsics=0.0, solve=solve,
                          total=(time.perf_counter() - start_time) if start_time else total,
                          solve_stages={"online_updates": solve - finish_s,
                                        "finish": finish_s}, stages=stages)

        outliers = Outliers(note="outlier dropping is a batch feature: the online graph keeps"
                                 " every stop (with the robust kernel on its prior while"
                                 " collecting)")
        return assemble("joint", problem, final.X, final.Zs, self.robot_poses(),
                        covariance=Covariance(dict(final.covariance), 1.0), outliers=outliers,
                        noise=self.noise,
                        warnings=[f"stop {r['stop']} {r['camera']}: detection rejected:"
                                  f" {r['reason']}" for r in self.intake.rejected],
                        start="closed-form", detection=None,
                        optimizer=OptimizerReport(self.final_iterations),
                        clock=StageClock(), timing=timing, t_start=t0)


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


__all__ = ["DEFAULT_MIN_STOPS", "INTRINSICS_VIEWS", "RELINEARIZE", "Estimate",
           "OnlineCalibrator", "StopUpdate", "replay"]

"""Held-out stops: calibrate on some stops, predict the board's corners in the others.

The yardstick on real data without ground truth (DESIGN.md): K folds of the stops, each
held out once; the rest calibrated from scratch (calibrateCamera's intrinsics estimated
again from the training stops' views), then every held-out image's corners predicted
through the robot's *reported* pose, ``camera_T_world_i = Z_d B_i X^-1``, with the fold's
own intrinsics.  A better fit to a method's own model is not a better answer; a better
prediction of stops it has not seen is what a user relies on when the robot moves
somewhere new.

Each held-out image also gets the error it was expected to have: the fold's misfit of
its own images through the reported poses (per camera, as an RMS per corner) plus what
the fold's covariance of X and Z_d puts on those corners.  Observed over predicted far
above 1 says the calibration does not carry to new stops as its own fit suggests: an
error that depends on where the robot is (its kinematics), not on chance.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import gtsam
import numpy as np

from ..errors import CalibrationError
from ..estimation.estimates import Covariance
from ..model.problem import MIN_STOPS, Camera, Problem
from ..vision.detect import calibrate_intrinsics, solve_pnp
from .metrics import chain_camera_T_world, project, rms

#: Folds by default; fewer when the stops are too few for every training set to have
#: MIN_TRAINING stops.
FOLDS = 5
MIN_TRAINING = 5


@dataclass(frozen=True)
class Fit:
    """What a fold's calibration hands the prediction: the paper's X and Z_d, each
    camera's (K, dist) in use, the in-sample RMS per camera through the robot's poses
    (px per corner, None without corners), the covariance of X and the Z_d (or None),
    and where solved the robot's kinematics."""

    X: np.ndarray
    Zs: list[np.ndarray]
    intrinsics: list[tuple[np.ndarray, np.ndarray]]
    in_sample_px: list[float | None]
    covariance: Covariance | None = None
    #: calibrated kinematics (``hand_T_base(joints)``): held-out stops are predicted
    #: through them at their joint readings instead of through the reported poses
    robot: object | None = None

    def robot_pose(self, problem: Problem, i: int) -> np.ndarray:
        """The paper's B_i this fit predicts stop ``i`` through."""
        stop = problem.stops[i]
        hand_T_base = stop.hand_T_base if self.robot is None or stop.joints is None \
            else self.robot.hand_T_base(stop.joints)
        return problem.mount.robot_pose(hand_T_base)


@dataclass(frozen=True)
class HeldOut:
    """One held-out image: its stop and camera, the RMS per corner of its predicted
    corners (px), the RMS it was expected to have, and its corners."""

    stop: int
    camera: str
    observed_px: float
    predicted_px: float | None
    corners: int

    def to_dict(self) -> dict:
        return {"stop": self.stop, "camera": self.camera, "observed_px": self.observed_px,
                "predicted_px": self.predicted_px, "corners": self.corners}


@dataclass(frozen=True)
class Score:
    """One method over every fold.

    Attributes
    ----------
    method : its name
    rms_px : per camera, the RMS over all its held-out corners (None: none held out)
    predicted_rms_px : per camera, the RMS the folds expected
    held_out : every held-out image
    seconds : wall time of its folds
    failed : why a fold could not be calibrated (the score is then not usable)
    fits : each fold's calibration
    """

    method: str
    rms_px: list[float | None]
    predicted_rms_px: list[float | None]
    held_out: tuple[HeldOut, ...] = field(default=(), repr=False)
    seconds: float = 0.0
    failed: str | None = None
    #: each fold's calibration, in fold order
    fits: tuple[Fit, ...] = field(default=(), repr=False)

    @property
    def total_rms_px(self) -> float | None:
        """The RMS over every held-out corner of every camera."""
        squares = [h.observed_px ** 2 * h.corners for h in self.held_out]
        corners = sum(h.corners for h in self.held_out)
        return float(np.sqrt(sum(squares) / corners)) if corners and not self.failed else None

    def ratios(self) -> list[float]:
        """Observed over predicted RMS of every held-out image that has a prediction."""
        return [h.observed_px / h.predicted_px for h in self.held_out
                if h.predicted_px and h.predicted_px > 0]

    def to_dict(self) -> dict:
        ratios = self.ratios()
        doc = {"rms_px": self.rms_px, "predicted_rms_px": self.predicted_rms_px,
               "total_rms_px": self.total_rms_px,
               "median_observed_over_predicted": float(np.median(ratios)) if ratios else None,
               "seconds": self.seconds}
        if self.failed:
            doc["failed"] = self.failed
        return doc


def folds_of(n_stops: int, k: int = FOLDS, seed: int = 0) -> list[list[int]]:
    """The held-out stops of each fold: a seeded shuffle cut into ``k`` near-equal parts
    (shuffled, so that stops recorded along a path are not held out a stretch at a
    time).  With few stops ``k`` grows (up to one stop a fold) until every training set
    keeps MIN_TRAINING stops."""
    k = max(2, k)
    while k < n_stops and n_stops - -(-n_stops // k) < MIN_TRAINING:
        k += 1
    if k > n_stops or n_stops - -(-n_stops // k) < MIN_TRAINING:
        raise CalibrationError(
            f"{n_stops} stops are too few to hold any out: cross-validation needs at least"
            f" {MIN_TRAINING + 1} (every training set keeps {MIN_TRAINING})")
    order = np.random.default_rng(seed).permutation(n_stops)
    return [sorted(int(i) for i in part) for part in np.array_split(order, k)]


def intrinsics_views(problem: Problem, camera: str, stops) -> list:
    """[((k, 3) board points, (k, 2) pixels)] of ``camera`` at ``stops``."""
    points = problem.board.points
    out = []
    for i in stops:
        obs = problem.stops[i].observations.get(camera)
        if obs is not None and obs.corners is not None and obs.camera_T_world is not None:
            out.append((points[obs.point_ids], obs.corners))
    return out


def training_problem(problem: Problem, train: list[int],
                     extra_views: dict[str, list] | None = None,
                     distortion: str = "k1k2p1p2") -> Problem:
    """The stops ``train`` (renumbered 0..) as a problem after detection; cameras whose
    intrinsics calibrateCamera estimated get them again from these stops' views (and
    ``extra_views``: {camera: views for intrinsics only}), and their board poses again."""
    cameras, stops = [], [problem.stops[i] for i in train]
    for cam in problem.cameras:
        if cam.intrinsics_from != "calibrateCamera":
            cameras.append(cam)
            continue
        views = intrinsics_views(problem, cam.name, train) + list(
            (extra_views or {}).get(cam.name, []))
        if len(views) < MIN_STOPS:
            raise CalibrationError(f"camera {cam.name}: {len(views)} training views; its"
                                   f" intrinsics need {MIN_STOPS}")
        K, dist, _, _ = calibrate_intrinsics(views, cam.image_size, distortion)
        cameras.append(Camera(cam.name, cam.image_size, K, dist, "calibrateCamera"))
        points = problem.board.points
        posed = []
        for stop in stops:
            obs = stop.observations.get(cam.name)
            if obs is not None and obs.corners is not None and obs.camera_T_world is not None:
                pose = solve_pnp(points[obs.point_ids], obs.corners, K, dist)
                observations = {**stop.observations,
                                cam.name: dataclasses.replace(obs, camera_T_world=pose)}
                posed.append(dataclasses.replace(stop, observations=observations))
            else:
                posed.append(stop)
        stops = posed
    return problem.replace(cameras=cameras, stops=stops, ground_truth=None)


def _intrinsics_of(vector: np.ndarray, k3: float) -> tuple[np.ndarray, np.ndarray]:
    """(K, dist) of a Cal3DS2 vector [fx, fy, s, u0, v0, k1, k2, p1, p2] and OpenCV's k3."""
    fx, fy, skew, u0, v0, k1, k2, p1, p2 = vector
    return np.array([[fx, skew, u0], [0.0, fy, v0], [0.0, 0.0, 1.0]]), \
        np.array([k1, k2, p1, p2, k3])


def _jacobian(fit: Fit, d: int, K, dist, B_of, points, blocks: list[str]) -> np.ndarray:
    """(2k, sum of the blocks' dimensions) derivative of the k projected corners by the
    blocks' tangents ("X", "Z<d>": right tangents; "K<d>": the Cal3DS2 vector; "robot":
    the kinematic deviations, through ``B_of(delta)``), by central differences."""
    dist = np.zeros(5) if dist is None else np.r_[dist, np.zeros(5)][:5]
    k0 = np.array([K[0, 0], K[1, 1], K[0, 1], K[0, 2], K[1, 2], *dist[:4]])
    X, Z = fit.X, fit.Zs[d]
    delta0 = None if fit.robot is None else np.asarray(fit.robot.delta, float)
    scale = max(1.0, float(np.abs(X[:3, 3]).max()), float(np.abs(Z[:3, 3]).max()))

    def corners(block: str, step: np.ndarray):
        Xm, Zm, k, B = X, Z, k0, B_of(delta0)
        if block == "X":
            Xm = X @ gtsam.Pose3.Expmap(step).matrix()
        elif block.startswith("Z"):
            Zm = Z @ gtsam.Pose3.Expmap(step).matrix()
        elif block.startswith("K"):
            k = k0 + step
        else:
            B = B_of(delta0 + step)
        Kd, distd = _intrinsics_of(k, dist[4])
        return project(Kd, distd, chain_camera_T_world(Xm, Zm, B), points).ravel()

    columns = []
    for block in blocks:
        if block in ("X",) or block.startswith("Z"):
            steps = [1e-6] * 3 + [1e-6 * scale] * 3
        elif block.startswith("K"):
            steps = [1e-6 * max(1.0, abs(v)) for v in k0]
        else:
            steps = [1e-7 if angular else 1e-6 * scale for angular in fit.robot.model.angular]
        for axis, h in enumerate(steps):
            e = np.zeros(len(steps))
            e[axis] = h
            columns.append((corners(block, e) - corners(block, -e)) / (2 * h))
    return np.column_stack(columns)


def _parameter_term(fit: Fit, problem: Problem, i: int, d: int, K, dist, points) -> float:
    """What the fold's covariance of X, Z_d (and K_d, and the kinematics) puts on a view,
    per corner: tr(J Sigma J^T) / corners, with the joint covariance where the fit has it
    (X and Z_d are strongly correlated through the chain), else their blocks alone."""
    cov = fit.covariance
    blocks = [b for b in ("X", f"Z{d}", f"K{d}", "robot") if b in cov.full_names]
    S = cov.joint(blocks) if {"X", f"Z{d}"} <= set(blocks) else None
    if S is None:
        blocks = ["X", f"Z{d}"]
        S = np.zeros((12, 12))
        S[:6, :6], S[6:, 6:] = cov.blocks["X"], cov.blocks[f"Z{d}"]
    stop = problem.stops[i]

    def B_of(delta):
        if delta is None or stop.joints is None:
            return problem.mount.robot_pose(stop.hand_T_base)
        return problem.mount.robot_pose(fit.robot.model.hand_T_base(stop.joints, delta))

    J = _jacobian(fit, d, K, dist, B_of, points, blocks)
    return float(np.einsum("ij,jk,ik->", J, S, J)) / len(points)


def predict(problem: Problem, fit: Fit, test: list[int]) -> list[HeldOut]:
    """Every held-out image of ``test`` (stop indices of ``problem``) against ``fit``."""
    out = []
    for d, name in enumerate(problem.camera_names):
        K, dist = fit.intrinsics[d]
        for i in test:
            obs = problem.stops[i].observations.get(name)
            if obs is None or obs.corners is None or K is None:
                continue
            points = problem.board.points[obs.point_ids]
            B = fit.robot_pose(problem, i)
            px = project(K, dist, chain_camera_T_world(fit.X, fit.Zs[d], B), points)
            observed = rms(np.linalg.norm(px - obs.corners, axis=1))
            predicted = None
            if fit.in_sample_px[d] is not None:
                expected = fit.in_sample_px[d] ** 2
                if fit.covariance is not None:
                    expected += _parameter_term(fit, problem, i, d, K, dist, points)
                predicted = float(np.sqrt(expected))
            out.append(HeldOut(i, name, float(observed), predicted, len(points)))
    return out


def in_sample_rms(problem: Problem, X, Zs, intrinsics, robot=None) -> list[float | None]:
    """Per camera, the RMS per corner of its images through the robot's reported poses
    (``robot``: its calibrated kinematics' at the readings; None for a camera without
    corners or intrinsics)."""
    out = []
    mount = problem.mount
    for d, name in enumerate(problem.camera_names):
        K, dist = intrinsics[d]
        errors = []
        for i in problem.corner_stops(name):
            obs = problem.stops[i].observations[name]
            if K is None or obs.camera_T_world is None:
                continue
            stop = problem.stops[i]
            B = mount.robot_pose(stop.hand_T_base if robot is None
                                 else robot.hand_T_base(stop.joints))
            px = project(K, dist, chain_camera_T_world(X, Zs[d], B),
                         problem.board.points[obs.point_ids])
            errors.append(np.linalg.norm(px - obs.corners, axis=1))
        out.append(rms(np.concatenate(errors)) if errors else None)
    return out


def fold_spread(fits, X: np.ndarray, Zs: list[np.ndarray]) -> np.ndarray:
    """(6 (1 + D), 6 (1 + D)) delete-a-fold jackknife covariance of X and the Z_d: the
    spread of the folds' answers about the whole data's (right tangents), times (K - 1)
    / K: each fold's answer is a leave-a-group-out estimate."""
    k = len(fits)
    tangents = np.array([np.concatenate(
        [gtsam.Pose3.Logmap(gtsam.Pose3(X).between(gtsam.Pose3(f.X)))]
        + [gtsam.Pose3.Logmap(gtsam.Pose3(Z).between(gtsam.Pose3(fz)))
           for Z, fz in zip(Zs, f.Zs)]) for f in fits])
    centred = tangents - tangents.mean(axis=0)
    return (k - 1) / k * centred.T @ centred


def cross_validate(problem: Problem, methods: list[str],
                   solve: Callable[[Problem, str], Fit], k: int = FOLDS, seed: int = 0,
                   extra_views: dict[str, list] | None = None,
                   distortion: str = "k1k2p1p2") -> dict[str, Score]:
    """Every method's held-out prediction over the same folds.

    Parameters
    ----------
    problem : after detection (corners and board poses)
    methods : names for ``solve``
    solve : (training problem, method) -> Fit
    k, seed : folds (:func:`folds_of`)
    extra_views : {camera: views for intrinsics only} (the dataset's internal images)
    """
    folds = folds_of(len(problem.stops), k, seed)
    trainings = []
    for test in folds:
        train = [i for i in range(len(problem.stops)) if i not in set(test)]
        trainings.append((test, training_problem(problem, train, extra_views, distortion)))
    names = problem.camera_names
    scores = {}
    for method in methods:
        t0, held, failed, fits = time.perf_counter(), [], None, []
        for test, fold in trainings:
            try:
                fit = solve(fold, method)
            except CalibrationError as exc:
                failed = str(exc)
                break
            fits.append(fit)
            held += predict(problem, fit, test)
        per_camera, predicted = [], []
        for name in names:
            mine = [h for h in held if h.camera == name]
            corners = sum(h.corners for h in mine)
            per_camera.append(float(np.sqrt(sum(h.observed_px ** 2 * h.corners
                                                for h in mine) / corners))
                              if corners and not failed else None)
            with_prediction = [h for h in mine if h.predicted_px is not None]
            n = sum(h.corners for h in with_prediction)
            predicted.append(float(np.sqrt(sum(h.predicted_px ** 2 * h.corners
                                               for h in with_prediction) / n))
                             if n and not failed else None)
        scores[method] = Score(method, per_camera, predicted, tuple(held),
                               time.perf_counter() - t0, failed, tuple(fits))
    return scores


__all__ = ["FOLDS", "Fit", "HeldOut", "Score", "cross_validate", "fold_spread", "folds_of",
           "in_sample_rms", "predict", "training_problem"]

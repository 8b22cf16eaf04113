"""The online graph in ISAM2: the joint method's factors, one stop at a time.

:class:`Tracker` starts ISAM2 from a batch joint solution, adds each new stop's factors
(a prior on its robot pose, one reprojection factor per image) with the held noise
levels, keeps the ``window`` newest stops' poses as variables (older ones marginalised
into a linear factor on X, the Z_d and the intrinsics), and relinearises everything
when the globals drift past :data:`RELINEARIZE`.
"""

from __future__ import annotations

import gtsam
import numpy as np

from ..estimation.estimates import NoiseLevels
from ..estimation.information import covariances, linearise
from ..estimation.lm import levenberg_marquardt
from ..graph.builders import (
    add_joint_reprojection_factors,
    add_robot_priors,
    add_skew_priors,
    calibration_of,
)
from ..graph.keys import KEYS
from .intake import Intake

#: ISAM2 relinearises a variable once its step from the linearisation point exceeds
#: these (per tangent axis).  Poses: rad for rotations; translations in board squares
#: (multiplied by the board's square).  A pose 1e-3 rad off its linearisation point
#: moves a corner by about f * 1e-6 px through the second-order terms: nothing the
#: estimate can see.  Intrinsics: [fx, fy, s, u0, v0] px, [k1, k2], [p1, p2].
RELINEARIZE = {"rotation": 1e-3, "translation_squares": 0.04,
               "intrinsics": (1.0, 1.0, 1.0, 1.0, 1.0, 0.05, 0.05, 1e-3, 1e-3)}


def isam2_params(board_scale: float) -> gtsam.ISAM2Params:
    """ISAM2's parameters: relinearise each variable past :data:`RELINEARIZE`, every
    update."""
    pose = np.r_[[RELINEARIZE["rotation"]] * 3,
                 [RELINEARIZE["translation_squares"] * board_scale] * 3]
    thresholds = gtsam.ISAM2ThresholdMap()
    for key in (KEYS.x, KEYS.z(0), KEYS.b(0)):
        thresholds.insert((chr(gtsam.Symbol(key).chr()), pose))
    thresholds.insert((chr(gtsam.Symbol(KEYS.k(0)).chr()),
                       np.asarray(RELINEARIZE["intrinsics"], float)))
    params = gtsam.ISAM2Params()
    params.setRelinearizeThreshold(thresholds)
    params.relinearizeSkip = 1
    return params


class Tracker:
    """ISAM2 over the intake's stops at held noise levels.

    Parameters
    ----------
    intake : the stops
    noise : the levels held from the start
    refine : the intrinsics are variables
    robust, threshold : the kernel on the robot priors while collecting, in sigmas
    window : stops whose robot poses stay variables (None: every stop)
    """

    def __init__(self, intake: Intake, noise: NoiseLevels, refine: bool, robust: str,
                 threshold: float, window: int | None):
        self.intake, self.noise, self.refine = intake, noise, refine
        self.robust, self.threshold, self.window = robust, threshold, window
        self.n = len(intake.cameras)
        self.calibrations = [calibration_of(c.K, c.dist) for c in intake.cameras]
        self.isam: gtsam.ISAM2 | None = None
        self.active: list[int] = []
        self.marginalised: dict[int, np.ndarray] = {}

    @property
    def global_keys(self) -> list[int]:
        return [KEYS.x] + [KEYS.z(d) for d in range(self.n)]

    @property
    def k_keys(self) -> list[int]:
        return [KEYS.k(d) for d in range(self.n)]

    def start(self, posed: list[int], solution) -> None:
        """ISAM2 from a batch joint solution of the stops ``posed`` (renumbered 0..)."""
        self.isam = gtsam.ISAM2(isam2_params(self.intake.board.scale))
        values = gtsam.Values()
        values.insert(KEYS.x, gtsam.Pose3(solution.X))
        for d, Z in enumerate(solution.Zs):
            values.insert(KEYS.z(d), gtsam.Pose3(Z))
        if self.refine:
            cals = solution.calibrations or [cal for cal, _ in self.calibrations]
            for d, cal in enumerate(cals):
                values.insert(KEYS.k(d), cal)
        graph = gtsam.NonlinearFactorGraph()
        if self.refine:
            add_skew_priors(graph, self.calibrations)
        for k, i in enumerate(posed):
            graph.push_back(self.stop_factors(i, robust=True))
            values.insert(KEYS.b(i), gtsam.Pose3(solution.robot_poses[k]))
        self.isam.update(graph, values)
        self.active = list(posed)
        self.marginalise_old()

    def stop_factors(self, i: int, robust: bool, calibrations=None,
                     refine: bool | None = None) -> gtsam.NonlinearFactorGraph:
        """One stop's factors at the held noise levels: a prior on its robot pose and a
        reprojection factor per image (with the robust kernel on the prior if ``robust``)."""
        graph = gtsam.NonlinearFactorGraph()
        add_joint_reprojection_factors(graph, self.intake.images([i]),
                                       calibrations or self.calibrations,
                                       list(self.noise.pixel),
                                       self.refine if refine is None else refine)
        add_robot_priors(graph, {i: self.intake.mount.robot_pose(self.intake.hand_T_bases[i])},
                         self.noise.robot_rotation, self.noise.robot_translation,
                         self.intake.mount, kernel=self.robust if robust else None,
                         threshold=self.threshold)
        return graph

    def track(self, index: int) -> int:
        """Add stop ``index``; returns the variables ISAM2 relinearised."""
        values = gtsam.Values()
        values.insert(KEYS.b(index), gtsam.Pose3(self.settled_pose(index)))
        result = self.isam.update(self.stop_factors(index, robust=True), values)
        relinearized = result.getVariablesRelinearized()
        self.active.append(index)
        if self.drifted():
            return self.relinearise_all()
        self.marginalise_old()
        return relinearized

    def drifted(self) -> bool:
        """Whether X, a Z_d or the intrinsics have moved past :data:`RELINEARIZE` from the
        point the marginalised stops were linearised at."""
        if not self.marginalised:
            return False
        delta = self.isam.getDelta()
        pose = np.r_[[RELINEARIZE["rotation"]] * 3,
                     [RELINEARIZE["translation_squares"] * self.intake.board.scale] * 3]
        limits = [(k, pose) for k in self.global_keys]
        if self.refine:
            limits += [(k, np.asarray(RELINEARIZE["intrinsics"])) for k in self.k_keys]
        return any(np.any(np.abs(delta.at(k)) > limit) for k, limit in limits)

    def relinearise_all(self) -> int:
        """A new ISAM2 from the current estimate: every stop's factors linearised again
        (two updates, so that the stops' poses settle too), then the old stops
        marginalised again.  O(stops), and rare: the estimate moves less with every stop.
        Returns the number of variables relinearised."""
        graph, values = self.graph(robust=True)
        self.isam = gtsam.ISAM2(isam2_params(self.intake.board.scale))
        self.isam.update(graph, values)
        self.isam.update()
        self.active = self.intake.posed_stops()
        self.marginalised = {}
        self.marginalise_old()
        return values.size()

    def marginalise_old(self) -> None:
        """Keep the ``window`` newest stops' poses in ISAM2; older ones are marginalised
        (their estimate kept for the final solve)."""
        if self.window is None or len(self.active) <= self.window:
            return
        old = self.active[:len(self.active) - self.window]
        keys = gtsam.KeyList()
        for i in old:
            keys.push_back(KEYS.b(i))
        estimates = {i: self.isam.calculateEstimatePose3(KEYS.b(i)).matrix() for i in old}
        try:
            self.isam.marginalizeLeaves(keys)
        except RuntimeError:
            return  # not leaves of the Bayes tree yet; a later update makes them so
        self.marginalised.update(estimates)
        self.active = self.active[len(old):]

    def settled_pose(self, i: int) -> np.ndarray:
        """B_i at the optimum of its own (plain) factors with X, the Z_d and the intrinsics
        held at the current estimate: LM on the one variable, from the robot's pose.

        ISAM2 linearises the new stop there, and its robust kernel weighs the prior by
        the stop's fit.  (The chain start Z^-1 A_i X is further off: a single view's
        PnP depth errs by millimetres.)
        """
        graph = self.stop_factors(i, robust=False, calibrations=self.intrinsics(), refine=False)
        values = gtsam.Values()
        for key in self.global_keys:
            pose = self.isam.calculateEstimatePose3(key)
            graph.add(gtsam.NonlinearEqualityPose3(key, pose))
            values.insert(key, pose)
        values.insert(KEYS.b(i), gtsam.Pose3(self.intake.mount.robot_pose(
            self.intake.hand_T_bases[i])))
        return levenberg_marquardt(graph, values).values.atPose3(KEYS.b(i)).matrix()

    def intrinsics(self) -> list[tuple[gtsam.Cal3DS2, float]]:
        """Each camera's current calibration and k3 (held, or ISAM2's estimate)."""
        if not self.refine:
            return list(self.calibrations)
        return [(self.isam.calculateEstimateCal3DS2(k), k3)
                for k, (_, k3) in zip(self.k_keys, self.calibrations)]

    def estimate(self):
        """X, [Z_d], [(K, dist)] and the joint marginal covariance of X and the Z_d."""
        keys = self.global_keys
        X = self.isam.calculateEstimatePose3(KEYS.x).matrix()
        Zs = [self.isam.calculateEstimatePose3(k).matrix() for k in keys[1:]]
        joint = self.isam.jointMarginalCovariance(keys)
        names = ["X"] + [f"Z{d}" for d in range(len(Zs))]
        covariance = {name: joint.at(k, k) for name, k in zip(names, keys)}
        intrinsics = [(cal.K(), np.r_[cal.k(), k3]) for cal, k3 in self.intrinsics()]
        return X, Zs, intrinsics, covariance

    def graph(self, robust: bool = False) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
        """The whole online graph (plain unless ``robust``) and the ISAM2 estimate."""
        graph = gtsam.NonlinearFactorGraph()
        if self.refine:
            add_skew_priors(graph, self.calibrations)
        for i in self.intake.posed_stops():
            graph.push_back(self.stop_factors(i, robust))
        values = self.isam.calculateEstimate()
        for i, B in self.marginalised.items():
            values.insert(KEYS.b(i), gtsam.Pose3(B))
        return graph, values

    def final_solve(self):
        """One batch LM solve of the plain graph from the ISAM2 estimate: (report, the
        covariance of the globals with every stop's pose eliminated, keys)."""
        graph, values = self.graph(robust=False)
        report = levenberg_marquardt(graph, values)
        keys = self.global_keys + (self.k_keys if self.refine else [])
        stops = self.intake.posed_stops()
        dims = dict.fromkeys(keys, 6) | {KEYS.b(i): 6 for i in stops}
        if self.refine:
            dims |= dict.fromkeys(self.k_keys, 9)
        cov = covariances(linearise(graph, report.values, dims), keys, dims,
                          {KEYS.b(i) for i in stops})
        return report, cov, keys


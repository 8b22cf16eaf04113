"""The kinematic method: the joint method with the robot's kinematics in the graph.

Where a dataset gives the robot's model (a DH table or a URDF file) and each stop's joint
readings, a stop's pose B_i is tied not to what the controller reported but to the
model's forward kinematics at the readings, under deviations ``delta`` of its kinematic
parameters (zero offsets, link lengths and twists: :mod:`rwhe_graph.model.kinematics`)
that the graph estimates with X, the Z_d and the intrinsics.  The per-stop robot noise
(estimated as in the joint method) is then what the kinematics leave: encoder noise,
compliance.  Only the deviations the stops identify are variables
(:func:`~rwhe_graph.model.kinematics.identifiable`: X and Z absorb any base- or tool-like
change); the rest are held at nominal and named, and a weak prior keeps the poorly
conditioned ones near nominal.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import gtsam
import numpy as np

from factors.kinematics import make_kinematic_factor, make_kinematic_prior

from ..errors import CalibrationError
from ..graph.builders import robust
from ..graph.keys import KEYS
from ..model.kinematics import KinematicModel
from .base import Method, MethodInput, Solution
from .joint import JOINT, _JointSolve
from .joint_graph import JointGraph
from .loops import solve_loops

#: The prior on each free deviation: loose against an arm's errors (0.02-0.1 deg, 0.2-1
#: mm), firm against directions the stops barely see.
PRIOR_ANGLE_DEG = 1.0
PRIOR_LENGTH_SQUARES = 0.4


@dataclass(frozen=True)
class RobotFit:
    """The robot's kinematics as calibrated.

    Attributes
    ----------
    model : the nominal model
    free : names of the deviations solved for; delta : (P,) every deviation (held ones 0)
    covariance : (k, k) of the free deviations (rad; model units)
    held : {name: why it was held at nominal}
    """

    model: KinematicModel
    free: tuple[str, ...]
    delta: np.ndarray
    covariance: np.ndarray | None = field(default=None, repr=False)
    held: dict = field(default_factory=dict)

    def hand_T_base(self, joints: np.ndarray) -> np.ndarray:
        """(4, 4) the corrected kinematics' hand pose at ``joints``."""
        return self.model.hand_T_base(joints, self.delta)

    def to_dict(self) -> dict:
        """result.json's ``robot``: the corrected model in the form it was given, each
        free deviation with its sigma, and the held ones with the reason."""
        sigma = np.sqrt(np.maximum(np.diag(self.covariance), 0.0)) \
            if self.covariance is not None else [None] * len(self.free)
        where = {name: i for i, name in enumerate(self.model.names)}
        return {"corrected": self.model.to_dict(self.delta),
                "deviations": {n: {"value": float(self.delta[where[n]]),
                                   "sigma": None if s is None else float(s),
                                   "unit": "rad" if self.model.angular[where[n]]
                                   else self.model.units}
                               for n, s in zip(self.free, sigma)},
                "held": dict(self.held)}


class KinematicGraph(JointGraph):
    """The joint graph with each stop's pose tied to the kinematics at its readings."""

    def __init__(self, inp: MethodInput, refine: bool):
        super().__init__(inp, refine)
        problem = inp.problem
        if not problem.has_joints:
            raise CalibrationError(
                f"{problem.source}: the kinematic method needs the robot's model and every"
                " stop's joint readings (dataset.json \"robot\" and per stop \"joints\")")
        self.model = problem.robot
        self.joints = {i: problem.stops[i].joints for i in self.stops}
        found = self.model.identifiability(np.array([self.joints[i] for i in self.stops]))
        self.free = tuple(found.free)
        self.held = dict(found.held)
        if not self.free:
            raise CalibrationError(f"{problem.source}: the stops identify none of the robot's"
                                   " kinematic parameters; use the joint method")
        self.forward = self.model.forward_function(self.free)
        self.extra_keys = [KEYS.p]
        self.dims = self.dims | {KEYS.p: len(self.free)}
        scale = problem.board.scale
        self.prior_sigmas = self.model.sigmas(np.radians(PRIOR_ANGLE_DEG),
                                              PRIOR_LENGTH_SQUARES * scale)[
            self.model.index(self.free)]
        self.robot_frames = "hand_T_base" if problem.mount.B == ("hand", "base") \
            else "base_T_hand"

    def add_robot_factors(self, rest, priors: dict, noise, kernel, threshold) -> list:
        mount = self.inp.problem.mount
        for i, B in priors.items():
            model = gtsam.noiseModel.Gaussian.SqrtInformation(
                mount.robot_noise_whitening(B, noise.robot_rotation, noise.robot_translation),
                False)
            rest.add(make_kinematic_factor(robust(model, kernel, threshold), KEYS.b(i),
                                           KEYS.p, self.joints[i], self.forward,
                                           self.robot_frames))
        rest.add(make_kinematic_prior(KEYS.p, self.prior_sigmas))
        return [[(("rotation", i), slice(0, 3)), (("translation", i), slice(3, 6))]
                for i in priors] + [[]]

    def insert_extra(self, values: gtsam.Values) -> None:
        values.insert(KEYS.p, np.zeros(len(self.free)))

    def fit(self, values: gtsam.Values, cov) -> RobotFit:
        free = values.atVector(KEYS.p)
        return RobotFit(self.model, self.free, self.model.expand(free, self.free),
                        None if cov is None else cov.block(KEYS.p), self.held)


def solve_kinematic(inp: MethodInput) -> Solution:
    inp.require_corners("kinematic")
    if inp.options["robot_noise"] is not None and inp.options["robot_noise"][0] == 0:
        raise CalibrationError("the kinematic method ties each stop's pose to the kinematics"
                               " with the robot's noise: give a positive robot noise (or none"
                               " to estimate it)")
    t0 = time.perf_counter()
    c2 = solve_loops("c2", inp, covariance=False, record_history=False)
    solve = _JointSolve(inp, c2, inp.options["refine_intrinsics"], graph=KinematicGraph)
    solution = solve.run(t0)
    solution.robot = solve.joint.fit(solution.values, solve.final_covariance)
    solution.stages = {"c2": c2.solve_s, "kinematic": solution.solve_s - c2.solve_s}
    return solution


METHODS = [Method("kinematic", "the joint method with the robot's kinematics in the graph:"
                  " each stop's pose tied to the model's forward kinematics at its joint"
                  " readings, the identifiable kinematic parameters solved with X, Z and the"
                  " intrinsics (needs dataset.json \"robot\" and per-stop \"joints\")",
                  "reprojection", "ours", solve_kinematic, needs_corners=True,
                  needs_joints=True, options=JOINT.options)]

__all__ = ["METHODS", "KinematicGraph", "RobotFit", "solve_kinematic"]

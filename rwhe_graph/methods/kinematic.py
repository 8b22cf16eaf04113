"""The kinematic method: the joint method with the robot's kinematics in the graph.

Where a dataset gives the robot's model (a DH table or a URDF file) and each stop's joint
readings, a stop's pose B_i is tied not to what the controller reported but to the
model's forward kinematics at the readings, under deviations ``delta`` of its kinematic
parameters (zero offsets, link lengths and twists: :mod:`rwhe_graph.model.kinematics`)
that the graph estimates with X, the Z_d and the intrinsics.  The per-stop robot noise
(estimated as in the joint method) is then what the kinematics leave: encoder noise,
compliance.  Every deviation is a variable: those the stops identify with a loose prior,
the others (:func:`~rwhe_graph.model.kinematics.identifiable`: base- or tool-like ones,
which X or Z takes up) with an uncalibrated arm's tolerance as prior, so that X's and Z's
covariance carries what those leave undetermined.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import gtsam
import numpy as np

from factors.kinematics import make_kinematic_prior, make_shared_kinematic_factors

from ..errors import CalibrationError
from ..graph.builders import robust
from ..graph.keys import KEYS
from ..model.kinematics import MM_PER, KinematicModel
from .base import Method, MethodInput, Solution
from .joint import JOINT, _JointSolve
from .joint_graph import JointGraph
from .loops import solve_loops

#: The prior on each deviation the stops identify: loose against an arm's errors (0.02-0.1
#: deg, 0.2-1 mm), firm against directions the stops barely see.
PRIOR_ANGLE_DEG = 1.0
PRIOR_LENGTH_MM = 10.0
#: The prior on each deviation they do not (a base- or tool-like one, which X or Z takes
#: up): an uncalibrated arm's tolerance.  These stay variables, so that X's and Z's
#: covariance carries what the arm's unknown base and tool offsets leave undetermined.
HELD_ANGLE_DEG = 0.1
HELD_LENGTH_MM = 1.0


@dataclass(frozen=True)
class RobotFit:
    """The robot's kinematics as calibrated.

    Attributes
    ----------
    model : the nominal model
    delta : (P,) every deviation from it (rad; model units), in ``model.names`` order
    covariance : (P, P) of ``delta``
    unidentified : {name: why the stops cannot tell it} - those rest on their tolerance
        prior (:data:`HELD_ANGLE_DEG`, :data:`HELD_LENGTH_MM`), and X or Z takes them up
    """

    model: KinematicModel
    delta: np.ndarray
    covariance: np.ndarray | None = field(default=None, repr=False)
    unidentified: dict = field(default_factory=dict)

    def hand_T_base(self, joints: np.ndarray) -> np.ndarray:
        """(4, 4) the corrected kinematics' hand pose at ``joints``."""
        return self.model.hand_T_base(joints, self.delta)

    def to_dict(self) -> dict:
        """result.json's ``robot``: the corrected model in the form it was given, and
        every deviation with its sigma, unit and whether the stops identify it."""
        sigma = np.sqrt(np.maximum(np.diag(self.covariance), 0.0)) \
            if self.covariance is not None else [None] * len(self.delta)
        return {"corrected": self.model.to_dict(self.delta),
                "deviations": {
                    n: {"value": float(v), "sigma": None if s is None else float(s),
                        "unit": "rad" if angular else self.model.units,
                        "identified": n not in self.unidentified}
                    for n, v, s, angular in zip(self.model.names, self.delta, sigma,
                                                self.model.angular)},
                "unidentified": dict(self.unidentified),
                "prior": {"identified": [PRIOR_ANGLE_DEG, PRIOR_LENGTH_MM],
                          "unidentified": [HELD_ANGLE_DEG, HELD_LENGTH_MM],
                          "meaning": "1-sigma of each deviation's prior: deg, mm"}}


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
        n_all = self.model.n_parameters

        def forwards(Q, delta):
            return self.model.forwards(Q, delta)

        self.forwards = forwards
        self.extra_keys = [KEYS.p]
        self.dims = self.dims | {KEYS.p: n_all}
        mm = MM_PER[self.model.units]  # model lengths are in the dataset's unit
        identified = np.isin(np.arange(n_all), self.model.index(self.free))
        self.prior_sigmas = np.where(
            identified, self.model.sigmas(np.radians(PRIOR_ANGLE_DEG), PRIOR_LENGTH_MM / mm),
            self.model.sigmas(np.radians(HELD_ANGLE_DEG), HELD_LENGTH_MM / mm))
        self.robot_frames = "hand_T_base" if problem.mount.B == ("hand", "base") \
            else "base_T_hand"

    def add_robot_factors(self, rest, priors: dict, noise, kernel, threshold) -> list:
        mount = self.inp.problem.mount
        noises = [robust(gtsam.noiseModel.Gaussian.SqrtInformation(
            mount.robot_noise_whitening(B, noise.robot_rotation, noise.robot_translation),
            False), kernel, threshold) for B in priors.values()]
        if priors:
            # One vectorised pass over the stops' kinematics per delta, shared by them all.
            for factor in make_shared_kinematic_factors(
                    noises, [KEYS.b(i) for i in priors], KEYS.p,
                    np.array([self.joints[i] for i in priors]), self.forwards,
                    self.robot_frames):
                rest.add(factor)
        rest.add(make_kinematic_prior(KEYS.p, self.prior_sigmas))
        return [[(("rotation", i), slice(0, 3)), (("translation", i), slice(3, 6))]
                for i in priors] + [[]]

    def insert_extra(self, values: gtsam.Values) -> None:
        values.insert(KEYS.p, np.zeros(self.model.n_parameters))

    def fit(self, values: gtsam.Values, cov) -> RobotFit:
        return RobotFit(self.model, np.asarray(values.atVector(KEYS.p)),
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

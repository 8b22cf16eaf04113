"""What a method is: a registry entry (name, help, family, options) and a solve function.

A method's ``solve(MethodInput) -> Solution`` builds its graph with
:mod:`rwhe_graph.graph`, runs a solver from :mod:`rwhe_graph.estimation.lm` and, when
asked, :mod:`rwhe_graph.estimation.covariance`.  It sees the problem after detection, the
loops, a start, and its own options.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import gtsam
import numpy as np

from ..errors import CalibrationError
from ..estimation.estimates import Covariance, NoiseLevels, Outliers
from ..graph.builders import ImageCorners, Loop, camera_weights
from ..graph.measurements import corner_images
from ..model.problem import Problem

#: Options every method takes: calibrate()'s own keywords (the method's are in its entry).
COMMON_OPTIONS = ("start", "weights", "distortion", "record_history", "covariance", "checks",
                  "jobs", "progress")


@dataclass(frozen=True)
class Option:
    """A method's own parameter: ``calibrate(..., name=value)`` and ``--name`` on the CLI.

    ``nargs``/``metavar`` shape the CLI flag; ``check(value) -> value``, when given,
    validates and converts (raising CalibrationError with a message that says what to
    give).
    """

    name: str
    default: Any
    help: str
    nargs: int | None = None
    metavar: tuple[str, ...] | str | None = None
    type: Callable = float
    check: Callable[[Any], Any] | None = None

    @property
    def flag(self) -> str:
        return "--" + self.name.replace("_", "-")

    def checked(self, value):
        return value if self.check is None else self.check(value)


@dataclass(frozen=True)
class Method:
    """One calibration method.

    Attributes
    ----------
    name : CLI / result name, e.g. ``"c2"``
    help : one line for ``--help`` and the README
    family : "loop" | "separable" | "reprojection" | "comparison"
    origin : "paper" (Tabb & Ahmad Yousef), "comparison" (their seven comparison
        methods) or "ours"
    solve : MethodInput -> Solution
    needs_corners : True when it needs detected corners and intrinsics, not just poses
    needs_joints : True when it needs the robot's model and joint readings
    uses_start : True when it iterates from the closed-form (or identity) start
    options : its own parameters
    reference : where it comes from (paper equations)
    holds_intrinsics : it takes the intrinsics as exact, so that calibrateCamera's own
        uncertainty must be carried into its covariance afterwards (:mod:`..uncertainty`)
    resolve : MethodInput -> Solution from ``inp.start`` (its own answer) with other
        intrinsics, without the board poses (the carry then skips PnP); None: ``solve``
        on board poses solved again
    intrinsics_sensitivity : (MethodInput, Solution) -> per camera the (6 (1 + D), 9)
        derivative of the answer (right tangents of X, Z_1..Z_D) by that camera's Cal3DS2
        vector, from the method's own normal equations: the carry then solves nothing
        again; None: the carry moves the intrinsics and solves again
    board_pose_sensitivity : (MethodInput, Solution) -> per loop (``inp.loops`` order) the
        (6 (1 + D), 6) derivative of the answer by its board pose A_i (left tangent): the
        carry then moves the board poses with the intrinsics to first order
        (:class:`~rwhe_graph.methods.uncertainty.PnPResponse`) and solves nothing again
    """

    name: str
    help: str
    family: str
    origin: str
    solve: Callable[[MethodInput], Solution]
    needs_corners: bool = False
    needs_joints: bool = False
    uses_start: bool = True
    options: tuple[Option, ...] = ()
    reference: str = ""
    holds_intrinsics: bool = False
    resolve: Callable[[MethodInput], Solution] | None = None
    intrinsics_sensitivity: Callable[[MethodInput, Solution], list[np.ndarray]] | None = None
    board_pose_sensitivity: Callable[[MethodInput, Solution], list[np.ndarray]] | None = None

    def checked_options(self, options: dict) -> dict:
        """Its own options, defaults filled in and each checked; unknown ones refused."""
        known = {o.name: o for o in self.options}
        unknown = sorted(set(options) - set(known))
        if unknown:
            def named(name: str) -> str:  # the keyword, and the command line's flag
                return f"{name} (--{name.replace('_', '-')})"

            own = ", ".join(named(n) for n in sorted(known)) or "none of its own"
            raise CalibrationError(
                f"method {self.name} has no option {', '.join(named(n) for n in unknown)};"
                f" its own are {own}, beside calibrate()'s {', '.join(COMMON_OPTIONS)}")
        return {name: o.checked(options.get(name, o.default)) for name, o in known.items()}


@dataclass(frozen=True)
class MethodInput:
    """What a method solves from.

    Attributes
    ----------
    problem : Problem after detection (poses, and corners where there were images)
    loops : the paper's (A_i, B_i) per camera and stop
    start : (X, [Z_d]) initial values, or None for methods that need none
    weights : apply the per-camera weights w_d = min_s / |S_d| (paper Eq. 23)
    options : the method's own options, checked
    record_history : keep the optimiser's path (for the viewer)
    covariance : compute covariances
    """

    problem: Problem
    loops: list[Loop]
    start: tuple[np.ndarray, list[np.ndarray]] | None
    weights: bool = True
    options: dict = field(default_factory=dict)
    record_history: bool = False
    covariance: bool = True

    @property
    def n_cameras(self) -> int:
        return len(self.problem.cameras)

    @cached_property
    def images(self) -> list[ImageCorners]:
        return corner_images(self.problem)

    def loop_weights(self) -> list[float]:
        return camera_weights([sum(lp.camera == d for lp in self.loops)
                               for d in range(self.n_cameras)], self.weights)

    def image_weights(self) -> list[float]:
        return camera_weights([sum(im.camera == d for im in self.images)
                               for d in range(self.n_cameras)], self.weights)

    def require_corners(self, method: str) -> None:
        if not self.images or any(c.K is None for c in self.problem.cameras):
            raise CalibrationError(
                f"{self.problem.source}: {method} needs detected corners and intrinsics for"
                " every camera; this dataset has board poses only (use c1, c2, geodesic or a"
                " separable method)")


@dataclass
class Solution:
    """A method's answer in the paper's symbols, and what it took.

    Attributes
    ----------
    X : (4, 4) array - the paper's X (frames: ``problem.mount.X``)
    Zs : list of (4, 4) arrays - the paper's Z_d per camera (frames: ``problem.mount.Z``)
    stages : {stage name: seconds} - graph building plus solving, per stage
    iterations, initial_error, final_error : the last stage's optimiser figures
    covariance : Covariance of X and each Z_d, or None
    history : [(iteration, X, [Z_d], error)] of the last stage, when recorded
    calibrations : refined gtsam calibrations per camera (rp2), or None
    noise : the noise levels the solution was weighted with (joint)
    outliers : the stops and images that did not fit, with the evidence (joint)
    """

    X: np.ndarray
    Zs: list[np.ndarray]
    stages: dict[str, float] = field(default_factory=dict)
    iterations: int = 0
    initial_error: float = float("nan")
    final_error: float = float("nan")
    covariance: Covariance | None = None
    history: list = field(default_factory=list)
    calibrations: list | None = None
    values: gtsam.Values | None = None
    noise: NoiseLevels | None = None
    outliers: Outliers | None = None
    #: {stop: B_i} the method estimated (joint: the robot poses are variables)
    robot_poses: dict | None = None
    #: what the method itself found worth telling the user
    warnings: list = field(default_factory=list)
    #: the robot's kinematics as calibrated (the kinematic method's RobotFit), or None
    robot: object | None = None

    @property
    def solve_s(self) -> float:
        return sum(self.stages.values())

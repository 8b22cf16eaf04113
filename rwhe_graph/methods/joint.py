"""The joint method: every stop's robot pose is a variable, tied to what the robot said.

Graph (:mod:`.joint_graph`): X, every Z_d, one Pose3 B_i per stop (and, refined, each
camera's Cal3DS2); a prior per stop between B_i and the robot's measurement with the
robot's noise (hand frame), and one reprojection factor per image through
Z_d B_i X^-1.  It is the maximum-likelihood estimate when both the corners and the robot
are noisy; with the robot noise set to zero it is rp1 (rp2 with refined intrinsics).

Stages: noise levels by variance components (:mod:`.joint_noise`); a few rounds with a
Cauchy kernel (default) on every robot prior, the intrinsics held where they start (a
false detection refined into them can collapse a focal length; where the test after
this stage fails in bulk, it runs again with them free); then Baarda's tests
(:mod:`.joint_outliers`) flag what does not fit: a flagged stop loses its prior (its
images stay: with a free pose they still inform the cameras), a flagged image its
factor, and the plain graph is solved again until the flags stop changing.

Intrinsics are refined with the rest by default (held at calibrateCamera's, their own
error bounds Z from below and the sigmas cover little: benchmarks/README.md);
``refine_intrinsics=False`` holds them and carries calibrateCamera's uncertainty into
the covariance.  Covariance: the marginal of X and each Z_d at the optimum with the
estimated noise.
"""

from __future__ import annotations

import time

import numpy as np

from ..errors import CalibrationError, UnobservableError
from ..estimation.estimates import Covariance, NoiseLevels, Outliers
from ..estimation.information import redundancy
from ..estimation.lm import levenberg_marquardt, lm_params
from ..estimation.starts import starting_point
from ..graph.keys import KEYS
from ..graph.measurements import loops_of, require_stops
from ..model.problem import Problem
from .base import Method, MethodInput, Option, Solution
from .joint_graph import Flags, JointGraph, with_intrinsics_uncertainty
from .joint_noise import VCE_MAX_ROUNDS, VCE_TOLERANCE, settled, state_of, update_noise
from .joint_outliers import flag_outliers
from .loops import history_recorder, solve_loops
from .reprojection import solve_reprojection

#: Rounds of the robust stage, and of the test / solve-again loop after it.
ROBUST_ROUNDS = 4
RETEST_ROUNDS = 3
#: The robust stage's LM stops at this relative decrease (the plain stage's: 1e-12): its
#: values only start the plain stage and feed the outlier test, and under the kernel's
#: reweighting LM converges linearly (benchmarks/README.md: what it costs in accuracy).
ROBUST_TOLERANCE = 1e-6


def solve_joint(inp: MethodInput) -> Solution:
    opts = inp.options
    problem = inp.problem
    inp.require_corners("joint")
    require_stops(problem, corners=True)
    refine = opts["refine_intrinsics"]
    t0 = time.perf_counter()
    c2 = solve_loops("c2", inp, covariance=False, record_history=False)
    if opts["robot_noise"] is not None and opts["robot_noise"][0] == 0:
        # No robot noise: the B_i are exact and this is rp1 (rp2 with refined intrinsics).
        sol = solve_reprojection(inp, (c2.X, c2.Zs), refine, inp.record_history,
                                 inp.covariance)
        sol.stages = {"c2": c2.solve_s, "joint": sol.solve_s}
        return sol
    try:
        return _JointSolve(inp, c2, refine).run(t0)
    except UnobservableError as exc:
        # Too few stops to tell the robot's noise from the calibration: take the robot's
        # poses as exact, and say so.
        fallback = "rp2" if refine else "rp1"
        sol = solve_reprojection(inp, (c2.X, c2.Zs), refine, inp.record_history,
                                 inp.covariance)
        sol.stages = {"c2": c2.solve_s, fallback: sol.solve_s}
        sol.warnings = [f"joint: with {len(problem.stops)} stops the data cannot tell the"
                        f" robot's noise from the calibration ({exc}); solved as {fallback},"
                        " taking the robot's poses as exact: add stops (10 or more) for the"
                        " joint estimate"]
        return sol


def solve_batch(problem: Problem, **options) -> Solution:
    """The joint method on a problem after detection, from the closed-form start, with the
    camera weights off and no covariance: the start of the online calibrator and the
    state the suggestions rank from (``options``: the joint method's own)."""
    loops = loops_of(problem)
    start = starting_point(loops, len(problem.cameras), "closed-form")
    return solve_joint(MethodInput(problem, loops, start, False,
                                   JOINT.checked_options(options), covariance=False))


class _JointSolve:
    """One joint solve: the values, noise levels and iterations its stages carry on."""

    def __init__(self, inp: MethodInput, c2: Solution, refine: bool, graph=JointGraph):
        opts = inp.options
        self.inp, self.c2, self.refine = inp, c2, refine
        self.joint = joint = graph(inp, refine)
        scale = inp.problem.board.scale
        if opts["robot_noise"] is not None:
            rot_deg, trans = opts["robot_noise"]
            noise = NoiseLevels((0.5,) * joint.n, np.radians(rot_deg), trans,
                                robot_estimated=False)
        else:
            noise = NoiseLevels((0.5,) * joint.n, np.radians(0.05) / np.sqrt(3), 0.02 * scale)
        if opts["pixel_noise"] is not None:
            noise = noise.replace(pixel=tuple(pixel_noise_per_camera(opts["pixel_noise"],
                                                                     joint.n)),
                                  pixel_estimated=False)
        self.noise = noise
        self.floors = (1e-6, 1e-6 * scale)
        self.kernel, self.threshold = opts["robust"], opts["robust_threshold"]
        self.values = joint.values(c2.X, c2.Zs, joint.chain_starts(c2.X, c2.Zs))
        self.history: list = []
        self.iterations = 0

    def solve(self, flags: Flags, robust_stage: bool, rounds: int, hold: bool = False):
        """LM with variance components until the levels (or X and Z) settle; ``hold``:
        with the intrinsics held where they are."""
        joint, previous = self.joint, None
        for _ in range(rounds):
            built = joint.build(self.noise, self.kernel if robust_stage else None,
                                self.threshold, flags, refine=False if hold else None)
            self.history.clear()
            # A variable per stop: the Python loop, with the images' passes vectorised and
            # the step solved over the stops, keeps it linear in the stops.
            params = lm_params()
            if robust_stage:
                params.setRelativeErrorTol(ROBUST_TOLERANCE)
            # Held, the calibration values stay in ``values`` (no factor moves them).
            report = levenberg_marquardt(built.graph, self.values, params,
                                         on_iteration=history_recorder(self.history, joint.n)
                                         if self.inp.record_history else None,
                                         python_loop=True, **built.solver)
            self.values = report.values
            self.iterations += report.iterations
            rows, cov = joint.system(built.linearise, self.values,
                                     refine=False if hold else None)
            self.noise, change = update_noise(self.noise, redundancy(rows, cov, built.groups),
                                              self.floors, robust=robust_stage)
            state = state_of(joint.pose_keys, self.values, cov)
            if change < VCE_TOLERANCE or (previous is not None and settled(previous, state)):
                return
            previous = state

    def robust_stage(self) -> Flags:
        """The robust rounds, with the intrinsics held where they start, and their test.

        Held, because the kernel is on the robot priors: a board seen flipped, refined
        into K, collapsed a focal length (benchmarks/README.md).  Where the test fails in
        bulk (K's own misfit read as the stops'), the stage runs again with K free.
        """
        start, held = (self.values, self.noise), self.refine
        self.solve(Flags(), True, ROBUST_ROUNDS, hold=held)
        flags = flag_outliers(self.joint, self.noise, self.values, Flags(),
                              refine=False if held else None).flags
        if held and flags.warning:
            self.values, self.noise = start
            self.solve(Flags(), True, ROBUST_ROUNDS)
            flags = flag_outliers(self.joint, self.noise, self.values, Flags()).flags
        return flags

    def run(self, t0: float) -> Solution:
        inp, joint, drop = self.inp, self.joint, self.inp.options["drop_outliers"]
        flags = self.robust_stage() if self.kernel != "none" else Flags()
        for _ in range(RETEST_ROUNDS):
            used = flags if drop else Flags()
            self.solve(used, False, VCE_MAX_ROUNDS)
            tested = flag_outliers(joint, self.noise, self.values, used)
            settled_flags = tested.flags.same(flags) or not drop
            flags = tested.flags
            if settled_flags:
                break
        used = flags if drop else Flags()
        final = joint.build(self.noise, flags=used)
        # The last test took the covariance of this graph at these values, unless the
        # flags it found differ from those it tested without.
        cov = tested.covariance if settled_flags else joint.system(final.linearise,
                                                                   self.values)[1]
        self.final_covariance = cov
        elapsed = time.perf_counter() - t0
        values = self.values
        return Solution(values.atPose3(KEYS.x).matrix(),
                        [values.atPose3(KEYS.z(d)).matrix() for d in range(joint.n)],
                        stages={"c2": self.c2.solve_s, "joint": elapsed - self.c2.solve_s},
                        iterations=self.iterations, final_error=final.graph.error(values),
                        covariance=self.covariance(cov, used) if inp.covariance else None,
                        history=list(self.history), values=values,
                        calibrations=[values.atCal3DS2(k) for k in joint.k_keys]
                        if self.refine else None,
                        noise=self.noise, outliers=self.outliers(flags, drop),
                        robot_poses={i: values.atPose3(KEYS.b(i)).matrix()
                                     for i in joint.stops})

    def covariance(self, cov, used: Flags) -> Covariance:
        joint = self.joint
        blocks = [cov.block(k) for k in joint.pose_keys]
        keys = joint.global_keys()
        full = cov.global_[np.ix_(*[np.concatenate([np.arange(cov.column[k][0],
                                                              sum(cov.column[k]))
                                                    for k in keys])] * 2)]
        carried = not self.refine and any(c.intrinsics_from == "calibrateCamera"
                                          for c in self.inp.problem.cameras)
        if carried:
            full, keys = with_intrinsics_uncertainty(joint, self.noise, self.values, used), \
                joint.pose_keys
            blocks = [full[6 * k:6 * k + 6, 6 * k:6 * k + 6] for k in range(len(blocks))]
        names = KEYS.names(joint.n)
        return Covariance.of(blocks, 1.0,
                             "information inverse, pixel and robot noise estimated (VCE)",
                             "calibrateCamera's uncertainty carried in" if carried else "") \
            .replace(full=full, full_names=tuple(names[k] for k in keys),
                     full_dims=tuple(joint.dims[k] for k in keys))

    def outliers(self, flags: Flags, drop: bool) -> Outliers:
        names = self.inp.problem.camera_names
        return Outliers(tuple(sorted(flags.stops)),
                        tuple(sorted((i, names[d]) for i, d in flags.images)),
                        bool(drop), tuple(flags.evidence), flags.warning,
                        tests=tuple(flags.tests))


def _robot_noise(value):
    if value is None:
        return None
    rot, trans = (float(v) for v in value)
    if not (np.isfinite(rot) and np.isfinite(trans) and rot >= 0 and trans >= 0) \
            or (rot == 0) != (trans == 0):
        raise CalibrationError(
            "robot noise must be two numbers, rotation (deg per axis) and translation (dataset"
            f" units per axis), both zero (exact robot) or both positive; got {list(value)}")
    return rot, trans


def _pixel_noise(value):
    """One number of pixels for every camera, or (Python API) a sequence of one per camera."""
    if value is None:
        return None
    values = [float(v) for v in np.ravel(np.asarray(value, dtype=float))]
    for v in values:
        if not (np.isfinite(v) and 0 < v < 1e4):
            raise CalibrationError(f"pixel noise must be a positive number of pixels, got {v}")
    if not values:
        raise CalibrationError("pixel noise: give a number of pixels (or one per camera)")
    return values[0] if np.ndim(value) == 0 else tuple(values)


def pixel_noise_per_camera(value, n_cameras: int) -> list[float]:
    """The ``pixel_noise`` option as one level per camera (a number serves every camera)."""
    if isinstance(value, tuple):
        if len(value) != n_cameras:
            raise CalibrationError(f"pixel noise: {len(value)} levels for {n_cameras} cameras;"
                                   " give one number or one per camera")
        return list(value)
    return [value] * n_cameras


def _kernel(value):
    if value not in ("huber", "cauchy", "none"):
        raise CalibrationError(f"robust kernel must be huber, cauchy or none, got {value!r}")
    return value


def _threshold(value):
    value = float(value)
    if not (np.isfinite(value) and value > 0):
        raise CalibrationError(f"robust threshold must be a positive number of sigmas, got"
                               f" {value}")
    return value


def _optional_bool(value):
    if value is None or isinstance(value, bool):
        return value
    raise CalibrationError(f"expected true or false, got {value!r}")


JOINT = Method("joint", "every stop's robot pose a variable with the robot's noise (estimated"
           " from the data), every corner reprojected through Z B_i X^-1; robust, flags"
           " outliers", "reprojection", "ours", solve_joint, needs_corners=True,
           options=(Option("robot_noise", None, "joint: the robot's pose noise, rotation (deg"
                           " per axis) and translation (dataset units per axis), hand frame;"
                           " 0 0 makes it rp1; estimated from the data when not given",
                           nargs=2, metavar=("ROT_DEG", "TRANS"), check=_robot_noise),
                    Option("pixel_noise", None, "joint: the corners' noise, px per coordinate"
                           " (every camera); estimated from the data when not given",
                           check=_pixel_noise),
                    Option("refine_intrinsics", True, "joint: refine each camera's"
                           " intrinsics with the rest (default); --no-refine-intrinsics holds"
                           " them, carrying calibrateCamera's own uncertainty into the sigmas",
                           type=bool, check=_optional_bool),
                    Option("robust", "cauchy", "joint: robust kernel on the robot priors"
                           " (huber, cauchy, none)", type=str, check=_kernel),
                    Option("robust_threshold", 3.0, "joint: the kernel's threshold, in"
                           " sigmas", check=_threshold),
                    Option("drop_outliers", True, "joint: solve again without the flagged"
                           " stops' priors and images", type=bool,
                           check=_optional_bool)))

METHODS = [JOINT]

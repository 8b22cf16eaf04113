"""One calibration run: dataset -> problem -> (detection) -> method -> Result.

The graph works in the paper's symbols ``A_i X = Z_d B_i``;
:mod:`rwhe_graph.model.frames` says which frames they are for the problem's mount, so
every method serves both mounts.
"""

from __future__ import annotations

import dataclasses
import os
import time

import numpy as np

from .diagnostics import systematic
from .diagnostics.conventions import preflight
from .diagnostics.heldout import FOLDS, fold_spread, folds_of
from .diagnostics.metrics import evaluate
from .diagnostics.mounts import settle_mount
from .diagnostics.observability import check_motions, weak_directions
from .diagnostics.outliers import screen
from .diagnostics.systematic import Structure
from .errors import CalibrationError
from .estimation.covariance import larger
from .estimation.estimates import Covariance, NoiseLevels, Outliers
from .estimation.starts import STARTS, ClosedForm, starting_point
from .graph.measurements import loops_of, require_stops
from .io.readers import load_dataset
from .methods import COMMON_OPTIONS, METHODS, MethodInput, method_options
from .methods.uncertainty import add_intrinsics_uncertainty
from .model.problem import Camera, Problem
from .result import OptimizerReport, Result, Timing
from .selection import CANDIDATES, Selection, select
from .vision.detect import DISTORTION_MODELS, DetectionReport, detect, needs_detection

#: The default on datasets with images (or corners) and on pose-only ones: joint is the
#: most accurate with noisy robot poses and its sigmas cover the truth (issue 9's study);
#: with poses alone c2-separable had the lowest median error of X and Z at every robot
#: noise level (rp-style methods need corners).
DEFAULT_WITH_IMAGES = "joint"
DEFAULT_POSE_ONLY = "c2-separable"


#: With the robot's model and its joint readings the graph calibrates the kinematics too.
DEFAULT_WITH_JOINTS = "kinematic"


def default_method(problem: Problem) -> str:
    """``kinematic`` with images or corners and joint readings, ``joint`` with images or
    corners alone, else ``c2-separable``."""
    seen = any(o.image is not None or o.corners is not None
               for s in problem.stops for o in s.observations.values())
    if not seen:
        return DEFAULT_POSE_ONLY
    return DEFAULT_WITH_JOINTS if problem.has_joints else DEFAULT_WITH_IMAGES


def calibrate(dataset: Problem | str | os.PathLike, method: str | None = None, *,
              start: str = "closed-form", weights: bool = True, distortion: str = "k1k2p1p2",
              record_history: bool = False, covariance: bool = True, checks: bool = True,
              jobs: int | None = None, progress=None, select: bool = True,
              folds: int = FOLDS, **options) -> Result:
    """Calibrate: detect the target where there are images, then solve with ``method``.

    Parameters
    ----------
    dataset : a Problem, or the folder of a dataset (any layout :func:`load_dataset` reads)
    method : a name from :data:`rwhe_graph.METHODS` (``rwhe calibrate --help`` lists them);
        None (``auto``): on data with images or corners, the candidate that predicts
        held-out stops best (:mod:`rwhe_graph.selection`: joint unless another predicts
        clearly better), ``c2-separable`` on poses alone
    start : "closed-form" (Shah's, as OpenCV's, default) or "identity" (the paper's)
    weights : per-camera weights w_d = min_s / |S_d| (paper Eq. 23)
    distortion : lens model for calibrateCamera, "k1k2p1p2" (= Cal3DS2) or "k1k2p1p2k3"
    record_history : keep the optimiser's path (for the rerun viewer)
    covariance : compute covariances of X and every Z_d
    checks : run the convention checks first (:func:`.conventions.preflight`): refuse
        inverted poses, unit mix-ups, a mirrored board...; warn on likely ones
    jobs : processes for detection (None: every core); progress : callable(done, total)
    select, folds : with ``method=None``, choose by held-out stops in ``folds`` folds
        (``select=False``: the joint method without the choice)
    **options : the method's own options (e.g. ``geodesic_sigmas=(rot_deg, trans)``)

    Returns
    -------
    Result - named frames, metrics, covariance and timing; raises CalibrationError on
    bad input or degenerate data.
    """
    if method is not None and method not in METHODS:
        raise CalibrationError(f"unknown method {method!r}; use one of {', '.join(METHODS)}")
    if distortion not in DISTORTION_MODELS:
        raise CalibrationError(f"unknown distortion model {distortion!r};"
                               f" use one of {sorted(DISTORTION_MODELS)}")
    if method is not None:
        own = method_options(method, options)
    t_start = time.perf_counter()
    clock = StageClock()
    problem = dataset if isinstance(dataset, Problem) else load_dataset(dataset)
    clock.lap("load")
    auto = method is None
    if auto:
        method = default_method(problem)
        own = method_options(method, options)
    report = None
    if needs_detection(problem):
        problem, report = detect(problem, distortion=distortion, jobs=jobs, progress=progress)
    clock.lap("detection")
    warnings = []
    if checks:  # a mount the dataset does not say, tested before anything depends on it
        problem, warnings = settle_mount(problem)
    warnings += check_motions(problem)
    loops = loops_of(problem)
    # One closed form serves the checks' loop test and the start.
    closed = ClosedForm.of(loops, len(problem.cameras))
    if checks:
        warnings += preflight(problem, closed)
    require_stops(problem)
    clock.lap("checks")
    selection = None
    if auto and select and method in (DEFAULT_WITH_IMAGES, DEFAULT_WITH_JOINTS) \
            and not options:
        selection = _select(problem, report, method, weights, distortion, folds)
        if selection is not None:
            method = selection.method
            own = method_options(method, {})
    clock.lap("selection")
    entry = METHODS[method]
    if entry.uses_start:
        start_values = starting_point(loops, len(problem.cameras), start, closed)
    else:
        start, start_values = None, None
    inp = MethodInput(problem, loops, start_values, weights, own, record_history, covariance)
    clock.lap("start")
    solution = entry.solve(inp)
    clock.lap("solve")
    cov, lost = (None, []) if solution.covariance is None else \
        _intrinsics_in_covariance(entry, inp, solution)
    clock.lap("intrinsics_uncertainty")
    structure = systematic.structure_of(problem, solution.X, solution.Zs, solution.robot)
    found = structure.systematic or (selection is not None and selection.switched)
    widen = found and cov is not None and selection is not None
    if widen:
        cov = _widened(cov, selection.scores[method].fits, solution)
    warning = systematic.warning(structure, selection.reason if selection is not None
                                 and selection.switched else None, problem.units, widen)
    if warning is None and not problem.has_joints:
        warning = systematic.caveat(solution.noise, problem.board.scale, problem.units)
    clock.lap("systematic")
    if solution.calibrations is not None:
        problem = problem.replace(cameras=[
            Camera(c.name, c.image_size, cal.K(),
                   np.r_[cal.k(), c.dist[4:] if c.dist is not None else []], "refined")
            for c, cal in zip(problem.cameras, solution.calibrations)])
    return assemble(method, problem, solution.X, solution.Zs, solution.robot_poses,
                    covariance=cov, outliers=solution.outliers, noise=solution.noise,
                    selection=selection,
                    warnings=warnings + solution.warnings + lost + ([warning] if warning
                                                                    else []),
                    structure=structure, robot=solution.robot, start=start, detection=report,
                    optimizer=OptimizerReport(solution.iterations, solution.initial_error,
                                              solution.final_error, solution.history),
                    clock=clock, timing=lambda total, stages: Timing(
                        detection=report.detection_s if report else 0.0,
                        intrinsics=report.intrinsics_s if report else 0.0,
                        solve=solution.solve_s, total=total,
                        solve_stages=dict(solution.stages), stages=stages),
                    t_start=t_start)


def _select(problem: Problem, report: DetectionReport | None, default: str, weights: bool,
            distortion: str, folds: int) -> Selection | None:
    """The default's choice by held-out stops; None where the stops are too few to hold
    any out (the joint method then stands)."""
    extra = {c.name: c.internal_views for c in report.cameras} if report else None
    try:
        folds_of(len(problem.stops), folds)
    except CalibrationError:
        return None
    candidates = ((default,) if default not in CANDIDATES else ()) + CANDIDATES
    return select(problem, default, candidates, weights=weights, extra_views=extra,
                  distortion=distortion, folds=folds)


def _widened(cov: Covariance, fits, solution) -> Covariance:
    """The covariance of X and the Z_d, direction by direction no smaller than the spread
    of the held-out folds' answers (delete-a-fold jackknife): what cross-validation shows
    of an error that varies with the stops, which a random-per-stop model misses."""
    if len(fits) < 2:
        return cov
    spread = fold_spread(fits, solution.X, solution.Zs)
    names = list(cov.blocks)
    blocks = {n: larger(b, spread[6 * k:6 * k + 6, 6 * k:6 * k + 6])
              for k, (n, b) in enumerate(cov.blocks.items())}
    poses = cov.joint(names)
    return cov.replace(blocks=blocks, full=None if poses is None else larger(poses, spread),
                       full_names=tuple(names) if poses is not None else (),
                       full_dims=(6,) * len(names) if poses is not None else (),
                       basis=cov.basis + "; widened to the held-out folds' spread"
                                         " (delete-a-fold jackknife): the robot's error is"
                                         " systematic")


def _intrinsics_in_covariance(entry, inp: MethodInput, solution) -> tuple[Covariance, list]:
    """The solution's covariance with how the intrinsics enter it said, and
    calibrateCamera's own uncertainty carried in where the method held them."""
    cov, lost = solution.covariance, []
    estimated = any(c.intrinsics_from == "calibrateCamera" for c in inp.problem.cameras)
    if cov.intrinsics:
        return cov, lost
    if solution.calibrations is not None:
        return cov.replace(intrinsics="refined with the rest"), lost
    if all(c.K is None for c in inp.problem.cameras):
        return cov.replace(intrinsics="not used (the board poses are given)"), lost
    if not estimated:
        return cov.replace(intrinsics="taken as exact (given by the dataset)"), lost
    if entry.holds_intrinsics:
        carried, lost = add_intrinsics_uncertainty(entry, inp, solution)
        return carried.replace(intrinsics="held exact (could not be carried)" if lost else
                               "calibrateCamera's uncertainty carried in"), lost
    return cov.replace(intrinsics="held exact"), lost


def assemble(method: str, problem: Problem, X, Zs, robot_poses, *,
             covariance: Covariance | None, outliers: Outliers | None,
             noise: NoiseLevels | None, warnings: list[str], start: str | None,
             detection: DetectionReport | None, optimizer: OptimizerReport, clock,
             timing, t_start: float, selection: Selection | None = None,
             structure: Structure | None = None, robot=None) -> Result:
    """The one place a Result is made: the answer's metrics, its outliers (screened where
    the method tested none), the warnings its covariance gives, and the timing
    (``timing(total seconds, stages) -> Timing``, called last).  ``robot_poses``: {stop:
    B_i} the method estimated (joint, kinematic), or None."""
    # With calibrated kinematics the robot's poses are its model's at the readings.
    measured = problem if robot is None else problem.replace(stops=[
        dataclasses.replace(s, hand_T_base=robot.hand_T_base(s.joints)) for s in problem.stops])
    metrics, triangulated = evaluate(measured, X, Zs, robot_poses)
    clock.lap("metrics")
    outliers = outliers if outliers is not None else screen(problem, metrics)
    clock.lap("outliers")
    warnings = list(warnings)
    if outliers.warning:
        warnings.append(outliers.warning)
    if covariance is not None:
        warnings += weak_directions(covariance.blocks, problem.board.scale, problem.units)
    clock.lap("covariance")
    # The Result's own construction is timed up to here only; it builds nothing costly.
    return Result(method=method, problem=problem, X=X, Z=list(Zs), metrics=metrics,
                  covariance=covariance, timing=timing(time.perf_counter() - t_start,
                                                       clock.stages),
                  optimizer=optimizer, detection=detection, start=start,
                  triangulated=triangulated, warnings=warnings, noise=noise,
                  outliers=outliers, selection=selection, systematic=structure, robot=robot,
                  estimated_robot_poses=None if robot_poses is None else
                  {int(i): np.asarray(B, dtype=float) for i, B in robot_poses.items()})


class StageClock:
    """Wall seconds of each of calibrate()'s stages, in the order they ran."""

    def __init__(self):
        self.stages: dict[str, float] = {}
        self._last = time.perf_counter()

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.stages[name] = now - self._last
        self._last = now


__all__ = ["COMMON_OPTIONS", "STARTS", "StageClock", "assemble", "calibrate", "method_options"]

"""One calibration run: dataset -> problem -> (detection) -> method -> Result.

The graph works in the paper's symbols ``A_i X = Z_d B_i``; :mod:`.frames` says
which frames they are for the problem's mount, so every method serves both mounts.
"""

from __future__ import annotations

import os
import time

from .diagnostics.conventions import preflight
from .vision.detect import DISTORTION_MODELS, detect, needs_detection
from .errors import CalibrationError
from .estimation.starts import STARTS, remembered_closed_forms, starting_point
from .graph.measurements import loops_of, require_stops
from .methods import METHODS, MethodInput
from .diagnostics.metrics import evaluate
from .diagnostics.observability import check_motions, weak_directions
from .diagnostics.outliers import screen
from .model.problem import Camera, Problem
from .io.readers import load_dataset
from .result import Covariance, OptimizerReport, Result, Timing
from .methods.uncertainty import add_intrinsics_uncertainty

import numpy as np

#: Options every method takes (the method's own are in its registry entry).
COMMON_OPTIONS = ("start", "weights", "distortion", "record_history", "covariance", "checks",
                  "jobs", "progress")


def method_options(method: str, options: dict) -> dict:
    """The method's own options, defaults filled in and each checked; unknown ones refused."""
    entry = METHODS[method]
    known = {o.name: o for o in entry.options}
    unknown = sorted(set(options) - set(known))
    if unknown:
        allowed = sorted(known) + list(COMMON_OPTIONS)
        raise CalibrationError(f"method {method} has no option {', '.join(unknown)}; it takes"
                               f" {', '.join(allowed)}")
    return {name: o.checked(options.get(name, o.default)) for name, o in known.items()}


#: The default on datasets with images (or corners) and on pose-only ones: joint is the
#: most accurate with noisy robot poses and its sigmas cover the truth (issue 9's study);
#: with poses alone c2-separable had the lowest median error of X and Z at every robot
#: noise level (rp-style methods need corners).
DEFAULT_WITH_IMAGES = "joint"
DEFAULT_POSE_ONLY = "c2-separable"


def default_method(problem: Problem) -> str:
    """``joint`` when some camera has images or corners, else ``c2-separable``."""
    seen = any(o.image is not None or o.corners is not None
               for s in problem.stops for o in s.observations.values())
    return DEFAULT_WITH_IMAGES if seen else DEFAULT_POSE_ONLY


def calibrate(dataset: Problem | str | os.PathLike, method: str | None = None, *,
              start: str = "closed-form", weights: bool = True, distortion: str = "k1k2p1p2",
              record_history: bool = False, covariance: bool = True, checks: bool = True,
              jobs: int | None = None, progress=None, **options) -> Result:
    """Calibrate: detect the target where there are images, then solve with ``method``.

    Parameters
    ----------
    dataset : a Problem, or the folder of a dataset (any layout :func:`load_dataset` reads)
    method : a name from :data:`rwhe_graph.METHODS` (``rwhe calibrate --help`` lists them);
        None: ``joint`` on data with images or corners, ``c2-separable`` on poses alone
    start : "closed-form" (Shah's, as OpenCV's, default) or "identity" (the paper's)
    weights : per-camera weights w_d = min_s / |S_d| (paper Eq. 23)
    distortion : lens model for calibrateCamera, "k1k2p1p2" (= Cal3DS2) or "k1k2p1p2k3"
    record_history : keep the optimiser's path (for the rerun viewer)
    covariance : compute covariances of X and every Z_d
    checks : run the convention checks first (:func:`.conventions.preflight`): refuse
        inverted poses, unit mix-ups, a mirrored board...; warn on likely ones
    jobs : processes for detection (None: every core); progress : callable(done, total)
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
    clock = _StageClock()
    problem = dataset if isinstance(dataset, Problem) else load_dataset(dataset)
    clock.lap("load")
    if method is None:
        method = default_method(problem)
        own = method_options(method, options)
    entry = METHODS[method]
    report = None
    if needs_detection(problem):
        problem, report = detect(problem, distortion=distortion, jobs=jobs, progress=progress)
    clock.lap("detection")
    with remembered_closed_forms():  # the preflight's closed form is the start's
        warnings = check_motions(problem)
        if checks:
            warnings += preflight(problem)
        require_stops(problem)
        clock.lap("checks")
        loops = loops_of(problem)
        if entry.uses_start:
            start_values = starting_point(loops, len(problem.cameras), start)
        else:
            start, start_values = None, None
    inp = MethodInput(problem, loops, start_values, weights, own, record_history, covariance)
    clock.lap("start")
    solution = entry.solve(inp)
    clock.lap("solve")
    estimated = any(c.intrinsics_from == "calibrateCamera" for c in problem.cameras)
    if solution.covariance is not None:
        cov_doc = solution.covariance
        if solution.calibrations is not None:
            cov_doc.setdefault("intrinsics", "refined with the rest")
        elif not estimated:
            cov_doc.setdefault("intrinsics", "taken as exact (given by the dataset)")
        elif entry.holds_intrinsics:
            cov_doc["blocks"], lost = add_intrinsics_uncertainty(entry, inp, solution)
            cov_doc["intrinsics"] = ("held exact (could not be carried)" if lost else
                                     "calibrateCamera's uncertainty carried in")
            solution.warnings += lost
        else:
            cov_doc.setdefault("intrinsics", "held exact")
    clock.lap("intrinsics_uncertainty")
    if solution.calibrations is not None:
        problem = problem.replace(cameras=[
            Camera(c.name, c.image_size, cal.K(),
                   np.r_[cal.k(), c.dist[4:] if c.dist is not None else []], "refined")
            for c, cal in zip(problem.cameras, solution.calibrations)])
    metrics, triangulated = evaluate(problem, solution.X, solution.Zs, solution.robot_poses)
    clock.lap("metrics")
    warnings += solution.warnings
    outliers = solution.outliers if solution.outliers is not None else screen(problem, metrics)
    clock.lap("outliers")
    if outliers.get("warning"):
        warnings.append(outliers["warning"])
    cov = None
    if solution.covariance is not None:
        names = ["X"] + [f"Z{d}" for d in range(len(solution.Zs))]
        cov = Covariance(dict(zip(names, solution.covariance["blocks"])),
                         solution.covariance["variance_scale"],
                         solution.covariance.get("basis", ""),
                         solution.covariance.get("intrinsics", ""))
        warnings += weak_directions(cov.blocks, problem.board.scale, problem.units)
    clock.lap("covariance")
    # The Result's own construction is timed up to here only; it builds nothing costly.
    timing = Timing(detection=report.detection_s if report else 0.0,
                    intrinsics=report.intrinsics_s if report else 0.0,
                    solve=solution.solve_s, total=time.perf_counter() - t_start,
                    solve_stages=dict(solution.stages), stages=clock.stages)
    return Result(method, problem, solution.X, solution.Zs, metrics, cov, timing,
                  OptimizerReport(solution.iterations, solution.initial_error,
                                  solution.final_error, solution.history),
                  report, start, triangulated, warnings, solution.noise, outliers)


class _StageClock:
    """Wall seconds of each of calibrate()'s stages, in the order they ran."""

    def __init__(self):
        self.stages: dict[str, float] = {}
        self._last = time.perf_counter()

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.stages[name] = now - self._last
        self._last = now


__all__ = ["COMMON_OPTIONS", "STARTS", "calibrate", "method_options"]

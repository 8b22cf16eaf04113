"""Solvers: a built graph and its initial values in, optimised values out.

Batch Levenberg-Marquardt today (gtsam's, with its iteration hook recording the
path for the viewer); the builders in :mod:`.builders` do not care which solver runs.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import gtsam


@dataclass
class SolveReport:
    """What a solver did: the optimised values, iterations, errors (gtsam's 0.5 * sum of
    whitened squares) and wall time in seconds."""

    values: gtsam.Values
    iterations: int
    initial_error: float
    final_error: float
    seconds: float


def lm_params(max_iterations: int = 200) -> gtsam.LevenbergMarquardtParams:
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(max_iterations)
    params.setRelativeErrorTol(1e-12)
    params.setAbsoluteErrorTol(1e-14)
    return params


def levenberg_marquardt(graph: gtsam.NonlinearFactorGraph, initial: gtsam.Values,
                        params: gtsam.LevenbergMarquardtParams | None = None,
                        on_iteration=None) -> SolveReport:
    """gtsam's Levenberg-Marquardt on any graph.

    Parameters
    ----------
    graph, initial : the graph and its initial values
    params : LM parameters (default :func:`lm_params`: 200 iterations, relative
        error tolerance 1e-12); its ``iterationHook`` is set here
    on_iteration : optional ``(iteration, values, error)`` callback; it sees the start
        (iteration 0) and every iteration after it

    Returns
    -------
    SolveReport - values, iterations, initial and final error, seconds
    """
    params = params or lm_params()
    t0 = time.perf_counter()
    errors: list[float] = []
    optimizer = None

    def hook(iteration, error_before, error_after):
        if not errors:
            errors.append(error_before)
            if on_iteration:
                on_iteration(0, initial, error_before)
        errors.append(error_after)
        if on_iteration:
            on_iteration(iteration, optimizer.values(), error_after)

    params.iterationHook = hook
    optimizer = gtsam.LevenbergMarquardtOptimizer(graph, initial, params)
    values = optimizer.optimize()
    if not errors:  # converged before the first iteration
        errors.append(optimizer.error())
        if on_iteration:
            on_iteration(0, initial, errors[0])
    return SolveReport(values, optimizer.iterations(), errors[0], optimizer.error(),
                       time.perf_counter() - t0)

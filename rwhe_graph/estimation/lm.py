"""Solvers: a built graph and its initial values in, optimised values out.

Batch Levenberg-Marquardt today (gtsam's, with its iteration hook recording the
path for the viewer); the builders in :mod:`.builders` do not care which solver runs.

gtsam's optimizer hands each ``CustomFactor`` callback Values that Python has never
seen, and pybind11 copies them for every call: on a graph with a variable per stop (the
joint method) a pass over the factors costs O(N^2).  :func:`levenberg_marquardt` with
``python_loop`` runs the same algorithm (gtsam's LM: its damping, lambda schedule, model
fidelity and convergence tests) from Python over Values that Python owns, so that the
callbacks see them without a copy; the damped step is gtsam's elimination unless the
caller gives a ``system`` that solves it (the joint's, :mod:`.arrow`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import gtsam
import numpy as np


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
                        on_iteration=None, python_loop: bool = False,
                        error=None, system=None) -> SolveReport:
    """gtsam's Levenberg-Marquardt on any graph.

    Parameters
    ----------
    graph, initial : the graph and its initial values
    params : LM parameters (default :func:`lm_params`: 200 iterations, relative
        error tolerance 1e-12); its ``iterationHook`` is set here
    on_iteration : optional ``(iteration, values, error)`` callback; it sees the start
        (iteration 0) and every iteration after it
    python_loop : drive the iterations from Python (module docstring): for graphs with
        many variables and ``CustomFactor`` s; the same steps, in linear time
    error : with ``python_loop``, ``error(values)`` equal to ``graph.error(values)`` but
        cheaper (e.g. factors that share one vectorised pass,
        :func:`.builders.add_joint_reprojection_factors`), for the error-only evaluations
    system : with ``python_loop``, what linearises the graph and solves the damped step
        instead of gtsam's elimination: ``system.linearize(values)`` with ``error0`` and
        ``solve(lam) -> (delta, decrease of the linearised cost)``, e.g.
        :class:`.arrow.ArrowSystem` for the joint graph

    Returns
    -------
    SolveReport - values, iterations, initial and final error, seconds
    """
    params = params or lm_params()
    if python_loop:
        return _python_levenberg_marquardt(graph, initial, params, on_iteration,
                                           error or graph.error, system)
    if error is not None or system is not None:
        raise ValueError("error= and system= need python_loop=True (gtsam's optimizer"
                         " evaluates and solves its own)")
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


#: gtsam's LevenbergMarquardtParams defaults that its Python binding does not expose.
MIN_MODEL_FIDELITY = 1e-3


def _damped(linear: gtsam.GaussianFactorGraph, dims: list[tuple[int, int]],
            lam: float) -> gtsam.GaussianFactorGraph:
    """gtsam's damped system: a prior sqrt(lambda) I on every variable."""
    damped = gtsam.GaussianFactorGraph()
    damped.push_back(linear)
    sigma = 1.0 / np.sqrt(lam)
    models = {}
    for key, dim in dims:
        if dim not in models:
            models[dim] = (np.eye(dim), np.zeros(dim),
                           gtsam.noiseModel.Isotropic.Sigma(dim, sigma))
        A, b, model = models[dim]
        damped.push_back(gtsam.JacobianFactor(key, A, b, model))
    return damped


class _Eliminated:
    """The graph linearised by gtsam, the damped step by gtsam's elimination."""

    def __init__(self, graph, values, ordering, dims, zero):
        self.linear = graph.linearize(values)
        self.ordering, self.dims = ordering, dims
        self.error0 = self.linear.error(zero)

    def solve(self, lam):
        delta = _damped(self.linear, self.dims, lam).optimize(self.ordering)
        return delta, self.error0 - self.linear.error(delta)


def _python_levenberg_marquardt(graph, initial, params, on_iteration, error_of,
                                system=None) -> SolveReport:
    """gtsam's LevenbergMarquardtOptimizer (non-diagonal damping, fixed lambda factor)
    step for step, the loop in Python (see the module docstring for why)."""
    if params.getDiagonalDamping() or not params.getUseFixedLambdaFactor():
        raise ValueError("python_loop supports gtsam's default damping only")
    t0 = time.perf_counter()
    lm = _PythonLM(graph, initial, params, error_of, system)
    first_error = lm.error
    if on_iteration:
        on_iteration(0, lm.values, lm.error)
    if lm.error <= params.getErrorTol() or params.getMaxIterations() == 0:
        return SolveReport(lm.values, 0, lm.error, lm.error, time.perf_counter() - t0)
    while True:
        before = lm.error
        lm.iterate()
        if on_iteration:
            on_iteration(lm.iterations, lm.values, lm.error)
        if not (lm.iterations < params.getMaxIterations() and np.isfinite(before)) or \
                gtsam.checkConvergence(params, before, lm.error):
            break
    return SolveReport(lm.values, lm.iterations, first_error, lm.error,
                       time.perf_counter() - t0)


class _PythonLM:
    """The state of gtsam's LM (values, error, lambda) and its two steps, named as in
    gtsam's LevenbergMarquardtOptimizer: ``iterate`` linearises once and calls
    ``try_lambda`` until a step is taken or lambda runs out."""

    def __init__(self, graph, initial, params, error_of, system):
        self.params, self.error_of = params, error_of
        self.values = gtsam.Values(initial)
        if system is None:
            ordering = gtsam.Ordering.ColamdNonlinearFactorGraph(graph)
            zero = self.values.zeroVectors()
            dims = [(key, zero.at(key).size) for key in self.values.keys()]

            def linearize(at):
                return _Eliminated(graph, at, ordering, dims, zero)

            self.linearize = linearize
        else:
            self.linearize = system.linearize
        self.error = error_of(self.values)
        self.lam = params.getlambdaInitial()
        self.iterations = 0

    def iterate(self) -> None:
        linear = self.linearize(self.values)
        while not self.try_lambda(linear):
            pass

    def try_lambda(self, linear) -> bool:
        """One damped step at the current lambda: taken (lambda falls) if the model
        predicted the decrease well enough; True when this iteration is over (a step
        taken, a decrease too small to go on, or lambda at its bound)."""
        params = self.params
        success, stop = False, False
        try:
            delta, linear_change = linear.solve(self.lam)
            solved = True
        except (RuntimeError, np.linalg.LinAlgError):
            solved = False
        if solved and linear_change >= 0:
            new_values = self.values.retract(delta)
            new_error = self.error_of(new_values)
            change = self.error - new_error
            if linear_change > np.finfo(float).eps * linear.error0:
                success = change / linear_change > MIN_MODEL_FIDELITY
            if abs(change) < params.getRelativeErrorTol() * self.error:
                stop = True
        if success:
            self.values, self.error = new_values, new_error
            self.lam = max(params.getlambdaLowerBound(), self.lam / params.getlambdaFactor())
            self.iterations += 1
            return True
        if stop:
            return True
        self.lam *= params.getlambdaFactor()
        return self.lam >= params.getlambdaUpperBound()

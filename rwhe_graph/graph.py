"""gtsam graphs for the paper's methods, solved with Levenberg-Marquardt.

Variables: ``X`` (key ``x0``) and one ``Z_d`` per camera (keys ``z0, z1, ...``),
all ``gtsam.Pose3``.  The builders (``add_loop_factors``) take keys, so the
factors can live in a caller's larger graph.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import gtsam
import numpy as np

from factors.loop import make_loop_factor

from .errors import CalibrationError

LOOP_METHODS = ("c1", "c2", "geodesic")


def key_world_T_base() -> int:
    return gtsam.symbol("x", 0)


def key_camera_T_hand(camera: int) -> int:
    return gtsam.symbol("z", camera)


@dataclass
class Loop:
    """One loop measurement: camera index, ``camera_T_world`` (A) and ``hand_T_base`` (B)."""

    camera: int
    camera_T_world: np.ndarray
    hand_T_base: np.ndarray


@dataclass
class Solution:
    """Optimised X and Z_d, with what the optimiser did."""

    world_T_base: np.ndarray
    camera_T_hand: list[np.ndarray]
    iterations: int = 0
    initial_error: float = float("nan")
    final_error: float = float("nan")
    solve_s: float = 0.0
    covariance: dict | None = None
    # (iteration, world_T_base, [camera_T_hand], error) for replaying the LM path.
    history: list = field(default_factory=list)


def camera_weights(stops_per_camera: list[int], enabled: bool = True) -> list[float]:
    """Paper Eq. 23: ``w_d = min_s / |S_d|`` so that every camera counts equally."""
    if not enabled:
        return [1.0] * len(stops_per_camera)
    smallest = min(n for n in stops_per_camera if n > 0)
    return [smallest / n if n else 0.0 for n in stops_per_camera]


def loop_noise(kind: str, weight: float, rotation_sigma: float = 0.01,
               translation_sigma: float = 1.0) -> gtsam.noiseModel.Base:
    """Noise model of one loop factor; weight w scales the cost, i.e. sigma / sqrt(w)."""
    scale = 1.0 / np.sqrt(weight)
    if kind == "geodesic":
        return gtsam.noiseModel.Diagonal.Sigmas(
            np.r_[[rotation_sigma] * 3, [translation_sigma] * 3] * scale)
    # c1/c2: the paper's plain Frobenius cost, all 12 entries alike.
    return gtsam.noiseModel.Isotropic.Sigma(12, scale)


def add_loop_factors(graph: gtsam.NonlinearFactorGraph, kind: str, loops: list[Loop],
                     weights: list[float], key_x: int | None = None,
                     key_z=key_camera_T_hand, **sigmas) -> None:
    """Add one ``kind`` factor per loop to ``graph`` (c1, c2 or geodesic)."""
    key_x = key_world_T_base() if key_x is None else key_x
    noises = {d: loop_noise(kind, w, **sigmas) for d, w in enumerate(weights) if w > 0}
    for loop in loops:
        graph.add(make_loop_factor(kind, noises[loop.camera], key_x, key_z(loop.camera),
                                   loop.camera_T_world, loop.hand_T_base))


def lm_params(max_iterations: int = 200) -> gtsam.LevenbergMarquardtParams:
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(max_iterations)
    params.setRelativeErrorTol(1e-12)
    params.setAbsoluteErrorTol(1e-14)
    return params


def optimize(graph: gtsam.NonlinearFactorGraph, initial: gtsam.Values,
             params: gtsam.LevenbergMarquardtParams | None = None, record=None):
    """Run LM one iteration at a time so that ``record(iteration, values, error)`` sees the path.

    Returns (values, iterations, initial_error, final_error).
    """
    params = params or lm_params()
    optimizer = gtsam.LevenbergMarquardtOptimizer(graph, initial, params)
    error0 = graph.error(initial)
    if record:
        record(0, initial, error0)
    error = error0
    iterations = 0
    while iterations < params.getMaxIterations():
        optimizer.iterate()
        iterations += 1
        new_error = optimizer.error()
        if record:
            record(iterations, optimizer.values(), new_error)
        converged = gtsam.checkConvergence(params.getRelativeErrorTol(),
                                           params.getAbsoluteErrorTol(), params.getErrorTol(),
                                           error, new_error)
        error = new_error
        if converged or optimizer.lambda_() > params.getlambdaUpperBound():
            break
    return optimizer.values(), iterations, error0, error


def pose_covariances(graph, values, keys, residual_dim: int) -> dict:
    """Marginal 6x6 covariances ([rot rad, trans] tangent), scaled by the residual variance.

    A singular information matrix means the data leave a transform unobservable.
    """
    n_params = 6 * len(keys)
    dof = residual_dim - n_params
    variance = 2.0 * graph.error(values) / dof if dof > 0 else float("nan")
    try:
        marginals = gtsam.Marginals(graph, values)
        covs = [marginals.marginalCovariance(k) for k in keys]
    except RuntimeError as exc:
        raise CalibrationError(
            "the robot motions leave the calibration unobservable (singular information"
            f" matrix: {exc}); use stops with rotations about at least two different axes")
    return {"variance_scale": variance, "blocks": [np.asarray(c) * variance for c in covs]}


def solve_loops(kind: str, loops: list[Loop], n_cameras: int, world_T_base0: np.ndarray,
                camera_T_hand0: list[np.ndarray], weights: list[float] | None = None,
                record_history: bool = False, covariance: bool = True, **sigmas) -> Solution:
    """Simultaneous c1 / c2 / geodesic over one X and ``n_cameras`` Z (paper Eq. 6, 10, 22-23)."""
    if kind not in LOOP_METHODS:
        raise CalibrationError(f"unknown loop method {kind!r}; use one of {LOOP_METHODS}")
    counts = [sum(1 for lp in loops if lp.camera == d) for d in range(n_cameras)]
    for d, count in enumerate(counts):
        if count < 3:
            raise CalibrationError(
                f"camera {d} has {count} usable stops; at least 3 are needed")
    weights = camera_weights(counts) if weights is None else weights
    t0 = time.perf_counter()
    graph = gtsam.NonlinearFactorGraph()
    add_loop_factors(graph, kind, loops, weights, **sigmas)
    initial = gtsam.Values()
    initial.insert(key_world_T_base(), gtsam.Pose3(world_T_base0))
    for d in range(n_cameras):
        initial.insert(key_camera_T_hand(d), gtsam.Pose3(camera_T_hand0[d]))
    history = []

    def record(iteration, values, error):
        history.append((iteration, values.atPose3(key_world_T_base()).matrix(),
                        [values.atPose3(key_camera_T_hand(d)).matrix() for d in range(n_cameras)],
                        error))

    values, iterations, e0, e1 = optimize(graph, initial, record=record if record_history else None)
    solve_s = time.perf_counter() - t0
    keys = [key_world_T_base()] + [key_camera_T_hand(d) for d in range(n_cameras)]
    cov = None
    if covariance:
        per_factor = 6 if kind == "geodesic" else 12
        cov = pose_covariances(graph, values, keys, per_factor * len(loops))
    return Solution(world_T_base=values.atPose3(keys[0]).matrix(),
                    camera_T_hand=[values.atPose3(k).matrix() for k in keys[1:]],
                    iterations=iterations, initial_error=e0, final_error=e1, solve_s=solve_s,
                    covariance=cov, history=history)

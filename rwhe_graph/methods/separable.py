"""Separable c1 / c2 (paper Eq. 7-8, 11-12): rotations on a Rot3 graph, then the
translations, which are linear once the rotations are fixed, by least squares."""

from __future__ import annotations

import time

import gtsam
import numpy as np

from ..builders import add_loop_factors, add_rotation_factors, loop_noise_models, pose_values
from ..builders import rotation_values
from ..covariance import pose_covariances
from ..geometry import make_pose
from ..keys import KEYS
from ..solvers import levenberg_marquardt
from ..translations import solve_translations
from .base import Method, MethodInput, Solution
from .loops import history_recorder


def _rotation_pose(values, key) -> np.ndarray:
    return make_pose(values.atRot3(key).matrix(), np.zeros(3))


def solve_separable(kind: str, inp: MethodInput) -> Solution:
    n = inp.n_cameras
    X0, Zs0 = inp.start
    weights = inp.loop_weights()
    t0 = time.perf_counter()
    graph = gtsam.NonlinearFactorGraph()
    add_rotation_factors(graph, kind, inp.loops, weights, per_camera=True)
    history: list = []
    report = levenberg_marquardt(
        graph, rotation_values(X0, Zs0),
        on_iteration=history_recorder(history, n, _rotation_pose) if inp.record_history else None)
    world_R_base = report.values.atRot3(KEYS.x).matrix()
    camera_R_hands = [report.values.atRot3(KEYS.z(d)).matrix() for d in range(n)]
    X, Zs = solve_translations(kind, inp.loops, n, world_R_base, camera_R_hands, weights)
    elapsed = time.perf_counter() - t0
    cov = None
    if inp.covariance:
        # The covariance of the simultaneous c1/c2 cost at the separable solution.
        loop_graph = gtsam.NonlinearFactorGraph()
        add_loop_factors(loop_graph, kind, inp.loops, loop_noise_models(kind, weights),
                         per_camera=True)
        cov = pose_covariances(loop_graph, pose_values(X, Zs),
                               [KEYS.x] + [KEYS.z(d) for d in range(n)], 12 * len(inp.loops))
    return Solution(X, Zs, stages={f"{kind}-separable": elapsed}, iterations=report.iterations,
                    initial_error=report.initial_error, final_error=report.final_error,
                    covariance=cov, history=history)


METHODS = [
    Method("c1-separable", "rotations by sum ||R_A R_X - R_Z R_B||_F^2 (Rot3 graph), then the"
           " translations by linear least squares", "separable", "paper",
           lambda inp: solve_separable("c1", inp), reference="Eq. 7-8"),
    Method("c2-separable", "rotations by sum ||R_A - R_Z R_B R_X^T||_F^2 (Rot3 graph), then"
           " the translations by linear least squares", "separable", "paper",
           lambda inp: solve_separable("c2", inp), reference="Eq. 11-12"),
]

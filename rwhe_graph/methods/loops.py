"""The simultaneous loop methods: c1, c2 (paper Eq. 5-6, 9-10, 22-23) and geodesic (ours)."""

from __future__ import annotations

import time

import gtsam
import numpy as np

from factors.loop_batch import STACKED, by_board_poses

from ..errors import CalibrationError
from ..estimation.covariance import LOOP_ROWS, pose_covariances
from ..estimation.estimates import Covariance
from ..estimation.lm import levenberg_marquardt
from ..graph.builders import GEODESIC_SIGMAS, add_loop_factors, loop_noise_models, pose_values
from ..graph.keys import KEYS
from ..model.limits import ROTATION_SIGMA_DEG, TRANSLATION_SIGMA
from .base import Method, MethodInput, Option, Solution


def history_recorder(history: list, n_cameras: int, pose=lambda values, key: values.atPose3(key)
                     .matrix()):
    """An ``on_iteration`` that appends (iteration, X, [Z_d], error) to ``history``."""
    def record(iteration, values, error):
        history.append((iteration, pose(values, KEYS.x),
                        [pose(values, KEYS.z(d)) for d in range(n_cameras)], error))
    return record


def solve_loops(kind: str, inp: MethodInput, start=None, covariance: bool | None = None,
                record_history: bool | None = None, **sigmas) -> Solution:
    """One X and one Z_d per camera from every loop's ``kind`` factor."""
    n = inp.n_cameras
    X0, Zs0 = start or inp.start
    t0 = time.perf_counter()
    graph = gtsam.NonlinearFactorGraph()
    add_loop_factors(graph, kind, inp.loops, loop_noise_models(kind, inp.loop_weights(),
                                                               **sigmas), per_camera=True)
    history: list = []
    record = inp.record_history if record_history is None else record_history
    report = levenberg_marquardt(graph, pose_values(X0, Zs0),
                                 on_iteration=history_recorder(history, n) if record else None)
    elapsed = time.perf_counter() - t0
    keys = [KEYS.x] + [KEYS.z(d) for d in range(n)]
    values = report.values
    want_cov = inp.covariance if covariance is None else covariance
    per_factor = 6 if kind == "geodesic" else 12
    cov = Covariance.from_document(pose_covariances(
        graph, values, keys, per_factor * len(inp.loops), groups=LOOP_ROWS[kind]),
        KEYS.names(n)) if want_cov else None
    return Solution(values.atPose3(KEYS.x).matrix(),
                    [values.atPose3(KEYS.z(d)).matrix() for d in range(n)],
                    stages={kind: elapsed}, iterations=report.iterations,
                    initial_error=report.initial_error, final_error=report.final_error,
                    covariance=cov, history=history, values=values)


def board_pose_sensitivity(kind: str):
    """The loop methods' derivative of (X, Z_1..Z_D) by each loop's A_i (left tangent) at
    the answer: the optimum keeps J_t^T W r = 0 as A_i moves, so dt = -(J_t^T W J_t)^-1
    J_t^T W (dr/dA_i) dA_i (Gauss-Newton, as the re-solves are to first order), with
    dr/dA_i the top 3x4 of G_k A_i X (c1) or G_k A_i (c2), and -dLog(r_i) Ad((Z B_i)^-1)
    for geodesic's r_i = Log((A_i X)^-1 Z B_i)."""
    residuals = STACKED[kind]
    rows = 6 if kind == "geodesic" else 12

    def sensitivity(inp: MethodInput, solution: Solution) -> list[np.ndarray]:
        n = inp.n_cameras
        dim = 6 * (1 + n)
        models = loop_noise_models(kind, inp.loop_weights(), **_loop_sigmas(kind, inp))
        information = np.zeros((dim, dim))
        cross = [None] * len(inp.loops)
        for d, model in models.items():
            index = [k for k, lp in enumerate(inp.loops) if lp.camera == d]
            if not index:
                continue
            As = np.array([inp.loops[k].A for k in index])
            Bs = np.array([inp.loops[k].B for k in index])
            residual, d_x, d_z = residuals(solution.X, solution.Zs[d], As, Bs, jacobians=True)
            weight = np.tile(1.0 / model.sigmas() ** 2, len(index))[:, None]
            J = np.zeros((len(d_x), dim))
            J[:, :6], J[:, 6 + 6 * d:12 + 6 * d] = d_x, d_z
            information += J.T @ (weight * J)
            d_a = by_board_poses(kind, solution.X, solution.Zs[d], As, Bs, residual)
            per_loop = np.einsum("mrp,mrk->mpk", (weight * J).reshape(len(index), rows, dim),
                                 d_a)
            for k, c in zip(index, per_loop):
                cross[k] = c
        have = [k for k, c in enumerate(cross) if c is not None]
        if have:  # one solve for every loop's columns
            solved = -np.linalg.solve(information, np.hstack([cross[k] for k in have]))
            for k, part in zip(have, np.split(solved, len(have), axis=1)):
                cross[k] = part
        return cross

    return sensitivity


def _loop_sigmas(kind: str, inp: MethodInput) -> dict:
    """The loop noise models' sigmas a method solves with (geodesic's are options)."""
    if kind != "geodesic" or "geodesic_sigmas" not in inp.options:
        return {}  # loop_noise's own defaults
    rot_deg, trans = inp.options["geodesic_sigmas"]
    return {"rotation_sigma": np.radians(rot_deg), "translation_sigma": trans}


def _geodesic_sigmas(value):
    (lo_r, hi_r), (lo_t, hi_t) = ROTATION_SIGMA_DEG, TRANSLATION_SIGMA
    try:
        rot_deg, trans = (float(v) for v in value)
    except (TypeError, ValueError):
        rot_deg = trans = float("nan")
    if not (lo_r <= rot_deg <= hi_r and lo_t <= trans <= hi_t):
        raise CalibrationError(f"geodesic sigmas must be two positive numbers, rotation in"
                               f" [{lo_r:g}, {hi_r:g}] deg and translation in [{lo_t:g},"
                               f" {hi_t:g}] dataset units, got {value!r}")
    return rot_deg, trans


def _geodesic(inp: MethodInput) -> Solution:
    return solve_loops("geodesic", inp, **_loop_sigmas("geodesic", inp))


METHODS = [
    Method("c1", "sum ||A_i X - Z B_i||_F^2 over all loops, simultaneous", "loop", "paper",
           lambda inp: solve_loops("c1", inp), reference="Eq. 5-6, 22", holds_intrinsics=True,
           board_pose_sensitivity=board_pose_sensitivity("c1")),
    Method("c2", "sum ||A_i - Z B_i X^-1||_F^2 over all loops, simultaneous", "loop", "paper",
           lambda inp: solve_loops("c2", inp), reference="Eq. 9-10", holds_intrinsics=True,
           board_pose_sensitivity=board_pose_sensitivity("c2")),
    Method("geodesic", "sum ||Log((A_i X)^-1 Z B_i)||^2 with rotation / translation sigmas:"
           " the unit-consistent loop error", "loop", "ours", _geodesic,
           options=(Option("geodesic_sigmas", (float(np.degrees(GEODESIC_SIGMAS[0])),
                                               GEODESIC_SIGMAS[1]),
                           "geodesic: expected loop error per stop, rotation (deg) and"
                           " translation (dataset units)", nargs=2,
                           metavar=("ROT_DEG", "TRANS"), check=_geodesic_sigmas),),
           holds_intrinsics=True, board_pose_sensitivity=board_pose_sensitivity("geodesic")),
]

"""The reprojection methods: rp1 (paper Eq. 16, intrinsics fixed) and rp2 (Eq. 17, each
camera's Cal3DS2 refined).  rp1 starts from c2 and rp2 from rp1, as the paper does."""

from __future__ import annotations

import time

import gtsam
import numpy as np

from factors.reprojection import intrinsics_vector
from factors.reprojection_stack import ImageStack, stack_normal_equations

from ..estimation.covariance import pose_covariances
from ..estimation.estimates import Covariance
from ..estimation.lm import levenberg_marquardt
from ..graph.builders import (
    add_intrinsics,
    add_reprojection_factors,
    add_skew_priors,
    calibration_of,
    pose_values,
    reprojection_row_stops,
)
from ..graph.keys import KEYS
from ..graph.measurements import require_stops
from .base import Method, MethodInput, Solution
from .loops import history_recorder, solve_loops

PIXEL_SIGMA = 1.0


def solve_reprojection(inp: MethodInput, start, refine_intrinsics: bool, record_history: bool,
                       covariance: bool) -> Solution:
    """X and every Z_d (and, refined, every camera's Cal3DS2) from all images' corners."""
    n = inp.n_cameras
    X0, Zs0 = start
    t0 = time.perf_counter()
    initial = pose_values(X0, Zs0)
    calibrations = [calibration_of(c.K, c.dist) for c in inp.problem.cameras]
    sigmas = [PIXEL_SIGMA / np.sqrt(w) if w > 0 else np.inf for w in inp.image_weights()]

    def build(reduced):
        graph = gtsam.NonlinearFactorGraph()
        add_reprojection_factors(graph, inp.images, calibrations, sigmas, refine_intrinsics,
                                 per_camera=True, reduced=reduced)
        return graph

    # The solve needs only each camera's normal equations (p + 1 rows, not two per corner);
    # the clustered covariance needs the rows.
    graph = build(reduced=True)
    extra = add_intrinsics(graph, initial, calibrations) if refine_intrinsics else []
    history: list = []
    report = levenberg_marquardt(graph, initial, on_iteration=history_recorder(history, n)
                                 if record_history else None)
    elapsed = time.perf_counter() - t0
    values = report.values
    # A stop's images share its robot pose error, which neither method models: cluster
    # by stop (the model-based sigma covers little then: benchmarks/README.md).
    cov = None
    if covariance:
        rows = build(reduced=False)
        if refine_intrinsics:
            add_skew_priors(rows, calibrations)
        cov = Covariance.from_document(pose_covariances(
            rows, values, [KEYS.x] + [KEYS.z(d) for d in range(n)],
            sum(2 * len(im.corners) for im in inp.images), len(extra),
            clusters=reprojection_row_stops(inp.images, per_camera=True)), KEYS.names(n))
    return Solution(values.atPose3(KEYS.x).matrix(),
                    [values.atPose3(KEYS.z(d)).matrix() for d in range(n)],
                    stages={"rp2" if refine_intrinsics else "rp1": elapsed},
                    iterations=report.iterations, initial_error=report.initial_error,
                    final_error=report.final_error, covariance=cov, history=history,
                    values=values,
                    calibrations=[values.atCal3DS2(k) for k in extra] if extra else None)


def intrinsics_sensitivity(inp: MethodInput, solution: Solution) -> list[np.ndarray]:
    """d(X, Z_1..Z_D right tangents) / d(camera d's Cal3DS2 vector) at rp1's optimum.

    The optimum keeps J_t^T e = 0 as the intrinsics k move, so dt = -(J_t^T J_t)^-1
    J_t^T J_k dk (Gauss-Newton's normal equations with K a variable, as rp2 builds them,
    at rp1's answer): first order, as the carry's re-solves are.
    """
    n = inp.n_cameras
    dim = 6 * (1 + n)
    information, cross = np.zeros((dim, dim)), [np.zeros((dim, 9)) for _ in range(n)]
    for d, w in enumerate(inp.image_weights()):
        mine = [im for im in inp.images if im.camera == d]
        if w <= 0 or not mine:
            continue
        cam = inp.problem.cameras[d]
        cal, k3 = calibration_of(cam.K, cam.dist)
        stack = ImageStack([im.points for im in mine], [im.corners for im in mine])
        robot = np.array([im.B for im in mine])[stack.order]
        normal, _, _, _ = stack_normal_equations(solution.X, solution.Zs[d],
                                                 intrinsics_vector(cal), robot, stack, k3,
                                                 intrinsics=True,
                                                 scale=np.sqrt(w) / PIXEL_SIGMA)
        index = np.r_[0:6, 6 + 6 * d:12 + 6 * d]
        information[np.ix_(index, index)] += normal[:12, :12]
        cross[d][index] = normal[:12, 12:]
    return np.split(-np.linalg.solve(information, np.hstack(cross)), n, axis=1)


def _chain(inp: MethodInput, refine: bool) -> Solution:
    inp.require_corners("rp2" if refine else "rp1")
    require_stops(inp.problem, corners=True)
    c2 = solve_loops("c2", inp, covariance=False, record_history=False)
    rp1 = solve_reprojection(inp, (c2.X, c2.Zs), False, inp.record_history and not refine,
                             inp.covariance and not refine)
    stages = {"c2": c2.solve_s, "rp1": rp1.solve_s}
    if not refine:
        rp1.stages = stages
        return rp1
    rp2 = solve_reprojection(inp, (rp1.X, rp1.Zs), True, inp.record_history, inp.covariance)
    rp2.stages = {**stages, "rp2": rp2.solve_s}
    return rp2


METHODS = [
    Method("rp1", "reprojection error of every corner through Z B_i X^-1, intrinsics fixed;"
           " starts from c2", "reprojection", "paper", lambda inp: _chain(inp, False),
           needs_corners=True, reference="Eq. 16", holds_intrinsics=True,
           resolve=lambda inp: solve_reprojection(inp, inp.start, False, False, False),
           intrinsics_sensitivity=intrinsics_sensitivity),
    Method("rp2", "as rp1, each camera's intrinsics refined (Cal3DS2); starts from rp1",
           "reprojection", "paper", lambda inp: _chain(inp, True), needs_corners=True,
           reference="Eq. 17"),
]

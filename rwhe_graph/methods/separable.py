"""Separable c1 / c2 (paper Eq. 7-8, 11-12): rotations on a Rot3 graph, then the
translations, which are linear once the rotations are fixed, by least squares."""

from __future__ import annotations

import time

import gtsam
import numpy as np

from ..errors import UnobservableError
from ..estimation.covariance import larger, left_out_scores
from ..estimation.estimates import Covariance
from ..estimation.lm import levenberg_marquardt
from ..estimation.translations import poses_of, solve_translations, translation_system
from ..graph.builders import add_rotation_factors, loop_row_stops, rotation_values
from ..graph.keys import KEYS
from ..model.geometry import make_pose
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
    cov = Covariance.from_document(separable_covariance(kind, inp, graph, report.values,
                                                        weights), KEYS.names(n)) \
        if inp.covariance else None
    return Solution(X, Zs, stages={f"{kind}-separable": elapsed}, iterations=report.iterations,
                    initial_error=report.initial_error, final_error=report.final_error,
                    covariance=cov, history=history)


def separable_covariance(kind: str, inp: MethodInput, graph, rotations, weights) -> dict:
    """The covariance of the separable estimator itself (not of the simultaneous cost).

    Stage 1 gives the rotations delta (Rot3 tangent) with s_R (J^T J)^-1, s_R from the
    rotation residuals; stage 2 the translation unknowns tau = argmin |A(delta) tau - b|
    with s_t (A^T A)^-1 given the rotations, plus G Sigma_delta G^T through the rotations
    (G = d tau / d delta by central differences).  Both map to the poses' tangents by
    the derivative of (delta, tau) -> (X, Z_d), also by central differences.
    """
    n = inp.n_cameras
    keys = [KEYS.x] + [KEYS.z(d) for d in range(n)]
    R0 = [rotations.atRot3(k).matrix() for k in keys]
    # Stage 1: the rotation graph at its optimum.
    ordering = gtsam.Ordering()
    for k in keys:
        ordering.push_back(k)
    linear = graph.linearize(rotations)
    J, b = linear.jacobian(ordering)
    H = J.T @ J
    p_r = 3 * len(keys)
    s_r = float(b @ b) / (len(b) - p_r)
    C_delta = s_r * _inverse(H, "rotations")

    def tau(delta):
        Rs = [R @ gtsam.Rot3.Expmap(delta[3 * k:3 * k + 3]).matrix() for k, R in enumerate(R0)]
        A, rhs = translation_system(kind, inp.loops, n, Rs[1:], weights)
        return np.linalg.lstsq(A, rhs, rcond=None)[0], A, rhs

    t0, A, rhs = tau(np.zeros(p_r))
    s_t = float(np.sum((A @ t0 - rhs) ** 2)) / (len(rhs) - len(t0))
    C_tau_given = s_t * _inverse(A.T @ A, "translations")
    eps = 1e-6
    G = np.column_stack([(tau(eps * e)[0] - tau(-eps * e)[0]) / (2 * eps) for e in np.eye(p_r)])
    C = np.block([[C_delta, C_delta @ G.T], [G @ C_delta, C_tau_given + G @ C_delta @ G.T]])
    # The same two stages with each stop's residuals as they are (a stop's loops share its
    # robot pose error; rotation entries are not independent): the per-stop sandwich.
    C_stops = _stop_sandwich(
        (J, b, np.concatenate(loop_row_stops(inp.loops, 9, per_camera=True)), H),
        (A, rhs - A @ t0, np.repeat([lp.stop for lp in inp.loops], 3), A.T @ A), G)

    def poses(theta):
        delta, t = theta[:p_r], theta[p_r:]
        Rs = [R @ gtsam.Rot3.Expmap(delta[3 * k:3 * k + 3]).matrix() for k, R in enumerate(R0)]
        X, Zs = poses_of(kind, Rs[0], Rs[1:], t)
        return [X] + Zs

    base = poses(np.r_[np.zeros(p_r), t0])

    def tangent(theta):
        return np.concatenate([gtsam.Pose3.Logmap(gtsam.Pose3(P0).inverse() * gtsam.Pose3(P))
                               for P0, P in zip(base, poses(theta))])

    theta0 = np.r_[np.zeros(p_r), t0]
    scale = np.r_[np.full(p_r, 1e-6), np.full(len(t0), 1e-6 * max(1.0, np.abs(t0).max()))]
    F = np.column_stack([(tangent(theta0 + h * e) - tangent(theta0 - h * e)) / (2 * h)
                         for h, e in zip(scale, np.eye(len(theta0)))])
    full, stops = F @ C @ F.T, F @ C_stops @ F.T
    blocks = [larger(full[k:k + 6, k:k + 6], stops[k:k + 6, k:k + 6])
              for k in range(0, 6 * len(keys), 6)]
    return {"variance_scale": s_t, "variance_components": {"rotation": s_r, "translation": s_t},
            "blocks": blocks, "full": larger(full, stops), "full_keys": keys,
            "full_dims": [6] * len(keys),
            "basis": "two stages, the rotation's error carried into the translation; the larger"
                     " of the model-based and the per-stop sandwich (CR3)"}


def _stop_sandwich(rotation, translation, G) -> np.ndarray:
    """Covariance of (delta, tau) from each stop's influence on both stages, jackknifed:
    stage k gives (J, residual b, row stops, J^T J); tau's error is its own stage's plus
    G times delta's."""
    labels = np.union1d(rotation[2], translation[2])
    influence = []
    for J, b, stops, H in (rotation, translation):
        # Per stop, J_c^T J_c and J_c^T b_c, then its score as if left out (CR3).
        index = np.searchsorted(labels, stops)
        M = np.zeros((len(labels), H.shape[0], H.shape[0]))
        v = np.zeros((len(labels), H.shape[0]))
        np.add.at(M, index, J[:, :, None] * J[:, None, :])
        np.add.at(v, index, J * b[:, None])
        influence.append(left_out_scores(H, M, v) @ np.linalg.pinv(H).T)
    influence = np.hstack([influence[0], influence[1] + influence[0] @ G.T])
    n = len(labels)
    return influence.T @ influence * (n - 1) / max(n, 1)


def _inverse(matrix, what):
    scale = 1.0 / np.sqrt(np.maximum(np.diag(matrix), 1e-300))
    scaled = matrix * np.outer(scale, scale)
    eigvals, eigvecs = np.linalg.eigh((scaled + scaled.T) / 2)
    if eigvals[0] <= 1e-12 * eigvals[-1]:
        raise UnobservableError(f"the stops leave the {what} unobservable (singular"
                                " information); use stops with rotations about at least two"
                                " different axes")
    return (eigvecs / eigvals) @ eigvecs.T * np.outer(scale, scale)


METHODS = [
    Method("c1-separable", "rotations by sum ||R_A R_X - R_Z R_B||_F^2 (Rot3 graph), then the"
           " translations by linear least squares", "separable", "paper",
           lambda inp: solve_separable("c1", inp), reference="Eq. 7-8", holds_intrinsics=True),
    Method("c2-separable", "rotations by sum ||R_A - R_Z R_B R_X^T||_F^2 (Rot3 graph), then"
           " the translations by linear least squares", "separable", "paper",
           lambda inp: solve_separable("c2", inp), reference="Eq. 11-12", holds_intrinsics=True),
]

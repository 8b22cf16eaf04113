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
from factors.reprojection import make_reprojection_factor
from factors.rotation import make_rotation_factor

from .errors import CalibrationError
from .geometry import make_pose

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
    values: gtsam.Values | None = None
    calibrations: list | None = None  # rp2: refined gtsam.Cal3DS2 per camera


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


def pose_covariances(graph, values, keys, residual_dim: int, extra_params: int = 0) -> dict:
    """Marginal 6x6 covariances ([rot rad, trans] tangent), scaled by the residual variance.

    Computed from the dense Gauss-Newton Hessian with an eigen-decomposition
    rather than gtsam.Marginals: mm translations next to radian rotations make the
    Hessian badly scaled, and Marginals' Cholesky then fails on problems that are
    well observable.  A (relatively) zero eigenvalue means the data leave a
    direction unobservable.
    """
    n_params = 6 * len(keys) + 9 * extra_params
    dof = residual_dim - n_params
    variance = 2.0 * graph.error(values) / dof if dof > 0 else float("nan")
    ordering = gtsam.Ordering()
    all_keys = list(keys) + [k for k in gtsam.KeyVector(values.keys()) if k not in keys]
    for k in all_keys:
        ordering.push_back(k)
    hessian, _ = graph.linearize(values).hessian(ordering)
    # Jacobi scaling: the eigenvalue test must not depend on units.
    scale = 1.0 / np.sqrt(np.maximum(np.diag(hessian), 1e-300))
    scaled = hessian * np.outer(scale, scale)
    eigvals, eigvecs = np.linalg.eigh(scaled)
    if eigvals[0] <= 1e-10 * eigvals[-1]:
        raise CalibrationError(
            "the robot motions leave the calibration unobservable (the information matrix is"
            f" singular, condition {eigvals[-1] / max(eigvals[0], 1e-300):.1e}); use stops with"
            " rotations about at least two different axes")
    covariance = (eigvecs / eigvals) @ eigvecs.T * np.outer(scale, scale)
    blocks = [covariance[6 * i:6 * i + 6, 6 * i:6 * i + 6] * variance for i in range(len(keys))]
    return {"variance_scale": variance, "blocks": blocks}


def _solve(graph, initial, n_cameras, residual_dim, record_history, covariance,
           extra_keys=()) -> Solution:
    """LM on a built graph with X and the Z_d as Pose3; fills a Solution."""
    keys = [key_world_T_base()] + [key_camera_T_hand(d) for d in range(n_cameras)]
    history = []

    def record(iteration, values, error):
        history.append((iteration, values.atPose3(keys[0]).matrix(),
                        [values.atPose3(k).matrix() for k in keys[1:]], error))

    t0 = time.perf_counter()
    values, iterations, e0, e1 = optimize(graph, initial, record=record if record_history else None)
    solve_s = time.perf_counter() - t0
    cov = pose_covariances(graph, values, keys, residual_dim, len(extra_keys)) if covariance else None
    solution = Solution(world_T_base=values.atPose3(keys[0]).matrix(),
                        camera_T_hand=[values.atPose3(k).matrix() for k in keys[1:]],
                        iterations=iterations, initial_error=e0, final_error=e1, solve_s=solve_s,
                        covariance=cov, history=history, values=values)
    return solution


def _initial_poses(world_T_base0, camera_T_hand0) -> gtsam.Values:
    initial = gtsam.Values()
    initial.insert(key_world_T_base(), gtsam.Pose3(world_T_base0))
    for d, z in enumerate(camera_T_hand0):
        initial.insert(key_camera_T_hand(d), gtsam.Pose3(z))
    return initial


def _check_counts(measurements, n_cameras, what="usable stops"):
    """Per-camera counts of ``measurements`` (anything with ``.camera``); at least 3 each."""
    counts = [sum(1 for m in measurements if m.camera == d) for d in range(n_cameras)]
    for d, count in enumerate(counts):
        if count < 3:
            raise CalibrationError(f"camera {d} has {count} {what}; at least 3 are needed")
    return counts


def solve_loops(kind: str, loops: list[Loop], n_cameras: int, world_T_base0: np.ndarray,
                camera_T_hand0: list[np.ndarray], weights: list[float] | None = None,
                record_history: bool = False, covariance: bool = True, **sigmas) -> Solution:
    """Simultaneous c1 / c2 / geodesic over one X and ``n_cameras`` Z (paper Eq. 6, 10, 22-23)."""
    if kind not in LOOP_METHODS:
        raise CalibrationError(f"unknown loop method {kind!r}; use one of {LOOP_METHODS}")
    counts = _check_counts(loops, n_cameras)
    weights = camera_weights(counts) if weights is None else weights
    t0 = time.perf_counter()
    graph = gtsam.NonlinearFactorGraph()
    add_loop_factors(graph, kind, loops, weights, **sigmas)
    build_s = time.perf_counter() - t0
    per_factor = 6 if kind == "geodesic" else 12
    solution = _solve(graph, _initial_poses(world_T_base0, camera_T_hand0), n_cameras,
                      per_factor * len(loops), record_history, covariance)
    solution.solve_s += build_s
    return solution


def solve_separable(kind: str, loops: list[Loop], n_cameras: int, world_T_base0: np.ndarray,
                    camera_T_hand0: list[np.ndarray], weights: list[float] | None = None,
                    record_history: bool = False, covariance: bool = True) -> Solution:
    """Separable c1 / c2 (paper Eq. 7-8, 11-12): rotations on a Rot3 graph, then the
    translations, which are linear once the rotations are fixed, by least squares."""
    counts = _check_counts(loops, n_cameras)
    weights = camera_weights(counts) if weights is None else weights
    t0 = time.perf_counter()
    graph = gtsam.NonlinearFactorGraph()
    noises = {d: gtsam.noiseModel.Isotropic.Sigma(9, 1.0 / np.sqrt(w))
              for d, w in enumerate(weights) if w > 0}
    for lp in loops:
        graph.add(make_rotation_factor(kind, noises[lp.camera], key_world_T_base(),
                                       key_camera_T_hand(lp.camera), lp.camera_T_world[:3, :3],
                                       lp.hand_T_base[:3, :3]))
    initial = gtsam.Values()
    initial.insert(key_world_T_base(), gtsam.Rot3(world_T_base0[:3, :3]))
    for d in range(n_cameras):
        initial.insert(key_camera_T_hand(d), gtsam.Rot3(camera_T_hand0[d][:3, :3]))
    history = []

    def record(iteration, values, error):
        history.append((iteration, _rot_pose(values.atRot3(key_world_T_base())),
                        [_rot_pose(values.atRot3(key_camera_T_hand(d)))
                         for d in range(n_cameras)], error))

    values, iterations, e0, e1 = optimize(graph, initial, record=record if record_history else None)
    world_R_base = values.atRot3(key_world_T_base()).matrix()
    camera_R_hands = [values.atRot3(key_camera_T_hand(d)).matrix() for d in range(n_cameras)]
    world_T_base, camera_T_hands = separable_translations(kind, loops, n_cameras, world_R_base,
                                                          camera_R_hands, weights)
    solve_s = time.perf_counter() - t0
    cov = None
    if covariance:
        # Report the covariance of the simultaneous c1/c2 cost at the separable solution.
        loop_graph = gtsam.NonlinearFactorGraph()
        add_loop_factors(loop_graph, kind, loops, weights)
        cov = pose_covariances(loop_graph, _initial_poses(world_T_base, camera_T_hands),
                               [key_world_T_base()] + [key_camera_T_hand(d) for d in range(n_cameras)],
                               12 * len(loops))
    return Solution(world_T_base, camera_T_hands, iterations, e0, e1, solve_s, cov, history)


def _rot_pose(rot: gtsam.Rot3) -> np.ndarray:
    return make_pose(rot.matrix(), np.zeros(3))


def separable_translations(kind, loops, n_cameras, world_R_base, camera_R_hands, weights):
    """Linear least squares for the translations given the rotations.

    c1 (Eq. 8):  R_A t_X + t_A - R_Z t_B - t_Z = 0, unknowns t_X, t_Z.
    c2 (Eq. 12): t_A - R_Z R_B t~_X - R_Z t_B - t_Z = 0, unknowns t~_X (of X^-1), t_Z.
    """
    n_unknowns = 3 + 3 * n_cameras
    rows, rhs = [], []
    for lp in loops:
        r_a, t_a = lp.camera_T_world[:3, :3], lp.camera_T_world[:3, 3]
        r_b, t_b = lp.hand_T_base[:3, :3], lp.hand_T_base[:3, 3]
        r_z = camera_R_hands[lp.camera]
        block = np.zeros((3, n_unknowns))
        zc = slice(3 + 3 * lp.camera, 6 + 3 * lp.camera)
        if kind == "c1":
            block[:, :3], block[:, zc] = r_a, -np.eye(3)
            target = r_z @ t_b - t_a
        else:
            block[:, :3], block[:, zc] = r_z @ r_b, np.eye(3)
            target = t_a - r_z @ t_b
        w = np.sqrt(weights[lp.camera])
        rows.append(w * block)
        rhs.append(w * target)
    A, b = np.vstack(rows), np.concatenate(rhs)
    if np.linalg.matrix_rank(A) < n_unknowns:
        raise CalibrationError("the stops leave the translations unobservable (rank-deficient"
                               " system); add stops with varied rotations")
    t = np.linalg.lstsq(A, b, rcond=None)[0]
    # c2: t[:3] belongs to X^-1 = [R_X^T, t~], so X = [R_X, -R_X t~].
    world_T_base = make_pose(world_R_base, t[:3] if kind == "c1" else -world_R_base @ t[:3])
    return world_T_base, [make_pose(camera_R_hands[d], t[3 + 3 * d: 6 + 3 * d])
                          for d in range(n_cameras)]


@dataclass
class ImageCorners:
    """One image for the reprojection methods: camera index, the paper's B_i, the (k, 2)
    corners (pixels) and the (k, 3) board points they are."""

    camera: int
    hand_T_base: np.ndarray
    corners: np.ndarray
    points: np.ndarray


def key_calibration(camera: int) -> int:
    return gtsam.symbol("k", camera)


def calibration_of(K: np.ndarray, dist: np.ndarray | None):
    """OpenCV K, dist -> gtsam Cal3DS2 (zero skew) and the fixed k3 left outside it."""
    raw = np.zeros(5) if dist is None else np.ravel(dist)
    if raw.size > 5 and np.any(raw[5:] != 0):
        raise CalibrationError("only the k1 k2 p1 p2 [k3] lens model is supported, got"
                               f" {raw.size} distortion coefficients")
    dist = np.r_[raw, np.zeros(5)][:5]
    cal = gtsam.Cal3DS2(K[0, 0], K[1, 1], K[0, 1], K[0, 2], K[1, 2], *dist[:4])
    return cal, float(dist[4])


def solve_reprojection(images: list[ImageCorners], n_cameras: int,
                       intrinsics: list[tuple[np.ndarray, np.ndarray]], world_T_base0,
                       camera_T_hand0, weights: list[float] | None = None,
                       refine_intrinsics: bool = False, pixel_sigma: float = 1.0,
                       record_history: bool = False, covariance: bool = True) -> Solution:
    """rp1 (paper Eq. 16; fixed intrinsics) or rp2 (Eq. 17; Cal3DS2 variables per camera)."""
    counts = _check_counts(images, n_cameras, "images with corners")
    weights = camera_weights(counts) if weights is None else weights
    t0 = time.perf_counter()
    graph = gtsam.NonlinearFactorGraph()
    initial = _initial_poses(world_T_base0, camera_T_hand0)
    calibrations = [calibration_of(K, dist) for K, dist in intrinsics]
    noises = {}  # by (camera, corners in view)
    for im in images:
        cal, k3 = calibrations[im.camera]
        kwargs = ({"key_calibration": key_calibration(im.camera)} if refine_intrinsics
                  else {"calibration": cal})
        size = (im.camera, len(im.corners))
        if size not in noises:
            noises[size] = gtsam.noiseModel.Isotropic.Sigma(
                2 * size[1], pixel_sigma / np.sqrt(weights[im.camera]))
        graph.add(make_reprojection_factor(noises[size], key_world_T_base(),
                                           key_camera_T_hand(im.camera), im.hand_T_base,
                                           im.points, im.corners, k3=k3, **kwargs))
    extra = []
    if refine_intrinsics:
        for d, (cal, _) in enumerate(calibrations):
            initial.insert(key_calibration(d), cal)
            # OpenCV's model has no skew: pin it so rp2 refines the same model.
            graph.add(gtsam.PriorFactorCal3DS2(key_calibration(d), cal,
                      gtsam.noiseModel.Diagonal.Precisions(np.r_[0.0, 0.0, 1e12, [0.0] * 6])))
            extra.append(key_calibration(d))
    build_s = time.perf_counter() - t0
    solution = _solve(graph, initial, n_cameras, sum(2 * len(im.corners) for im in images),
                      record_history, covariance,
                      extra_keys=extra)
    solution.solve_s += build_s
    if refine_intrinsics:
        solution.calibrations = [solution.values.atCal3DS2(k) for k in extra]
    return solution

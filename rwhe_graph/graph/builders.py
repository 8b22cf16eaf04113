"""Factor builders: add a dataset's (or one stop's) factors to any gtsam graph.

They take the keys and noise models from the caller, so the calibration can live in a
larger graph (a SLAM back-end, an online solver).  Measurements are in the paper's
symbols (``A_i X = Z_d B_i``; :mod:`.frames` says which frames they are per mount).
Solving is :mod:`.solvers`' job, covariance :mod:`.covariance`'s.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from factors.loop import make_loop_factor
from factors.loop_batch import make_stacked_loop_factor, make_stacked_rotation_factor, stacked_noise
from factors.reprojection import make_joint_reprojection_factor, make_reprojection_factor
from factors.reprojection_batch import make_camera_reprojection_factor, shared_joint_reprojection
from factors.reprojection_stack import ImageStack
from factors.rotation import make_rotation_factor

from ..errors import CalibrationError
from .keys import KEYS, Keys

#: Default geodesic noise per stop: rotation (rad) and translation (dataset units).
GEODESIC_SIGMAS = (0.01, 1.0)


@dataclass(frozen=True)
class Loop:
    """One loop measurement of camera ``camera`` at a stop.

    Attributes
    ----------
    camera : int - camera index d
    A : (4, 4) array - the board's pose in the camera (eye-in-hand camera_T_world), PnP
    B : (4, 4) array - the robot's pose (eye-in-hand hand_T_base)
    stop : int - the stop's index (loops of one stop share its robot pose error)
    """

    camera: int
    A: np.ndarray
    B: np.ndarray
    stop: int = 0


@dataclass(frozen=True)
class ImageCorners:
    """One image for the reprojection factors.

    Attributes
    ----------
    camera : int - camera index d
    B : (4, 4) array - the robot's pose at the image's stop (eye-in-hand hand_T_base)
    corners : (k, 2) array - detected points, pixels
    points : (k, 3) array - the same points in the board frame, dataset units
    stop : int - the stop's index (its robot pose's key in the joint graph)
    """

    camera: int
    B: np.ndarray
    corners: np.ndarray
    points: np.ndarray
    stop: int = 0


def camera_weights(stops_per_camera: list[int], enabled: bool = True) -> list[float]:
    """Paper Eq. 23: ``w_d = min_s / |S_d|`` so that every camera counts equally."""
    if not enabled:
        return [1.0] * len(stops_per_camera)
    smallest = min(n for n in stops_per_camera if n > 0)
    return [smallest / n if n else 0.0 for n in stops_per_camera]


def loop_noise(kind: str, weight: float = 1.0, rotation_sigma: float = GEODESIC_SIGMAS[0],
               translation_sigma: float = GEODESIC_SIGMAS[1]) -> gtsam.noiseModel.Base:
    """Noise model of one loop factor; weight w scales the cost, i.e. sigma / sqrt(w).

    geodesic: diagonal, ``rotation_sigma`` (rad) on the 3 rotation entries and
    ``translation_sigma`` (dataset units) on the 3 translation entries; c1/c2: the
    paper's plain Frobenius cost, all 12 entries (the top 3x4 block of the loop
    error, row-major: 9 unitless rotation entries mixed with 3 translations) alike.
    """
    scale = 1.0 / np.sqrt(weight)
    if kind == "geodesic":
        return gtsam.noiseModel.Diagonal.Sigmas(
            np.r_[[rotation_sigma] * 3, [translation_sigma] * 3] * scale)
    return gtsam.noiseModel.Isotropic.Sigma(12, scale)


def loop_noise_models(kind: str, weights: list[float],
                      **sigmas) -> dict[int, gtsam.noiseModel.Base]:
    """One loop noise model per camera with a positive weight."""
    return {d: loop_noise(kind, w, **sigmas) for d, w in enumerate(weights) if w > 0}


def add_loop_factors(graph: gtsam.NonlinearFactorGraph, kind: str, loops: list[Loop],
                     noise_models: dict[int, gtsam.noiseModel.Base], keys: Keys = KEYS,
                     per_camera: bool = False) -> None:
    """One ``kind`` factor per loop on (X, Z_d), with camera d's noise model.

    Parameters
    ----------
    graph : the graph to add to (yours)
    kind : "c1" (top 3x4 of A X - Z B), "c2" (of A - Z B X^-1) or "geodesic"
        (Log((A X)^-1 Z B), [rot rad, trans])
    loops : the measurements (A_i (4, 4), B_i (4, 4), camera d), dataset units
    noise_models : {camera d: noise model} of matching dimension (12, 12 or 6), e.g.
        :func:`loop_noise_models`
    keys : where X (``keys.x``, Pose3) and Z_d (``keys.z(d)``, Pose3) live
    per_camera : one factor per camera over all its loops instead
        (:func:`factors.loop_batch.make_stacked_loop_factor`): the same cost, evaluated
        for all loops at once
    """
    if per_camera:
        for d, (As, Bs) in _per_camera(loops).items():
            graph.add(make_stacked_loop_factor(kind, stacked_noise(noise_models[d], len(As)),
                                               keys.x, keys.z(d), As, Bs))
        return
    for loop in loops:
        graph.add(make_loop_factor(kind, noise_models[loop.camera], keys.x, keys.z(loop.camera),
                                   loop.A, loop.B))


def _per_camera(loops: list[Loop]) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """{camera: ((n, 4, 4) A_i, (n, 4, 4) B_i)} in the loops' order."""
    cameras = sorted({lp.camera for lp in loops})
    return {d: (np.array([lp.A for lp in loops if lp.camera == d]),
                np.array([lp.B for lp in loops if lp.camera == d])) for d in cameras}


def loop_row_stops(loops: list[Loop], rows_per_loop: int, per_camera: bool = False
                   ) -> list[np.ndarray]:
    """Per factor that :func:`add_loop_factors` / :func:`add_rotation_factors` add (in
    order), the stop of each of its residual rows (for clustered covariances)."""
    if per_camera:
        return [np.repeat([lp.stop for lp in loops if lp.camera == d], rows_per_loop)
                for d in sorted({lp.camera for lp in loops})]
    return [np.full(rows_per_loop, lp.stop) for lp in loops]


def add_rotation_factors(graph: gtsam.NonlinearFactorGraph, kind: str, loops: list[Loop],
                         weights: list[float], keys: Keys = KEYS,
                         per_camera: bool = False) -> None:
    """The separable methods' first stage: c1 / c2 rotation factors on Rot3 variables.

    ``keys.x`` and ``keys.z(d)`` must hold Rot3 (the rotations of X and Z_d; see
    :func:`rotation_values`); camera d's 9 residuals get sigma 1 / sqrt(weights[d]).
    ``per_camera``: one factor per camera over all its loops (the same cost).
    """
    noises = {d: gtsam.noiseModel.Isotropic.Sigma(9, 1.0 / np.sqrt(w))
              for d, w in enumerate(weights) if w > 0}
    if per_camera:
        for d, (As, Bs) in _per_camera(loops).items():
            graph.add(make_stacked_rotation_factor(kind, stacked_noise(noises[d], len(As)),
                                                   keys.x, keys.z(d), As[:, :3, :3],
                                                   Bs[:, :3, :3]))
        return
    for lp in loops:
        graph.add(make_rotation_factor(kind, noises[lp.camera], keys.x, keys.z(lp.camera),
                                       lp.A[:3, :3], lp.B[:3, :3]))


def calibration_of(K: np.ndarray, dist: np.ndarray | None):
    """OpenCV intrinsics as gtsam's: (Cal3DS2 with K's skew, the fixed k3 outside it).

    ``K`` (3, 3) pixels, ``dist`` OpenCV's k1 k2 p1 p2 [k3] (longer only with zeros).
    """
    raw = np.zeros(5) if dist is None else np.ravel(dist)
    if raw.size > 5 and np.any(raw[5:] != 0):
        raise CalibrationError("only the k1 k2 p1 p2 [k3] lens model is supported, got"
                               f" {raw.size} distortion coefficients")
    dist = np.r_[raw, np.zeros(5)][:5]
    cal = gtsam.Cal3DS2(K[0, 0], K[1, 1], K[0, 1], K[0, 2], K[1, 2], *dist[:4])
    return cal, float(dist[4])


def add_reprojection_factors(graph: gtsam.NonlinearFactorGraph, images: list[ImageCorners],
                             calibrations: list[tuple[gtsam.Cal3DS2, float]],
                             pixel_sigmas: list[float], refine_intrinsics: bool = False,
                             keys: Keys = KEYS, per_camera: bool = False,
                             reduced: bool = False) -> None:
    """One reprojection factor per image on (X, Z_d) [and K_d when refined].

    ``calibrations``: per camera (Cal3DS2, fixed k3), e.g. from :func:`calibration_of`;
    ``pixel_sigmas``: per camera, the corner noise in pixels (divide by sqrt(w_d) to
    weight cameras), or a gtsam noise model of one corner (:func:`corner_noise`).
    ``per_camera``: one factor per camera over all its images instead
    (:func:`factors.reprojection_batch.make_camera_reprojection_factor`): the same cost,
    one vectorised evaluation per camera instead of one Python call per image;
    ``reduced`` (with ``per_camera``): each in its square-root information form, for
    solving (the same steps; the rows are gone, so not for clustered covariances).
    """
    if per_camera:
        _add_camera_reprojection_factors(graph, images, calibrations, pixel_sigmas,
                                         refine_intrinsics, keys, reduced)
        return
    if reduced:
        raise ValueError("reduced factors are per camera: pass per_camera=True")
    noises = {}  # by (camera, corners in view)
    for im in images:
        kwargs, k3 = _calibration(calibrations, im.camera, refine_intrinsics, keys)
        graph.add(make_reprojection_factor(_image_noise(noises, im, pixel_sigmas), keys.x,
                                           keys.z(im.camera), im.B,
                                           im.points, im.corners, k3=k3, **kwargs))


def _add_camera_reprojection_factors(graph, images, calibrations, pixel_sigmas,
                                     refine_intrinsics, keys, reduced) -> None:
    for d in sorted({im.camera for im in images}):
        mine = [im for im in images if im.camera == d]
        kwargs, k3 = _calibration(calibrations, d, refine_intrinsics, keys)
        rows = 2 * sum(len(im.corners) for im in mine)
        graph.add(make_camera_reprojection_factor(
            corner_noise(pixel_sigmas[d], rows // 2), keys.x, keys.z(d),
            [im.B for im in mine], [im.points for im in mine], [im.corners for im in mine],
            k3=k3, reduced=reduced, **kwargs))


def reprojection_row_stops(images: list[ImageCorners], per_camera: bool = False
                           ) -> list[np.ndarray]:
    """Per factor that :func:`add_reprojection_factors` adds (in order), the stop of each
    of its residual rows (for clustered covariances)."""
    if not per_camera:
        return [np.full(2 * len(im.corners), im.stop) for im in images]
    out = []
    for d in sorted({im.camera for im in images}):
        mine = [im for im in images if im.camera == d]
        stack = ImageStack([im.points for im in mine], [im.corners for im in mine])
        labels = np.empty(stack.rows, int)
        for i, im in enumerate(mine):
            labels[stack.image_rows(i)] = im.stop
        out.append(labels)
    return out


def _calibration(calibrations, d: int, refine_intrinsics: bool, keys: Keys):
    """A reprojection factor's intrinsics arguments for camera d (its key when refined,
    its fixed Cal3DS2 otherwise) and the fixed k3."""
    cal, k3 = calibrations[d]
    if refine_intrinsics:
        return {"key_calibration": keys.k(d), "calibration_type": type(cal)}, k3
    return {"calibration": cal}, k3


def corner_noise(pixel_sigma, corners: int, kernel: str | None = None,
                 threshold: float = 3.0) -> gtsam.noiseModel.Base:
    """The noise model of ``corners`` corners (2 rows each) from a camera's pixel noise:
    a number of pixels per coordinate, or a gtsam noise model of one corner (2-dim:
    Isotropic / Diagonal, optionally Robust) tiled over them."""
    if not isinstance(pixel_sigma, gtsam.noiseModel.Base):
        return robust(gtsam.noiseModel.Isotropic.Sigma(2 * corners, float(pixel_sigma)),
                      kernel, threshold)
    base, estimator = pixel_sigma, None
    if isinstance(pixel_sigma, gtsam.noiseModel.Robust):
        base, estimator = pixel_sigma.noise(), pixel_sigma.robust()
    if base.dim() != 2 or not isinstance(base, gtsam.noiseModel.Diagonal):
        raise CalibrationError("a camera's pixel noise model is one corner's: 2-dimensional,"
                               f" Isotropic or Diagonal (optionally Robust); got a {base.dim()}"
                               f"-dimensional {type(base).__name__}")
    tiled = gtsam.noiseModel.Diagonal.Sigmas(np.tile(base.sigmas(), corners))
    if estimator is not None:
        return gtsam.noiseModel.Robust.Create(estimator, tiled)
    return robust(tiled, kernel, threshold)


def _image_noise(noises: dict, im: ImageCorners, pixel_sigmas, kernel: str | None = None,
                 threshold: float = 3.0):
    """One pixel noise model per (camera, corners in view), made once."""
    size = (im.camera, len(im.corners))
    if size not in noises:
        noises[size] = corner_noise(pixel_sigmas[im.camera], size[1], kernel, threshold)
    return noises[size]


def robust(noise: gtsam.noiseModel.Base, kernel: str | None, threshold: float):
    """``noise`` wrapped in a robust kernel ("huber", "cauchy"; None / "none": as is).

    ``threshold`` is in sigmas of the factor's whitened error norm.
    """
    if kernel in (None, "none"):
        return noise
    estimators = {"huber": gtsam.noiseModel.mEstimator.Huber,
                  "cauchy": gtsam.noiseModel.mEstimator.Cauchy}
    if kernel not in estimators:
        raise CalibrationError(f"unknown robust kernel {kernel!r}; use huber, cauchy or none")
    return gtsam.noiseModel.Robust.Create(estimators[kernel].Create(threshold), noise)


def add_joint_reprojection_factors(graph: gtsam.NonlinearFactorGraph,
                                   images: list[ImageCorners],
                                   calibrations: list[tuple[gtsam.Cal3DS2, float]],
                                   pixel_sigmas: list[float], refine_intrinsics: bool = False,
                                   keys: Keys = KEYS, kernel: str | None = None,
                                   threshold: float = 3.0, shared: bool = False):
    """One reprojection factor per image on (X, Z_d, B_i) [and K_d]: the joint method's.

    As :func:`add_reprojection_factors`, with each image's robot pose the Pose3 variable
    ``keys.b(image.stop)``; ``kernel`` / ``threshold`` make each factor robust.
    ``shared``: each camera's factors share one vectorised evaluation of all its images
    (:func:`factors.reprojection_batch.make_shared_joint_reprojection_factors`; the same
    factors, added in the same order, at a fraction of the Python cost).

    Returns, with ``shared``, one :class:`factors.reprojection_batch.SharedImages` per
    camera (their ``error`` and ``blocks`` evaluate every image at once; None with a
    kernel); otherwise None.
    """
    if shared:
        return _add_shared_joint_factors(graph, images, calibrations, pixel_sigmas,
                                         refine_intrinsics, keys, kernel, threshold)
    noises = {}
    for im in images:
        kwargs, k3 = _calibration(calibrations, im.camera, refine_intrinsics, keys)
        graph.add(make_joint_reprojection_factor(_image_noise(noises, im, pixel_sigmas, kernel,
                                                              threshold), keys.x,
                                                 keys.z(im.camera),
                                                 keys.b(im.stop), im.points, im.corners, k3=k3,
                                                 **kwargs))


def _add_shared_joint_factors(graph, images, calibrations, pixel_sigmas, refine_intrinsics,
                              keys, kernel, threshold) -> list:
    noises: dict = {}
    made: dict = {}
    shared: dict = {}
    for d in sorted({im.camera for im in images}):
        mine = [im for im in images if im.camera == d]
        kwargs, k3 = _calibration(calibrations, d, refine_intrinsics, keys)
        models = []
        for im in mine:
            models.append(_image_noise(noises, im, pixel_sigmas, kernel, threshold))
        shared[d] = shared_joint_reprojection(
            models, keys.x, keys.z(d), [keys.b(im.stop) for im in mine],
            [im.points for im in mine], [im.corners for im in mine], k3=k3, **kwargs)
        made[d] = iter(shared[d].factors)
    for im in images:  # in the order given, as the per-image builder adds them
        graph.add(next(made[im.camera]))
    return list(shared.values())


def add_robot_priors(graph: gtsam.NonlinearFactorGraph, Bs: dict[int, np.ndarray],
                     rotation_sigma: float, translation_sigma: float, mount,
                     keys: Keys = KEYS, kernel: str | None = None,
                     threshold: float = 3.0) -> None:
    """A prior per stop tying the variable ``keys.b(i)`` to the robot's measured B_i.

    ``rotation_sigma`` (rad per axis) and ``translation_sigma`` (dataset units per axis)
    describe the robot's error in the hand frame (``mount.robot_noise_whitening``); or
    ``rotation_sigma`` is a 6-dim gtsam noise model of B's right tangent, used as it is
    (``translation_sigma`` is then ignored).
    """
    for i, B in Bs.items():
        if isinstance(rotation_sigma, gtsam.noiseModel.Base):
            noise = rotation_sigma  # the caller's, in B's right tangent
        else:
            noise = gtsam.noiseModel.Gaussian.SqrtInformation(
                mount.robot_noise_whitening(B, rotation_sigma, translation_sigma), False)
        graph.add(gtsam.PriorFactorPose3(keys.b(i), gtsam.Pose3(B),
                                         robust(noise, kernel, threshold)))


def add_intrinsics(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values,
                   calibrations: list[tuple[gtsam.Cal3DS2, float]], keys: Keys = KEYS) -> list[int]:
    """Each camera's Cal3DS2 as a variable, skew pinned at 0 as in OpenCV's model.

    Parameters
    ----------
    graph, values : yours; gets a skew prior per camera, and the initial calibrations
    calibrations : per camera (Cal3DS2, k3), e.g. from :func:`calibration_of` (pixels)
    keys : ``keys.k(d)`` is camera d's variable

    Returns
    -------
    list of int - the calibration keys, camera order
    """
    for d, (cal, _) in enumerate(calibrations):
        values.insert(keys.k(d), cal)
    add_skew_priors(graph, calibrations, keys)
    return [keys.k(d) for d in range(len(calibrations))]


def add_skew_priors(graph: gtsam.NonlinearFactorGraph,
                    calibrations: list[tuple[gtsam.Cal3DS2, float]], keys: Keys = KEYS) -> None:
    """Pin each camera's skew where it is (OpenCV's model has none); nothing else."""
    for d, (cal, _) in enumerate(calibrations):
        graph.add(gtsam.PriorFactorCal3DS2(keys.k(d), cal, gtsam.noiseModel.Diagonal.Precisions(
            np.r_[0.0, 0.0, 1e12, [0.0] * 6])))


def add_start_priors(graph: gtsam.NonlinearFactorGraph, X: np.ndarray, Zs: list[np.ndarray],
                     rotation_sigma: float, translation_sigma: float,
                     keys: Keys = KEYS) -> None:
    """Weak priors on X and every Z_d at a start, for a graph grown from its first stop.

    One stop constrains neither X nor Z (their product only), so ISAM2 fed stop by stop
    from stop 0 throws ``IndeterminateSystem``; priors as wide as the start's own
    uncertainty (``rotation_sigma`` rad, ``translation_sigma`` dataset units per axis)
    make every update solvable and fade as stops arrive.  The alternative is a batch
    start: hold the first stops until a closed form
    (:func:`rwhe_graph.estimation.closed_form_start`, three stops or more with varied
    rotations) gives X and Z, then add them all (what OnlineCalibrator does).

    Examples
    --------
    >>> isam = gtsam.ISAM2()                                   # doctest: +SKIP
    >>> graph = gtsam.NonlinearFactorGraph()
    >>> add_start_priors(graph, X0, Zs0, np.radians(10), 100.0)
    >>> add_reprojection_factors(graph, first_stop_images, calibrations, [0.5])
    >>> isam.update(graph, pose_values(X0, Zs0))               # solvable from stop 0
    """
    noise = gtsam.noiseModel.Diagonal.Sigmas(np.r_[[rotation_sigma] * 3,
                                                   [translation_sigma] * 3])
    graph.add(gtsam.PriorFactorPose3(keys.x, gtsam.Pose3(X), noise))
    for d, Z in enumerate(Zs):
        graph.add(gtsam.PriorFactorPose3(keys.z(d), gtsam.Pose3(Z), noise))


def pose_values(X: np.ndarray, Zs: list[np.ndarray], keys: Keys = KEYS) -> gtsam.Values:
    """Initial values: X (4, 4) and every Z_d (4, 4), dataset units, as Pose3 at ``keys``."""
    values = gtsam.Values()
    values.insert(keys.x, gtsam.Pose3(X))
    for d, z in enumerate(Zs):
        values.insert(keys.z(d), gtsam.Pose3(z))
    return values


def rotation_values(X: np.ndarray, Zs: list[np.ndarray], keys: Keys = KEYS) -> gtsam.Values:
    """Initial values for the separable methods: the rotations of X and Z_d as Rot3."""
    values = gtsam.Values()
    values.insert(keys.x, gtsam.Rot3(X[:3, :3]))
    for d, z in enumerate(Zs):
        values.insert(keys.z(d), gtsam.Rot3(z[:3, :3]))
    return values

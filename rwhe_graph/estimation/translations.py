"""Translations of X and Z_d given their rotations: linear least squares (paper Eq. 8 / 12).

Used by the separable methods and by the comparison methods that solve rotations first.
"""

from __future__ import annotations

import numpy as np

from ..errors import CalibrationError
from ..model.geometry import make_pose


def solve_translations(kind, loops, n_cameras, world_R_base, camera_R_hands, weights):
    """(X, [Z_d]) (4, 4) from fixed rotations and the loops' A_i, B_i.

    c1 (Eq. 8):  R_A t_X + t_A - R_Z t_B - t_Z = 0, unknowns t_X, t_Z.
    c2 (Eq. 12): t_A - R_Z R_B t~_X - R_Z t_B - t_Z = 0, unknowns t~_X (of X^-1), t_Z.
    ``weights`` per camera scale its rows by sqrt(w_d).
    """
    A, b = translation_system(kind, loops, n_cameras, camera_R_hands, weights)
    return poses_of(kind, world_R_base, camera_R_hands, _least_squares(A, b))


def poses_of(kind, world_R_base, camera_R_hands, t):
    """(X, [Z_d]) from the rotations and the solved unknowns ``t`` (3 + 3 D,)."""
    # c2: t[:3] belongs to X^-1 = [R_X^T, t~], so X = [R_X, -R_X t~].
    world_T_base = make_pose(world_R_base, t[:3] if kind == "c1" else -world_R_base @ t[:3])
    return world_T_base, [make_pose(camera_R_hands[d], t[3 + 3 * d: 6 + 3 * d])
                          for d in range(len(camera_R_hands))]


def _least_squares(A, b):
    if np.linalg.matrix_rank(A) < A.shape[1]:
        raise CalibrationError("the stops leave the translations unobservable (rank-deficient"
                               " system); add stops with varied rotations")
    return np.linalg.lstsq(A, b, rcond=None)[0]


def translation_system(kind, loops, n_cameras, camera_R_hands, weights):
    """The weighted linear system (A, b) of :func:`solve_translations`: 3 rows a loop,
    built for all loops at once (the separable covariance and the intrinsics carry build
    it a few dozen times per call)."""
    n_unknowns = 3 + 3 * n_cameras
    As = np.array([lp.A for lp in loops])
    Bs = np.array([lp.B for lp in loops])
    cameras = np.array([lp.camera for lp in loops])
    R_z = np.asarray(camera_R_hands)[cameras]
    z_t_b = (R_z @ Bs[:, :3, 3:4])[..., 0]
    blocks = np.zeros((len(loops), 3, n_unknowns))
    if kind == "c1":
        blocks[:, :, :3], sign, target = As[:, :3, :3], -1.0, z_t_b - As[:, :3, 3]
    else:
        blocks[:, :, :3], sign, target = R_z @ Bs[:, :3, :3], 1.0, As[:, :3, 3] - z_t_b
    loop = np.arange(len(loops))
    for j in range(3):  # +-I in each loop's camera columns
        blocks[loop, j, 3 + 3 * cameras + j] = sign
    w = np.sqrt(np.asarray(weights, float))[cameras]
    return (w[:, None, None] * blocks).reshape(-1, n_unknowns), (w[:, None] * target).reshape(-1)

"""Translations of X and Z_d given their rotations: linear least squares (paper Eq. 8 / 12).

Used by the separable methods and by the comparison methods that solve rotations first.
"""

from __future__ import annotations

import numpy as np

from .errors import CalibrationError
from .geometry import make_pose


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
    """The weighted linear system (A, b) of :func:`solve_translations`: 3 rows a loop."""
    n_unknowns = 3 + 3 * n_cameras
    rows, rhs = [], []
    for lp in loops:
        r_a, t_a = lp.A[:3, :3], lp.A[:3, 3]
        r_b, t_b = lp.B[:3, :3], lp.B[:3, 3]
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
    return np.vstack(rows), np.concatenate(rhs)

"""Loop-closure factors for ``A_i X = Z B_i`` over two ``gtsam.Pose3`` variables.

Paper symbols to frames: ``A = camera_T_world`` (PnP), ``B = hand_T_base``
(robot), ``X = world_T_base``, ``Z = camera_T_hand``. Both sides of the loop are
``camera_T_base``.  In eye-to-hand mode the caller passes ``B = base_T_hand``
and the unknowns become ``X = board_T_hand``, ``Z = camera_T_base``; the
algebra is the same.

Residuals (pure functions of 4x4 arrays, testable without a graph):

- c1 (paper Eq. 5): ``A X - Z B``, top 3x4 block, 12 numbers, row-major;
- c2 (paper Eq. 9): ``A - Z B X^-1``, top 3x4 block, 12 numbers;
- geodesic: ``Log((A X)^-1 Z B)`` in se(3), 6 numbers ``[rot (rad), trans]``.

Jacobians are with respect to gtsam's right perturbations ``X * Exp(xi)``.
"""

from __future__ import annotations

import gtsam
import numpy as np

from ._custom import pair_factor
from .lie import SE3_GENERATORS, columns
from .lie import invert as _inv


def c1_residual(world_T_base, camera_T_hand, camera_T_world, hand_T_base, jacobians=False):
    """``vec(A X - Z B)[:12]``; with ``jacobians`` also (12, 6) d/dX and d/dZ."""
    camera_T_base_left = camera_T_world @ world_T_base
    camera_T_base_right = camera_T_hand @ hand_T_base
    residual = (camera_T_base_left - camera_T_base_right)[:3].ravel()
    if not jacobians:
        return residual
    d_x = columns(camera_T_base_left @ SE3_GENERATORS)
    d_z = -columns(camera_T_hand @ SE3_GENERATORS @ hand_T_base)
    return residual, d_x, d_z


def c2_residual(world_T_base, camera_T_hand, camera_T_world, hand_T_base, jacobians=False):
    """``vec(A - Z B X^-1)[:12]``; with ``jacobians`` also (12, 6) d/dX and d/dZ."""
    base_T_world = _inv(world_T_base)
    camera_T_world_chain = camera_T_hand @ hand_T_base @ base_T_world
    residual = (camera_T_world - camera_T_world_chain)[:3].ravel()
    if not jacobians:
        return residual
    # (X Exp(xi))^-1 ~ (I - xi^) X^-1, so the chain gains -Z B xi^ X^-1.
    d_x = columns(camera_T_hand @ hand_T_base @ SE3_GENERATORS @ base_T_world)
    d_z = -columns(camera_T_hand @ SE3_GENERATORS @ hand_T_base @ base_T_world)
    return residual, d_x, d_z


def geodesic_residual(world_T_base, camera_T_hand, camera_T_world, hand_T_base, jacobians=False):
    """``Log((A X)^-1 Z B)`` (6,); with ``jacobians`` also (6, 6) d/dX and d/dZ."""
    base_T_base = gtsam.Pose3(_inv(camera_T_world @ world_T_base) @ camera_T_hand @ hand_T_base)
    residual = gtsam.Pose3.Logmap(base_T_base)
    if not jacobians:
        return residual
    # Exp(-xi) E = E Exp(-Ad(E^-1) xi) and E' = E Exp(Ad(B^-1) xi) for Z B -> Z Exp(xi) B.
    log_derivative = gtsam.Pose3.LogmapDerivative(residual)
    d_x = -log_derivative @ base_T_base.inverse().AdjointMap()
    d_z = log_derivative @ gtsam.Pose3(_inv(hand_T_base)).AdjointMap()
    return residual, d_x, d_z


RESIDUALS = {"c1": c1_residual, "c2": c2_residual, "geodesic": geodesic_residual}


def make_loop_factor(kind: str, noise: gtsam.noiseModel.Base, key_world_T_base: int,
                     key_camera_T_hand: int, camera_T_world: np.ndarray,
                     hand_T_base: np.ndarray) -> gtsam.CustomFactor:
    """A ``CustomFactor`` on (X, Z) for one stop and camera; ``kind`` in c1, c2, geodesic."""
    return pair_factor(noise, (key_world_T_base, key_camera_T_hand),
                       lambda values, key: values.atPose3(key).matrix(), RESIDUALS[kind],
                       np.asarray(camera_T_world, dtype=float),
                       np.asarray(hand_T_base, dtype=float))


def make_c1_factor(noise, key_world_T_base, key_camera_T_hand, camera_T_world, hand_T_base):
    return make_loop_factor("c1", noise, key_world_T_base, key_camera_T_hand, camera_T_world,
                            hand_T_base)


def make_c2_factor(noise, key_world_T_base, key_camera_T_hand, camera_T_world, hand_T_base):
    return make_loop_factor("c2", noise, key_world_T_base, key_camera_T_hand, camera_T_world,
                            hand_T_base)


def make_geodesic_factor(noise, key_world_T_base, key_camera_T_hand, camera_T_world, hand_T_base):
    return make_loop_factor("geodesic", noise, key_world_T_base, key_camera_T_hand,
                            camera_T_world, hand_T_base)

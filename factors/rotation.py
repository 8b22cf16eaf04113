"""Rotation-only factors for the separable methods, over two ``gtsam.Rot3`` variables.

- c1 (paper Eq. 7): ``R_A R_X - R_Z R_B``, 9 numbers, row-major;
- c2 (paper Eq. 11): ``R_A - R_Z R_B R_X^T``, 9 numbers.

``R_A`` is the rotation of camera_T_world, ``R_B`` of hand_T_base, ``R_X`` of
world_T_base, ``R_Z`` of camera_T_hand.  Jacobians w.r.t. ``R Exp(w)``.
"""

from __future__ import annotations

import gtsam
import numpy as np

from ._custom import pair_factor
from .lie import SO3_GENERATORS


def _columns(products: np.ndarray) -> np.ndarray:
    return products.reshape(3, 9).T


def c1_rotation_residual(world_R_base, camera_R_hand, camera_R_world, hand_R_base, jacobians=False):
    left = camera_R_world @ world_R_base
    residual = (left - camera_R_hand @ hand_R_base).ravel()
    if not jacobians:
        return residual
    return (residual, _columns(left @ SO3_GENERATORS),
            -_columns(camera_R_hand @ SO3_GENERATORS @ hand_R_base))


def c2_rotation_residual(world_R_base, camera_R_hand, camera_R_world, hand_R_base, jacobians=False):
    residual = (camera_R_world - camera_R_hand @ hand_R_base @ world_R_base.T).ravel()
    if not jacobians:
        return residual
    # (R_X Exp(w))^T ~ (I - [w]x) R_X^T
    return (residual, _columns(camera_R_hand @ hand_R_base @ SO3_GENERATORS @ world_R_base.T),
            -_columns(camera_R_hand @ SO3_GENERATORS @ hand_R_base @ world_R_base.T))


ROTATION_RESIDUALS = {"c1": c1_rotation_residual, "c2": c2_rotation_residual}


def make_rotation_factor(kind: str, noise, key_world_R_base: int, key_camera_R_hand: int,
                         camera_R_world: np.ndarray, hand_R_base: np.ndarray) -> gtsam.CustomFactor:
    """``kind`` in c1, c2: a CustomFactor on two Rot3 variables for one stop and camera."""
    return pair_factor(noise, (key_world_R_base, key_camera_R_hand),
                       lambda values, key: values.atRot3(key).matrix(), ROTATION_RESIDUALS[kind],
                       np.asarray(camera_R_world, float), np.asarray(hand_R_base, float))

"""Every loop of one camera in one factor: the c1, c2 and geodesic loop factors and the
separable methods' rotation factors, stacked.

The residual is the per-loop factors' residuals (:mod:`factors.loop`,
:mod:`factors.rotation`) one loop after the other, each in its own order, and so are the
Jacobians; c1, c2 and the rotation factors are evaluated for all loops at once (batched
4x4 products), the geodesic one loop at a time through gtsam's Logmap (one Python call per
linearisation instead of one per loop).
"""

from __future__ import annotations

import gtsam
import numpy as np

from .lie import SE3_GENERATORS, SO3_GENERATORS, invert
from .loop import geodesic_residual


def _columns(products: np.ndarray, rows: int = 3) -> np.ndarray:
    """(n, k, 4, 4) perturbed products -> (n * 4 rows, k) Jacobian, each loop's rows in the
    order of ``matrix[:rows].ravel()``."""
    n, k = products.shape[:2]
    return products[:, :, :rows].reshape(n, k, -1).transpose(0, 2, 1).reshape(-1, k)


def c1_residuals(world_T_base, camera_T_hand, camera_T_worlds, hand_T_bases, jacobians=False):
    """c1 (A_i X - Z B_i, top 3x4 of each) for (n, 4, 4) A and B: (12 n,) [, d/dX, d/dZ]."""
    left = camera_T_worlds @ world_T_base
    right = camera_T_hand @ hand_T_bases
    residual = (left - right)[:, :3].reshape(-1)
    if not jacobians:
        return residual
    d_x = _columns(left[:, None] @ SE3_GENERATORS)
    d_z = -_columns((camera_T_hand @ SE3_GENERATORS)[None] @ hand_T_bases[:, None])
    return residual, d_x, d_z


def c2_residuals(world_T_base, camera_T_hand, camera_T_worlds, hand_T_bases, jacobians=False):
    """c2 (A_i - Z B_i X^-1, top 3x4 of each): (12 n,) [, d/dX, d/dZ]."""
    base_T_world = invert(world_T_base)
    hand_T_world = hand_T_bases @ base_T_world
    chain = camera_T_hand @ hand_T_world
    residual = (camera_T_worlds - chain)[:, :3].reshape(-1)
    if not jacobians:
        return residual
    # (X Exp(xi))^-1 ~ (I - xi^) X^-1, so the chain gains -Z B xi^ X^-1.
    camera_T_base = camera_T_hand @ hand_T_bases
    d_x = _columns(camera_T_base[:, None] @ (SE3_GENERATORS @ base_T_world))
    d_z = -_columns((camera_T_hand @ SE3_GENERATORS)[None] @ hand_T_world[:, None])
    return residual, d_x, d_z


def geodesic_residuals(world_T_base, camera_T_hand, camera_T_worlds, hand_T_bases,
                       jacobians=False):
    """Log((A_i X)^-1 Z B_i) of each loop: (6 n,) [, d/dX, d/dZ] (gtsam's Logmap)."""
    out = [geodesic_residual(world_T_base, camera_T_hand, a, b, jacobians)
           for a, b in zip(camera_T_worlds, hand_T_bases)]
    if not jacobians:
        return np.concatenate(out)
    return tuple(np.concatenate(part) for part in zip(*out))


def c1_rotation_residuals(world_R_base, camera_R_hand, camera_R_worlds, hand_R_bases,
                          jacobians=False):
    """R_A R_X - R_Z R_B of each loop (9 each, row-major): (9 n,) [, d/dX, d/dZ]."""
    left = camera_R_worlds @ world_R_base
    residual = (left - camera_R_hand @ hand_R_bases).reshape(-1)
    if not jacobians:
        return residual
    return (residual, _columns(left[:, None] @ SO3_GENERATORS),
            -_columns((camera_R_hand @ SO3_GENERATORS)[None] @ hand_R_bases[:, None]))


def c2_rotation_residuals(world_R_base, camera_R_hand, camera_R_worlds, hand_R_bases,
                          jacobians=False):
    """R_A - R_Z R_B R_X^T of each loop: (9 n,) [, d/dX, d/dZ]."""
    hand_R_world = hand_R_bases @ world_R_base.T
    residual = (camera_R_worlds - camera_R_hand @ hand_R_world).reshape(-1)
    if not jacobians:
        return residual
    # (R_X Exp(w))^T ~ (I - [w]x) R_X^T
    camera_R_base = camera_R_hand @ hand_R_bases
    return (residual, _columns(camera_R_base[:, None] @ (SO3_GENERATORS @ world_R_base.T)),
            -_columns((camera_R_hand @ SO3_GENERATORS)[None] @ hand_R_world[:, None]))


def by_board_poses(kind: str, world_T_base, camera_T_hand, camera_T_worlds, hand_T_bases,
                   residual=None) -> np.ndarray:
    """(n, rows, 6) each loop's residual by a left perturbation of its board pose A_i
    (A_i -> Exp(xi) A_i): the top 3x4 of G_k A_i X (c1) or G_k A_i (c2), both linear in
    A_i; -dLog(r_i) Ad((Z B_i)^-1) for geodesic (``residual``: its (6 n,) residual, when
    already at hand)."""
    if kind == "geodesic":
        if residual is None:
            residual = geodesic_residuals(world_T_base, camera_T_hand, camera_T_worlds,
                                          hand_T_bases)
        return np.array([-gtsam.Pose3.LogmapDerivative(r)
                         @ gtsam.Pose3(camera_T_hand @ b).inverse().AdjointMap()
                         for r, b in zip(np.reshape(residual, (-1, 6)), hand_T_bases)])
    moved = SE3_GENERATORS[None] @ np.asarray(camera_T_worlds)[:, None]  # G_k A_i
    if kind == "c1":
        moved = moved @ world_T_base
    return _columns(moved).reshape(len(camera_T_worlds), 12, 6)


STACKED = {"c1": c1_residuals, "c2": c2_residuals, "geodesic": geodesic_residuals}
STACKED_ROTATION = {"c1": c1_rotation_residuals, "c2": c2_rotation_residuals}


def _stacked_factor(noise, keys, read, residual_fn, As, Bs) -> gtsam.CustomFactor:
    def error(this, values, H):
        x, z = read(values, keys[0]), read(values, keys[1])
        if H is None:
            return residual_fn(x, z, As, Bs)
        residual, d_x, d_z = residual_fn(x, z, As, Bs, jacobians=True)
        H[0] = d_x
        H[1] = d_z
        return residual

    return gtsam.CustomFactor(noise, list(keys), error)


def make_stacked_loop_factor(kind: str, noise, key_world_T_base: int, key_camera_T_hand: int,
                             camera_T_worlds, hand_T_bases) -> gtsam.CustomFactor:
    """One ``CustomFactor`` on (X, Z) for all loops of one camera; ``kind`` in c1, c2,
    geodesic; ``noise`` of dimension 12 n (c1, c2) or 6 n (geodesic), e.g.
    :func:`stacked_noise` of the per-loop model."""
    return _stacked_factor(noise, (key_world_T_base, key_camera_T_hand),
                           lambda values, key: values.atPose3(key).matrix(), STACKED[kind],
                           np.asarray(camera_T_worlds, float), np.asarray(hand_T_bases, float))


def make_stacked_rotation_factor(kind: str, noise, key_world_R_base: int, key_camera_R_hand: int,
                                 camera_R_worlds, hand_R_bases) -> gtsam.CustomFactor:
    """One ``CustomFactor`` on two Rot3 (X, Z) for all loops of one camera; ``kind`` in c1,
    c2; ``noise`` of dimension 9 n."""
    return _stacked_factor(noise, (key_world_R_base, key_camera_R_hand),
                           lambda values, key: values.atRot3(key).matrix(),
                           STACKED_ROTATION[kind], np.asarray(camera_R_worlds, float),
                           np.asarray(hand_R_bases, float))


def stacked_noise(per_loop: gtsam.noiseModel.Base, n: int) -> gtsam.noiseModel.Base:
    """The noise model of n loops stacked from one loop's (isotropic or diagonal)."""
    if isinstance(per_loop, gtsam.noiseModel.Isotropic):
        return gtsam.noiseModel.Isotropic.Sigma(per_loop.dim() * n, per_loop.sigma())
    if isinstance(per_loop, gtsam.noiseModel.Diagonal):
        return gtsam.noiseModel.Diagonal.Sigmas(np.tile(per_loop.sigmas(), n))
    raise TypeError(f"cannot stack a {type(per_loop).__name__} noise model; use per-loop"
                    " factors")


__all__ = ["make_stacked_loop_factor", "make_stacked_rotation_factor", "stacked_noise",
           "c1_residuals", "c2_residuals", "geodesic_residuals", "c1_rotation_residuals",
           "c2_rotation_residuals", "by_board_poses"]

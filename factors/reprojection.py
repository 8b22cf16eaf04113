"""Reprojection factor: all board corners of one image in one ``CustomFactor``.

Residual (2m,): ``x_ij - project(K_d, camera_T_world_i @ P_j)`` with the chain
``camera_T_world_i = Z_d B_i X^-1`` (paper Eq. 13-15), ordered u0, v0, u1, v1...
Variables: ``X = world_T_base`` and ``Z = camera_T_hand`` (``gtsam.Pose3``) and,
for rp2, the intrinsics (``gtsam.Cal3_S2`` or ``gtsam.Cal3DS2``).

Lens model: OpenCV's (= gtsam's Cal3DS2 plus an optional fixed k3):
``x_d = x g + 2 p1 x y + p2 (r^2 + 2 x^2)``, ``y_d = y g + p1 (r^2 + 2 y^2) + 2 p2 x y``,
``g = 1 + k1 r^2 + k2 r^4 + k3 r^6``, ``u = fx x_d + s y_d + u0``, ``v = fy y_d + v0``.
Everything is vectorised over the corners: one Python call per image.
"""

from __future__ import annotations

import gtsam
import numpy as np

from ._lie import skew


def intrinsics_vector(calibration) -> np.ndarray:
    """gtsam calibration -> [fx, fy, s, u0, v0, k1, k2, p1, p2] (zeros for Cal3_S2)."""
    v = np.asarray(calibration.vector(), dtype=float)
    return np.r_[v, np.zeros(9 - v.size)]


def _skews(points: np.ndarray) -> np.ndarray:
    """(m, 3) -> (m, 3, 3) cross-product matrices."""
    out = np.zeros((len(points), 3, 3))
    out[:, 0, 1], out[:, 0, 2] = -points[:, 2], points[:, 1]
    out[:, 1, 0], out[:, 1, 2] = points[:, 2], -points[:, 0]
    out[:, 2, 0], out[:, 2, 1] = -points[:, 1], points[:, 0]
    return out


def project_with_jacobians(k: np.ndarray, camera_t_points: np.ndarray, k3: float = 0.0):
    """Pixels (m, 2), d(pixel)/d(point) (m, 2, 3) and d(pixel)/d(k[:9]) (m, 2, 9)."""
    fx, fy, s, u0, v0, k1, k2, p1, p2 = k
    X, Y, Z = camera_t_points.T
    x, y = X / Z, Y / Z
    r2 = x * x + y * y
    g = 1 + k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3
    xd = x * g + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * g + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    pixels = np.column_stack([fx * xd + s * yd + u0, fy * yd + v0])
    m = len(x)
    # d(x_d, y_d)/d(x, y)
    dg = 2 * (k1 + 2 * k2 * r2 + 3 * k3 * r2 ** 2)  # dg/dr2 times 2
    dxd_dx = g + x * dg * x + 2 * p1 * y + 6 * p2 * x
    dxd_dy = x * dg * y + 2 * p1 * x + 2 * p2 * y
    dyd_dx = y * dg * x + 2 * p1 * x + 2 * p2 * y
    dyd_dy = g + y * dg * y + 6 * p1 * y + 2 * p2 * x
    d_dist = np.stack([np.stack([dxd_dx, dxd_dy], -1), np.stack([dyd_dx, dyd_dy], -1)], 1)
    d_pix_dist = np.array([[fx, s], [0.0, fy]])
    d_norm = np.zeros((m, 2, 3))
    d_norm[:, 0, 0] = d_norm[:, 1, 1] = 1 / Z
    d_norm[:, 0, 2], d_norm[:, 1, 2] = -x / Z, -y / Z
    d_point = d_pix_dist @ d_dist @ d_norm
    d_k = np.zeros((m, 2, 9))
    d_k[:, 0, 0], d_k[:, 0, 2], d_k[:, 0, 3] = xd, yd, 1.0
    d_k[:, 1, 1], d_k[:, 1, 4] = yd, 1.0
    d_dist_k = np.stack([np.stack([x * r2, x * r2 ** 2, 2 * x * y, r2 + 2 * x * x], -1),
                         np.stack([y * r2, y * r2 ** 2, r2 + 2 * y * y, 2 * x * y], -1)], 1)
    d_k[:, :, 5:] = d_pix_dist @ d_dist_k
    return pixels, d_point, d_k


def reprojection_residual(world_T_base, camera_T_hand, k, hand_T_base, world_t_corners,
                          corners_px, k3=0.0, jacobians=False):
    """``x_ij - project(...)`` (2m,); with ``jacobians`` also d/dX (2m, 6), d/dZ, d/dk (2m, 9)."""
    base_T_world_R = world_T_base[:3, :3].T
    base_t_points = (world_t_corners - world_T_base[:3, 3]) @ base_T_world_R.T
    hand_t_points = base_t_points @ hand_T_base[:3, :3].T + hand_T_base[:3, 3]
    camera_t_points = hand_t_points @ camera_T_hand[:3, :3].T + camera_T_hand[:3, 3]
    pixels, d_point, d_k = project_with_jacobians(k, camera_t_points, k3)
    residual = (corners_px - pixels).ravel()
    if not jacobians:
        return residual
    camera_R_base = camera_T_hand[:3, :3] @ hand_T_base[:3, :3]
    # X Exp(xi): p_c changes by -R_zb (w x q + v), q the point in the base frame.
    d_p_x = np.concatenate([camera_R_base @ _skews(base_t_points),
                            np.broadcast_to(-camera_R_base, (len(base_t_points), 3, 3))], 2)
    # Z Exp(xi): p_c changes by R_z (w x s + v), s the point in the hand frame.
    d_p_z = np.concatenate([-camera_T_hand[:3, :3] @ _skews(hand_t_points),
                            np.broadcast_to(camera_T_hand[:3, :3], (len(base_t_points), 3, 3))], 2)
    d_x = -(d_point @ d_p_x).reshape(-1, 6)
    d_z = -(d_point @ d_p_z).reshape(-1, 6)
    return residual, d_x, d_z, -d_k.reshape(-1, 9)


def make_reprojection_factor(noise, key_world_T_base, key_camera_T_hand, hand_T_base,
                             world_t_corners, corners_px, calibration=None, key_calibration=None,
                             k3: float = 0.0) -> gtsam.CustomFactor:
    """One image's corners. Fixed intrinsics: pass ``calibration`` (Cal3_S2 / Cal3DS2);
    variable intrinsics (rp2): pass ``key_calibration`` of a Cal3_S2 or Cal3DS2 variable."""
    hand_T_base = np.asarray(hand_T_base, float)
    world_t_corners = np.asarray(world_t_corners, float)
    corners_px = np.asarray(corners_px, float).reshape(-1, 2)
    if (calibration is None) == (key_calibration is None):
        raise ValueError("pass exactly one of calibration (fixed) or key_calibration (variable)")
    keys = [key_world_T_base, key_camera_T_hand]
    fixed_k = None if calibration is None else intrinsics_vector(calibration)
    if key_calibration is not None:
        keys.append(key_calibration)

    def error(this, values, H):
        world_T_base = values.atPose3(keys[0]).matrix()
        camera_T_hand = values.atPose3(keys[1]).matrix()
        if fixed_k is None:
            try:
                calib = values.atCal3DS2(keys[2])
            except RuntimeError:
                calib = values.atCal3_S2(keys[2])
            k, dim = intrinsics_vector(calib), calib.dim()
        else:
            k, dim = fixed_k, 0
        if H is None:
            return reprojection_residual(world_T_base, camera_T_hand, k, hand_T_base,
                                         world_t_corners, corners_px, k3)
        residual, d_x, d_z, d_k = reprojection_residual(
            world_T_base, camera_T_hand, k, hand_T_base, world_t_corners, corners_px, k3,
            jacobians=True)
        H[0] = np.asfortranarray(d_x)
        H[1] = np.asfortranarray(d_z)
        if dim:
            H[2] = np.asfortranarray(d_k[:, :dim])
        return residual

    return gtsam.CustomFactor(noise, keys, error)


__all__ = ["make_reprojection_factor", "reprojection_residual", "project_with_jacobians",
           "intrinsics_vector", "skew"]

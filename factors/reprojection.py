"""Reprojection factor: all board corners of one image in one ``CustomFactor``.

Residual (2m,): ``x_ij - project(K_d, camera_T_world_i @ P_j)`` with the chain
``camera_T_world_i = Z_d B_i X^-1`` (paper Eq. 13-15), ordered u0, v0, u1, v1...
Variables: ``X = world_T_base`` and ``Z = camera_T_hand`` (``gtsam.Pose3``) and,
for rp2, the intrinsics (``gtsam.Cal3_S2`` or ``gtsam.Cal3DS2``); in the joint
factor the stop's robot pose ``B_i = hand_T_base`` is a ``Pose3`` variable too.

Cheirality: a corner behind the camera (depth <= 0) has no projection.  As gtsam's
own projection factors do when they do not throw, such a corner gets the residual
``2 fx`` in both coordinates and zero Jacobians (``cheirality="penalize"``, the
default: LM backs away); ``cheirality="raise"`` raises :class:`CheiralityError`.

Lens model: OpenCV's (= gtsam's Cal3DS2 plus an optional fixed k3):
``x_d = x g + 2 p1 x y + p2 (r^2 + 2 x^2)``, ``y_d = y g + p1 (r^2 + 2 y^2) + 2 p2 x y``,
``g = 1 + k1 r^2 + k2 r^4 + k3 r^6``, ``u = fx x_d + s y_d + u0``, ``v = fy y_d + v0``.
Everything is vectorised over the corners: one Python call per image.
"""

from __future__ import annotations

import gtsam
import numpy as np


class CheiralityError(ValueError):
    """A board point lies behind the camera (``cheirality="raise"``)."""


def intrinsics_vector(calibration) -> np.ndarray:
    """gtsam calibration -> [fx, fy, s, u0, v0, k1, k2, p1, p2] (zeros for Cal3_S2)."""
    v = calibration.vector()
    if v.size == 9:
        return v
    out = np.zeros(9)
    out[:v.size] = v
    return out


class Lens:
    """OpenCV's k1 k2 p1 p2 [k3] model on normalised points (x, y): the distorted point
    and, on demand, its derivatives - the one place that writes the lens out."""

    def __init__(self, k: np.ndarray, x: np.ndarray, y: np.ndarray, k3: float = 0.0):
        _, _, _, _, _, k1, k2, p1, p2 = k
        self.k, self.k3, self.x, self.y = k, k3, x, y
        self.xx, self.yy, self.xy = x * x, y * y, x * y
        self.r2 = r2 = self.xx + self.yy
        self.g = 1 + r2 * (k1 + r2 * (k2 + k3 * r2))
        self.xd = x * self.g + 2 * p1 * self.xy + p2 * (r2 + 2 * self.xx)
        self.yd = y * self.g + p1 * (r2 + 2 * self.yy) + 2 * p2 * self.xy

    def pixels_into(self, out: np.ndarray) -> np.ndarray:
        fx, fy, s, u0, v0 = self.k[:5]
        out[:, 0] = fx * self.xd + s * self.yd + u0
        out[:, 1] = fy * self.yd + v0
        return out

    def by_normalised(self):
        """d(pixel)/d(x, y) as (a00, a01, a10, a11) (entries written out: tiny per-corner
        matrix products are slow in numpy)."""
        fx, fy, s, _, _, k1, k2, p1, p2 = self.k
        x, y, r2 = self.x, self.y, self.r2
        dg = 2 * (k1 + r2 * (2 * k2 + 3 * self.k3 * r2))  # 2 dg/dr2
        dxd_dx = self.g + dg * self.xx + 2 * p1 * y + 6 * p2 * x
        dxd_dy = dg * self.xy + 2 * p1 * x + 2 * p2 * y  # = dyd_dx for this model
        dyd_dy = self.g + dg * self.yy + 6 * p1 * y + 2 * p2 * x
        return (fx * dxd_dx + s * dxd_dy, fx * dxd_dy + s * dyd_dy, fy * dxd_dy, fy * dyd_dy)

    def by_intrinsics(self, sign: float = 1.0) -> np.ndarray:
        """d(pixel)/d(fx, fy, s, u0, v0, k1, k2, p1, p2), (m, 2, 9), times ``sign``."""
        fx, fy, s = self.k[:3]
        x, y, r2, xx, yy, xy = self.x, self.y, self.r2, self.xx, self.yy, self.xy
        d_k = np.zeros((len(x), 2, 9))
        d_k[:, 0, 0], d_k[:, 0, 2], d_k[:, 0, 3] = sign * self.xd, sign * self.yd, sign
        d_k[:, 1, 1], d_k[:, 1, 4] = sign * self.yd, sign
        r4 = r2 * r2
        for j, (dx, dy) in enumerate(((x * r2, y * r2), (x * r4, y * r4),
                                      (2 * xy, r2 + 2 * yy), (r2 + 2 * xx, 2 * xy))):
            d_k[:, 0, 5 + j] = sign * (fx * dx + s * dy)
            d_k[:, 1, 5 + j] = sign * (fy * dy)
        return d_k


def project_with_jacobians(k: np.ndarray, camera_t_points: np.ndarray, k3: float = 0.0,
                           jacobians: bool = True):
    """Pixels (m, 2); with ``jacobians`` also d(pixel)/d(point) (m, 2, 3) and d/dk (m, 2, 9)."""
    X, Y, Z = camera_t_points.T
    x, y = X / Z, Y / Z
    lens = Lens(k, x, y, k3)
    pixels = lens.pixels_into(np.empty((len(x), 2)))
    if not jacobians:
        return pixels
    a00, a01, a10, a11 = lens.by_normalised()
    inv_z = 1 / Z
    d_point = np.empty((len(x), 2, 3))
    d_point[:, 0, 0], d_point[:, 0, 1] = a00 * inv_z, a01 * inv_z
    d_point[:, 0, 2] = -(a00 * x + a01 * y) * inv_z
    d_point[:, 1, 0], d_point[:, 1, 1] = a10 * inv_z, a11 * inv_z
    d_point[:, 1, 2] = -(a10 * x + a11 * y) * inv_z
    return pixels, d_point, lens.by_intrinsics()


def _cross_rows(rows: np.ndarray, points: np.ndarray) -> np.ndarray:
    """cross(rows[i, r], points[i]) for (m, 2, 3) rows and (m, 3) points (np.cross is slow here)."""
    a0, a1, a2 = rows[..., 0], rows[..., 1], rows[..., 2]
    q0, q1, q2 = points[:, None, 0], points[:, None, 1], points[:, None, 2]
    return np.stack([a1 * q2 - a2 * q1, a2 * q0 - a0 * q2, a0 * q1 - a1 * q0], axis=-1)


def _behind(camera_t_points, cheirality: str) -> np.ndarray | None:
    """Mask of points behind the camera (None when all are in front)."""
    behind = camera_t_points[:, 2] <= 0
    if not behind.any():
        return None
    if cheirality == "raise":
        raise CheiralityError(f"{int(behind.sum())} board points lie behind the camera")
    return behind


def reprojection_residual(world_T_base, camera_T_hand, k, hand_T_base, world_t_corners,
                          corners_px, k3=0.0, jacobians=False, cheirality="penalize"):
    """``x_ij - project(...)`` (2m,); with ``jacobians`` also d/dX (2m, 6), d/dZ, d/dk (2m, 9).

    A point behind the camera: see the module docstring (``cheirality``).
    """
    base_t_points = (world_t_corners - world_T_base[:3, 3]) @ world_T_base[:3, :3]
    hand_t_points = base_t_points @ hand_T_base[:3, :3].T + hand_T_base[:3, 3]
    camera_t_points = hand_t_points @ camera_T_hand[:3, :3].T + camera_T_hand[:3, 3]
    behind = _behind(camera_t_points, cheirality)
    if not jacobians:
        residual = corners_px - project_with_jacobians(k, camera_t_points, k3, False)
        if behind is not None:
            residual[behind] = 2.0 * k[0]
        return residual.ravel()
    pixels, d_point, d_k = project_with_jacobians(k, camera_t_points, k3)
    residual = corners_px - pixels
    if behind is not None:
        residual[behind] = 2.0 * k[0]
        d_point[behind] = 0.0
        d_k[behind] = 0.0
    residual = residual.ravel()
    m = len(base_t_points)
    # X Exp(xi): p_c changes by -R_zb (w x q + v), q the point in the base frame; a row
    # vector a times [q]x is cross(a, q).
    d_base = d_point @ (camera_T_hand[:3, :3] @ hand_T_base[:3, :3])
    d_x = np.empty((m, 2, 6))
    d_x[:, :, :3] = -_cross_rows(d_base, base_t_points)
    d_x[:, :, 3:] = d_base
    # Z Exp(xi): p_c changes by R_z (w x s + v), s the point in the hand frame.
    d_hand = d_point @ camera_T_hand[:3, :3]
    d_z = np.empty((m, 2, 6))
    d_z[:, :, :3] = _cross_rows(d_hand, hand_t_points)
    d_z[:, :, 3:] = -d_hand
    return residual, d_x.reshape(-1, 6), d_z.reshape(-1, 6), -d_k.reshape(-1, 9)


#: How a calibration variable is read from gtsam.Values, by its type.
CALIBRATION_READERS = {gtsam.Cal3DS2: gtsam.Values.atCal3DS2, gtsam.Cal3_S2: gtsam.Values.atCal3_S2}


def _reader_for(values, key):
    """The Values reader of a calibration variable of unknown type (tried once per factor)."""
    for reader in CALIBRATION_READERS.values():
        try:
            reader(values, key)
            return reader
        except RuntimeError:
            continue
    raise TypeError(f"variable {gtsam.DefaultKeyFormatter(key)} is not a Cal3DS2 or Cal3_S2")


def _image_factor(noise, key_world_T_base, key_camera_T_hand, robot, world_t_corners,
                  corners_px, calibration, key_calibration, k3, calibration_type,
                  cheirality) -> gtsam.CustomFactor:
    """The reprojection factor of one image; ``robot`` is a fixed (4, 4) hand_T_base or
    the key of a Pose3 variable holding it."""
    world_t_corners = np.asarray(world_t_corners, float)
    corners_px = np.asarray(corners_px, float).reshape(-1, 2)
    if (calibration is None) == (key_calibration is None):
        raise ValueError("pass exactly one of calibration (fixed) or key_calibration (variable)")
    if cheirality not in ("penalize", "raise"):
        raise ValueError(f"cheirality must be 'penalize' or 'raise', got {cheirality!r}")
    robot_is_variable = not isinstance(robot, np.ndarray)
    keys = [key_world_T_base, key_camera_T_hand] + ([robot] if robot_is_variable else [])
    fixed_k = None if calibration is None else intrinsics_vector(calibration)
    reader = [None]
    if key_calibration is not None:
        keys.append(key_calibration)
        if calibration_type is not None:
            reader[0] = CALIBRATION_READERS[calibration_type]

    def error(this, values, H):
        world_T_base = values.atPose3(keys[0]).matrix()
        camera_T_hand = values.atPose3(keys[1]).matrix()
        hand_T_base = values.atPose3(keys[2]).matrix() if robot_is_variable else robot
        if fixed_k is None:
            if reader[0] is None:
                reader[0] = _reader_for(values, keys[-1])
            calib = reader[0](values, keys[-1])
            k, dim = intrinsics_vector(calib), calib.dim()
        else:
            k, dim = fixed_k, 0
        if H is None:
            return reprojection_residual(world_T_base, camera_T_hand, k, hand_T_base,
                                         world_t_corners, corners_px, k3, cheirality=cheirality)
        residual, d_x, d_z, d_k = reprojection_residual(
            world_T_base, camera_T_hand, k, hand_T_base, world_t_corners, corners_px, k3,
            jacobians=True, cheirality=cheirality)
        H[0] = np.asfortranarray(d_x)
        H[1] = np.asfortranarray(d_z)
        if robot_is_variable:
            # B Exp(xi) moves a point in the hand frame exactly as X Exp(-xi) does.
            H[2] = np.asfortranarray(-d_x)
        if dim:
            H[len(keys) - 1] = np.asfortranarray(d_k[:, :dim])
        return residual

    return gtsam.CustomFactor(noise, keys, error)


def make_reprojection_factor(noise, key_world_T_base, key_camera_T_hand, hand_T_base,
                             world_t_corners, corners_px, calibration=None, key_calibration=None,
                             k3: float = 0.0, calibration_type=None,
                             cheirality: str = "penalize") -> gtsam.CustomFactor:
    """One image's corners on (X, Z) [and K], the robot's pose fixed.

    Parameters
    ----------
    noise : gtsam noise model of dimension 2m (pixels)
    key_world_T_base, key_camera_T_hand : keys of the Pose3 variables X and Z
    hand_T_base : (4, 4) the stop's robot pose B_i (dataset units)
    world_t_corners : (m, 3) the board points, board frame; corners_px : (m, 2) pixels
    calibration : fixed intrinsics (Cal3_S2 / Cal3DS2), or key_calibration : the key of
        a Cal3_S2 or Cal3DS2 variable (with ``calibration_type``, or it is found on the
        first evaluation)
    k3 : OpenCV's k3, held fixed outside the gtsam calibration
    cheirality : "penalize" or "raise" for points behind the camera (module docstring)
    """
    return _image_factor(noise, key_world_T_base, key_camera_T_hand,
                         np.asarray(hand_T_base, float), world_t_corners, corners_px,
                         calibration, key_calibration, k3, calibration_type, cheirality)


def make_joint_reprojection_factor(noise, key_world_T_base, key_camera_T_hand, key_hand_T_base,
                                   world_t_corners, corners_px, calibration=None,
                                   key_calibration=None, k3: float = 0.0, calibration_type=None,
                                   cheirality: str = "penalize") -> gtsam.CustomFactor:
    """One image's corners on (X, Z, B_i) [and K]: the stop's robot pose is a variable.

    As :func:`make_reprojection_factor`, with ``key_hand_T_base`` the key of the stop's
    Pose3 (hand_T_base) instead of a fixed pose; tie it to the robot's measurement with
    a prior (the joint method's robot noise).
    """
    return _image_factor(noise, key_world_T_base, key_camera_T_hand, int(key_hand_T_base),
                         world_t_corners, corners_px, calibration, key_calibration, k3,
                         calibration_type, cheirality)


__all__ = ["make_reprojection_factor", "make_joint_reprojection_factor", "reprojection_residual",
           "project_with_jacobians", "intrinsics_vector", "CheiralityError"]

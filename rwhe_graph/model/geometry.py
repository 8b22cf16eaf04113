"""Small rigid-transform helpers on 4x4 numpy arrays and gtsam poses.

Every pose is named ``a_T_b``: it maps coordinates in frame b to frame a.
"""

from __future__ import annotations

import gtsam
import numpy as np

from factors.lie import invert  # noqa: F401 (the one pose inversion, shared with the factors)

#: Largest accepted deviation of R^T R from I (and of det R from 1) in input files.
ROTATION_TOLERANCE = 1e-4


def make_pose(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """(3, 3) rotation and (3,) translation -> (4, 4) homogeneous transform."""
    a_T_b = np.eye(4)
    a_T_b[:3, :3] = rotation
    a_T_b[:3, 3] = np.ravel(translation)
    return a_T_b




def rotation_angle_deg(rotation: np.ndarray) -> float:
    """Angle of a rotation matrix in degrees, robust near 0 and 180."""
    cos = np.clip((np.trace(rotation) - 1.0) / 2.0, -1.0, 1.0)
    sin = np.linalg.norm([rotation[2, 1] - rotation[1, 2],
                          rotation[0, 2] - rotation[2, 0],
                          rotation[1, 0] - rotation[0, 1]]) / 2.0
    return float(np.degrees(np.arctan2(sin, cos)))


def rotation_error_deg(r_estimate: np.ndarray, r_true: np.ndarray) -> float:
    return rotation_angle_deg(r_estimate.T @ r_true)


def project_to_so3(matrix: np.ndarray) -> np.ndarray:
    """Nearest rotation (Frobenius) to a 3x3 matrix, via SVD."""
    u, _, vt = np.linalg.svd(matrix)
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1.0, 1.0, d]) @ vt


def average_poses(a_T_bs) -> np.ndarray:
    """Least-squares mean of (n, 4, 4) poses: chordal L2 mean of the rotations (the
    projection of their sum onto SO(3)) and the mean translation."""
    a_T_bs = np.asarray(a_T_bs)
    return make_pose(project_to_so3(a_T_bs[:, :3, :3].sum(axis=0)), a_T_bs[:, :3, 3].mean(axis=0))


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """Uniformly distributed rotation (from a unit quaternion)."""
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return quaternion_to_rotation(q)


def quaternion_to_rotation(q: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) -> (3, 3) rotation."""
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def rotation_to_quaternion(rotation: np.ndarray) -> np.ndarray:
    """(3, 3) rotation -> unit quaternion (w, x, y, z) with w >= 0."""
    q = gtsam.Rot3(rotation).toQuaternion()
    out = np.array([q.w(), q.x(), q.y(), q.z()])
    return out if out[0] >= 0 else -out


def rotation_problem(matrix: np.ndarray, tolerance: float = ROTATION_TOLERANCE) -> str | None:
    """Why a 4x4 matrix is not a rigid transform, or None when it is one."""
    matrix = np.asarray(matrix, dtype=float)
    if matrix.shape != (4, 4):
        return f"expected a 4x4 matrix, got shape {matrix.shape}"
    if not np.all(np.isfinite(matrix)):
        return "contains NaN or infinite values"
    if not np.allclose(matrix[3], [0, 0, 0, 1], atol=tolerance):
        return f"last row is {matrix[3].tolist()}, expected [0, 0, 0, 1]"
    rotation = matrix[:3, :3]
    orth = np.abs(rotation.T @ rotation - np.eye(3)).max()
    if orth > tolerance:
        return f"rotation part is not orthonormal (max |R^T R - I| = {orth:.2e} > {tolerance:g})"
    det = np.linalg.det(rotation)
    if abs(det - 1.0) > tolerance:
        return f"rotation part has determinant {det:.6f}, expected +1 (a reflection?)"
    return None


def orthonormalize(a_T_b: np.ndarray) -> np.ndarray:
    """Snap the rotation of an accepted (nearly rigid) transform onto SO(3)."""
    return make_pose(project_to_so3(a_T_b[:3, :3]), a_T_b[:3, 3])

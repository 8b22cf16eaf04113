"""Closed-form starting points for the iterative methods.

``identity`` is the paper's start (Sect. 2.1); ``closed-form`` runs Shah's Kronecker
method (OpenCV's ``calibrateRobotWorldHandEye`` algorithm, in numpy:
:func:`shah_closed_form`) on the camera with the most stops, then each Z_d for that X.
"""

from __future__ import annotations

import hashlib
from contextlib import contextmanager
from contextvars import ContextVar

import cv2
import numpy as np

from . import baselines
from ..errors import CalibrationError
from ..model.geometry import average_poses, invert, make_pose
from ..graph.measurements import busiest_camera, loops_per_camera

STARTS = ("closed-form", "identity")


def opencv_robot_world_hand_eye(camera_T_worlds, hand_T_bases,
                                method=cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH):
    """OpenCV's closed form on one camera: the paper's A_i and B_i (lists of (4, 4))
    in, (X, Z) (4, 4) each out (eye-in-hand: world_T_base, camera_T_hand)."""
    if len(camera_T_worlds) < 3:
        raise CalibrationError(
            "closed-form start needs at least 3 stops with a board pose, got"
            f" {len(camera_T_worlds)}")
    A = np.asarray(camera_T_worlds, dtype=np.float64)
    B = np.asarray(hand_T_bases, dtype=np.float64)

    def solve():
        # OpenCV wants (3, 1) translations; 1-D ones trip a gemm assertion.
        r_a = [np.ascontiguousarray(a[:3, :3]) for a in A]
        t_a = [np.ascontiguousarray(a[:3, 3:4]) for a in A]
        r_b = [np.ascontiguousarray(b[:3, :3]) for b in B]
        t_b = [np.ascontiguousarray(b[:3, 3:4]) for b in B]
        r_x, t_x, r_z, t_z = cv2.calibrateRobotWorldHandEye(r_a, t_a, r_b, t_b, method=method)
        return make_pose(r_x, t_x), make_pose(r_z, t_z)

    return _remembered(A, B, str(int(method)), solve)


def shah_closed_form(camera_T_worlds, hand_T_bases):
    """Shah's closed form on one camera, (X, Z): numpy's (:func:`.baselines.shah`,
    OpenCV's algorithm: its answers to 1e-12 on consistent data, 1e-9 on pairs that fit
    no loop; 4-6x faster at 100-300 stops), OpenCV's own where that one refuses (too
    few stops, a near-singular rotation vector, rank-deficient translations, a
    decomposition that fails), which OpenCV answers or raises on as it always did.  On
    motions that leave X unobservable (rotations about one axis) the two refuse and
    answer on different draws, and no answer means anything: calibrate()'s
    check_motions refuses such data first."""
    A = np.asarray(camera_T_worlds, dtype=np.float64)
    B = np.asarray(hand_T_bases, dtype=np.float64)

    def solve():
        try:
            return baselines.shah(A, B)
        except (CalibrationError, np.linalg.LinAlgError):
            return opencv_robot_world_hand_eye(A, B)

    return _remembered(A, B, "shah", solve)


def _remembered(A: np.ndarray, B: np.ndarray, tag: str, solve):
    """``solve()``, answered once per inputs (byte for byte) and ``tag`` inside
    :func:`remembered_closed_forms`."""
    memo = _REMEMBERED.get()
    if memo is None:
        return solve()
    key = hashlib.blake2b(A.tobytes() + B.tobytes() + str(A.shape + B.shape).encode()
                          + tag.encode(), digest_size=20).digest()
    if key not in memo:
        X, Z = solve()
        memo[key] = (X.copy(), Z.copy())
    return memo[key][0].copy(), memo[key][1].copy()


#: Inside :func:`remembered_closed_forms`: {digest of the inputs: (X, Z)}.
_REMEMBERED: ContextVar[dict | None] = ContextVar("closed_forms", default=None)


@contextmanager
def remembered_closed_forms():
    """Within the block, the closed forms answer the same inputs (byte for byte) once:
    calibrate() asks for the same solve in its preflight and for its start."""
    token = _REMEMBERED.set({})
    try:
        yield
    finally:
        _REMEMBERED.reset(token)


def closed_form_start(loops_per_camera):
    """Shah's closed form (:func:`shah_closed_form`) on the camera with the most stops
    gives X; each Z_d is then the least-squares hand-eye for that X.

    Parameters
    ----------
    loops_per_camera : [(As, Bs)] per camera - the paper's A_i and B_i, (4, 4) each
        (:func:`~rwhe_graph.graph.measurements.loops_per_camera`), dataset units

    Returns
    -------
    (X (4, 4), [Z_d (4, 4) per camera]) in the paper's symbols
    """
    X, _ = shah_closed_form(*loops_per_camera[busiest_camera(loops_per_camera)])
    # Every Z from the same X keeps the start consistent across cameras.
    return X, [hand_eye_given_world(X, a, b) for a, b in loops_per_camera]


def hand_eye_given_world(world_T_base, camera_T_worlds, hand_T_bases):
    """Least-squares Z for a known X: the mean of A_i X B_i^-1 on SE(3)."""
    return average_poses([a @ world_T_base @ invert(b)
                          for a, b in zip(camera_T_worlds, hand_T_bases)])


def identity_start(n_cameras: int):
    return np.eye(4), [np.eye(4) for _ in range(n_cameras)]


def starting_point(loops, n_cameras: int, start: str):
    """(X, [Z_d]) to iterate from: ``"closed-form"`` or ``"identity"``."""
    if start == "identity":
        return identity_start(n_cameras)
    if start == "closed-form":
        return closed_form_start(loops_per_camera(loops, n_cameras))
    raise CalibrationError(f"unknown start {start!r}; use one of {STARTS}")

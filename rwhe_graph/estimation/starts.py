"""Closed-form starting points for the iterative methods.

``identity`` is the paper's start (Sect. 2.1); ``closed-form`` runs Shah's Kronecker
method (OpenCV's ``calibrateRobotWorldHandEye`` algorithm, in numpy:
:func:`shah_closed_form`) on the camera with the most stops, then each Z_d for that X.
A :class:`ClosedForm` is that solve, made once: calibrate() hands it to the convention
checks, which test the loops with it, and then starts from it.
"""

from __future__ import annotations

import re

import cv2
import numpy as np

from ..errors import CalibrationError
from ..graph.measurements import busiest_camera, loops_per_camera
from ..model.geometry import average_poses, invert, make_pose
from . import baselines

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

    # OpenCV wants (3, 1) translations; 1-D ones trip a gemm assertion.
    r_a = [np.ascontiguousarray(a[:3, :3]) for a in A]
    t_a = [np.ascontiguousarray(a[:3, 3:4]) for a in A]
    r_b = [np.ascontiguousarray(b[:3, :3]) for b in B]
    t_b = [np.ascontiguousarray(b[:3, 3:4]) for b in B]
    try:
        r_x, t_x, r_z, t_z = cv2.calibrateRobotWorldHandEye(r_a, t_a, r_b, t_b, method=method)
    except cv2.error as exc:  # "determinant(R) is null" on board poses that do not change
        text = str(exc).strip().splitlines()[-1]
        reason = re.sub(r"^.*error: \(-?\d+:[^)]*\)\s*", "", text).split(" in function")[0]
        raise CalibrationError(
            f"the closed form (OpenCV's calibrateRobotWorldHandEye) failed ({reason}): the"
            " board poses do not change as the robot's do; check that each stop has its own"
            " image (or camera_T_world) and its own robot pose") from None
    return make_pose(r_x, t_x), make_pose(r_z, t_z)


def shah_closed_form(camera_T_worlds, hand_T_bases):
    """Shah's closed form on one camera, (X, Z): numpy's (:func:`.baselines.shah`,
    OpenCV's algorithm, faster: benchmarks/README.md), OpenCV's own where that one
    refuses (too few stops, a near-singular rotation vector, rank-deficient
    translations, a decomposition that fails).  On motions that leave X unobservable no
    answer means anything: calibrate()'s check_motions refuses such data first."""
    A = np.asarray(camera_T_worlds, dtype=np.float64)
    B = np.asarray(hand_T_bases, dtype=np.float64)
    try:
        return baselines.shah(A, B)
    except (CalibrationError, np.linalg.LinAlgError):
        return opencv_robot_world_hand_eye(A, B)


class ClosedForm:
    """Shah's closed form on the camera with the most stops, solved when first asked.

    calibrate() makes one from the loops and hands it to the convention checks (their
    loop test with the poses as given) and to :func:`starting_point`, so the solve runs
    once, where the first of them needs it (its errors are raised there).
    """

    def __init__(self, per_camera):
        self.per_camera = per_camera
        self.busiest = busiest_camera(per_camera)
        self._solved = None

    @classmethod
    def of(cls, loops, n_cameras: int) -> ClosedForm:
        return cls(loops_per_camera(loops, n_cameras))

    def solve(self) -> tuple[np.ndarray, np.ndarray]:
        """(X, Z of the busiest camera), (4, 4) each, the paper's symbols."""
        if self._solved is None:
            self._solved = shah_closed_form(*self.per_camera[self.busiest])
        return self._solved[0].copy(), self._solved[1].copy()


def closed_form_start(loops_per_camera, closed: ClosedForm | None = None):
    """Shah's closed form (:func:`shah_closed_form`) on the camera with the most stops
    gives X; each Z_d is then the least-squares hand-eye for that X.

    Parameters
    ----------
    loops_per_camera : [(As, Bs)] per camera - the paper's A_i and B_i, (4, 4) each
        (:func:`~rwhe_graph.graph.measurements.loops_per_camera`), dataset units
    closed : that closed form, when it is already made (of these loops)

    Returns
    -------
    (X (4, 4), [Z_d (4, 4) per camera]) in the paper's symbols
    """
    X, _ = (closed or ClosedForm(loops_per_camera)).solve()
    # Every Z from the same X keeps the start consistent across cameras.
    return X, [hand_eye_given_world(X, a, b) for a, b in loops_per_camera]


def hand_eye_given_world(world_T_base, camera_T_worlds, hand_T_bases):
    """Least-squares Z for a known X: the mean of A_i X B_i^-1 on SE(3)."""
    return average_poses([a @ world_T_base @ invert(b)
                          for a, b in zip(camera_T_worlds, hand_T_bases)])


def identity_start(n_cameras: int):
    return np.eye(4), [np.eye(4) for _ in range(n_cameras)]


def starting_point(loops, n_cameras: int, start: str, closed: ClosedForm | None = None):
    """(X, [Z_d]) to iterate from: ``"closed-form"`` (``closed``: its solve, when made)
    or ``"identity"``."""
    if start == "identity":
        return identity_start(n_cameras)
    if start == "closed-form":
        per_camera = closed.per_camera if closed is not None else \
            loops_per_camera(loops, n_cameras)
        return closed_form_start(per_camera, closed)
    raise CalibrationError(f"unknown start {start!r}; use one of {STARTS}")

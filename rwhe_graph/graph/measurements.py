"""From a problem to the graph's measurements, in the paper's symbols (via frames.py)."""

from __future__ import annotations

import numpy as np

from ..errors import CalibrationError
from ..model.problem import MIN_STOPS, Problem
from .builders import ImageCorners, Loop


def robot_poses(problem: Problem) -> list[np.ndarray]:
    """The paper's B_i of every stop (frames: ``problem.mount.B``)."""
    return [problem.mount.robot_pose(s.hand_T_base) for s in problem.stops]


def loops_of(problem: Problem) -> list[Loop]:
    """One loop (A_i, B_i) per camera and stop where the camera has a board pose."""
    robot = robot_poses(problem)
    return [Loop(d, problem.stops[i].observations[name].camera_T_world, robot[i], i)
            for d, name in enumerate(problem.camera_names) for i in problem.pose_stops(name)]


def corner_images(problem: Problem) -> list[ImageCorners]:
    """One entry per image with detected points: its camera, B_i, pixels and board points."""
    robot = robot_poses(problem)
    points = problem.board.points
    return [ImageCorners(d, robot[i], obs.corners, points[obs.point_ids], i)
            for d, name in enumerate(problem.camera_names) for i in problem.corner_stops(name)
            for obs in [problem.stops[i].observations[name]]]


def loops_per_camera(loops: list[Loop], n_cameras: int):
    """[(As, Bs)] per camera: each camera's A_i and B_i (lists of (4, 4)), stop order."""
    return [([lp.A for lp in loops if lp.camera == d], [lp.B for lp in loops if lp.camera == d])
            for d in range(n_cameras)]


def busiest_camera(per_camera) -> int:
    """The camera with the most stops: the one a single-camera method takes X from."""
    return int(np.argmax([len(As) for As, _ in per_camera]))


def require_stops(problem: Problem, corners: bool = False) -> None:
    """Every camera needs a board pose (``corners``: detected corners) at MIN_STOPS stops
    or more; the one place that says so."""
    for name in problem.camera_names:
        count = len(problem.corner_stops(name) if corners else problem.pose_stops(name))
        if count < MIN_STOPS:
            what = "detected corners" if corners else "a board pose"
            raise CalibrationError(
                f"{problem.source}: camera {name} has {count} stops with {what};"
                f" at least {MIN_STOPS} are needed")

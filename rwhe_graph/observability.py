"""Robot motions that leave X or Z unobservable, detected before any solve."""

from __future__ import annotations

import numpy as np

from .errors import CalibrationError
from .geometry import rotation_angle_deg
from .problem import Problem


def check_motions(problem: Problem) -> None:
    """Raise when AX = ZB cannot be solved: it needs relative rotations about at least
    two distinct axes."""
    rotations = [s.hand_T_base[:3, :3] for s in problem.stops]
    axes = []
    for r in rotations[1:]:
        rel = r @ rotations[0].T
        if rotation_angle_deg(rel) > 1.0:
            axis = np.array([rel[2, 1] - rel[1, 2], rel[0, 2] - rel[2, 0], rel[1, 0] - rel[0, 1]])
            if np.linalg.norm(axis) > 1e-9:
                axes.append(axis / np.linalg.norm(axis))
    if not axes:
        raise CalibrationError(
            f"{problem.source}: the robot never rotates by more than 1 degree between stops;"
            " X and Z are unobservable. Record stops with varied hand orientations")
    spread = max(np.degrees(np.arccos(min(1.0, abs(a @ b)))) for a in axes for b in axes)
    if spread < 5.0:
        raise CalibrationError(
            f"{problem.source}: all robot rotations share one axis (spread {spread:.1f} deg);"
            " the rotation about it leaves X and Z unobservable. Add stops that rotate the hand"
            " about at least two different axes")

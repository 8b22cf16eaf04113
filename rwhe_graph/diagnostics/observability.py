"""Robot motions that leave X or Z unobservable (refused) or weakly observable (warned).

Two views of the same question:

- before solving, from the robot's rotations alone (:func:`check_motions`, O(N)):
  ``A X = Z B`` needs relative rotations about at least two distinct axes;
- after solving, from the information matrix (:func:`weak_directions`): the
  covariance of X and each Z_d says which direction the data pin down worst.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from ..errors import CalibrationError
from ..model.problem import Problem

#: Below this largest relative rotation the robot "never rotates".
MIN_ROTATION_DEG = 1.0
#: Out-of-axis rotation (RMS over stops) below which the motions share one axis.
MIN_SECOND_AXIS_DEG = 0.2
#: Weak, warned: largest relative rotation, out-of-axis RMS rotation, stop count.
WEAK_ROTATION_DEG = 10.0
WEAK_SECOND_AXIS_DEG = 3.0
FEW_STOPS = 6


@dataclass(frozen=True)
class MotionSpread:
    """The robot's rotations relative to its first stop (hand frame of that stop).

    max_angle_deg : largest relative rotation; principal_deg : (3,) RMS rotation about
    each principal axis, largest first; axes : (3, 3) those axes as columns.
    """

    max_angle_deg: float
    principal_deg: np.ndarray
    axes: np.ndarray


def motion_spread(problem: Problem) -> MotionSpread:
    """Principal rotations of every stop relative to the first, in O(N).

    Rotation vectors come from the log map, which is exact up to 180 degrees (the
    axis of R - R^T vanishes there).  If all of them share one axis, so does every
    pairwise relative motion: the first stop is a sufficient reference.
    """
    R0 = problem.stops[0].hand_T_base[:3, :3]
    vectors = np.array([gtsam.Rot3.Logmap(gtsam.Rot3(s.hand_T_base[:3, :3] @ R0.T))
                        for s in problem.stops[1:]])
    scatter = vectors.T @ vectors / len(vectors)
    eigvals, eigvecs = np.linalg.eigh(scatter)
    order = np.argsort(eigvals)[::-1]
    principal = np.degrees(np.sqrt(np.maximum(eigvals[order], 0.0)))
    return MotionSpread(float(np.degrees(np.linalg.norm(vectors, axis=1).max())), principal,
                        eigvecs[:, order])


def check_motions(problem: Problem) -> list[str]:
    """Raise when the robot's rotations leave X and Z unobservable; return warnings when
    they leave them weakly observable (what to add is in each message)."""
    spread = motion_spread(problem)
    if spread.max_angle_deg < MIN_ROTATION_DEG:
        raise CalibrationError(
            f"{problem.source}: the robot never rotates by more than {MIN_ROTATION_DEG:g}"
            " degree between stops; X and Z are unobservable. Record stops with varied hand"
            " orientations")
    axis = np.round(spread.axes[:, 0], 2).tolist()
    if spread.principal_deg[1] < MIN_SECOND_AXIS_DEG:
        raise CalibrationError(
            f"{problem.source}: all robot rotations share one axis ({axis} in the first"
            f" stop's hand frame; {spread.principal_deg[1]:.2f} deg RMS about any other);"
            " the rotation about it leaves X and Z unobservable. Add stops that rotate the"
            " hand about at least two different axes")
    warnings = []
    if spread.max_angle_deg < WEAK_ROTATION_DEG:
        warnings.append(
            f"the robot's orientations differ by at most {spread.max_angle_deg:.1f} deg; X and"
            " Z are weakly observable. Add stops that tilt the hand by 20-40 deg about two or"
            " more axes")
    elif spread.principal_deg[1] < WEAK_SECOND_AXIS_DEG:
        warnings.append(
            f"the robot rotates mostly about one axis ({axis} in the first stop's hand frame;"
            f" {spread.principal_deg[1]:.1f} deg RMS about any other); X and Z are weakly"
            " observable about it. Add stops that rotate the hand by 20 deg or more about an"
            " axis perpendicular to it")
    if len(problem.stops) < FEW_STOPS:
        warnings.append(f"only {len(problem.stops)} robot stops; {FEW_STOPS * 2} or more with"
                        " varied orientations give a calibration you can trust")
    return warnings


#: A direction whose 1-sigma exceeds these is reported (rotation, translation in board
#: squares), and so is one the data pin down this many times worse than the best.
WEAK_SIGMA_DEG = 0.5
WEAK_SIGMA_SQUARES = 0.2
WEAK_CONDITION = 30.0


def weak_directions(covariance, scale: float, units: str = "units") -> list[str]:
    """Warnings for unknowns with a poorly constrained rotation or translation direction.

    ``covariance``: {"X": (6, 6), "Z0": ...} in the [rot rad, trans] tangent; ``scale``:
    a typical length of the board (dataset units) to judge translations by.
    """
    advice = {"rotation": "add stops that rotate the hand about axes perpendicular to it",
              "translation": "add stops with larger rotations about other axes (a"
                             " translation along the rotation axis is fixed only by them)"}
    warnings = []
    for name, block in covariance.items():
        for part, sl, unit, limit, to_unit in (
                ("rotation", slice(0, 3), "deg", WEAK_SIGMA_DEG, np.degrees),
                ("translation", slice(3, 6), units, WEAK_SIGMA_SQUARES * scale, float)):
            eigvals, eigvecs = np.linalg.eigh(np.asarray(block)[sl, sl])
            sigmas = np.sqrt(np.maximum(eigvals, 0.0))
            worst, best = sigmas[-1], max(sigmas[0], 1e-300)
            if to_unit(worst) > limit or worst / best > WEAK_CONDITION:
                direction = np.round(eigvecs[:, -1], 2).tolist()
                warnings.append(
                    f"{name} {part} is poorly constrained along {direction} (1-sigma"
                    f" {to_unit(worst):.3g} {unit}, {worst / best:.0f}x the best direction);"
                    f" {advice[part]}")
    return warnings

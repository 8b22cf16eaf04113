"""Does the robot's error follow its configuration?  A test without joint readings.

Given a calibration, each stop's images imply where the hand was (``Z_d^-1 A_i X``, the
camera's board pose through the calibrated chain); against the robot's reported pose
that is a correction per stop, in the hand frame.  A robot whose error is random per
stop gives corrections that nothing predicts; an arm whose kinematics are off (zero
offsets, link lengths) gives corrections that are smooth functions of where the hand
is.  Each of the six axes is regressed on the hand's position and orientation (seven
columns with a constant).  An axis is structured when the regression's F test rejects
"no dependence" at :data:`ALPHA` (over the six axes, Bonferroni) and its leave-one-out
R^2 (from the hat matrix: no refit) is positive: a new stop's configuration predicts
part of it.  Random corrections give R^2 near or below zero; the real KUKA set's
0.86-0.98 (benchmarks/README.md).  Each stop's correction carries its images' own pose
error (a single view's depth errs by millimetres), so a small systematic error under a
noisy board pose needs many stops to show.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from ..estimation.stats import f_sf
from ..model.geometry import average_poses, invert
from ..model.problem import Problem

#: The false-alarm rate of the whole test (six axes).
ALPHA = 1e-3
#: Fewer stops than this leave the seven-column regression nothing to test.
MIN_STOPS_TESTED = 14
AXES = ("rotation x", "rotation y", "rotation z", "translation x", "translation y",
        "translation z")


@dataclass(frozen=True)
class Structure:
    """What the test found.

    Attributes
    ----------
    r2 : per axis (hand frame; rotation then translation) the leave-one-out R^2
    p : per axis the F test's p-value of "the configuration predicts nothing"
    structured : per axis the RMS of the part the configuration predicts (rad, then
        dataset units)
    stops : how many stops were tested
    """

    r2: tuple[float, ...]
    structured: tuple[float, ...]
    stops: int
    p: tuple[float, ...] = (1.0,) * 6

    def _axes(self) -> list[int]:
        return [k for k in range(6) if self.p[k] < ALPHA / 6 and self.r2[k] > 0]

    @property
    def systematic(self) -> bool:
        return self.stops >= MIN_STOPS_TESTED and bool(self._axes())

    def text(self, units: str) -> str:
        """The axes that depend on the configuration, with their size."""
        parts = []
        for k in sorted(self._axes(), key=lambda k: -self.r2[k]):
            size = f"{np.degrees(self.structured[k]):.3g} deg" if k < 3 else \
                f"{self.structured[k]:.3g} {units}"
            parts.append(f"{AXES[k]} R^2 {self.r2[k]:.2f} ({size} RMS, p {self.p[k]:.1g})")
        return ", ".join(parts)

    def to_dict(self) -> dict:
        return {"leave_one_out_r2": dict(zip(AXES, self.r2)), "p": dict(zip(AXES, self.p)),
                "structured_rms": dict(zip(AXES, self.structured)),
                "meaning": "how much of the robot's pose error the images imply (hand frame)"
                           " the hand's position and orientation predict at a stop left out;"
                           " rotation in rad, translation in dataset units",
                "stops": self.stops, "systematic": self.systematic}


def corrections(problem: Problem, X: np.ndarray, Zs: list[np.ndarray], robot=None):
    """Per stop with a board pose: (base_T_hand reported (4, 4), the correction xi (6,) in
    the hand frame that takes the reported hand to where the images put it); ``robot``
    (a calibrated kinematics, ``hand_T_base(joints)``): its hand poses instead of the
    reported ones."""
    mount = problem.mount
    out = []
    for stop in problem.stops:
        reported = stop.hand_T_base if robot is None else robot.hand_T_base(stop.joints)
        implied = [mount.hand_T_base(invert(Zs[d]) @ stop.observations[name].camera_T_world
                                     @ X)
                   for d, name in enumerate(problem.camera_names)
                   if name in stop.observations
                   and stop.observations[name].camera_T_world is not None]
        if not implied:
            continue
        hand_T_base = average_poses(implied) if len(implied) > 1 else implied[0]
        base_T_hand = invert(reported)
        # base_T_hand_reported @ Exp(xi) = base_T_hand_implied: xi in the hand frame.
        xi = gtsam.Pose3.Logmap(gtsam.Pose3(reported @ invert(hand_T_base)))
        out.append((base_T_hand, np.asarray(xi)))
    return out


def structure_of(problem: Problem, X: np.ndarray, Zs: list[np.ndarray],
                 robot=None) -> Structure:
    """The leave-one-out regression of the module docstring on a calibration (``robot``:
    against the calibrated kinematics' poses, as :func:`corrections`)."""
    found = corrections(problem, X, Zs, robot)
    n = len(found)
    if n < MIN_STOPS_TESTED:
        return Structure((0.0,) * 6, (0.0,) * 6, n)
    poses = np.array([p for p, _ in found])
    xi = np.array([x for _, x in found])
    mean_R = average_poses(list(poses))[:3, :3]
    rotations = np.array([gtsam.Rot3.Logmap(gtsam.Rot3(mean_R.T @ p[:3, :3]))
                          for p in poses])
    positions = poses[:, :3, 3]
    spread = positions.std(axis=0)
    features = np.column_stack([np.ones(n), (positions - positions.mean(axis=0))
                                / np.where(spread > 0, spread, 1.0), rotations])
    # Leave-one-out residuals e_i / (1 - h_ii) from the hat matrix, all axes at once.
    pinv = np.linalg.pinv(features)
    hat = features @ pinv
    fitted = hat @ xi
    leverage = np.clip(np.diag(hat), 0.0, 1.0 - 1e-9)
    loo = (xi - fitted) / (1.0 - leverage)[:, None]
    total = np.sum((xi - xi.mean(axis=0)) ** 2, axis=0)
    r2 = 1.0 - np.sum(loo ** 2, axis=0) / np.where(total > 0, total, np.inf)
    structured = np.sqrt(np.mean((fitted - xi.mean(axis=0)) ** 2, axis=0))
    explained = np.sum((fitted - xi.mean(axis=0)) ** 2, axis=0)
    residual = np.sum((xi - fitted) ** 2, axis=0)
    columns = np.linalg.matrix_rank(features)
    p = [f_sf((e / (columns - 1)) / (r / (n - columns)), columns - 1, n - columns)
         if r > 0 else 0.0 for e, r in zip(explained, residual)]
    return Structure(tuple(float(v) for v in r2), tuple(float(v) for v in structured), n,
                     tuple(float(v) for v in p))




def warning(structure: Structure | None, switched: str | None, units: str,
            widened: bool = False) -> str | None:
    """The warning a systematic robot error earns (None without evidence): what showed
    it (``switched``: the default's choice of another method by held-out stops), what
    it means for the sigmas, and what to do."""
    evidence = []
    if structure is not None and structure.systematic:
        evidence.append("the pose errors the images imply follow the arm's configuration"
                        f" ({structure.text(units)}, leave-one-out)")
    if switched:
        evidence.append(switched)
    if not evidence:
        return None
    sigmas = ("the sigmas were widened to the held-out folds' spread, which still leaves"
              " out any error all stops share" if widened else
              "the sigmas describe repeatability in this workspace, not accuracy")
    return ("the robot's error looks systematic (it depends on where the arm is, not on"
            " chance): " + "; ".join(evidence) + f"; {sigmas}: give the robot's joint"
            " readings and its kinematic model (dataset.json \"robot\" and per stop"
            " \"joints\") to calibrate the arm with the rest, or spread the stops over the"
            " workspace")


#: A robot error estimated below this share of a board square is no error to speak of.
NEGLIGIBLE_SQUARES = 1e-3


def caveat(noise, scale: float, units: str) -> str | None:
    """Where the robot's error was estimated (the joint method) without joint readings:
    what a systematic error of that size would do, which the images cannot show apart
    from a random one.  None where it was given, or is negligible."""
    if noise is None or not noise.robot_estimated \
            or noise.robot_translation < NEGLIGIBLE_SQUARES * scale:
        return None
    rot_deg, trans = noise.robot_option()
    return (f"the robot's pose error (estimated {rot_deg:.2g} deg / {trans:.2g} {units} a"
            " stop) is taken as random; on an arm whose kinematics are not calibrated such"
            " error is systematic (it repeats with the configuration), and a systematic"
            " error of that size biases X and Z by about as much, beyond their sigmas; the"
            " images cannot tell the two apart: give the robot's joint readings and its"
            " kinematic model (dataset.json \"robot\" and per stop \"joints\") to calibrate"
            " the arm with the rest")


__all__ = ["ALPHA", "MIN_STOPS_TESTED", "NEGLIGIBLE_SQUARES", "Structure", "caveat",
           "corrections", "structure_of", "warning"]

"""The typed result of one calibration: named frames, metrics, covariance, timing.

``Result.to_json()`` is the ``result.json`` contract (README "Result file");
``Result.summary()`` the text the CLI prints.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from .diagnostics.metrics import UNITS, Metrics, reprojection_residuals
from .diagnostics.systematic import Structure
from .estimation.estimates import Covariance, NoiseLevels, Outliers
from .model.frames import Mount
from .model.geometry import invert, rotation_angle_deg
from .model.problem import Problem
from .result_file import NamedFrames, SavedResult, read_result, summary
from .selection import Selection
from .vision.detect import DetectionReport


@dataclass(frozen=True)
class Timing:
    """Seconds: detection, intrinsics (calibrateCamera + PnP), solve (graph building and
    the optimiser, all stages), total (the whole call); ``stages``: every stage of the
    call (load, detection, checks, start, solve, intrinsics_uncertainty, metrics,
    outliers, covariance), wall seconds each."""

    detection: float
    intrinsics: float
    solve: float
    total: float
    solve_stages: dict[str, float] = field(default_factory=dict)
    stages: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"detection": self.detection, "intrinsics": self.intrinsics, "solve": self.solve,
                "solve_stages": self.solve_stages, "stages": self.stages, "total": self.total}


@dataclass(frozen=True)
class OptimizerReport:
    """The last optimiser stage: iterations, gtsam errors (0.5 * whitened sum of squares)
    and, when recorded, the path [(iteration, X, [Z_d], error)]."""

    iterations: int = 0
    initial_error: float = float("nan")
    final_error: float = float("nan")
    history: list = field(default_factory=list, repr=False)

    def to_dict(self) -> dict:
        """result.json's ``optimizer``; an error the method did not record is null, with
        the reason beside it (``initial_error_note``, ``final_error_note``)."""
        doc = {"iterations": self.iterations}
        for key in ("initial_error", "final_error"):
            value = getattr(self, key)
            doc[key] = float(value) if np.isfinite(value) else None
            if doc[key] is None:
                doc[f"{key}_note"] = self._why_missing(key)
        return doc

    def _why_missing(self, key: str) -> str:
        if self.iterations == 0:
            return "a closed-form method: no optimiser ran"
        if key == "initial_error":
            # The joint and kinematic methods re-weight their graph between LM runs
            # (variance components, outlier tests): each run starts on another graph.
            return ("the method ran the optimiser on several re-weighted graphs; no one"
                    " initial error describes them (final_error is the last graph's)")
        return "the method did not record it"


@dataclass(frozen=True)
class RobotCorrection:
    """How far a method moved one stop's robot pose (joint, kinematic).

    Attributes
    ----------
    hand_T_base : (4, 4) the pose it estimated (base -> hand), dataset units
    rotation_deg : angle of held_T_estimated (the held hand -> the estimated one), degrees
    translation_hand : (3,) the estimated hand's origin in the held hand's frame, dataset
        units
    """

    hand_T_base: np.ndarray
    rotation_deg: float
    translation_hand: np.ndarray

    @classmethod
    def between(cls, held_hand_T_base: np.ndarray, hand_T_base: np.ndarray) -> RobotCorrection:
        """The correction from the held pose to the estimated one (both (4, 4) hand_T_base)."""
        # base_T_hand_held^-1 @ base_T_hand_estimated: the estimated hand in the held one.
        held_T_estimated = held_hand_T_base @ invert(hand_T_base)
        return cls(np.asarray(hand_T_base, dtype=float),
                   rotation_angle_deg(held_T_estimated[:3, :3]),
                   held_T_estimated[:3, 3].copy())

    @property
    def translation(self) -> float:
        """Length of the correction's translation, dataset units."""
        return float(np.linalg.norm(self.translation_hand))


@dataclass(frozen=True, repr=False, kw_only=True)
class Result(NamedFrames):
    """One calibration.

    The unknowns are held in the paper's symbols (``X``, ``Z``; frames per
    ``mount``: see :mod:`rwhe_graph.model.frames`) and read by their names:
    eye-in-hand ``world_T_base`` and ``camera_T_hand``, eye-to-hand
    ``hand_T_board`` and ``camera_T_base`` (``frames()`` gives them all).

    Attributes
    ----------
    method : str
    problem : Problem - after detection (with refined intrinsics for rp2)
    X : (4, 4) array - the paper's X, dataset units
    Z : list of (4, 4) arrays - the paper's Z_d per camera, dataset units
    metrics : Metrics
    covariance : Covariance or None
    timing : Timing
    optimizer : OptimizerReport
    detection : DetectionReport or None (no images)
    start : "closed-form", "identity" or None (closed-form methods)
    triangulated : (n, 3) array or None - target points triangulated for rae
    warnings : what makes this calibration less trustworthy, each with what to do
    noise : NoiseLevels the solution was weighted with (joint), or None
    outliers : Outliers - what did not fit
    selection : how ``auto`` chose the method (held-out stops), or None
    systematic : the test of the robot's error against its configuration, or None
    robot : the robot's kinematics as calibrated (the kinematic method), or None
    estimated_robot_poses : {stop: (4, 4) B_i} the method estimated, or None

    :func:`read_result` reads ``result.json`` back (a :class:`SavedResult`: the frames,
    intrinsics, sigmas and the rest, without the problem).
    """

    method: str
    problem: Problem
    X: np.ndarray
    Z: list[np.ndarray]
    metrics: Metrics
    covariance: Covariance | None
    timing: Timing
    optimizer: OptimizerReport = field(default_factory=OptimizerReport)
    detection: DetectionReport | None = None
    start: str | None = "closed-form"
    triangulated: np.ndarray | None = None
    warnings: list[str] = field(default_factory=list)
    noise: NoiseLevels | None = None
    outliers: Outliers = field(default_factory=Outliers)
    selection: Selection | None = None
    systematic: Structure | None = None
    robot: object | None = None

    #: {stop: B_i (4, 4)} the method estimated (joint, kinematic: each stop's pose is a
    #: variable), the paper's B (frames ``mount.B``); None where the method takes the
    #: robot's poses as they are
    estimated_robot_poses: dict[int, np.ndarray] | None = None

    # -- named frames (NamedFrames: frames(), world_T_base, camera_T_hand, ...) -----

    @property
    def mount(self) -> Mount:
        return self.problem.mount

    @property
    def intrinsics(self) -> list[tuple[np.ndarray | None, np.ndarray | None]]:
        """[(K (3, 3), dist (5,))] per camera, pixels."""
        return [(c.K, c.dist) for c in self.problem.cameras]

    @property
    def camera_names(self) -> list[str]:
        """The cameras' names, in the order of ``Z``."""
        return self.problem.camera_names

    @property
    def units(self) -> str:
        """The problem's length unit."""
        return self.problem.units

    def robot_poses(self) -> list[np.ndarray]:
        """The paper's B_i the calibration holds for each stop (frames: ``mount.B``): the
        robot's reported poses, or with calibrated kinematics the corrected kinematics at
        the joint readings."""
        if self.robot is not None:
            return [self.mount.robot_pose(self.robot.hand_T_base(s.joints))
                    for s in self.problem.stops]
        return [self.mount.robot_pose(s.hand_T_base) for s in self.problem.stops]

    def robot_corrections(self) -> dict[int, RobotCorrection]:
        """{stop: RobotCorrection}: how far the method moved each stop's robot pose from the
        one :meth:`robot_poses` holds (empty where it estimated none)."""
        if not self.estimated_robot_poses:
            return {}
        held = self.robot_poses()
        return {int(i): RobotCorrection.between(self.mount.hand_T_base(held[i]),
                                                self.mount.hand_T_base(B))
                for i, B in sorted(self.estimated_robot_poses.items())}

    def reprojection_residuals(self, estimated: bool = False) -> list[dict[int, np.ndarray]]:
        """Per camera, {stop: (k,) pixel distances between the detected corners and their
        reprojections through the chain Z_d B_i X^-1}: B_i the robot's poses
        (:meth:`robot_poses`), or with ``estimated`` those the method estimated (empty
        dicts where it estimated none).  A camera without intrinsics or corners: {}."""
        p = self.problem
        robot = (self.estimated_robot_poses or {}) if estimated else \
            dict(enumerate(self.robot_poses()))
        points = p.board.points
        out = []
        for d, cam in enumerate(p.cameras):
            stops = [i for i in p.corner_stops(cam.name) if i in robot]
            if cam.K is None or not stops:
                out.append({})
                continue
            seen = [p.stops[i].observations[cam.name] for i in stops]
            residuals = reprojection_residuals(cam.K, cam.dist, self.X, self.Z[d],
                                               [robot[i] for i in stops],
                                               [o.corners for o in seen],
                                               [points[o.point_ids] for o in seen])
            out.append(dict(zip(map(int, stops), residuals)))
        return out

    # -- output ----------------------------------------------------------------------

    @staticmethod
    def from_json(doc: dict | str | os.PathLike, source: str = "result.json") -> SavedResult:
        """A result.json read back (a document, or a file's path): a :class:`SavedResult`
        (the answer alone, in the same names: a Result also holds the problem it was
        solved on, which the file does not)."""
        if isinstance(doc, dict):
            return SavedResult.from_json(doc, source)
        return read_result(doc)

    def to_json(self) -> dict:
        """The ``result.json`` document (nested lists, row-major, dataset units)."""
        p = self.problem
        doc = {"method": self.method, "mount": p.mount.name, "units": p.units,
               "cameras": p.camera_names, "start": self.start}
        if p.mount_from != "given":  # said by a file beside, a flag, or the loop fit
            doc["mount_from"] = p.mount_from
        if p.reading is not None:
            doc["reading"] = p.reading
        doc.update(p.mount.unknowns_document(self.X, self.Z))
        doc["intrinsics"] = [{"K": K.tolist() if K is not None else None,
                              "dist": dist.tolist() if dist is not None else None}
                             for K, dist in self.intrinsics]
        doc["metrics"] = self.metrics.to_dict()
        if self.covariance is not None:
            doc["covariance"] = self.covariance.to_dict()
        # ground_truth.json's unknown (null) entries were skipped: each with its note
        doc["warnings"] = list(self.warnings) + list((p.ground_truth or {}).get("_skipped", []))
        doc["outliers"] = self.outliers.to_dict()
        if self.noise is not None:
            doc["noise"] = self.noise.to_dict()
        if self.selection is not None:
            doc["selection"] = self.selection.to_dict()
        if self.systematic is not None and self.systematic.stops:
            doc["systematic"] = self.systematic.to_dict()
        if self.robot is not None:
            doc["robot"] = self.robot.to_dict()
        if self.estimated_robot_poses:
            doc["estimated_robot_poses"] = self._estimated_document()
        doc["optimizer"] = self.optimizer.to_dict()
        doc["timing_s"] = self.timing.to_dict()
        if self.detection is not None:
            doc["detection"] = {r.name: {"found_stops": r.found, "missing_images": r.missing,
                                         "internal_found": r.internal_found,
                                         "calibration_rms_px": r.calibration_rms_px,
                                         "intrinsics_from": r.intrinsics_from,
                                         "rejected": r.rejected,
                                         "pnp_rms_px": r.pnp_rms_px}
                                for r in self.detection.cameras}
        return doc

    def _estimated_document(self) -> dict:
        """result.json's ``estimated_robot_poses``: per stop the pose and its correction."""
        held = ("the calibrated kinematics at the joint readings" if self.robot is not None
                else "the robot's reported poses")
        return {"relative_to": held,
                "meaning": "per stop the hand_T_base the method estimated, and its correction"
                           f" from {held}: base_T_hand_held @ held_T_estimated ="
                           " base_T_hand_estimated; rotation_deg its angle, translation its"
                           " length (dataset units), translation_hand its vector in the"
                           " held hand's frame",
                "stops": [{"stop": i, "hand_T_base": c.hand_T_base.tolist(),
                           "rotation_deg": c.rotation_deg, "translation": c.translation,
                           "translation_hand": c.translation_hand.tolist()}
                          for i, c in self.robot_corrections().items()]}

    def summary(self) -> str:
        """What the CLI prints: the named frames, the metrics with units, the timing."""
        return summary(self.to_json())

    def __repr__(self) -> str:
        rmse = "/".join("-" if v is None else f"{v:.3g}" for v in self.metrics.rrmse_px)
        return (f"<Result {self.method} {self.mount.name}: {len(self.Z)} camera(s),"
                f" {len(self.problem.stops)} stops, rrmse {rmse} px, e_R2"
                f" {self.metrics.e_R2_deg:.3g} deg, e_t {self.metrics.e_t:.3g}"
                f" {self.problem.units}>")


__all__ = ["Covariance", "OptimizerReport", "Result", "RobotCorrection", "SavedResult", "Timing",
           "UNITS", "read_result", "summary"]

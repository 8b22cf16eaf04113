"""The typed result of one calibration: named frames, metrics, covariance, timing.

``Result.to_json()`` is the ``result.json`` contract (README "Result file");
``Result.summary()`` the text the CLI prints.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .diagnostics.metrics import UNITS, Metrics
from .diagnostics.systematic import Structure
from .estimation.estimates import Covariance, NoiseLevels, Outliers
from .model.frames import Mount
from .model.frames import mount as mount_named
from .model.problem import Problem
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
        return {"iterations": self.iterations, "initial_error": self.initial_error,
                "final_error": self.final_error}


@dataclass(frozen=True, repr=False, kw_only=True)
class Result:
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

    # -- named frames ----------------------------------------------------------------

    @property
    def mount(self) -> Mount:
        return self.problem.mount

    def frames(self) -> dict:
        """The unknowns by name: ``{x_name: (4, 4), z_name: [(4, 4) per camera]}``."""
        return {self.mount.x_name: self.mount.named_x(self.X),
                self.mount.z_name: [self.mount.named_z(z) for z in self.Z]}

    def _named(self, name: str):
        frames = self.frames()
        if name not in frames:
            raise AttributeError(f"a {self.mount.name} result has {' and '.join(frames)},"
                                 f" not {name}")
        return frames[name]

    @property
    def world_T_base(self) -> np.ndarray:
        """(4, 4) robot base -> world (board), eye-in-hand only."""
        return self._named("world_T_base")

    @property
    def camera_T_hand(self) -> list[np.ndarray]:
        """[(4, 4) hand -> camera d], eye-in-hand only."""
        return self._named("camera_T_hand")

    @property
    def hand_T_board(self) -> np.ndarray:
        """(4, 4) board -> hand, eye-to-hand only."""
        return self._named("hand_T_board")

    @property
    def camera_T_base(self) -> list[np.ndarray]:
        """[(4, 4) robot base -> camera d], eye-to-hand only."""
        return self._named("camera_T_base")

    @property
    def intrinsics(self) -> list[tuple[np.ndarray | None, np.ndarray | None]]:
        """[(K (3, 3), dist (5,))] per camera, pixels."""
        return [(c.K, c.dist) for c in self.problem.cameras]

    def robot_poses(self) -> list[np.ndarray]:
        """The paper's B_i the calibration holds for each stop (frames: ``mount.B``): the
        robot's reported poses, or with calibrated kinematics the corrected kinematics at
        the joint readings."""
        if self.robot is not None:
            return [self.mount.robot_pose(self.robot.hand_T_base(s.joints))
                    for s in self.problem.stops]
        return [self.mount.robot_pose(s.hand_T_base) for s in self.problem.stops]

    # -- output ----------------------------------------------------------------------

    def to_json(self) -> dict:
        """The ``result.json`` document (nested lists, row-major, dataset units)."""
        p = self.problem
        doc = {"method": self.method, "mount": p.mount.name, "units": p.units,
               "cameras": p.camera_names, "start": self.start}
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

    def summary(self) -> str:
        """What the CLI prints: the named frames, the metrics with units, the timing."""
        return summary(self.to_json())

    def __repr__(self) -> str:
        rmse = "/".join("-" if v is None else f"{v:.3g}" for v in self.metrics.rrmse_px)
        return (f"<Result {self.method} {self.mount.name}: {len(self.Z)} camera(s),"
                f" {len(self.problem.stops)} stops, rrmse {rmse} px, e_R2"
                f" {self.metrics.e_R2_deg:.3g} deg, e_t {self.metrics.e_t:.3g}"
                f" {self.problem.units}>")


def _matrix_text(name: str, matrix) -> str:
    rows = "\n".join("   " + " ".join(f"{v:12.6f}" for v in row) for row in np.asarray(matrix))
    return f"{name}\n{rows}"


def summary(doc: dict) -> str:
    """The summary of a ``result.json`` document."""
    start = f", start: {doc['start']}" if doc["start"] else ""
    units = doc["units"]
    lines = [f"method {doc['method']} ({doc['mount']}{start}), units {units}"]
    chosen = doc.get("selection")
    if chosen:
        scores = ", ".join(f"{m} {c['total_rms_px']:.3g}" for m, c in chosen["candidates"].items()
                           if c.get("total_rms_px") is not None)
        lines.append(f"auto chose {chosen['method']}: {chosen['reason']}; held-out RMS px:"
                     f" {scores}")
    m = mount_named(doc["mount"])
    lines.append(_matrix_text(f"{m.x_name} ({m.symbol(m.x_name)})", doc[m.x_name]))
    for name, z in zip(doc["cameras"], doc[m.z_name]):
        lines.append(_matrix_text(f"{m.z_name} ({m.symbol(m.z_name)}) {name}", z))
    met = doc["metrics"]
    estimated = met.get("rrmse_estimated_robot_px") or [None] * len(doc["cameras"])
    for name, value, own in zip(doc["cameras"], met["rrmse_px"], estimated):
        lines.append(f"reprojection RMSE {name}: "
                     + ("n/a (no corners)" if value is None else f"{value:.4f} px")
                     + ("" if own is None else f" through the robot's poses, {own:.4f} px"
                        " through the poses the method estimated"))
    left_out = met.get("rae_left_out") or 0
    lines.append(f"e_R2 {met['e_R2_deg']:.4f} deg   e_t {met['e_t']:.4f} {units}   rae "
                 + ("n/a" if met.get("rae") is None else f"{met['rae']:.4f} {units}")
                 + (f" ({left_out} points could not be triangulated)" if left_out else "")
                 + "   (loop rotation / translation errors, triangulation error)")
    cov = doc.get("covariance")
    if cov:
        for name in cov["sigma"]:
            s = np.asarray(cov["sigma"][name])
            lines.append(f"1-sigma {name}: rotation {np.degrees(s[:3]).round(4).tolist()} deg,"
                         f" translation {s[3:].round(4).tolist()} {units}")
        if cov.get("basis"):
            lines.append(f"(sigmas: {cov['basis']}; intrinsics {cov['intrinsics']})")
    gt = met.get("ground_truth")
    if gt:
        lines.append(f"vs ground truth: X {gt['X']['angle_deg']:.4f} deg {gt['X']['e_t']:.4f}; "
                     + "; ".join(f"Z{d} {z['angle_deg']:.4f} deg {z['e_t']:.4f}"
                                 for d, z in enumerate(gt["Z"])) + f" ({units})")
    for name, det in (doc.get("detection") or {}).items():
        if det["missing_images"]:
            lines.append(f"{name}: board not found in {len(det['missing_images'])} images: "
                         + ", ".join(Path(p).name for p in det["missing_images"]))
        for rejected in det.get("rejected", []):
            lines.append(f"{name}: detection in {Path(rejected['image']).name} (stop"
                         f" {rejected['stop']}) rejected: {rejected['reason']}")
    noise = doc.get("noise")
    if noise:
        lines.append("noise (estimated): " if noise.get("robot_estimated") else "noise: ")
        lines[-1] += (", ".join(f"{p:.3f} px" for p in noise["pixel_px"])
                      + f"; robot {noise['robot_rotation_deg']:.4f} deg,"
                      f" {noise['robot_translation']:.4f} {units} per axis")
    out = doc.get("outliers") or {}
    if out.get("stops") or out.get("images"):
        verb = "dropped" if out.get("dropped") else "flagged"
        lines.append(f"outliers {verb}: stops {out['stops']}, images "
                     + ", ".join(f"{c}@{i}" for i, c in out["images"]))
        for e in out.get("evidence", [])[:10]:
            where = f"stop {e['stop']}" + (f" {e['camera']}" if e.get("camera") else "")
            lines.append(f"  {where}: {e['test']}: {e['statistic']:.3g} > {e['bound']:.3g}"
                         f" ({e['meaning']})")
    for warning in doc.get("warnings", []):
        lines.append(f"warning: {warning}")
    t = doc["timing_s"]
    lines.append(f"time: detection {t['detection']:.3f} s, intrinsics {t['intrinsics']:.3f} s,"
                 f" solve {t['solve']:.4f} s, total {t['total']:.3f} s")
    return "\n".join(lines)


__all__ = ["Covariance", "OptimizerReport", "Result", "Timing", "UNITS", "summary"]

"""A result read back from ``result.json``: the named frames, intrinsics, sigmas and the rest.

A :class:`~rwhe_graph.result.Result` holds the problem it was solved on (stops, images);
the file holds the answer alone, which is what a tool downstream needs (``rwhe export``,
a robot cell's start-up).  :class:`SavedResult` reads it, checked, in the same names.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import gtsam
import numpy as np

from .errors import CalibrationError
from .estimation.estimates import Covariance, Sigma
from .model.checks import json_integer, shown
from .model.frames import MOUNTS, Mount
from .model.frames import mount as mount_named
from .model.geometry import rotation_problem


class NamedFrames:
    """The unknowns by name, for anything with ``mount``, ``X`` and ``Z`` (the paper's
    symbols): eye-in-hand ``world_T_base`` and ``camera_T_hand``, eye-to-hand
    ``hand_T_board`` and ``camera_T_base``."""

    mount: Mount
    X: np.ndarray
    Z: list
    covariance: Covariance | None
    camera_names: tuple
    units: str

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

    def sigma(self, name: str, camera: str | int | None = None) -> Sigma:
        """1-sigma of an unknown by its frame name (``"world_T_base"``, ``"camera_T_hand"``
        with ``camera``; eye-to-hand ``"hand_T_board"``, ``"camera_T_base"``; either
        direction, ``"base_T_world"`` too) or its symbol (``"X"``, ``"Z0"``): per axis of
        the named pose's right tangent (:class:`Sigma`: ``rotation_deg``, ``translation``,
        ``units``; ``vector`` (6,) rad and units as ``covariance.sigma``)."""
        if self.covariance is None:
            raise ValueError("this result has no covariance (calibrate(..., covariance=True))")
        if name in self.covariance.blocks:
            block, pose, inverse = self.covariance.blocks[name], None, False
        else:
            symbol = self.mount.symbol(name)  # "X", "X^-1", "Z", "Z^-1"
            if symbol.startswith("Z"):
                names = list(self.camera_names)
                if camera is None and len(names) > 1:
                    raise ValueError(f"{name}: name the camera (one of {names})")
                d = 0 if camera is None else (camera if isinstance(camera, int)
                                              else names.index(camera))
                block, pose = self.covariance.blocks[f"Z{d}"], self.Z[d]
            else:
                block, pose = self.covariance.blocks["X"], self.X
            inverse = symbol.endswith("^-1")
        if inverse:
            # (T Exp(xi))^-1 = T^-1 Exp(-Ad(T) xi): the inverse's tangent is -Ad(T) xi.
            adjoint = gtsam.Pose3(pose).AdjointMap()
            block = adjoint @ block @ adjoint.T
        s = np.sqrt(np.maximum(np.diag(block), 0.0))
        return Sigma(frame=name, rotation_deg=np.degrees(s[:3]), translation=s[3:],
                     units=self.units)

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


@dataclass(frozen=True, repr=False, kw_only=True)
class SavedResult(NamedFrames):
    """A calibration as ``result.json`` holds it (:func:`read_result`, :meth:`from_json`).

    Attributes
    ----------
    method : str - the method that solved it (after ``auto``'s choice)
    mount : Mount - which frames X and Z are (:mod:`rwhe_graph.model.frames`)
    units : str - the dataset's length unit ("mm", "m", "cm", "in")
    cameras : tuple of str - camera names, in the order of ``Z`` and ``intrinsics``
    X : (4, 4) array - the paper's X, dataset units
    Z : list of (4, 4) arrays - the paper's Z_d per camera, dataset units
    intrinsics : [(K (3, 3) or None, dist (k,) or None)] per camera, pixels
    covariance : Covariance or None - 6x6 blocks "X", "Z0", ... in the right-perturbation
        tangent [rx, ry, rz (rad), tx, ty, tz (dataset units)] of X and each Z_d
    warnings : tuple of str - what makes the calibration less trustworthy
    estimated_robot_poses : {stop: (4, 4) B_i} the method estimated (joint, kinematic:
        the paper's B, frames ``mount.B``), or None
    document : dict - the whole document (metrics, selection, systematic, timing, ...)
    source : str - where it was read from ("" for a document given directly)
    """

    method: str
    mount: Mount
    units: str
    cameras: tuple[str, ...]
    X: np.ndarray
    Z: list[np.ndarray]
    intrinsics: list[tuple[np.ndarray | None, np.ndarray | None]]
    covariance: Covariance | None
    warnings: tuple[str, ...] = ()
    estimated_robot_poses: dict[int, np.ndarray] | None = None
    document: dict = field(default_factory=dict)
    source: str = ""

    @classmethod
    def from_json(cls, doc: dict, source: str = "") -> SavedResult:
        """Read a ``result.json`` document (:meth:`Result.to_json`'s dict).

        Raises
        ------
        CalibrationError : not a result document, or a frame that is not a rigid transform
        """
        where = source or "result document"
        if not isinstance(doc, dict):
            raise CalibrationError(f"{where}: not a result.json (expected a JSON object)")
        missing = [k for k in ("method", "mount", "units", "cameras") if k not in doc]
        if missing:
            raise CalibrationError(f"{where}: not a result.json of rwhe calibrate (no"
                                   f" {', '.join(missing)})")
        if doc["mount"] not in MOUNTS:
            raise CalibrationError(f"{where}: mount {doc['mount']!r} is not one of"
                                   f" {', '.join(MOUNTS)}")
        mount = MOUNTS[doc["mount"]]
        cameras = doc["cameras"]
        if not isinstance(cameras, list) or not cameras \
                or not all(isinstance(c, str) for c in cameras):
            raise CalibrationError(f"{where}: 'cameras' must be a list of camera names")
        for key in (mount.x_name, mount.z_name):
            if key not in doc:
                raise CalibrationError(f"{where}: a {mount.name} result needs {mount.x_name}"
                                       f" and {mount.z_name}; {key} is missing")
        zs = doc[mount.z_name]
        if not isinstance(zs, list) or len(zs) != len(cameras):
            raise CalibrationError(f"{where}: {mount.z_name} must hold one 4x4 matrix per"
                                   f" camera ({len(cameras)})")
        X = mount.x_from_named(_pose(doc[mount.x_name], f"{where}: {mount.x_name}"))
        Z = [mount.z_from_named(_pose(z, f"{where}: {mount.z_name}[{d}] ({cameras[d]})"))
             for d, z in enumerate(zs)]
        intrinsics = [(_array(c.get("K"), (3, 3), f"{where}: intrinsics[{d}].K"),
                       _array(c.get("dist"), None, f"{where}: intrinsics[{d}].dist"))
                      for d, c in enumerate(doc.get("intrinsics") or [{}] * len(cameras))]
        return cls(method=str(doc["method"]), mount=mount, units=str(doc["units"]),
                   cameras=tuple(cameras), X=X, Z=Z, intrinsics=intrinsics,
                   covariance=_covariance(doc.get("covariance"), len(cameras)),
                   warnings=tuple(doc.get("warnings") or ()),
                   estimated_robot_poses=_robot_poses(doc.get("estimated_robot_poses"),
                                                      mount, where),
                   document=doc, source=source)

    # -- what a user asks of it ------------------------------------------------------

    @property
    def camera_names(self) -> tuple[str, ...]:
        """The cameras' names, in the order of ``Z``."""
        return self.cameras

    @property
    def metrics(self) -> dict:
        """result.json's ``metrics`` (``rrmse_px`` per camera, ``e_R2_deg``, ``e_t``, ...)."""
        return self.document.get("metrics", {})

    @property
    def selection(self) -> dict | None:
        """How ``auto`` chose the method (held-out stops), or None."""
        return self.document.get("selection")

    @property
    def systematic(self) -> dict | None:
        """The test of the robot's error against its configuration, or None."""
        return self.document.get("systematic")

    def to_json(self) -> dict:
        """The document it was read from."""
        return self.document

    def summary(self) -> str:
        """What ``rwhe calibrate`` printed for it."""

        return summary(self.document)

    def __repr__(self) -> str:
        return (f"<SavedResult {self.method} {self.mount.name}: {len(self.Z)} camera(s),"
                f" {self.units}{', from ' + self.source if self.source else ''}>")


def read_result(path: str | os.PathLike) -> SavedResult:
    """Read ``result.json`` (``rwhe calibrate -o``) into a :class:`SavedResult`.

    Raises
    ------
    CalibrationError : the file is missing, not JSON, or not a result
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise CalibrationError(f"{shown(path)}: no such file; give the result.json that"
                               " rwhe calibrate -o wrote") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CalibrationError(f"{shown(path)}: cannot read it ({exc})") from None
    try:
        doc = json.loads(text, parse_int=json_integer)
    except json.JSONDecodeError as exc:
        raise CalibrationError(f"{shown(path)}: not JSON ({exc})") from None
    return SavedResult.from_json(doc, shown(path))


def _pose(value, where: str) -> np.ndarray:
    try:
        matrix = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise CalibrationError(f"{where}: not a 4x4 matrix of numbers") from None
    problem = rotation_problem(matrix)
    if problem is not None:
        raise CalibrationError(f"{where}: not a rigid transform: {problem}")
    return matrix


def _array(value, shape, where: str) -> np.ndarray | None:
    if value is None:
        return None
    try:
        array = np.asarray(value, dtype=float)
        return array.reshape(shape) if shape is not None else array.ravel()
    except (TypeError, ValueError):
        raise CalibrationError(f"{where}: not {'a 3x3 matrix' if shape else 'a list'} of"
                               " numbers") from None


def _covariance(doc: dict | None, n_cameras: int) -> Covariance | None:
    """The 6x6 blocks of result.json's ``covariance`` (those it holds)."""
    if not doc:
        return None
    names = ["X"] + [f"Z{d}" for d in range(n_cameras)]
    try:
        blocks = {n: np.asarray(doc[n], dtype=float) for n in names
                  if doc.get(n) is not None and np.shape(doc[n]) == (6, 6)}
    except (TypeError, ValueError):
        raise CalibrationError("covariance: the blocks X, Z0, ... must be 6x6 matrices of"
                               " numbers") from None
    if not blocks:
        return None
    return Covariance(blocks, float(doc.get("variance_scale") or 1.0), doc.get("basis", ""),
                      doc.get("intrinsics", ""))


def _robot_poses(doc: dict | None, mount: Mount, where: str) -> dict[int, np.ndarray] | None:
    """{stop: B_i} from result.json's ``estimated_robot_poses`` (``hand_T_base`` per stop)."""
    if not doc:
        return None
    try:
        return {int(s["stop"]): mount.robot_pose(_pose(s["hand_T_base"],
                                                       f"{where}: estimated_robot_poses stop"
                                                       f" {s['stop']}"))
                for s in doc.get("stops", [])}
    except (KeyError, TypeError, ValueError):
        raise CalibrationError(f"{where}: estimated_robot_poses: each stop needs 'stop' and"
                               " 'hand_T_base'") from None


__all__ = ["NamedFrames", "SavedResult", "read_result"]


def _matrix_text(name: str, matrix) -> str:
    rows = "\n".join("   " + " ".join(f"{v:12.6f}" for v in row) for row in np.asarray(matrix))
    return f"{name}\n{rows}"


def summary(doc: dict) -> str:
    """The summary of a ``result.json`` document."""
    start = f", start: {doc['start']}" if doc["start"] else ""
    units = doc["units"]
    said = f" from {doc['mount_from']}" if doc.get("mount_from") else ""
    lines = [f"method {doc['method']} ({doc['mount']}{said}{start}), units {units}"]
    if doc.get("reading"):
        lines.append(f"read: {doc['reading']}")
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
        parts = [("X", gt["X"])] + [(f"Z{d}", z) for d, z in enumerate(gt["Z"])]
        lines.append("vs ground truth: " + "; ".join(
            f"{name} {e['angle_deg']:.4f} deg {e['e_t']:.4f}" if e else f"{name} unknown"
            for name, e in parts) + f" ({units})")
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

"""What the readers of other tools' layouts share: image lists in natural order, poses
from translations and quaternions, unit factors, and ``rwhe.json``, the file beside a
foreign layout that says what it does not (the board, the mount, the unit)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from .. import inputs, limits
from ..checks import shown
from ..errors import CalibrationError
from ..geometry import make_pose, quaternion_to_rotation, rotation_problem

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm"}
SETTINGS_FILE = "rwhe.json"
#: Length units a reader converts from, to millimetres.
MM_PER = {"m": 1000.0, "cm": 10.0, "mm": 1.0, "in": 25.4}

_DIGITS = re.compile(r"(\d+)")


def natural_key(name: str):
    """Sort key that puts ``2.png`` before ``10.png``: digit runs compare as numbers."""
    return [(0, int(part), "") if part.isdigit() else (1, 0, part.lower())
            for part in _DIGITS.split(str(name)) if part]


def images_in(folder: Path, pattern: str | None = None, root: Path | None = None) -> list[Path]:
    """Image files of a folder (matching ``pattern``, a regex on the name), in natural
    order: 1.png, 2.png, ..., 10.png (text order would give 1, 10, 11, ..., 2).  Each is a
    regular file inside the dataset folder ``root`` (default: ``folder``) once symlinks
    are resolved (:mod:`..inputs`), and there are at most ``limits.MAX_IMAGES``."""
    folder = Path(folder)
    root = folder if root is None else Path(root)
    rx = re.compile(pattern) if pattern else None
    files = [p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES
             and (rx is None or rx.fullmatch(p.name))]
    if len(files) > limits.MAX_IMAGES:
        raise CalibrationError(f"{shown(folder)}: more than {limits.MAX_IMAGES} images")
    for p in files:
        inputs.inside(root, p.relative_to(root), shown(folder))
        inputs.regular_file(p, what="image file")
    return sorted(files, key=lambda p: natural_key(p.name))


def pose_from_quaternion(t, q_xyzw, where: str) -> np.ndarray:
    """(4, 4) pose from a translation (3,) and a unit quaternion (x, y, z, w) (ROS order)."""
    q = np.asarray(q_xyzw, float)
    t = np.asarray(t, float)
    if q.shape != (4,) or t.shape != (3,) or not np.all(np.isfinite(q)) \
            or not np.all(np.isfinite(t)):
        raise CalibrationError(f"{where}: expected x y z and qx qy qz qw, got {t} {q}")
    norm = np.linalg.norm(q)
    if abs(norm - 1) > 1e-3:
        raise CalibrationError(f"{where}: quaternion norm {norm:.6g}, not a rotation; check the"
                               " column order (x y z qx qy qz qw)")
    return make_pose(quaternion_to_rotation(np.r_[q[3], q[:3]] / norm), t)


def pose_from_thetau(values, where: str) -> np.ndarray:
    """(4, 4) pose from ViSP's vpPoseVector [tx ty tz tux tuy tuz] (theta-u = axis-angle)."""
    import cv2

    v = np.asarray(values, float).ravel()
    if v.shape != (6,) or not np.all(np.isfinite(v)):
        raise CalibrationError(f"{where}: expected 6 numbers tx ty tz tux tuy tuz, got {v}")
    return make_pose(cv2.Rodrigues(v[3:].reshape(3, 1))[0], v[:3])


def checked_matrix(values, where: str) -> np.ndarray:
    m = np.asarray(values, float).reshape(4, 4)
    problem = rotation_problem(m)
    if problem:
        raise CalibrationError(f"{where}: {problem}")
    return m


def scaled(pose: np.ndarray, factor: float) -> np.ndarray:
    """The pose with its translation multiplied by ``factor`` (a unit change)."""
    out = np.array(pose, float)
    out[:3, 3] *= factor
    return out


def unit_factor(unit: str, where: str) -> float:
    if unit not in MM_PER:
        raise CalibrationError(f"{where}: unknown length unit {unit!r}; use one of"
                               f" {', '.join(MM_PER)}")
    return MM_PER[unit]


def settings(folder: Path, given: dict | None = None) -> dict:
    """``rwhe.json`` beside a foreign layout, overridden by ``given`` (the CLI's flags):
    ``board`` (dataset.json's board entry), ``mount``, ``units`` (the problem's, default
    mm), ``cameras`` ([{"name", "K", "dist"}]), and a reader's own keys."""
    path = Path(folder) / SETTINGS_FILE
    doc: dict = {}
    if path.is_file():
        try:
            doc = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise CalibrationError(f"{path}: invalid JSON ({exc})") from None
        if not isinstance(doc, dict):
            raise CalibrationError(f"{path}: expected an object")
    doc.update({k: v for k, v in (given or {}).items() if v is not None})
    return doc


def board_of(folder: Path, config: dict, layout: str):
    """The target the settings describe; CalibrationError saying how to give it."""
    from ..targets import target_from_dict

    if "board" not in config:
        raise CalibrationError(
            f"{folder}: the {layout} layout does not say which board the images show; add"
            f" {SETTINGS_FILE} beside it with e.g. {{\"board\": {{\"type\": \"chessboard\","
            " \"rows\": 6, \"cols\": 9, \"square\": 25}}} (the square in the dataset's unit,"
            " mm), or pass --board")
    return target_from_dict(config["board"], f"{folder / SETTINGS_FILE}: board")


def write_settings(folder: Path, problem, extra: dict | None = None) -> None:
    from ..writers import write_json_atomic

    doc = {"board": problem.board.to_dict(), "mount": problem.mount.name,
           "units": problem.units, **(extra or {})}
    write_json_atomic(Path(folder) / SETTINGS_FILE, doc)

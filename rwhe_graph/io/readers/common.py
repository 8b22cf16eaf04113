"""What the readers of other tools' layouts share: their files read through the
validation layer, image lists in natural order, poses from translations and
quaternions, unit factors, and ``rwhe.json``, the file beside a foreign layout that
says what it does not (the board, the mount, a bag's frames).

Every file a reader opens goes through :func:`layout_file` / :func:`read_text` /
:func:`load_yaml` (:mod:`..inputs`: inside the dataset folder unless
``--allow-outside``, a regular file checked before it is opened, a size bound, UTF-8
with an error that names the line), and every number and structure through
:mod:`..checks` (finite, in range per :mod:`..limits`, types named with the key or
line).  YAML is read safely, bounded and strictly by :mod:`.yaml_doc`.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

import cv2
import numpy as np

from ...errors import CalibrationError
from ...model import checks, limits
from ...model.checks import Where, shown
from ...model.frames import MOUNTS, Mount
from ...model.geometry import make_pose, quaternion_to_rotation
from ...model.targets import Target, target_from_dict
from .. import inputs
from ..writers import write_json_atomic
from .validate import decimal, load_json, spells_number, text_number
from .yaml_doc import parse_yaml, yaml_number  # noqa: F401 (the readers take them from here)

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm"}
SETTINGS_FILE = "rwhe.json"
#: Length units a reader converts from, to millimetres (the one list, model/checks.py's).
MM_PER = checks.MM_PER

_DIGITS = re.compile(r"(\d+)")


def one_line(text: str) -> str:
    return " ".join(str(text).split())


def natural_key(name: str):
    """Sort key that puts ``2.png`` before ``10.png``: digit runs compare as numbers."""
    return [(0, int(part), "") if part.isdigit() and part.isascii() and len(part) < 100
            else (1, 0, part.lower()) for part in _DIGITS.split(str(name)) if part]


# -- files -----------------------------------------------------------------------------

def layout_file(root: Path, path: Path, what: str = "file", limit: int | None = None) -> Path:
    """``path`` (in or under the dataset folder ``root``), checked without opening it: it
    resolves inside ``root`` (unless ``--allow-outside``), it is a regular file (a FIFO,
    a device or a folder is refused) of at most ``limit`` bytes."""
    root, path = Path(root), Path(path)
    try:
        relative = path.relative_to(root)
    except ValueError:
        relative = path
    inputs.inside(root, relative, shown(root))
    inputs.regular_file(path, limit, what)
    return path


def read_text(root: Path, path: Path, limit: int = limits.MAX_TEXT_BYTES,
              what: str = "text file") -> str:
    """A layout's text file: :func:`layout_file`, then read bounded and decoded as UTF-8
    (the error names the line of the first bad byte)."""
    layout_file(root, path, what)
    return inputs.read_text(path, limit, what)


def lines_of(root: Path, path: Path, what: str = "text file") -> list[str]:
    """The lines of a text file of at most MAX_STOPS + 1000 lines that matter."""
    text = read_text(root, path, what=what)
    count = text.count("\n")  # first: splitting 64 MiB of short lines takes seconds
    lines = text.splitlines() if count <= limits.MAX_STOPS + 1000 else None
    if lines is None or len(lines) > limits.MAX_STOPS + 1000:
        raise CalibrationError(f"{shown(path)}: {count + 1 if lines is None else len(lines)}"
                               f" lines; at most {limits.MAX_STOPS} poses (one a line) are"
                               " accepted")
    return lines


def load_yaml(root: Path, path: Path, limit: int = limits.MAX_YAML_BYTES):
    """A layout's YAML file: a regular UTF-8 file inside the folder, at most ``limit``
    bytes, read with the safe loader and the bounds of :func:`parse_yaml`."""
    return parse_yaml(read_text(root, path, limit, "YAML file"), shown(path))


def images_in(folder: Path, pattern: str | None = None, root: Path | None = None) -> list[Path]:
    """Image files of a folder (matching ``pattern``, a regex on the name), in natural
    order: 1.png, 2.png, ..., 10.png (text order would give 1, 10, 11, ..., 2).  Each is a
    regular file inside the dataset folder ``root`` (default: ``folder``) once symlinks
    are resolved (:mod:`..inputs`), and there are at most ``limits.MAX_IMAGES``."""
    folder = Path(folder)
    root = folder if root is None else Path(root)
    inputs.inside(root, folder.relative_to(root), shown(root))
    rx = re.compile(pattern) if pattern else None
    try:
        files = [p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES
                 and (rx is None or rx.fullmatch(p.name))]
    except OSError as exc:
        raise CalibrationError(f"{shown(folder)}: cannot list the folder ({exc.strerror})"
                               ) from None
    if len(files) > limits.MAX_IMAGES:
        raise CalibrationError(f"{shown(folder)}: more than {limits.MAX_IMAGES} images")
    for p in files:
        layout_file(root, p, "image file")
    return sorted(files, key=lambda p: natural_key(p.name))


def subfolders(folder: Path, root: Path) -> list[Path]:
    """The folders in ``folder`` (camera folders), natural order, at most MAX_CAMERAS,
    each inside ``root`` once symlinks are resolved."""
    try:
        dirs = [d for d in Path(folder).iterdir() if d.is_dir()]
    except OSError as exc:
        raise CalibrationError(f"{shown(folder)}: cannot list the folder ({exc.strerror})"
                               ) from None
    if len(dirs) > limits.MAX_CAMERAS:
        raise CalibrationError(f"{shown(folder)}: {len(dirs)} camera folders; at most"
                               f" {limits.MAX_CAMERAS} are accepted")
    for d in dirs:
        inputs.inside(root, d.relative_to(root), shown(folder))
    return sorted(dirs, key=lambda d: natural_key(d.name))


def matching(folder: Path, patterns) -> list[Path]:
    """Entries of ``folder`` whose name matches one of ``patterns`` (compiled regexes);
    nothing when the folder cannot be listed."""
    try:
        return [p for p in Path(folder).iterdir() if any(rx.fullmatch(p.name) for rx in patterns)]
    except OSError:
        return []


# -- numbers and poses ---------------------------------------------------------------

def line_numbers(line: str, where, split=None) -> list[float] | None:
    """The numbers of one text line (None when a field is not a number); a line longer
    than MAX_POSE_LINE_CHARS is refused before it is split (a 64 MiB line of numbers
    would take a minute)."""
    if len(line) > limits.MAX_POSE_LINE_CHARS:
        checks.fail(where, f"{len(line)} characters; a pose line holds at most 16 numbers"
                    f" (at most {limits.MAX_POSE_LINE_CHARS} characters): is this the pose"
                    " file, with one pose a line?")
    fields = [f for f in (split(line) if split else line.split()) if f]
    values = []
    for f in fields:
        value = decimal(f)
        if value is None:
            if spells_number(f):
                text_number(f, where)  # says NaN and infinity are not allowed
            return None
        if not math.isfinite(value):
            text_number(f, where)
        values.append(value)
    return values


def _translation(values, where, factor: float) -> np.ndarray:
    t = checks.array(values, where, (3,), "a translation x y z")
    if np.abs(t).max() > limits.MAX_TRANSLATION / factor:  # no overflow for 1e308
        checks.fail(where, f"translation of {np.abs(t).max():.3g} is out of range (at most"
                    f" {limits.MAX_TRANSLATION / factor:g} in the file's unit); check the"
                    " units of this pose")
    return t


def pose_from_quaternion(t, q_xyzw, where, factor: float = 1.0) -> np.ndarray:
    """(4, 4) pose from a translation (3,) and a unit quaternion (x, y, z, w) (ROS order),
    its translation multiplied by ``factor`` (a unit change) and bounded."""
    t = _translation(t, where, factor)
    q = checks.array(q_xyzw, where, (4,), "a quaternion qx qy qz qw")
    if np.abs(q).max() > 2.0:
        checks.fail(where, f"quaternion component of {np.abs(q).max():.3g}, not a rotation;"
                    " check the column order (x y z qx qy qz qw)")
    norm = float(np.linalg.norm(q))
    if abs(norm - 1) > 1e-3:
        checks.fail(where, f"quaternion norm {norm:.6g}, not a rotation; check the column"
                    " order (x y z qx qy qz qw)")
    return make_pose(quaternion_to_rotation(np.r_[q[3], q[:3]] / norm), t * factor)


def pose_from_thetau(values, where, factor: float = 1.0) -> np.ndarray:
    """(4, 4) pose from ViSP's vpPoseVector [tx ty tz tux tuy tuz] (theta-u = axis-angle,
    radians), its translation multiplied by ``factor`` and bounded."""
    v = checks.array(values, where, (6,), "6 numbers tx ty tz tux tuy tuz")
    t = _translation(v[:3], where, factor)
    if np.abs(v[3:]).max() > limits.MAX_ROTATION_VECTOR:
        checks.fail(where, f"theta-u of {np.abs(v[3:]).max():.3g} rad is out of range (at most"
                    f" {limits.MAX_ROTATION_VECTOR:g}); check the order tx ty tz tux tuy tuz")
    return make_pose(cv2.Rodrigues(v[3:].reshape(3, 1))[0], t * factor)


def matrix_pose(values, where, factor: float = 1.0, what: str = "a 4x4 pose") -> np.ndarray:
    """A row-major 4x4 (16 numbers) checked rigid, its translation multiplied by
    ``factor`` and bounded."""
    m = checks.rigid(np.asarray(values, float).reshape(4, 4), where, what)
    _translation(m[:3, 3], where, factor)
    return scaled(m, factor)


def scaled(pose: np.ndarray, factor: float) -> np.ndarray:
    """The pose with its translation multiplied by ``factor`` (a unit change)."""
    out = np.array(pose, float)
    out[:3, 3] *= factor
    return out


def unit_factor(unit, where) -> float:
    """Millimetres per ``unit`` (one of MM_PER)."""
    return MM_PER[checks.length_unit(unit, where)]


# -- rwhe.json and the settings a layout does not hold -------------------------------

def _board(value, where):
    return value if isinstance(value, Target) else target_from_dict(value, str(where))


def _mount(value, where):
    return value.name if isinstance(value, Mount) else checks.choice(value, where, tuple(MOUNTS))


def _units(value, where):
    if value != "mm":
        checks.fail(where, f"expected \"mm\", got {checks.kind(value)}: the readers of other"
                    " tools' layouts give poses in mm, so the board's lengths must be in mm"
                    " too (leave units out)")
    return value


def _at(where, key):
    return where / key if isinstance(where, Where) else f"{where}[{key}]"


def _topics(value, where):
    if isinstance(value, str):
        return [checks.text(value, where, 512)]
    names = checks.items(value, where, limits.MAX_CAMERAS, 1, "image topics (one a camera)")
    topics = [checks.text(v, _at(where, k), 512) for k, v in enumerate(names)]
    if len(set(topics)) != len(topics):
        checks.fail(where, f"a topic repeats in {topics}; give each camera's topic once")
    return topics


def _frame(value, where):
    name = checks.text(value, where, 512).lstrip("/")
    if not name:
        checks.fail(where, "expected a tf frame name, got '/'")
    return name


def _source_units(value, where):
    unit_factor(value, where)
    return value


#: The settings rwhe.json (or the command line) can give, and their checks.  Keys that
#: start with "_" are comments.
SETTING_CHECKS = {
    "board": _board,
    "mount": _mount,
    "units": _units,
    "source_units": _source_units,
    "base_frame": _frame,
    "hand_frame": _frame,
    "image_topic": _topics,
    "tolerance": lambda v, w: checks.real(v, w, 0.0, limits.MAX_TOLERANCE_S, open_lo=True,
                                          what="a tolerance in seconds"),
    "stops": lambda v, w: checks.choice(v, w, ("still", "all")),
    # bags: the CameraInfo topics (one a camera), or false to read none
    "camera_info_topic": _topics,
    "camera_info": checks.flag,
    # bags with a robot model: the JointState topic, and its names of the model's joints
    "joint_topic": lambda v, w: checks.text(v, w, 512),
    "joint_names": lambda v, w: [checks.text(n, _at(w, k), 512) for k, n in enumerate(
        checks.items(v, w, limits.MAX_JOINTS, 1, "joint names"))],
    # dataset.json's "robot" entry; the layout that reads it builds the model.
    "robot": checks.obj,
}


class Settings(dict):
    """Checked settings; :meth:`where` names where one came from (rwhe.json's key or the
    command line's flag), for the messages of the checks a reader makes later."""

    def __init__(self, values: dict, origins: dict):
        super().__init__(values)
        self.origins = origins

    def where(self, key: str):
        return self.origins.get(key, key)


def settings(folder: Path, given: dict | None = None, robot: bool = False) -> Settings:
    """``rwhe.json`` beside a foreign layout (a regular UTF-8 JSON file of at most
    MAX_SETTINGS_BYTES, inside the folder), overridden by ``given`` (the CLI's flags or
    ``load_dataset``'s keywords), each value checked (:data:`SETTING_CHECKS`): ``board``
    (dataset.json's board entry), ``mount``, ``units`` (mm), ``source_units``, and the
    bags' ``base_frame``, ``hand_frame``, ``image_topic``, ``tolerance``, ``stops``, and
    ``robot`` where the layout reads joint readings (``robot``: the CSV's)."""
    folder = Path(folder)
    path = folder / SETTINGS_FILE
    values: dict = {}
    origins: dict = {}
    if os.path.lexists(path):
        layout_file(folder, path, "settings file")
        doc = checks.obj(load_json(path, limits.MAX_SETTINGS_BYTES), Where(path))
        for key, value in doc.items():
            values[key], origins[key] = value, Where(path) / key
    for key, value in (given or {}).items():
        if value is not None:
            values[key] = value
            origins[key] = f"--{key.replace('_', '-')}" if key in SETTING_CHECKS else \
                f"setting {key!r}"
    out = {}
    for key, value in values.items():
        if key.startswith("_"):
            continue
        check = SETTING_CHECKS.get(key)
        if key == "robot" and not robot:
            checks.fail(origins[key], "this layout has no joint readings, so it takes no robot"
                        " model; the native (dataset.json) and CSV layouts do")
        if check is None:
            checks.fail(origins[key], f"unknown setting {shown(key)!r}; the settings are"
                        f" {', '.join(SETTING_CHECKS)} (keys that start with _ are comments)")
        out[key] = check(value, origins[key])
    return Settings(out, origins)


def mount_of(config: Settings, default: str = "eye-in-hand") -> tuple[str, str | None]:
    """The mount the settings say and who said it (``--mount`` or ``rwhe.json``), or the
    layout's default and None: the layout did not say it (Problem.mount_from)."""
    if "mount" not in config:
        return default, None
    origin = config.where("mount")
    return config["mount"], SETTINGS_FILE if isinstance(origin, Where) else str(origin)


def board_of(folder: Path, config: Settings, layout: str):
    """The target the settings describe; CalibrationError saying how to give it."""
    if "board" not in config:
        raise CalibrationError(
            f"{shown(folder)}: the {layout} layout does not say which board the images show;"
            f" add {SETTINGS_FILE} beside it with e.g. {{\"board\": {{\"type\":"
            " \"chessboard\", \"rows\": 6, \"cols\": 9, \"square\": 25}}} (the square in the"
            " dataset's unit, mm), or pass --board")
    return config["board"]


def write_settings(folder: Path, problem, extra: dict | None = None) -> None:
    doc = {"board": problem.board.to_dict(), "mount": problem.mount.name,
           "units": problem.units, **(extra or {})}
    write_json_atomic(Path(folder) / SETTINGS_FILE, doc)

"""The validation layer every reader runs before any work.

Files are read through :mod:`..inputs` (regular files only, bounded, UTF-8 decoded
with a clear error); documents are checked key by key with :mod:`..checks` and every
message names the file, the key or line, and what to give instead.  Bounds:
:mod:`..limits`.

Why typed checks rather than jsonschema or pydantic: a schema would check types, but
not that a rotation is orthonormal, that a file stays inside the dataset folder or
that a count matches the images, and its messages ("[1] is not of type 'object'")
name neither the fix nor, for the board, the target type's own fields (each target
checks those in its ``from_dict``, so new targets need no schema edit).  The checks
here are a few functions, and one dependency fewer.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np

from ...errors import CalibrationError
from ...model import checks, limits
from ...model.checks import Where, shown
from .. import inputs


def load_json(path: Path, limit: int = limits.MAX_JSON_BYTES):
    """A JSON document: a regular UTF-8 file of at most ``limit`` bytes, nested at most
    MAX_JSON_DEPTH levels."""
    text = inputs.read_text(path, limit)
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise CalibrationError(f"{shown(path)}: invalid JSON at line {exc.lineno} column"
                               f" {exc.colno}: {exc.msg}") from None
    except RecursionError:
        raise CalibrationError(f"{shown(path)}: nested more than {limits.MAX_JSON_DEPTH}"
                               " levels deep; a dataset needs at most 6") from None
    checks.depth(doc, shown(path))
    return doc


def numbers_by_line(text: str):
    """[(line number, token)] of a whitespace-separated text file."""
    return [(n, token) for n, line in enumerate(text.splitlines(), 1) for token in line.split()]


#: A decimal number as people and programs write it: 12, -0.5, .5, 1e-05, 1.5E+3.  Not
#: what Python's float() also takes ("1_000", "\u0661\u0662", "infinity", " 1 ").
_DECIMAL = re.compile(r"[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][-+]?[0-9]+)?")
_NOT_FINITE = re.compile(r"[-+]?(?:nan|inf|infinity|\.nan|\.inf)", re.IGNORECASE)


def decimal(token: str) -> float | None:
    """The value of a decimal number (inf for 1e400), None when ``token`` is not one."""
    if len(token) > 400 or not _DECIMAL.fullmatch(token):
        return None
    return float(token)


def text_number(token: str, where, what: str = "a number") -> float:
    """A finite number written as text (``nan``, ``inf``, ``1e400``, ``0x10``, ``1_000``
    refused, each with what it is)."""
    value = decimal(token)
    if value is None or not math.isfinite(value):
        why = " (NaN and infinity are not allowed)" if value is not None or \
            _NOT_FINITE.fullmatch(token) else ""
        checks.fail(where, f"{shown(token[:40])!r} is not {what}{why}")
    return value


def spells_number(token: str) -> bool:
    """``token`` is a decimal number or spells NaN / infinity (what :func:`text_number`
    reads or refuses as not finite, rather than as not a number)."""
    return decimal(token) is not None or bool(_NOT_FINITE.fullmatch(token))


def number_token(token: str, line: int, where, what: str = "a number") -> float:
    """:func:`text_number` of a token on ``line`` of a text file."""
    return text_number(token, f"{where}: line {line}", what)


def relative_file(value, folder: Path, where) -> Path:
    """An input file named in a document: a relative path inside the dataset folder (or
    anywhere, with ``--allow-outside``), a regular file."""
    name = checks.text(value, where, max_len=4096)
    if "\x00" in name:
        checks.fail(where, "file name has a NUL character")
    path = inputs.inside(folder, Path(name), where)
    inputs.regular_file(path, what="file")
    return path


def camera_entries(value, where) -> list[dict]:
    """The ``cameras`` list: each ``{"name", "image_size"?, "K"?, "dist"?}``, names unique."""
    cameras = checks.items(value, where, limits.MAX_CAMERAS, 1, "cameras")
    out, names = [], set()
    for d, entry in enumerate(cameras):
        here = where / d
        checks.obj(entry, here)
        name = checks.text(checks.require(entry, "name", here), here / "name", name_like=True)
        if name in names:
            checks.fail(here / "name", f"camera name {name!r} repeats; names must be unique")
        names.add(name)
        camera = {"name": name}
        if entry.get("image_size") is not None:
            camera["image_size"] = checks.image_size(entry["image_size"], here / "image_size")
        if entry.get("K") is not None:
            camera["K"] = checks.intrinsic_matrix(entry["K"], here / "K")
        if entry.get("dist") is not None:
            if "K" not in camera:
                checks.fail(here / "dist", "dist without K; give K as well, or neither")
            camera["dist"] = checks.distortion(entry["dist"], here / "dist")
        out.append(camera)
    return out


def per_camera(value, where, cameras: set[str]) -> dict:
    """A stop's ``{camera name: value}`` object (``images``, ``corners``...); null values
    are dropped, unknown cameras refused."""
    checks.obj(value, where)
    for name in value:
        if name not in cameras:
            checks.fail(where / name, f"unknown camera {name!r}; the cameras are"
                        f" {sorted(cameras)}")
    return {k: v for k, v in value.items() if v is not None}


def corners(value, where, n_points: int) -> np.ndarray:
    pts = checks.array(value, where, (None, 2), "a list of [x, y] pixel positions",
                       bound=limits.MAX_PIXEL)
    if len(pts) > n_points:
        checks.fail(where, f"{len(pts)} corners but the board has {n_points} points")
    return pts


def point_ids(value, where, n_points: int) -> np.ndarray:
    ids = checks.items(value, where, n_points, 0, "point ids")
    return np.array([checks.whole(v, where / k, 0, n_points - 1, "a point id")
                     for k, v in enumerate(ids)], dtype=int)


# -- ground_truth.json --------------------------------------------------------------

#: Keys of ground_truth.json that hold one pose, and those that hold one pose per camera
#: (both mounts' names, see frames.py).
GROUND_TRUTH_POSES = ("world_T_base", "hand_T_board")
GROUND_TRUTH_PER_CAMERA = ("camera_T_hand", "camera_T_base")


def ground_truth_document(doc, path: Path) -> dict:
    """``ground_truth.json``: the known keys checked (poses rigid, intrinsics valid); other
    keys (the simulator's settings) are kept as they are.  Counts against the dataset's
    cameras and stops are checked by the Problem."""
    where = Where(path)
    checks.obj(doc, where)
    for key in GROUND_TRUTH_POSES:
        if key in doc:
            checks.rigid(doc[key], where / key)
    for key in GROUND_TRUTH_PER_CAMERA:
        if key in doc:
            poses = checks.items(doc[key], where / key, limits.MAX_CAMERAS, 1,
                                 "4x4 poses (one per camera)")
            for d, pose in enumerate(poses):
                checks.rigid(pose, where / key / d)
    if "hand_T_base" in doc:
        poses = checks.items(doc["hand_T_base"], where / "hand_T_base", limits.MAX_STOPS, 0,
                             "4x4 poses (one per stop)")
        for i, pose in enumerate(poses):
            checks.rigid(pose, where / "hand_T_base" / i)
    if "intrinsics" in doc:
        entries = checks.items(doc["intrinsics"], where / "intrinsics", limits.MAX_CAMERAS, 1,
                               "intrinsics (one per camera)")
        for d, entry in enumerate(entries):
            checks.obj(entry, where / "intrinsics" / d)
            checks.intrinsic_matrix(checks.require(entry, "K", where / "intrinsics" / d),
                                    where / "intrinsics" / d / "K")
            if entry.get("dist") is not None:
                checks.distortion(entry["dist"], where / "intrinsics" / d / "dist")
    return doc

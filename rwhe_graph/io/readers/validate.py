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
import json.scanner
import math
import re
from pathlib import Path

import numpy as np

from ...errors import CalibrationError
from ...model import checks, limits
from ...model.checks import Where, shown
from .. import inputs


def load_json(path: Path, limit: int = limits.MAX_JSON_BYTES):
    """A JSON document: a regular UTF-8 file of at most ``limit`` bytes, parsed by
    :func:`parse_json`."""
    return parse_json(inputs.read_text(path, limit), path)


class _Repeated(Exception):
    def __init__(self, key):
        super().__init__(key)
        self.key = key


def _unique(pairs) -> dict:
    """json's object_pairs_hook: an object in which a key repeats is refused (json.loads
    keeps the last silently: two different hand_T_base in one stop read as the second)."""
    out = {}
    for key, value in pairs:
        if key in out:
            raise _Repeated(key)
        out[key] = value
    return out


def _repeated_lines(text: str, key: str) -> tuple[int, int] | None:
    """The lines of ``key``'s two entries in the first object that holds it twice: the
    text parsed again by json's Python scanner, which says where each object is (only
    once a key repeated: it is slower)."""
    found = []

    def parse_object(s_and_end, *rest):
        start = s_and_end[1]
        strict, scan_once, _, _, memo = rest  # as the scanner passes them
        pairs, end = json.decoder.JSONObject(s_and_end, strict, scan_once, None, list, memo)
        keys = [k for k, _ in pairs]
        if not found and keys.count(key) > 1:
            spots = [m.start() for m in re.finditer(re.escape(json.dumps(key)) + r"\s*:",
                                                    text[start:end])]
            if len(spots) >= 2:
                found.append(tuple(text.count("\n", 0, start + at) + 1 for at in spots[:2]))
        return dict(pairs), end

    decoder = json.JSONDecoder()
    decoder.parse_object = parse_object
    decoder.scan_once = json.scanner.py_make_scanner(decoder)
    try:
        decoder.decode(text)
    except (ValueError, RecursionError):
        pass
    return found[0] if found else None


def parse_json(text: str, path) -> object:
    """A JSON document: no key twice in one object, nested at most MAX_JSON_DEPTH levels,
    every string valid text (no NUL, no lone surrogate: :func:`checks.document_text`)."""
    where = shown(path)
    try:
        doc = json.loads(text, object_pairs_hook=_unique, parse_int=checks.json_integer)
    except _Repeated as exc:
        lines = _repeated_lines(text, exc.key)
        at = "" if lines is None else f" (line {lines[0]})" if lines[0] == lines[1] else \
            f" (lines {lines[0]} and {lines[1]})"
        raise CalibrationError(f"{where}: the key {shown(exc.key)!r} appears twice in one"
                               f" object{at}; keep one (a reader would take the last"
                               " without a word)") from None
    except json.JSONDecodeError as exc:
        raise CalibrationError(f"{where}: invalid JSON at line {exc.lineno} column"
                               f" {exc.colno}: {exc.msg}") from None
    except RecursionError:
        raise CalibrationError(f"{where}: nested more than {limits.MAX_JSON_DEPTH}"
                               " levels deep; a dataset needs at most 6") from None
    checks.depth(doc, where)
    checks.document_text(doc, Where(path))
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
    """A stop's ``{camera name: value}`` object (``images``, ``corners``...), keyed by the
    cameras' names (compared in NFC, as :func:`checks.text` gives them: ``caméra`` typed
    as e and an accent is that camera); null values are dropped, unknown cameras and a
    camera named twice refused."""
    checks.obj(value, where)
    out = {}
    for key, entry in value.items():
        name = checks.name(key)
        if name not in cameras:
            checks.fail(where / key, f"unknown camera {shown(key)!r}; the cameras are"
                        f" {sorted(cameras)}")
        if name in out:
            checks.fail(where / key, f"camera {name!r} is named twice (in two Unicode"
                        " spellings); keep one")
        out[name] = entry
    return {k: v for k, v in out.items() if v is not None}


#: Largest disagreement of two entries that give one pose: rotation (degrees) and
#: translation (dataset units, relative to the translation's size).
POSE_AGREEMENT_DEG = 1e-3
POSE_AGREEMENT_RELATIVE = 1e-6


def one_pose(first: np.ndarray, second: np.ndarray, where, names: tuple[str, str]):
    """``first``, when ``second`` (another entry for the same pose, converted to its
    direction) says the same; CalibrationError naming both entries when they contradict."""
    rotation = first[:3, :3].T @ second[:3, :3]
    angle = float(np.degrees(np.arccos(np.clip((np.trace(rotation) - 1) / 2, -1.0, 1.0))))
    shift = float(np.linalg.norm(first[:3, 3] - second[:3, 3]))
    scale = max(1.0, float(np.linalg.norm(first[:3, 3])))
    if angle > POSE_AGREEMENT_DEG or shift > POSE_AGREEMENT_RELATIVE * scale:
        checks.fail(where, f"{names[0]} and {names[1]} give different robot poses ({angle:.3g}"
                    f" deg and {shift:.3g} apart, {names[1]} inverted); give one of them")
    return first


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


#: Where ground_truth.json's notes go: what was skipped, one line each (shown with the
#: result's warnings).
SKIPPED = "_skipped"


def ground_truth_document(doc, path: Path) -> dict:
    """``ground_truth.json``: the known keys checked (poses rigid, intrinsics valid); other
    keys (the simulator's settings) are kept as they are.  A known key that is null, or a
    list of them with a null entry, is unknown: it is left out, with a note under
    :data:`SKIPPED`, and the comparisons that need it are skipped (a real four-camera
    set ships ``"hand_T_board": null``).  Counts against the dataset's cameras and stops
    are checked by the Problem."""
    where = Where(path)
    checks.obj(doc, where)
    doc = dict(doc)
    notes = []
    for key in (*GROUND_TRUTH_POSES, *GROUND_TRUTH_PER_CAMERA, "hand_T_base", "intrinsics"):
        value = doc.get(key, ())
        unknown = value is None or (isinstance(value, list) and any(v is None for v in value))
        if not unknown:
            continue
        if value is not None and key in GROUND_TRUTH_PER_CAMERA \
                and not all(v is None for v in value):
            # One camera's pose unknown: the others' are still compared.
            at = ", ".join(f"[{d}]" for d, v in enumerate(value) if v is None)
            notes.append(f"{shown(path)}: {key}{at} is null (unknown): that camera's"
                         " comparison with ground truth is skipped")
            continue
        doc.pop(key)
        at = "" if value is None else f"[{[v is None for v in value].index(True)}]"
        notes.append(f"{shown(path)}: {key}{at} is null (unknown): the comparisons with"
                     f" ground truth that need {key} are skipped")
    if notes:
        doc[SKIPPED] = notes
    for key in GROUND_TRUTH_POSES:
        if key in doc:
            checks.rigid(doc[key], where / key)
    for key in GROUND_TRUTH_PER_CAMERA:
        if key in doc:
            poses = checks.items(doc[key], where / key, limits.MAX_CAMERAS, 1,
                                 "4x4 poses (one per camera)")
            for d, pose in enumerate(poses):
                if pose is not None:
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

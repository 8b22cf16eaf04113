"""Typed checks of values read from files or given to the data model.

Each check takes the value and ``where`` (a :class:`Where` or a string naming the file
and the key), returns the value converted (a float, an int, a finite numpy array...)
and raises :class:`~.CalibrationError` with a message that names the place, says what
was expected and what was found.  No check trusts a type: JSON gives lists where
objects are expected, strings where numbers are, ``true`` where ``1`` is (a bool is
not a number here), NaN and 1e308 where a length is.

The readers (:mod:`.readers.validate`), the targets' ``from_dict`` and
:class:`~.problem.Problem` use them; the bounds are in :mod:`.limits`.
"""

from __future__ import annotations

import math
import os
import unicodedata
from pathlib import Path

import numpy as np

from ..errors import CalibrationError
from . import limits
from .geometry import rotation_problem


class Where:
    """A place in an input, for messages: ``dataset.json: stops[3].images.camera0``.

    ``where / key`` is the place one level down (a string key or a list index).
    """

    def __init__(self, file, keys: tuple = ()):
        self.file = file
        self.keys = tuple(keys)

    def __truediv__(self, key) -> Where:
        return Where(self.file, (*self.keys, key))

    def __str__(self) -> str:
        text = ""
        for key in self.keys:
            text += f"[{key}]" if isinstance(key, int) else (f".{key}" if text else str(key))
        head = shown(self.file) if isinstance(self.file, (Path, bytes)) else str(self.file)
        return f"{head}: {text}" if text else head


def shown(value) -> str:
    """A path or a name as printable text: bytes the file system gave that are not UTF-8
    appear as ``\\xff`` escapes instead of breaking the output, and a lone surrogate
    (from a ``\\ud800`` escape in a document) as its escape."""
    if isinstance(value, bytes):
        raw = value
    else:
        text = os.fspath(value) if isinstance(value, os.PathLike) else str(value)
        try:
            raw = text.encode("utf-8", "surrogateescape")
        except UnicodeEncodeError:  # a surrogate no file name holds
            raw = text.encode("utf-8", "backslashreplace")
    text = raw.decode("utf-8", "backslashreplace")
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


def kind(value) -> str:
    """How a JSON value is called in messages."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return f"{str(value).lower()} (a boolean)"
    if isinstance(value, (int, float)):
        return f"the number {value!r}"
    if isinstance(value, str):
        text = value if len(value) <= 40 else value[:37] + "..."
        return f"the string {shown(text)!r}"
    if isinstance(value, (list, tuple)):
        return f"a list of {len(value)}"
    if isinstance(value, dict):
        return "an object"
    if isinstance(value, np.ndarray):
        return f"an array of shape {value.shape}"
    return f"a {type(value).__name__}"


def fail(where, message: str):
    raise CalibrationError(f"{where}: {message}")


def is_number(value) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and \
        not isinstance(value, (bool, np.bool_))


def obj(value, where) -> dict:
    """A JSON object."""
    if not isinstance(value, dict):
        fail(where, f"expected an object {{...}}, got {kind(value)}")
    return value


def require(entry: dict, key: str, where):
    """``entry[key]``, or a message that names the missing key."""
    if key not in entry:
        fail(where, f"missing {key!r}")
    return entry[key]


def items(value, where, max_len: int, min_len: int = 0, what: str = "entries") -> list:
    """A JSON list of ``min_len..max_len`` entries."""
    if not isinstance(value, (list, tuple)):
        fail(where, f"expected a list of {what}, got {kind(value)}")
    if not min_len <= len(value) <= max_len:
        fail(where, f"expected {min_len}..{max_len} {what}, got {len(value)}")
    return list(value)


def text(value, where, max_len: int = limits.MAX_NAME_LENGTH, name_like: bool = False) -> str:
    """A non-empty printable string; ``name_like``: a name (a camera's: it becomes a key,
    a column, a recording's entity path and a folder), returned in Unicode's NFC form so
    that two spellings of one name (é as one code point or as e and an accent) are one
    name, and a single path part: no ``/``, not ``.`` or ``..``."""
    if not isinstance(value, str):
        fail(where, f"expected a string, got {kind(value)}")
    if not value or len(value) > max_len:
        fail(where, f"expected 1..{max_len} characters, got {len(value)}")
    if not value.isprintable():
        fail(where, f"{shown(value)!r} has control or invalid characters; use printable text")
    if name_like:
        value = unicodedata.normalize("NFC", value)
        if "/" in value:
            fail(where, f"{value!r} has a /; a name cannot contain one")
        if value in (".", ".."):
            fail(where, f"{value!r} is not a name (it becomes a folder: {value!r} would"
                 " write outside the dataset); give the camera a name")
    return value


def name(value) -> str:
    """A name as :func:`text` compares it (NFC), for keys that refer to a name."""
    return unicodedata.normalize("NFC", value) if isinstance(value, str) else value


#: Millimetres per length unit: the units a dataset, a pose file or a robot model may be
#: in.  One list (the readers, the data model and the robot models use it): a unit in
#: free text ("furlongs") is refused, not taken as a label.
MM_PER = {"m": 1000.0, "cm": 10.0, "mm": 1.0, "in": 25.4}


def length_unit(value, where) -> str:
    """One of :data:`MM_PER`'s units."""
    if not isinstance(value, str) or value not in MM_PER:
        given = repr(shown(value)) if isinstance(value, str) else kind(value)
        fail(where, f"unknown length unit {given}; use one of {', '.join(MM_PER)}")
    return value


def document_text(doc, where) -> None:
    """Every string of a parsed document (keys too) valid text: no NUL character and no
    lone surrogate (``"\\ud800"`` parses as one; it breaks every encoder later).  The
    surrogates U+DC80..U+DCFF pass: they stand for the bytes of a file name that is not
    UTF-8 (as Python gives it, and as native.write writes it)."""
    stack = [(doc, ())]  # children pushed last first: the first bad string is named
    while stack:
        node, path = stack.pop()
        if isinstance(node, dict):
            for key in node:
                _valid_text(key, where, path, "key")
            stack.extend((child, (*path, key)) for key, child in reversed(node.items()))
        elif isinstance(node, list):
            stack.extend((node[k], (*path, k)) for k in range(len(node) - 1, -1, -1))
        else:
            _valid_text(node, where, path, "value")


def _valid_text(value, where, path, what) -> None:
    if not isinstance(value, str):
        return
    here = Where(where.file, (*where.keys, *path)) if isinstance(where, Where) else \
        Where(where, path)
    if "\x00" in value:
        fail(here, f"a {what} with a NUL character ({shown(value[:40])!r}); remove it")
    for c in value:
        if "\ud800" <= c <= "\udfff" and not "\udc80" <= c <= "\udcff":
            fail(here, f"a {what} with a lone surrogate ({shown(value[:40])!r}), which is not"
                 " text: write the character itself (UTF-8), or a pair of surrogates")


def real(value, where, lo: float = -math.inf, hi: float = math.inf, *, open_lo: bool = False,
         what: str = "a number") -> float:
    """A finite number in [lo, hi] ((lo, hi] with ``open_lo``)."""
    if not is_number(value):
        fail(where, f"expected {what}, got {kind(value)}")
    try:
        number = float(value)
    except OverflowError:
        number = math.inf
    if not math.isfinite(number):
        fail(where, f"expected {what}, got {number!r} (NaN and infinity are not allowed)")
    if number < lo or number > hi or (open_lo and number == lo):
        left = "(" if open_lo else "["
        fail(where, f"{number:g} is out of range; expected {what} in {left}{lo:g}, {hi:g}]")
    return number


def whole(value, where, lo: int, hi: int, what: str = "a whole number") -> int:
    """A whole number in [lo, hi]; 6.0 counts as 6, 6.5 and "6" do not."""
    if not is_number(value):
        fail(where, f"expected {what} {lo}..{hi}, got {kind(value)}")
    if isinstance(value, (float, np.floating)):
        if not math.isfinite(value) or value != int(value):
            fail(where, f"expected {what} {lo}..{hi}, got {value!r}")
    number = int(value)
    if not lo <= number <= hi:
        fail(where, f"{number} is out of range; expected {what} {lo}..{hi}")
    return number


def array(value, where, shape: tuple, what: str, bound: float = math.inf) -> np.ndarray:
    """A finite float array of ``shape`` (``None`` in the shape: any length up to the
    largest accepted, which the caller checks), every |entry| <= ``bound``."""
    if isinstance(value, np.ndarray):
        arr = value
    else:
        if not isinstance(value, (list, tuple)):
            fail(where, f"expected {what}, got {kind(value)}")
        if _has_boolean(value):  # np.asarray([True, 0.5]) is [1.0, 0.5]
            fail(where, f"expected {what}: every entry a number (got a boolean, true or"
                 " false)")
        try:
            arr = np.asarray(value)
        except (ValueError, TypeError, OverflowError):
            fail(where, f"expected {what}: rows of equal length of numbers")
    if arr.dtype.kind not in "iuf" or arr.dtype == object:
        fail(where, f"expected {what}: every entry a number (got {_entry_kind(arr)})")
    if arr.ndim != len(shape) or any(s is not None and s != n for s, n in zip(shape, arr.shape)):
        want = "x".join("k" if s is None else str(s) for s in shape)
        fail(where, f"expected {what} ({want}), got shape {'x'.join(map(str, arr.shape))}")
    arr = arr.astype(float)
    if not np.all(np.isfinite(arr)):
        fail(where, f"{what} has NaN or infinite entries")
    if bound < math.inf and arr.size and np.abs(arr).max() > bound:
        fail(where, f"{what} has an entry of {np.abs(arr).max():.3g}; entries must be at most"
             f" {bound:g} in size")
    return arr


def _has_boolean(value) -> bool:
    stack = [value]
    while stack:
        node = stack.pop()
        if isinstance(node, (bool, np.bool_)):
            return True
        if isinstance(node, (list, tuple)):
            stack.extend(node)
    return False


def _entry_kind(arr: np.ndarray) -> str:
    if arr.dtype.kind == "b":
        return "booleans"
    if arr.dtype.kind in "US":
        return "strings"
    return "other values"


def rigid(value, where, what: str = "a 4x4 pose") -> np.ndarray:
    """A 4x4 rigid transform (rotation to 1e-4, translation bounded), as given."""
    matrix = array(value, where, (4, 4), what)
    if np.abs(matrix[:3, :3]).max() > 1.0 + limits.ROTATION_TOLERANCE:
        fail(where, f"rotation part has an entry of {np.abs(matrix[:3, :3]).max():.3g}; a"
             " rotation's entries are at most 1 in size: fix the pose")
    problem = rotation_problem(matrix)
    if problem:
        fail(where, f"{problem}; fix the pose")
    check_translation(matrix, where)
    return matrix


def check_translation(matrix: np.ndarray, where) -> None:
    size = float(np.abs(matrix[:3, 3]).max())
    if size > limits.MAX_TRANSLATION:
        fail(where, f"translation of {size:.3g} is out of range (at most"
             f" {limits.MAX_TRANSLATION:g} in the dataset's units); check the units of this"
             " pose")


def intrinsic_matrix(value, where) -> np.ndarray:
    """A camera matrix: focal lengths in [1, 1e6] px, principal point and skew within
    1e6 px, last row [0, 0, 1]."""
    K = array(value, where, (3, 3), "a 3x3 camera matrix K", bound=limits.MAX_PIXEL)
    if not np.allclose(K[2], [0.0, 0.0, 1.0], rtol=0, atol=1e-9) or \
            abs(K[1, 0]) > 1e-9 * abs(K[1, 1]):
        fail(where, f"K must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]], got {K.tolist()}")
    for name, f in (("fx", K[0, 0]), ("fy", K[1, 1])):
        if not limits.MIN_FOCAL <= f <= limits.MAX_PIXEL:
            fail(where, f"focal length {name} = {f:g} px is out of range"
                 f" [{limits.MIN_FOCAL:g}, {limits.MAX_PIXEL:g}]")
    return K


def distortion(value, where) -> np.ndarray:
    """OpenCV's distortion vector: 4, 5, 8, 12 or 14 finite coefficients, each at most
    1e4 in size."""
    if isinstance(value, (list, tuple)) and value and isinstance(value[0], (list, tuple)):
        value = [v for row in value for v in (row if isinstance(row, (list, tuple)) else [row])]
    dist = np.ravel(array(value, where, (None,), "a list of distortion coefficients"))
    if dist.size not in limits.DIST_LENGTHS:
        fail(where, f"{dist.size} distortion coefficients; OpenCV's models have"
             f" {', '.join(map(str, limits.DIST_LENGTHS))} (k1 k2 p1 p2 [k3 ...])")
    if np.abs(dist).max() > limits.MAX_DIST_COEFFICIENT:
        fail(where, f"distortion coefficient of {np.abs(dist).max():.3g} is out of range (at"
             f" most {limits.MAX_DIST_COEFFICIENT:g}); check dist")
    return dist


def image_size(value, where) -> tuple[int, int]:
    """(width, height) in pixels."""
    pair = items(value, where, 2, 2, "sides (width, height)")
    return tuple(whole(v, where, limits.MIN_IMAGE_SIDE, limits.MAX_IMAGE_SIDE,
                       "an image side in pixels") for v in pair)


def depth(value, where, limit: int = limits.MAX_JSON_DEPTH) -> None:
    """Refuse documents nested deeper than ``limit``."""
    stack = [(value, 1)]
    while stack:
        node, level = stack.pop()
        if level > limit:
            fail(where, f"nested more than {limit} levels deep; a dataset needs at most 6")
        if isinstance(node, dict):
            stack.extend((v, level + 1) for v in node.values())
        elif isinstance(node, list):
            stack.extend((v, level + 1) for v in node)


def square_size(value, where) -> float:
    """A board's square (or spacing): a positive, bounded length; a negative one is named
    for what it does (it mirrors the board, which turns X by 180 degrees)."""
    if is_number(value) and value < 0:
        fail(where, f"expected a positive square size, got {value!r}: a negative size mirrors"
             " the board and turns X by 180 degrees")
    return real(value, where, 0.0, limits.MAX_SQUARE, open_lo=True,
                what="a positive square size (dataset units)")


def flag(value, where) -> bool:
    """A boolean (``true`` / ``false``); 0, 1 and "yes" are not."""
    if not isinstance(value, (bool, np.bool_)):
        fail(where, f"expected true or false, got {kind(value)}")
    return bool(value)


def choice(value, where, choices) -> str:
    """One of ``choices`` (strings)."""
    name = text(value, where)
    if name not in choices:
        fail(where, f"{shown(name)!r} is not one of {', '.join(map(repr, choices))}")
    return name


def json_integer(token: str):
    """json's parse_int: a whole number, or (beyond any float's range and Python's own
    limit on digits, which raised a ValueError) the float it rounds to, infinite: the
    checks on numbers then refuse it where it stands."""
    return int(token) if len(token) <= 300 else float(token)

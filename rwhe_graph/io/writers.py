"""Atomic writers for everything a run outputs: text, JSON, CSV.

A path holds either its old content or the whole new one, never a part.  JSON is strict
(RFC 8259): no NaN or Infinity, which most parsers outside Python refuse.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from pathlib import Path

import numpy as np

from ..errors import CalibrationError
from .temporaries import LIVE, sweep, temporary_path


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    """Write through a temporary beside ``path`` (``.<name>.rwhe-tmp-<pid>``, see
    :mod:`.outputs`, which also sweeps those a killed run left) and rename it in place."""
    path = Path(path)
    sweep(path.parent)
    tmp = temporary_path(path)
    LIVE.add(tmp)
    try:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        make_public(tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    finally:
        LIVE.discard(tmp)


def csv_text(rows: list[dict], fields: list[str]) -> str:
    """Rows (dicts) as CSV with these columns; other keys are left out."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=fields, extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


#: Set (to anything but "" or "0") to make :func:`json_text` refuse non-finite numbers
#: instead of writing them as null: the tests set it, so that a NaN a new value brings
#: fails there, with its place, before a user's file holds a null nobody explained.
STRICT_ENV = "RWHE_STRICT_JSON"


def json_text(data) -> str:
    """The JSON text every writer uses: strict JSON, numpy arrays and paths as lists and
    strings, and every non-finite number (NaN, +-Infinity) as null.

    A value that is null for a reason should say it where it is made (e.g. result.json's
    ``optimizer.initial_error_note``); this is the net under those.  With the environment
    variable :data:`STRICT_ENV` set, a non-finite number raises ValueError naming where it
    is instead.
    """
    nulled: list[str] = []
    finite = finite_json(data, "$", nulled)
    if nulled and os.environ.get(STRICT_ENV, "") not in ("", "0"):
        raise ValueError(f"non-finite numbers in a JSON document ({STRICT_ENV} is set): "
                         + ", ".join(nulled[:10]) + (" ..." if len(nulled) > 10 else ""))
    # allow_nan=False: whatever the walk above missed fails here, never writes NaN.
    return json.dumps(finite, indent=1, default=_json_default, allow_nan=False) + "\n"


def finite_json(data, where: str = "$", nulled: list | None = None):
    """``data`` as plain JSON values (dicts, lists, str, int, float, bool, None) with every
    non-finite float replaced by None; the places replaced are appended to ``nulled``
    (``$.optimizer.initial_error``, ``$.rows[3].e_t``)."""
    if isinstance(data, bool) or data is None or isinstance(data, str):
        return data
    if isinstance(data, (float, np.floating)):
        if math.isfinite(data):
            return float(data)
        if nulled is not None:
            nulled.append(where)
        return None
    if isinstance(data, (int, np.integer)):
        return int(data)
    if isinstance(data, np.bool_):
        return bool(data)
    if isinstance(data, np.ndarray):
        return finite_json(data.tolist(), where, nulled)
    if isinstance(data, dict):
        return {_key(k): finite_json(v, f"{where}.{k}", nulled) for k, v in data.items()}
    if isinstance(data, (list, tuple)):
        return [finite_json(v, f"{where}[{i}]", nulled) for i, v in enumerate(data)]
    return data  # paths and the like: json.dumps' default below


def _key(key):
    """Dict keys as json.dumps takes them (numpy integers, e.g. stop indices, as int)."""
    return int(key) if isinstance(key, np.integer) else key


def make_public(path) -> None:
    """mkstemp makes 0600 files; give the result the mode a plain open() would."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, 0o666 & ~umask)


def write_json_atomic(path: str | os.PathLike, data) -> None:
    """Write JSON so that ``path`` holds either the old file or the whole new one."""
    path = Path(path)
    if not path.parent.exists():
        raise CalibrationError(f"{path}: folder {path.parent} does not exist")
    write_text_atomic(path, json_text(data))


def _json_default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj)}")

"""Atomic writers for everything a run outputs: text, JSON, CSV.

A path holds either its old content or the whole new one, never a part.
"""

from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path

import numpy as np

from ..errors import CalibrationError
from .outputs import LIVE, sweep, temporary_path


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


def json_text(data) -> str:
    """The JSON text every writer uses (numpy arrays and paths as lists and strings)."""
    return json.dumps(data, indent=1, default=_json_default) + "\n"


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

"""Atomic writers for everything a run outputs: text, JSON, CSV.

A path holds either its old content or the whole new one, never a part.
"""

from __future__ import annotations

import csv
import io
import json
import os
import tempfile
from pathlib import Path

import numpy as np

from .errors import CalibrationError


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        make_public(tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_csv_atomic(path: str | os.PathLike, rows: list[dict], fields: list[str]) -> None:
    """Rows (dicts) as CSV with these columns, written atomically; other keys are left out."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=fields, extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)
    write_text_atomic(Path(path), buf.getvalue())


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
    write_text_atomic(path, json.dumps(data, indent=1, default=_json_default) + "\n")


def _json_default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj)}")

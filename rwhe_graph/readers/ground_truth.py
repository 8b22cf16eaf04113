"""``ground_truth.json`` beside any layout: X and Z_d in the result's names (see frames.py)."""

from __future__ import annotations

import json
from pathlib import Path

from ..errors import CalibrationError
from ..writers import write_json_atomic

FILE = "ground_truth.json"


def read(folder: Path) -> dict | None:
    path = Path(folder) / FILE
    if not path.exists():
        return None
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise CalibrationError(f"{path}: invalid JSON ({exc})") from None


def write(ground_truth: dict | None, folder: Path) -> None:
    if ground_truth is not None:
        write_json_atomic(Path(folder) / FILE, ground_truth)

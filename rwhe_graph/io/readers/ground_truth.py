"""``ground_truth.json`` beside any layout: X and Z_d in the result's names (see frames.py)."""

from __future__ import annotations

import os
from pathlib import Path

from ...model.checks import shown
from .. import inputs
from ..writers import write_json_atomic
from . import validate

FILE = "ground_truth.json"


def read(folder: Path) -> dict | None:
    """The checked document (see :func:`.validate.ground_truth_document`), or None."""
    path = Path(folder) / FILE
    if not os.path.lexists(path):
        return None
    inputs.inside(folder, Path(FILE), shown(folder))  # a symlink out of the folder
    return validate.ground_truth_document(validate.load_json(path), path)


def write(ground_truth: dict | None, folder: Path) -> None:
    if ground_truth is not None:
        write_json_atomic(Path(folder) / FILE, ground_truth)

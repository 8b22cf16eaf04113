"""Calibration targets, one module each, registered by ``board.type``.

To add a target: write a module with a :class:`~.base.Target` subclass and add it to
``TARGETS`` below.
"""

from __future__ import annotations

from ..errors import CalibrationError
from .base import Detection, Target, Texture
from .charuco import Charuco
from .chessboard import Chessboard
from .circles import CircleGrid
from .tags import AprilGrid, AprilTags, TagGrid

TARGETS: dict[str, type[Target]] = {cls.kind: cls for cls in (
    Chessboard, Charuco, AprilTags, TagGrid, AprilGrid, CircleGrid)}


def target_from_dict(entry: dict, where: str = "board") -> Target:
    """The target a dataset.json ``board`` entry describes (``type`` defaults to chessboard)."""
    if not isinstance(entry, dict):
        raise CalibrationError(f"{where}: expected an object with a type and its fields, got"
                               f" {entry!r}")
    kind = entry.get("type", "chessboard")
    if kind not in TARGETS:
        raise CalibrationError(
            f"{where}: board type {kind!r} is not supported; use one of {sorted(TARGETS)}")
    try:
        return TARGETS[kind].from_dict(entry)
    except CalibrationError as exc:
        raise CalibrationError(f"{where}: {exc}") from None


__all__ = ["AprilGrid", "AprilTags", "Charuco", "Chessboard", "CircleGrid", "Detection",
           "TagGrid", "Target", "Texture", "TARGETS", "target_from_dict"]

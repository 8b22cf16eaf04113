"""Calibration targets, one module each, registered by ``board.type``.

To add a target: write a module with a :class:`~.base.Target` subclass and add it to
``TARGETS`` below.
"""

from __future__ import annotations

from ..errors import CalibrationError
from .base import Detection, Target
from .chessboard import Chessboard

TARGETS: dict[str, type[Target]] = {cls.kind: cls for cls in (Chessboard,)}


def target_from_dict(entry: dict, where: str = "board") -> Target:
    """The target a dataset.json ``board`` entry describes (``type`` defaults to chessboard)."""
    kind = entry.get("type", "chessboard")
    if kind not in TARGETS:
        raise CalibrationError(
            f"{where}: board type {kind!r} is not supported yet; use one of {sorted(TARGETS)}")
    return TARGETS[kind].from_dict(entry)


__all__ = ["Chessboard", "Detection", "Target", "TARGETS", "target_from_dict"]

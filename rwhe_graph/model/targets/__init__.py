"""Calibration targets, one module each, registered by ``board.type``.

To add a target: write a module with a :class:`~.base.Target` subclass and add it to
``TARGETS`` below.
"""

from __future__ import annotations

from ...errors import CalibrationError
from ..checks import kind as kind_of
from ..checks import shown
from .base import Detection, Target, Texture
from .charuco import Charuco
from .chessboard import Chessboard
from .circles import CircleGrid
from .tags import AprilGrid, AprilTags, TagGrid

TARGETS: dict[str, type[Target]] = {cls.kind: cls for cls in (
    Chessboard, Charuco, AprilTags, TagGrid, AprilGrid, CircleGrid)}


def target_from_dict(entry: dict, where: str = "board") -> Target:
    """The target a dataset.json ``board`` entry describes (``type`` defaults to chessboard).

    The generic shape (an object with a string ``type``) is checked here; each target's
    ``from_dict`` checks its own fields and raises CalibrationError naming the field.
    """
    if not isinstance(entry, dict):
        raise CalibrationError(f"{where}: expected an object {{\"type\": ..., ...}}, got"
                               f" {kind_of(entry)}")
    kind = entry.get("type", "chessboard")
    if not isinstance(kind, str):
        raise CalibrationError(f"{where}.type: expected a string (one of {sorted(TARGETS)}),"
                               f" got {kind_of(kind)}")
    if kind not in TARGETS:
        raise CalibrationError(
            f"{where}: board type {shown(kind)!r} is not supported; use one of"
            f" {sorted(TARGETS)}")
    try:
        return TARGETS[kind].from_dict(entry)
    except CalibrationError as exc:
        raise CalibrationError(f"{where}: {exc}") from None
    except (KeyError, TypeError, ValueError, OverflowError) as exc:  # a target that checks less
        raise CalibrationError(f"{where}: not a valid {kind} entry ({type(exc).__name__}:"
                               f" {exc})") from None


__all__ = ["AprilGrid", "AprilTags", "Charuco", "Chessboard", "CircleGrid", "Detection",
           "TagGrid", "Target", "Texture", "TARGETS", "target_from_dict"]

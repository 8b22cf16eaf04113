"""What every calibration target offers: points in its own frame and a detector.

A target's point ``k`` is row ``k`` of :attr:`Target.points`; a detection names the
points it found by these ids, so partial views (a board half out of the image, a
ChArUco corner hidden by a tag) are ordinary observations.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import numpy as np


@dataclass(frozen=True)
class Detection:
    """The points a detector found in one image.

    Attributes
    ----------
    ids : (k,) int array - point ids (rows of :attr:`Target.points`), each at most once
    pixels : (k, 2) float array - their image positions, pixels (x right, y down)
    """

    ids: np.ndarray
    pixels: np.ndarray


class Target(ABC):
    """A calibration target: known points in the board frame and a detector for them.

    The board frame is the paper's ``world`` in the eye-in-hand mount; ``z`` points
    into the board.  Subclasses are frozen dataclasses registered by their ``kind``
    (``dataset.json``'s ``board.type``) in :mod:`rwhe_graph.targets`.
    """

    #: ``board.type`` in dataset.json.
    kind: ClassVar[str]

    @property
    @abstractmethod
    def points(self) -> np.ndarray:
        """(n, 3) read-only array - every point in the board frame, dataset units."""

    @property
    def n_points(self) -> int:
        return len(self.points)

    @property
    @abstractmethod
    def scale(self) -> float:
        """A typical length on the board (a square's side), dataset units."""

    @abstractmethod
    def detect(self, gray: np.ndarray) -> Detection | None:
        """Find the target in a (H, W) uint8 grey image; None when it is not there."""

    @abstractmethod
    def outline(self) -> np.ndarray:
        """(m, 3) closed polygon of the board's edge in the board frame, dataset units."""

    @abstractmethod
    def describe(self) -> str:
        """A few words for messages, e.g. ``"8x6 chessboard"``."""

    @abstractmethod
    def to_dict(self) -> dict:
        """The ``board`` entry of dataset.json (with ``"type": kind``)."""

    @classmethod
    @abstractmethod
    def from_dict(cls, entry: dict) -> Target:
        """The target an entry of dataset.json describes (its ``type`` already matched)."""


def read_only(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array

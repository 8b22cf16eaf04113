"""The ChArUco target: a chessboard with ArUco markers in its white squares.

OpenCV's own board frame: origin at the board's outer top-left corner as
``CharucoBoard.generateImage`` draws it, x along the ``squares_x`` direction
(right on the print), y along ``squares_y`` (down), z into the board.  Point ``k``
is ChArUco corner id ``k = r * (squares_x - 1) + c`` at ``((c + 1) * square,
(r + 1) * square, 0)``.  The markers name the corners, so any part of the board
gives a pose and the origin never depends on the view.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache

import cv2
import numpy as np

from ...errors import CalibrationError
from .aruco import dictionary, dictionary_name, dictionary_size
from .base import Detection, Target, Texture, read_only
from .fields import Fields

#: Fewest corners a view may have: PnP from 4 neighbouring corners predicts the rest of
#: the board to 2 px (median, 120 px worst), from 6 to 0.07 px (0.3 px worst).
MIN_CORNERS = 6
#: Texels a square in the renderer's texture (an integer keeps every edge on a texel).
TEXELS_PER_SQUARE = 100


@dataclass(frozen=True)
class Charuco(Target):
    """A ChArUco board of ``squares_x`` x ``squares_y`` squares.

    Parameters
    ----------
    squares_x, squares_y : int - squares along a row and along a column (>= 2 each;
        OpenCV's ``CharucoBoard((squares_x, squares_y), ...)``)
    square : float - side of a square, dataset units
    marker : float - side of a marker, dataset units (< square)
    dictionary : str - OpenCV's dictionary, e.g. ``"DICT_5X5_100"``
    legacy_pattern : bool - boards made by OpenCV before 4.6 start the markers one
        square later when ``squares_y`` is even; a wrong flag finds nothing (no wrong ids)
    min_points : int - fewest corners a view may have (default 6)
    """

    kind = "charuco"

    squares_x: int
    squares_y: int
    square: float
    marker: float
    dictionary: str = "DICT_5X5_100"
    legacy_pattern: bool = False
    min_corners: int = MIN_CORNERS

    def __post_init__(self):
        object.__setattr__(self, "dictionary", dictionary_name(self.dictionary))
        if self.squares_x < 2 or self.squares_y < 2:
            raise CalibrationError(f"a ChArUco board needs at least 2x2 squares, got"
                                   f" {self.squares_x}x{self.squares_y}")
        if not 0 < self.marker < self.square:
            raise CalibrationError(f"ChArUco marker side ({self.marker}) must be positive and"
                                   f" smaller than the square ({self.square})")
        markers = (self.squares_x * self.squares_y) // 2
        if markers > dictionary_size(self.dictionary):
            raise CalibrationError(
                f"a {self.squares_x}x{self.squares_y} ChArUco board needs {markers} markers;"
                f" {self.dictionary} has {dictionary_size(self.dictionary)}")
        if not 4 <= self.min_corners <= self.n_points:
            raise CalibrationError(f"ChArUco min_points must be in 4..{self.n_points}, got"
                                   f" {self.min_corners}")

    @property
    def min_points(self) -> int:
        return self.min_corners

    @property
    def scale(self) -> float:
        return self.square

    @cached_property
    def points(self) -> np.ndarray:
        n = (self.squares_x - 1) * (self.squares_y - 1)
        r, c = np.divmod(np.arange(n), self.squares_x - 1)
        return read_only(np.column_stack([(c + 1) * self.square, (r + 1) * self.square,
                                          np.zeros(n)]).astype(float))

    def outline(self) -> np.ndarray:
        w, h = self.squares_x * self.square, self.squares_y * self.square
        return np.array([[0, 0, 0], [w, 0, 0], [w, h, 0], [0, h, 0], [0, 0, 0]], float)

    def describe(self) -> str:
        return f"{self.squares_x}x{self.squares_y} ChArUco board"

    def detect(self, gray: np.ndarray) -> Detection | None:
        corners, ids, _, _ = _detector(self).detectBoard(gray)
        if ids is None or len(ids) == 0:
            return None
        ids = ids.ravel().astype(int)
        order = np.argsort(ids)
        return Detection(ids[order], corners.reshape(-1, 2)[order].astype(float))

    def texture(self) -> Texture:
        pps = TEXELS_PER_SQUARE
        image = _board(self).generateImage((self.squares_x * pps, self.squares_y * pps),
                                           marginSize=0, borderBits=1)
        margin = pps // 2  # white paper around the outer squares
        image = cv2.copyMakeBorder(image, margin, margin, margin, margin, cv2.BORDER_CONSTANT,
                                   value=255)
        m = margin * self.square / pps
        return Texture((image / 255.0).astype(np.float32),
                       (-m, -m, self.squares_x * self.square + m,
                        self.squares_y * self.square + m))

    def to_dict(self) -> dict:
        return {"type": self.kind, "squares_x": self.squares_x, "squares_y": self.squares_y,
                "square": self.square, "marker": self.marker, "dictionary": self.dictionary,
                "legacy_pattern": self.legacy_pattern, "min_points": self.min_corners}

    @classmethod
    def from_dict(cls, entry: dict) -> Charuco:
        f = Fields(entry, cls.kind)
        return cls(squares_x=f.integer("squares_x", "squares along a row", 2),
                   squares_y=f.integer("squares_y", "squares along a column", 2),
                   square=f.number("square", "side of a square"),
                   marker=f.number("marker", "side of a marker"),
                   dictionary=f.text("dictionary", "OpenCV dictionary", "DICT_5X5_100"),
                   legacy_pattern=f.flag("legacy_pattern", False),
                   min_corners=f.integer("min_points", "fewest corners a view", 4, MIN_CORNERS))


# The OpenCV objects are not picklable; a cache keyed by the (frozen, hashable) target
# keeps the target itself a plain value that a process pool can send.
@lru_cache(maxsize=8)
def _board(target: Charuco):
    board = cv2.aruco.CharucoBoard((target.squares_x, target.squares_y), target.square,
                                   target.marker, dictionary(target.dictionary))
    board.setLegacyPattern(target.legacy_pattern)
    return board


@lru_cache(maxsize=8)
def _detector(target: Charuco):
    params = cv2.aruco.CharucoParameters()
    # Two markers at least: one marker alone gave corners 3.5 px off on rendered views.
    params.minMarkers = 2
    return cv2.aruco.CharucoDetector(_board(target), params, cv2.aruco.DetectorParameters())

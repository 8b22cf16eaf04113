"""The chessboard target: inner corners found by OpenCV's chessboard detectors.

Corner ``k = r * cols + c`` sits at ``(c * square, r * square_height, 0)`` in the
board frame, the convention of the paper's own program.  OpenCV may return the
corners turned by 180 degrees; ``corner_order`` says how they are put in board order.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np

from ...errors import CalibrationError
from .. import checks, limits
from .base import Detection, Target, Texture, grid_texture, read_only

SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
CORNER_ORDERS = ("paper", "black-corner")


@dataclass(frozen=True)
class Chessboard(Target):
    """A chessboard of ``rows`` x ``cols`` inner corners.

    Parameters
    ----------
    rows, cols : int - inner corners along a column and along a row (OpenCV's pattern
        size is ``(cols, rows)``)
    square : float - side of a square along a row, dataset units
    square_height : float, optional - side along a column when it differs
    corner_order : {"paper", "black-corner"} - "paper": corner 0 below the last one in
        the image (the paper program's rule); "black-corner": corner 0 diagonally next
        to a black outer corner square, unambiguous at any camera roll but needs
        rows + cols odd
    """

    kind = "chessboard"

    rows: int
    cols: int
    square: float
    square_height: float | None = None
    corner_order: str = "paper"

    def __post_init__(self):
        rows = checks.whole(self.rows, "board rows", limits.MIN_BOARD_SIDE,
                            limits.MAX_BOARD_SIDE, "a whole number of inner corners")
        cols = checks.whole(self.cols, "board cols", limits.MIN_BOARD_SIDE,
                            limits.MAX_BOARD_SIDE, "a whole number of inner corners")
        if rows * cols > limits.MAX_BOARD_POINTS:
            raise CalibrationError(f"board has {rows}x{cols} = {rows * cols} inner corners; at"
                                   f" most {limits.MAX_BOARD_POINTS} are accepted")
        square = checks.square_size(self.square, "board square")
        height = None if self.square_height is None else checks.square_size(self.square_height,
                                                                  "board square_height")
        for name, value in (("rows", rows), ("cols", cols), ("square", square),
                            ("square_height", height)):
            object.__setattr__(self, name, value)
        if not isinstance(self.corner_order, str) or self.corner_order not in CORNER_ORDERS:
            raise CalibrationError(f"board corner_order must be 'paper' or 'black-corner',"
                                   f" got {checks.kind(self.corner_order)}")
        if self.corner_order == "black-corner" and (self.rows + self.cols) % 2 == 0:
            raise CalibrationError(
                f"a {self.cols}x{self.rows} chessboard looks the same turned by 180 degrees, so"
                " corner_order 'black-corner' cannot fix its origin; use 'paper'")

    @property
    def pattern_size(self) -> tuple[int, int]:
        """OpenCV's (columns, rows) of inner corners."""
        return (self.cols, self.rows)

    @property
    def n_corners(self) -> int:
        return self.rows * self.cols

    @property
    def scale(self) -> float:
        return self.square

    @property
    def min_points(self) -> int:
        return self.n_corners  # OpenCV's detectors find the whole board or nothing

    @property
    def ambiguity(self) -> str | None:
        if self.corner_order == "paper":
            return (f"a {self.describe()} with corner_order 'paper': corner 0 is the one below"
                    " the last in the image, right while the camera rolls less than 90"
                    " degrees relative to the board")
        return None

    @property
    def _height(self) -> float:
        return self.square if self.square_height is None else self.square_height

    @cached_property
    def points(self) -> np.ndarray:
        r, c = np.divmod(np.arange(self.n_corners), self.cols)
        return read_only(np.column_stack([c * self.square, r * self._height,
                                          np.zeros(self.n_corners)]).astype(float))

    def world_t_corners(self) -> np.ndarray:
        """(rows*cols, 3) corner positions in the board (eye-in-hand: world) frame; a copy."""
        return self.points.copy()

    def outline(self) -> np.ndarray:
        sq, sh = self.square, self._height
        return np.array([[-sq, -sh, 0], [self.cols * sq, -sh, 0],
                         [self.cols * sq, self.rows * sh, 0], [-sq, self.rows * sh, 0],
                         [-sq, -sh, 0]])

    def describe(self) -> str:
        return f"{self.cols}x{self.rows} chessboard"

    def texture(self) -> Texture:
        sq, sh = self.square, self._height
        # A white margin of one square around the outer squares, as printed boards have;
        # 40 texels a square put every edge on a texel boundary.
        extent = (-2 * sq, -2 * sh, (self.cols + 1) * sq, (self.rows + 1) * sh)
        x, y = grid_texture(extent, sq / 40)
        ix, iy = np.floor(x / sq), np.floor(y / sh)
        on_squares = (x > -sq) & (x < self.cols * sq) & (y > -sh) & (y < self.rows * sh)
        black = on_squares & ((ix + iy) % 2 == 0)
        return Texture(np.where(black, 0.0, 1.0).astype(np.float32), extent)

    def detect(self, gray: np.ndarray) -> Detection | None:
        if min(self.rows, self.cols) < 3:
            raise CalibrationError(
                f"a {self.describe()} cannot be found in images: OpenCV's chessboard detector"
                " needs at least 3x3 inner corners")
        # The standard detector with FAST_CHECK gives up in ~15 ms on an image without a
        # board (~160 ms without it); the sector-based detector then finds most boards it
        # misses.  Its EXHAUSTIVE flag is not used: it costs up to 1 s a blank image and
        # found boards in empty images of a real set.
        flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE \
            | cv2.CALIB_CB_FAST_CHECK
        found, corners = cv2.findChessboardCorners(gray, self.pattern_size, flags=flags)
        if found:
            corners = cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1), SUBPIX_CRITERIA)
        else:
            found, corners = cv2.findChessboardCornersSB(gray, self.pattern_size)
            if not found:
                return None
        pixels = self.order_corners(corners.reshape(-1, 2).astype(float), gray)
        return Detection(np.arange(self.n_corners), pixels)

    def order_corners(self, corners: np.ndarray, gray: np.ndarray | None = None) -> np.ndarray:
        """Put OpenCV's corners in board order; it may return them turned by 180 degrees.

        "paper" rule: corner 0 below the last one in the image, right while the camera
        rolls less than 90 degrees relative to the board.  "black-corner" rule: corner 0
        is the one diagonally next to a black outer corner square, judged from the image.
        """
        if self.corner_order == "black-corner" and gray is not None:
            near_first, near_last = self._outer_square_intensities(corners, gray)
            if near_first is not None:
                return corners[::-1].copy() if near_first > near_last else corners
        return corners[::-1].copy() if corners[0, 1] < corners[-1, 1] else corners

    def _outer_square_intensities(self, corners, gray):
        """Mean grey level of the outer squares diagonal to the first and the last corner."""
        r, c = np.divmod(np.arange(self.n_corners), self.cols)
        grid = np.column_stack([c, r]).astype(np.float64)
        H, _ = cv2.findHomography(grid, corners.astype(np.float64))
        if H is None:
            return None, None
        offsets = np.array([[dx, dy] for dx in (-0.25, 0, 0.25) for dy in (-0.25, 0, 0.25)])
        values = []
        for center in ((-0.5, -0.5), (self.cols - 0.5, self.rows - 0.5)):
            pts = cv2.perspectiveTransform((np.asarray(center) + offsets).reshape(-1, 1, 2), H)
            pts = np.rint(pts.reshape(-1, 2)).astype(int)
            inside = (pts[:, 0] >= 0) & (pts[:, 0] < gray.shape[1]) & (pts[:, 1] >= 0) \
                & (pts[:, 1] < gray.shape[0])
            if not inside.all():
                return None, None
            values.append(float(gray[pts[:, 1], pts[:, 0]].mean()))
        return values

    def to_dict(self) -> dict:
        entry = {"type": self.kind, "rows": self.rows, "cols": self.cols, "square": self.square,
                 "corner_order": self.corner_order}
        if self.square_height is not None:
            entry["square_height"] = self.square_height
        return entry

    @classmethod
    def from_dict(cls, entry: dict) -> Chessboard:
        """``{"type": "chessboard", "rows", "cols", "square", "square_height"?,
        "corner_order"?}``, every field checked (messages name the field)."""
        def side(key):
            return checks.whole(checks.require(entry, key, "chessboard"), key,
                                limits.MIN_BOARD_SIDE, limits.MAX_BOARD_SIDE,
                                "a whole number of inner corners")

        def length(key):
            return checks.square_size(entry[key], key)

        rows, cols = side("rows"), side("cols")
        checks.require(entry, "square", "chessboard")
        height = None if entry.get("square_height") is None else length("square_height")
        # Odd boards have a colour-fixed origin; that is the native layout's default.
        order = entry.get("corner_order", "black-corner" if (rows + cols) % 2 else "paper")
        if not isinstance(order, str) or order not in CORNER_ORDERS:
            checks.fail("corner_order", f"expected one of {list(CORNER_ORDERS)}, got"
                        f" {checks.kind(order)}")
        return cls(rows=rows, cols=cols, square=length("square"), square_height=height,
                   corner_order=order)

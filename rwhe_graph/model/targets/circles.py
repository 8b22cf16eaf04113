"""Circle grids found by OpenCV's ``findCirclesGrid``: symmetric, or asymmetric (OpenCV's
staggered layout), optionally with one large dot that marks the origin.

Symmetric: point ``k = r * cols + c`` is the dot centre at ``(c, r) * square``.
With ``origin_marker`` "large_dot", point 0 is the large dot and, of the two grid
directions leaving it, x is the one that makes z point into the board (x then y
turn clockwise as the camera sees the print); without a marker, point 0 is the
end dot below the last one in the image (the paper's rule for chessboards).
Asymmetric (``cols`` dots a row, rows staggered by half a pitch): point
``k = r * cols + c`` at ``((2 c + r % 2) * square, r * square, 0)``, OpenCV's own
layout; it is unambiguous only with an odd number of rows.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np

from ...errors import CalibrationError
from .base import Detection, Target, Texture, downsample, grid_texture, read_only
from .fields import Fields

GRIDS = ("symmetric", "asymmetric")
ORIGIN_MARKERS = ("large_dot",)
#: The origin dot must cover this many times the area of the next largest corner dot
#: (the real set's smallest ratio is 1.9).
ORIGIN_RATIO = 1.3


@dataclass(frozen=True)
class CircleGrid(Target):
    """A grid of ``rows`` x ``cols`` dots: dark on white paper, or white on black.

    Parameters
    ----------
    rows, cols : int - dots along a column and along a row (OpenCV's pattern size is
        ``(cols, rows)``)
    square : float - centre-to-centre spacing of neighbouring dots in a row, dataset
        units (the asymmetric grid's rows are ``square`` apart, its dots ``2 square``)
    grid : "symmetric" or "asymmetric"
    origin_marker : "large_dot" or None
    dot_diameter, big_dot_diameter : float, optional - for the renderer only
    """

    kind = "circles"

    rows: int
    cols: int
    square: float
    grid: str = "symmetric"
    origin_marker: str | None = None
    dot_diameter: float | None = None
    big_dot_diameter: float | None = None

    def __post_init__(self):
        if self.rows < 2 or self.cols < 2:
            raise CalibrationError(f"a circle grid needs at least 2x2 dots, got"
                                   f" {self.cols}x{self.rows}")
        if not (np.isfinite(self.square) and self.square > 0):
            raise CalibrationError(f"circle spacing (square) must be a positive number, got"
                                   f" {self.square}; a negative size mirrors the board")
        if self.grid not in GRIDS:
            raise CalibrationError(f"circle grid must be one of {GRIDS}, got {self.grid!r}")
        if self.origin_marker is not None and (self.origin_marker not in ORIGIN_MARKERS
                                               or self.grid != "symmetric"):
            raise CalibrationError(f"origin_marker {self.origin_marker!r}: only a symmetric"
                                   " grid with 'large_dot' is supported")
        if self.grid == "asymmetric" and self.rows % 2 == 0:
            raise CalibrationError(
                f"an asymmetric circle grid with {self.rows} rows looks the same turned by"
                " 180 degrees, so its origin would flip between views (wrong in 2 of 3"
                " rendered views); use an odd number of rows")
        if self.grid == "symmetric" and self.origin_marker is None and self.rows == self.cols:
            raise CalibrationError(
                f"a {self.cols}x{self.rows} symmetric circle grid without an origin marker"
                " looks the same turned by 90 degrees; its origin cannot be found. Use a"
                " board with a large origin dot (origin_marker 'large_dot') or unequal rows"
                " and cols")

    @property
    def min_points(self) -> int:
        return self.rows * self.cols

    @property
    def scale(self) -> float:
        return self.square

    @property
    def ambiguity(self) -> str | None:
        if self.grid == "symmetric" and self.origin_marker is None:
            return (f"a {self.describe()} without an origin marker: point 0 is the end dot"
                    " below the last in the image, right while the camera rolls less than 90"
                    " degrees relative to the board")
        return None

    @cached_property
    def points(self) -> np.ndarray:
        r, c = np.divmod(np.arange(self.rows * self.cols), self.cols)
        x = c if self.grid == "symmetric" else 2 * c + r % 2
        return read_only(np.column_stack([x * self.square, r * self.square,
                                          np.zeros(len(r))]).astype(float))

    def outline(self) -> np.ndarray:
        lo, hi = self.points[:, :2].min(axis=0), self.points[:, :2].max(axis=0)
        m = self.square
        return np.array([[lo[0] - m, lo[1] - m, 0], [hi[0] + m, lo[1] - m, 0],
                         [hi[0] + m, hi[1] + m, 0], [lo[0] - m, hi[1] + m, 0],
                         [lo[0] - m, lo[1] - m, 0]])

    def describe(self) -> str:
        return f"{self.cols}x{self.rows} {self.grid} circle grid"

    @property
    def _diameters(self) -> tuple[float, float]:
        dot = self.dot_diameter or 0.4 * self.square
        return dot, self.big_dot_diameter or 2 * dot

    def detect(self, gray: np.ndarray) -> Detection | None:
        flags = cv2.CALIB_CB_SYMMETRIC_GRID if self.grid == "symmetric" \
            else cv2.CALIB_CB_ASYMMETRIC_GRID
        # Dark dots on white paper, or white dots on black (the blob detector looks for
        # dark blobs): the print's polarity is rarely stated.
        for image in (gray, 255 - gray):
            found, centres = cv2.findCirclesGrid(image, (self.cols, self.rows), flags=flags)
            if not found:
                continue
            grid = centres.reshape(self.rows, self.cols, 2).astype(float)
            grid = self._board_order(grid, image)
            if grid is None:
                return None
            return Detection(np.arange(self.rows * self.cols), grid.reshape(-1, 2))
        return None

    def _board_order(self, grid: np.ndarray, gray: np.ndarray) -> np.ndarray | None:
        """The (rows, cols, 2) centres turned into board order, or None when the view
        cannot be ordered (no distinct origin dot, or a mirrored layout)."""
        if self.grid == "asymmetric":
            return grid if _z_into_board(self.points[:, :2], grid.reshape(-1, 2)) else None
        if self.origin_marker == "large_dot":
            areas = {(a, b): _dark_area(gray, grid, a, b) for a in (0, -1) for b in (0, -1)}
            ranked = sorted(areas, key=areas.get, reverse=True)
            if areas[ranked[0]] < ORIGIN_RATIO * max(areas[ranked[1]], 1e-9):
                return None
            a, b = ranked[0]
            grid = grid[::-1] if a == -1 else grid
            grid = grid[:, ::-1] if b == -1 else grid
            if not _z_into_board(self.points[:, :2], grid.reshape(-1, 2)):
                if self.rows != self.cols:
                    return None  # the dot sits where this layout has no origin
                grid = grid.transpose(1, 0, 2)
            return grid
        if not _z_into_board(self.points[:, :2], grid.reshape(-1, 2)):
            grid = grid[:, ::-1]
        return grid[::-1, ::-1] if grid[0, 0, 1] < grid[-1, -1, 1] else grid

    def texture(self) -> Texture:
        dot, big = self._diameters
        texel = self.square / 40
        lo, hi = self.points[:, :2].min(axis=0), self.points[:, :2].max(axis=0)
        extent = (lo[0] - self.square, lo[1] - self.square, hi[0] + self.square,
                  hi[1] + self.square)
        ss = 4  # anti-aliased dot edges
        x, y = grid_texture(extent, texel, supersample=ss)
        image = np.ones(x.shape, np.float32)
        xs, ys = x[0], y[:, 0]
        for k, (px, py, _) in enumerate(self.points):
            radius = (big if k == 0 and self.origin_marker else dot) / 2
            i0, i1 = np.searchsorted(ys, [py - radius, py + radius])
            j0, j1 = np.searchsorted(xs, [px - radius, px + radius])
            patch = (x[i0:i1, j0:j1] - px) ** 2 + (y[i0:i1, j0:j1] - py) ** 2 <= radius ** 2
            image[i0:i1, j0:j1][patch] = 0
        return Texture(downsample(image, ss), extent)

    def to_dict(self) -> dict:
        entry = {"type": self.kind, "rows": self.rows, "cols": self.cols,
                 "square": self.square, "grid": self.grid}
        if self.origin_marker:
            entry["origin_marker"] = self.origin_marker
        for key in ("dot_diameter", "big_dot_diameter"):
            if getattr(self, key) is not None:
                entry[key] = getattr(self, key)
        return entry

    @classmethod
    def from_dict(cls, entry: dict) -> CircleGrid:
        f = Fields(entry, cls.kind)
        marker = f.text("origin_marker", "large_dot", "") or None
        # Free text that says "large dot" (the shared set's) means the large-dot marker.
        if marker is not None and marker not in ORIGIN_MARKERS:
            words = marker.lower().replace("_", " ")
            if "large" in words and "dot" in words:
                marker = "large_dot"
        optional = {key: f.number(key, "for the renderer") for key in
                    ("dot_diameter", "big_dot_diameter") if f.has(key)}
        return cls(rows=f.integer("rows", "dots along a column", 2),
                   cols=f.integer("cols", "dots along a row", 2),
                   square=f.number("square", "centre-to-centre spacing of the dots"),
                   grid=f.choice("grid", GRIDS, "symmetric"), origin_marker=marker,
                   **optional)


def _z_into_board(board_xy: np.ndarray, pixels: np.ndarray) -> bool:
    """Whether the board's x then y turn clockwise in the image (y down), i.e. its z axis
    points away from the camera: the board-to-image homography keeps orientation."""
    H, _ = cv2.findHomography(board_xy, pixels)
    if H is None:
        return False
    # The Jacobian of the homography at the first point: its sign of det is orientation.
    x, y = board_xy[0]
    w = H[2] @ [x, y, 1.0]
    u = H[:2] @ [x, y, 1.0] / w
    J = (H[:2, :2] - np.outer(u, H[2, :2])) / w
    return float(np.linalg.det(J)) > 0


def _dark_area(gray: np.ndarray, grid: np.ndarray, a: int, b: int) -> float:
    """Pixel area of the dark dot at grid corner (a, b): threshold half-way between the
    darkest and lightest grey in a window of 0.45 x the local dot pitch, then the
    connected component under the centre (findCirclesGrid does not return blob sizes)."""
    p = grid[a, b]
    along_a = grid[a + (1 if a == 0 else -1), b]
    along_b = grid[a, b + (1 if b == 0 else -1)]
    half = int(max(3, 0.45 * min(np.linalg.norm(along_a - p), np.linalg.norm(along_b - p))))
    x, y = int(np.rint(p[0])), int(np.rint(p[1]))
    h, w = gray.shape
    x0, x1, y0, y1 = max(0, x - half), min(w, x + half + 1), max(0, y - half), \
        min(h, y + half + 1)
    patch = gray[y0:y1, x0:x1]
    if patch.size == 0:
        return 0.0
    threshold = (float(patch.min()) + float(patch.max())) / 2
    _, labels = cv2.connectedComponents((patch < threshold).astype(np.uint8), connectivity=4)
    label = labels[min(y - y0, labels.shape[0] - 1), min(x - x0, labels.shape[1] - 1)]
    return float((labels == label).sum()) if label > 0 else 0.0

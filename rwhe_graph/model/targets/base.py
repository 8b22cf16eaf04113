"""What every calibration target offers: points in its own frame and a detector.

A target's point ``k`` is row ``k`` of :attr:`Target.points`; a detection names the
points it found by these ids, so partial views (a board half out of the image, a
ChArUco corner hidden by a tag) are ordinary observations.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import cv2
import numpy as np

#: Points whose spread across their best line is below this share of their spread along
#: it count as collinear: PnP cannot fix the rotation about that line.
COLLINEAR_RATIO = 0.05
#: Corners a user gives are out of the board's order when the best homography from the
#: board's points leaves this share of a square's width on each (RMS): lens distortion
#: leaves a few hundredths, a shuffled, shifted or transposed order about one.
ORDER_RESIDUAL = 0.25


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
    (``dataset.json``'s ``board.type``) in :mod:`rwhe_graph.model.targets`.
    """

    #: ``board.type`` in dataset.json.
    kind: ClassVar[str]
    #: Fewest points a view may have (a target that allows partial views sets its own).
    min_points: ClassVar[int] = 4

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

    @abstractmethod
    def texture(self) -> Texture:
        """The printed target as an image, for the renderer (:mod:`rwhe_graph.sim.render`)."""

    @property
    def ambiguity(self) -> str | None:
        """Why the target's origin is fixed only by a convention (e.g. a board that looks
        the same turned by 180 degrees), or None when the print fixes it."""
        return None

    @property
    def partial_views(self) -> bool:
        """Whether a view may show only some of the points (ChArUco, tag grids)."""
        return self.min_points < self.n_points

    def order_problem(self, corners: np.ndarray, ids: np.ndarray) -> str | None:
        """Why ``corners`` (k, 2) px cannot be the points ``ids`` in this order, or None.

        A planar target's points and their images are related by a homography (up to lens
        distortion); corners given in another order are not.  Turned by 180 degrees or
        mirrored still fit: those are the board-origin and orientation checks' business.
        """
        xy = self.points[ids]
        if len(ids) < 8 or np.ptp(xy[:, 2]) > 1e-9 * max(self.scale, 1e-12):
            return None
        H, _ = cv2.findHomography(xy[:, :2].astype(np.float64), corners.astype(np.float64), 0)
        if H is None:
            return None
        fitted = cv2.perspectiveTransform(xy[None, :, :2].astype(np.float64), H)[0]
        rms = float(np.sqrt(np.mean(np.sum((fitted - corners) ** 2, axis=1))))
        # a square's width in pixels, from the spreads of the points and the corners
        spread = np.sqrt(np.mean(np.sum((xy[:, :2] - xy[:, :2].mean(0)) ** 2, axis=1)))
        square_px = self.scale * np.sqrt(np.mean(np.sum((corners - corners.mean(0)) ** 2,
                                                        axis=1))) / max(spread, 1e-12)
        if rms <= ORDER_RESIDUAL * square_px:
            return None
        return (f"the corners are not in the board's order: the best homography from the"
                f" board's points leaves {rms:.3g} px RMS ({rms / square_px:.2g} squares);"
                " row k of corners is the point point_ids[k] of board.points (without"
                " point_ids, board.points[k]: row by row from corner 0), and OpenCV's"
                " findChessboardCorners output goes through board.order_corners(corners,"
                " gray) first")

    def check(self, detection: Detection) -> str | None:
        """Why a detection cannot give a pose (too few points, repeated or collinear), or
        None.  Whether it fits its own pose is detection's job (``rwhe_graph.vision.detect``)."""
        ids = np.asarray(detection.ids)
        if len(np.unique(ids)) != len(ids):
            return "the detector returned a point twice"
        if len(ids) < self.min_points:
            return f"{len(ids)} points found, a {self.describe()} view needs {self.min_points}"
        xy = self.points[ids, :2]
        spread = np.linalg.svd(xy - xy.mean(axis=0), compute_uv=False)
        if spread[1] < COLLINEAR_RATIO * spread[0]:
            return f"the {len(ids)} points found lie on one line; they do not fix a pose"
        return None


@dataclass(frozen=True)
class Texture:
    """A target's print for the renderer: grey levels and where they sit on the board.

    Attributes
    ----------
    image : (h, w) float32 array - 0 ink, 1 paper; row 0 at ``extent``'s y0
    extent : (x0, y0, x1, y1) - board-frame coordinates of the image's outer edges,
        dataset units; texel (i, j) covers x in [x0 + j t, x0 + (j + 1) t].  y1 < y0
        means the image's rows run towards -y.
    """

    image: np.ndarray
    extent: tuple[float, float, float, float]


def grid_texture(extent, texel: float, supersample: int = 1):
    """Board-frame (x, y) of every texel centre of ``extent`` (see :class:`Texture`).

    Returns (X, Y), each (h * supersample, w * supersample); a target paints on them
    and averages ``supersample`` x ``supersample`` blocks for anti-aliased edges.
    """
    x0, y0, x1, y1 = extent
    w, h = int(np.rint(abs(x1 - x0) / texel)), int(np.rint(abs(y1 - y0) / texel))
    step = texel / supersample
    xs = x0 + (np.arange(w * supersample) + 0.5) * step
    ys = y0 + np.sign(y1 - y0) * (np.arange(h * supersample) + 0.5) * step
    return np.meshgrid(xs, ys)


def downsample(image: np.ndarray, supersample: int) -> np.ndarray:
    """Average ``supersample`` x ``supersample`` blocks (see :func:`grid_texture`)."""
    h, w = image.shape[0] // supersample, image.shape[1] // supersample
    return image.reshape(h, supersample, w, supersample).mean(axis=(1, 3)).astype(np.float32)


def read_only(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array

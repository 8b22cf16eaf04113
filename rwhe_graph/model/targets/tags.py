"""Square fiducials: a grid of ArUco or AprilTag markers (one tag is a 1x1 grid), and
Kalibr's AprilGrid.  OpenCV's ``ArucoDetector`` finds the tags; each tag gives 4 points.

Tag grid (``type`` "apriltag" or "aruco"): tag ``k`` (id ``first_id + k``, or
``ids[k]``) sits at row ``k // cols``, column ``k % cols`` with its centre at
``(col, row) * (square + spacing)``; the origin is the centre of tag 0 (of the one
tag), x right and y down the print, z into the board.  Point ``4 k + j`` is the
tag's corner ``j`` in OpenCV's order: top-left, top-right, bottom-right,
bottom-left of the marker as ``generateImageMarker`` draws it, at
``(-s/2, -s/2), (s/2, -s/2), (s/2, s/2), (-s/2, s/2)`` from its centre.

AprilGrid (``type`` "aprilgrid", Kalibr's board): ``tag_rows`` x ``tag_cols``
AprilTag 36h11 tags of side ``square`` with gaps ``tag_spacing * square`` and a
black square in every gap corner.  Kalibr numbers tag ``k`` from the bottom-left,
row ``k // tag_cols``, and puts its frame at tag 0's bottom-left corner with x right,
y up the print and z out of it, towards the camera.  This project keeps z into the
board, so the AprilGrid's frame is Kalibr's turned by 180 degrees about x: x as in
Kalibr, y and z negated (a point at Kalibr's (x, y, 0) is at (x, -y, 0) here).
Point ``4 k + j`` is tag ``k``'s corner ``j`` in Kalibr's order (bottom-left,
bottom-right, top-right, top-left on the print), so point ids match Kalibr's.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property, lru_cache

import cv2
import numpy as np

from ...errors import CalibrationError
from .aruco import detector_parameters, dictionary, dictionary_name, dictionary_size, marker_bits
from .base import Detection, Target, Texture, downsample, grid_texture, read_only
from .fields import Fields

SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
#: How a tag grid refines the detector's corners: "edges" fits a line to each edge of
#: the black square and intersects them (0.05 px on rendered tags); "subpix" is
#: cornerSubPix (3, 3), what OpenCV's users do (0.23 px, pulled inwards by blur:
#: a scale bias); "contour" / "apriltag" / "none" are the aruco module's own.
REFINEMENTS = ("edges", "subpix", "contour", "apriltag", "none")
#: Corners of tag in OpenCV's order (TL, TR, BR, BL), from its centre, in tag sides.
_UNIT_CORNERS = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])


class _Tags(Target):
    """What the tag targets share: tags by id, each with 4 points, and their detector."""

    min_points = 4  # one tag fixes a pose

    #: {tag id: (4,) point ids in OpenCV's corner order}
    @property
    def tag_points(self) -> dict[int, np.ndarray]:
        raise NotImplementedError

    @property
    def border_bits(self) -> int:
        raise NotImplementedError

    @property
    def scale(self) -> float:
        return self.square

    def detect(self, gray: np.ndarray) -> Detection | None:
        corners, ids, _ = _detector(self.dictionary, self._aruco_refinement,
                                    self.border_bits).detectMarkers(gray)
        if ids is None:
            return None
        ids = ids.ravel().astype(int)
        counts = dict(zip(*np.unique(ids, return_counts=True)))
        point_ids, pixels = [], []
        for quad, tag in zip(corners, ids):
            # A tag of another board, or one seen twice (a reflection, a second print):
            # neither says where this board is.
            if tag not in self.tag_points or counts[tag] > 1:
                continue
            point_ids.append(self.tag_points[tag])
            pixels.append(self._refine(gray, quad.reshape(4, 2).astype(np.float64)))
        if not point_ids:
            return None
        ids, pixels = np.concatenate(point_ids), np.vstack(pixels)
        order = np.argsort(ids)
        return Detection(ids[order], pixels[order])

    _aruco_refinement = "none"

    def _refine(self, gray, quad):
        return quad

    def _paint_tags(self, x, y, image, border_bits):
        """Draw every tag's marker (OpenCV's bits, corner 0 where point 4k sits) on the
        texel grid (x, y)."""
        for tag, pids in self.tag_points.items():
            c0, c1, c3 = self.points[pids[0], :2], self.points[pids[1], :2], \
                self.points[pids[3], :2]
            bits = marker_bits(self.dictionary, tag, border_bits)
            n = bits.shape[0]
            e1, e2 = c1 - c0, c3 - c0
            u = ((x - c0[0]) * e1[0] + (y - c0[1]) * e1[1]) / (e1 @ e1) * n
            v = ((x - c0[0]) * e2[0] + (y - c0[1]) * e2[1]) / (e2 @ e2) * n
            inside = (u >= 0) & (u < n) & (v >= 0) & (v < n)
            iu = np.clip(np.floor(u).astype(int), 0, n - 1)
            iv = np.clip(np.floor(v).astype(int), 0, n - 1)
            image[inside] = bits[iv[inside], iu[inside]]


@dataclass(frozen=True)
class TagGrid(_Tags):
    """A grid of ArUco markers (``type`` "aruco"); :class:`AprilTags` for AprilTags.

    Parameters
    ----------
    rows, cols : int - tags along a column and along a row (1, 1 for a single tag)
    square : float - side of a tag (outer edge of its black border), dataset units
    spacing : float - gap between neighbouring tags, dataset units (grids only)
    dictionary : str - OpenCV dictionary name
    first_id : int - id of tag 0; the others follow row by row
    ids : tuple of int, optional - every tag's id, row by row (instead of first_id)
    refinement : one of :data:`REFINEMENTS`
    """

    kind = "aruco"

    rows: int = 1
    cols: int = 1
    square: float = 1.0
    spacing: float = 0.0
    dictionary: str = "DICT_4X4_50"
    first_id: int = 0
    ids: tuple[int, ...] | None = field(default=None)
    refinement: str = "edges"

    def __post_init__(self):
        object.__setattr__(self, "dictionary", dictionary_name(self.dictionary))
        n = self.rows * self.cols
        if self.rows < 1 or self.cols < 1:
            raise CalibrationError(f"a tag grid needs 1 or more rows and cols, got"
                                   f" {self.rows}x{self.cols}")
        if not (np.isfinite(self.square) and self.square > 0):
            raise CalibrationError(f"tag side (square) must be a positive number, got"
                                   f" {self.square}")
        if n > 1 and not (np.isfinite(self.spacing) and self.spacing >= 0):
            raise CalibrationError(f"tag spacing must be >= 0, got {self.spacing}")
        ids = tuple(range(self.first_id, self.first_id + n)) if self.ids is None \
            else tuple(int(i) for i in self.ids)
        if len(ids) != n or len(set(ids)) != n:
            raise CalibrationError(f"tag ids must be {n} distinct numbers, one per tag, got"
                                   f" {list(ids)}")
        size = dictionary_size(self.dictionary)
        if min(ids) < 0 or max(ids) >= size:
            raise CalibrationError(f"tag ids must lie in 0..{size - 1} for {self.dictionary},"
                                   f" got {min(ids)}..{max(ids)}")
        object.__setattr__(self, "ids", ids)
        if self.refinement not in REFINEMENTS:
            raise CalibrationError(f"tag refinement must be one of {REFINEMENTS}, got"
                                   f" {self.refinement!r}")

    border_bits = 1

    @cached_property
    def points(self) -> np.ndarray:
        pitch = self.square + self.spacing
        k = np.arange(self.rows * self.cols)
        centres = np.column_stack([k % self.cols, k // self.cols]) * pitch
        corners = centres[:, None, :] + self.square * _UNIT_CORNERS[None]
        return read_only(np.column_stack([corners.reshape(-1, 2), np.zeros(4 * len(k))]))

    @cached_property
    def tag_points(self) -> dict[int, np.ndarray]:
        return {tag: np.arange(4 * k, 4 * k + 4) for k, tag in enumerate(self.ids)}

    @property
    def _aruco_refinement(self) -> str:
        return self.refinement if self.refinement in ("contour", "apriltag") else "none"

    def _refine(self, gray, quad):
        if self.refinement == "subpix":
            return cv2.cornerSubPix(gray, quad.astype(np.float32).reshape(-1, 1, 2), (3, 3),
                                    (-1, -1), SUBPIX_CRITERIA).reshape(4, 2).astype(float)
        if self.refinement == "edges":
            border = self.border_bits / (dictionary(self.dictionary).markerSize
                                         + 2 * self.border_bits)
            return edge_corners(gray, quad, border)
        return quad

    def outline(self) -> np.ndarray:
        lo, hi = self.points[:, :2].min(axis=0), self.points[:, :2].max(axis=0)
        return np.array([[lo[0], lo[1], 0], [hi[0], lo[1], 0], [hi[0], hi[1], 0],
                         [lo[0], hi[1], 0], [lo[0], lo[1], 0]])

    def describe(self) -> str:
        family = self.dictionary.removeprefix("DICT_")
        if self.rows * self.cols == 1:
            return f"{family} tag {self.ids[0]}"
        return f"{self.cols}x{self.rows} grid of {family} tags"

    def texture(self) -> Texture:
        bits = dictionary(self.dictionary).markerSize + 2 * self.border_bits
        texel = self.square / (bits * 10)  # every bit edge on a texel boundary
        lo, hi = self.points[:, :2].min(axis=0), self.points[:, :2].max(axis=0)
        margin = np.ceil(0.5 * self.square / texel) * texel
        extent = (lo[0] - margin, lo[1] - margin, hi[0] + margin, hi[1] + margin)
        x, y = grid_texture(extent, texel)
        image = np.ones(x.shape, np.float32)
        self._paint_tags(x, y, image, self.border_bits)
        return Texture(image, extent)

    def to_dict(self) -> dict:
        entry = {"type": self.kind, "rows": self.rows, "cols": self.cols,
                 "square": self.square, "dictionary": self.dictionary,
                 "refinement": self.refinement}
        if self.rows * self.cols > 1:
            entry["spacing"] = self.spacing
        if self.ids == tuple(range(self.ids[0], self.ids[0] + len(self.ids))):
            entry["first_id" if len(self.ids) > 1 else "tag_id"] = self.ids[0]
        else:
            entry["ids"] = list(self.ids)
        return entry

    @classmethod
    def from_dict(cls, entry: dict) -> TagGrid:
        f = Fields(entry, cls.kind)
        rows = f.integer("rows", "tags along a column", 1, 1)
        cols = f.integer("cols", "tags along a row", 1, 1)
        spacing = f.number("spacing", "gap between tags", positive=False) \
            if rows * cols > 1 else 0.0
        ids = entry.get("ids")
        if ids is not None and (not isinstance(ids, list) or not all(
                isinstance(i, int) and not isinstance(i, bool) for i in ids)):
            raise CalibrationError(f"board ({cls.kind}): ids must be a list of whole numbers,"
                                   f" got {ids!r}")
        first = f.integer("tag_id" if f.has("tag_id") else "first_id", "id of the first tag",
                          0, 0)
        return cls(rows=rows, cols=cols, square=f.number("square", "side of a tag"),
                   spacing=spacing, dictionary=_dictionary_field(f, cls.default_dictionary),
                   first_id=first, ids=tuple(ids) if ids is not None else None,
                   refinement=f.choice("refinement", REFINEMENTS, "edges"))

    default_dictionary = "DICT_4X4_50"


@dataclass(frozen=True)
class AprilTags(TagGrid):
    """A grid of AprilTags (``type`` "apriltag"; one tag is rows = cols = 1)."""

    kind = "apriltag"
    default_dictionary = "DICT_APRILTAG_36h11"

    dictionary: str = "DICT_APRILTAG_36h11"


def _dictionary_field(f: Fields, default: str) -> str:
    """``dictionary`` (OpenCV's name) or ``family`` (AprilTag's, e.g. tag36h11); when both
    are given they must agree."""
    name = f.text("dictionary", "OpenCV dictionary", "") or None
    family = f.text("family", "AprilTag family", "") or None
    if name and family and dictionary_name(name) != dictionary_name(family):
        raise CalibrationError(f"board: dictionary {name!r} and family {family!r} disagree")
    return dictionary_name(name or family or default)


# -- Kalibr's AprilGrid ----------------------------------------------------------------

#: AprilTag 36h11 codes of ids 0 and 1 (the AprilTag library's code table; bit 35 is the
#: top-left data cell of the printed tag, row by row, set = white).  Used only to find
#: how this OpenCV's marker images are turned relative to Kalibr's print.
_KALIBR_CODES = {0: 0xd5d628584, 1: 0xd97f18b49}


@lru_cache(maxsize=1)
def kalibr_turns() -> int:
    """r such that Kalibr's printed tag is OpenCV's marker image turned r x 90 degrees
    counter-clockwise (``np.rot90``), checked against two known codes."""
    found = set()
    for tag, code in _KALIBR_CODES.items():
        cv_bits = marker_bits("DICT_APRILTAG_36h11", tag)[1:-1, 1:-1]
        n = cv_bits.shape[0]
        printed = np.array([[(code >> (n * n - 1 - (n * i + j))) & 1 for j in range(n)]
                            for i in range(n)])
        found |= {r for r in range(4) if np.array_equal(np.rot90(cv_bits, r), printed)}
    if len(found) != 1:
        raise RuntimeError(f"cannot relate OpenCV's AprilTag 36h11 images to Kalibr's: {found}")
    return found.pop()


@dataclass(frozen=True)
class AprilGrid(_Tags):
    """Kalibr's AprilGrid (see the module docstring for its frame).

    Parameters
    ----------
    tag_rows, tag_cols : int - tags along a column and along a row
    square : float - side of a tag (Kalibr's tagSize), dataset units
    tag_spacing : float - gap between tags as a share of ``square`` (Kalibr's tagSpacing)
    first_id : int - id of tag 0 (bottom-left)
    """

    kind = "aprilgrid"

    tag_rows: int = 6
    tag_cols: int = 6
    square: float = 1.0
    tag_spacing: float = 0.3
    first_id: int = 0
    dictionary = "DICT_APRILTAG_36h11"
    border_bits = 2  # Kalibr prints a 2-bit black border
    _aruco_refinement = "contour"

    def __post_init__(self):
        if self.tag_rows < 1 or self.tag_cols < 1:
            raise CalibrationError(f"an AprilGrid needs 1 or more tag_rows and tag_cols, got"
                                   f" {self.tag_cols}x{self.tag_rows}")
        if not (np.isfinite(self.square) and self.square > 0):
            raise CalibrationError(f"AprilGrid tag side (square) must be a positive number,"
                                   f" got {self.square}")
        if not 0 < self.tag_spacing < 1:
            raise CalibrationError(f"AprilGrid tag_spacing is the gap as a share of the tag"
                                   f" side, in (0, 1); got {self.tag_spacing}")
        last = self.first_id + self.tag_rows * self.tag_cols - 1
        if self.first_id < 0 or last >= dictionary_size(self.dictionary):
            raise CalibrationError(f"AprilGrid tag ids {self.first_id}..{last} do not fit"
                                   f" AprilTag 36h11 (0..586)")

    @cached_property
    def _layout(self):
        """(points (n, 3), {tag id: point ids in OpenCV's corner order})."""
        turns = kalibr_turns()
        size, pitch = self.square, self.square * (1 + self.tag_spacing)
        # Kalibr's corners j = bottom-left, bottom-right, top-right, top-left, in its frame.
        kalibr_corners = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float) * size
        n = self.tag_rows * self.tag_cols
        points = np.zeros((4 * n, 3))
        tags = {}
        for k in range(n):
            origin = np.array([k % self.tag_cols, k // self.tag_cols], float) * pitch
            points[4 * k:4 * k + 4, :2] = (origin + kalibr_corners) * [1.0, -1.0]
            # OpenCV's corner c lands at print position (c - turns) mod 4 of TL, TR, BR,
            # BL, which is Kalibr's corner 3 - position.
            tags[self.first_id + k] = np.array([4 * k + 3 - (c - turns) % 4 for c in range(4)])
        return read_only(points), tags

    @property
    def points(self) -> np.ndarray:
        return self._layout[0]

    @property
    def tag_points(self) -> dict[int, np.ndarray]:
        return self._layout[1]

    def _refine(self, gray, quad):
        # The corners are X-junctions with Kalibr's corner squares: cornerSubPix is
        # unbiased there, with a half-window of half a corner square.
        side = np.mean(np.linalg.norm(quad - np.roll(quad, 1, axis=0), axis=1))
        half = int(np.clip(round(0.5 * self.tag_spacing * side), 2, 12))
        return cv2.cornerSubPix(gray, quad.astype(np.float32).reshape(-1, 1, 2), (half, half),
                                (-1, -1), SUBPIX_CRITERIA).reshape(4, 2).astype(float)

    def _bounds(self, pad: float):
        lo, hi = self.points[:, :2].min(axis=0) - pad, self.points[:, :2].max(axis=0) + pad
        return lo, hi

    def outline(self) -> np.ndarray:
        lo, hi = self._bounds(self.tag_spacing * self.square)
        return np.array([[lo[0], lo[1], 0], [hi[0], lo[1], 0], [hi[0], hi[1], 0],
                         [lo[0], hi[1], 0], [lo[0], lo[1], 0]])

    def describe(self) -> str:
        return f"{self.tag_cols}x{self.tag_rows} AprilGrid"

    def texture(self) -> Texture:
        bits = dictionary(self.dictionary).markerSize + 2 * self.border_bits
        texel = self.square / (bits * 10)
        gap = self.tag_spacing * self.square
        lo, hi = self._bounds(gap + 0.5 * self.square)
        extent = (lo[0], lo[1], hi[0], hi[1])
        x, y = grid_texture(extent, texel, supersample=2)
        image = np.ones(x.shape, np.float32)
        self._paint_tags(x, y, image, self.border_bits)
        for pids in self.tag_points.values():
            t_lo, t_hi = self.points[pids, :2].min(axis=0), self.points[pids, :2].max(axis=0)
            for cx, cy in ((t_lo[0] - gap, t_lo[1] - gap), (t_hi[0], t_lo[1] - gap),
                           (t_hi[0], t_hi[1]), (t_lo[0] - gap, t_hi[1])):
                image[(x >= cx) & (x < cx + gap) & (y >= cy) & (y < cy + gap)] = 0
        return Texture(downsample(image, 2), extent)

    def to_dict(self) -> dict:
        return {"type": self.kind, "tag_rows": self.tag_rows, "tag_cols": self.tag_cols,
                "square": self.square, "tag_spacing": self.tag_spacing,
                "first_id": self.first_id}

    @classmethod
    def from_dict(cls, entry: dict) -> AprilGrid:
        f = Fields(entry, cls.kind)
        family = f.text("family", "AprilTag family", "tag36h11")
        if dictionary_name(family) != "DICT_APRILTAG_36h11":
            raise CalibrationError(f"board (aprilgrid): Kalibr's AprilGrid uses tag36h11, got"
                                   f" {family!r}")
        return cls(tag_rows=f.integer("tag_rows", "tags along a column"),
                   tag_cols=f.integer("tag_cols", "tags along a row"),
                   square=f.number("square", "side of a tag (Kalibr's tagSize)"),
                   tag_spacing=f.number("tag_spacing", "gap / tag side (Kalibr's tagSpacing)"),
                   first_id=f.integer("first_id", "id of the bottom-left tag", 0, 0))


@lru_cache(maxsize=8)
def _detector(name: str, refinement: str, border_bits: int):
    return cv2.aruco.ArucoDetector(dictionary(name), detector_parameters(refinement,
                                                                         border_bits))


# -- corner refinement from the edges -------------------------------------------------

def _bilinear(gray: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Grey levels at float pixel positions (..., 2), clamped inside the image."""
    h, w = gray.shape
    x = np.clip(pts[..., 0], 0, w - 1.001)
    y = np.clip(pts[..., 1], 0, h - 1.001)
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - x0, y - y0
    g = gray.astype(np.float64)
    return (g[y0, x0] * (1 - fx) * (1 - fy) + g[y0, x0 + 1] * fx * (1 - fy)
            + g[y0 + 1, x0] * (1 - fx) * fy + g[y0 + 1, x0 + 1] * fx * fy)


def edge_corners(gray: np.ndarray, quad: np.ndarray, border: float = 0.125,
                 iterations: int = 2, samples: int = 24) -> np.ndarray:
    """Corners of a dark square on light paper as the crossings of its 4 edge lines.

    A tag's outer corner is an L-shaped corner, where cornerSubPix is pulled inwards
    by blur; an edge line is not biased by a symmetric blur.  Along each edge (15% to
    85% of it) the profile across the edge is cut at half-way between its dark and
    light levels; a line is fitted through those points and neighbouring lines are
    intersected.  ``border`` is the black border's width as a share of the tag side
    (it bounds the inner half of each profile).  Returns the (4, 2) corners, pixels,
    or ``quad`` itself when an edge has too little contrast.
    """
    q = np.asarray(quad, np.float64).reshape(4, 2).copy()
    for _ in range(iterations):
        centre = q.mean(axis=0)
        lines = []
        for k in range(4):
            a, b = q[k], q[(k + 1) % 4]
            length = np.linalg.norm(b - a)
            along = (b - a) / length
            normal = np.array([-along[1], along[0]])
            if ((a + b) / 2 - centre) @ normal < 0:
                normal = -normal  # outwards, from the dark border to the paper
            half = max(1.5, 0.8 * border * length)
            s = np.linspace(-half, half, int(4 * half) + 1)
            base = a + np.outer(np.linspace(0.15, 0.85, samples) * length, along)
            profile = _bilinear(gray, base[:, None, :] + s[None, :, None] * normal)
            quarter = max(1, len(s) // 4)
            dark = np.median(profile[:, :quarter], axis=1)
            light = np.median(profile[:, -quarter:], axis=1)
            mid = (dark + light) / 2
            above = profile >= mid[:, None]
            j = np.argmax(above, axis=1)
            ok = above.any(axis=1) & (j > 0) & (light - dark >= 20)
            if ok.sum() < 4:
                return q
            rows, j = np.nonzero(ok)[0], j[ok]
            p1, p0 = profile[rows, j], profile[rows, j - 1]
            frac = (mid[rows] - p0) / np.maximum(p1 - p0, 1e-9)
            pts = base[rows] + (s[j - 1] + frac * (s[j] - s[j - 1]))[:, None] * normal
            c = pts.mean(axis=0)
            lines.append((c, np.linalg.svd(pts - c)[2][0]))
        corners = []
        for k in range(4):  # corner k ends edge k - 1 and starts edge k
            (c1, d1), (c2, d2) = lines[k - 1], lines[k]
            system = np.column_stack([d1, -d2])
            if abs(np.linalg.det(system)) < 1e-9:
                return q
            corners.append(c1 + np.linalg.solve(system, c2 - c1)[0] * d1)
        q = np.array(corners)
    return q

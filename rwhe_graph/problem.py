"""The data model: board, cameras, robot stops and what each camera saw at each stop.

Frames (see README "Frames"): ``world`` is the calibration board, ``base`` the
robot base, ``hand`` the end-effector, ``camera`` one camera.  The paper's
``A_i X = Z B_i`` reads ``camera_T_world @ world_T_base = camera_T_hand @ hand_T_base``.

In eye-to-hand mode the camera is fixed beside the robot and the board rides
on the hand; the same classes hold the data, ``camera_T_world`` then being the
camera-to-board pose seen by PnP (the ``world`` frame *is* the board frame).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import CalibrationError
from .frames import EYE_IN_HAND, Mount, mount as mount_named
from .geometry import orthonormalize, rotation_problem

MIN_STOPS = 3


@dataclass(frozen=True)
class Board:
    """A chessboard of ``rows`` x ``cols`` inner corners, ``square`` units apart.

    Corner ``k = r * cols + c`` sits at ``(c * square, r * square_height, 0)`` in
    the world frame, the convention of the paper's own program.
    """

    rows: int
    cols: int
    square: float
    square_height: float | None = None
    kind: str = "chessboard"
    #: How detected corners are put in board order (see ``detect.order_corners``):
    #: "paper" - corner 0 below the last in the image (the paper program's rule);
    #: "black-corner" - corner 0 diagonally next to a black outer corner square, which
    #: is unambiguous for any camera roll but needs rows + cols odd.
    corner_order: str = "paper"

    def __post_init__(self):
        if self.corner_order not in ("paper", "black-corner"):
            raise CalibrationError(f"board corner_order must be 'paper' or 'black-corner',"
                                   f" got {self.corner_order!r}")
        if self.corner_order == "black-corner" and (self.rows + self.cols) % 2 == 0:
            raise CalibrationError(
                f"a {self.cols}x{self.rows} chessboard looks the same turned by 180 degrees, so"
                " corner_order 'black-corner' cannot fix its origin; use 'paper'")
        if self.kind != "chessboard":
            raise CalibrationError(
                f"board type {self.kind!r} is not supported yet; use a chessboard"
                " (board.type = 'chessboard')")
        if self.rows < 2 or self.cols < 2:
            raise CalibrationError(
                f"board needs at least 2x2 inner corners, got rows={self.rows} cols={self.cols}")
        if not (np.isfinite(self.square) and self.square > 0):
            raise CalibrationError(f"board square size must be a positive number, got {self.square}")

    @property
    def pattern_size(self) -> tuple[int, int]:
        """OpenCV's (columns, rows) of inner corners."""
        return (self.cols, self.rows)

    @property
    def n_corners(self) -> int:
        return self.rows * self.cols

    def world_t_corners(self) -> np.ndarray:
        """(rows*cols, 3) corner positions in the world (board) frame, dataset units."""
        sh = self.square if self.square_height is None else self.square_height
        r, c = np.divmod(np.arange(self.n_corners), self.cols)
        return np.column_stack([c * self.square, r * sh, np.zeros(self.n_corners)]).astype(float)


@dataclass(frozen=True)
class Camera:
    """One camera. ``K`` (3, 3) pixels and ``dist`` (OpenCV order k1 k2 p1 p2 [k3 ...])."""

    name: str
    image_size: tuple[int, int] | None = None  # (width, height) pixels
    K: np.ndarray | None = None
    dist: np.ndarray | None = None

    def __post_init__(self):
        if self.K is not None:
            K = np.asarray(self.K, dtype=float)
            if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
                raise CalibrationError(
                    f"camera {self.name}: K must be a finite 3x3 matrix with positive focal"
                    f" lengths, got {np.asarray(self.K).tolist()}")
            object.__setattr__(self, "K", K)
        if self.dist is not None:
            dist = np.asarray(self.dist, dtype=float).ravel()
            if not np.all(np.isfinite(dist)):
                raise CalibrationError(f"camera {self.name}: distortion has NaN or inf: {dist}")
            object.__setattr__(self, "dist", dist)


@dataclass
class Observation:
    """What one camera saw at one stop.

    ``image``: path of the image (None for pose-only data); ``corners``: (m, 2)
    detected corners in pixels, board order; ``camera_T_world``: (4, 4) board
    pose from PnP or from the file.
    """

    image: Path | None = None
    corners: np.ndarray | None = None
    camera_T_world: np.ndarray | None = None
    #: Set once detection looked at ``image``; an image without the board keeps its
    #: observation (so the viewer can show it) with no corners and no pose.
    searched: bool = False


@dataclass
class Stop:
    """One robot stop: ``hand_T_base`` (4, 4), the paper's B_i, and per-camera observations."""

    hand_T_base: np.ndarray
    observations: dict[str, Observation] = field(default_factory=dict)


@dataclass
class Problem:
    """Everything one calibration needs, validated on construction."""

    board: Board
    cameras: list[Camera]
    stops: list[Stop]
    mount: Mount = EYE_IN_HAND  # or its name
    units: str = "mm"
    source: str = "<memory>"
    internal_images: dict[str, list[Path]] = field(default_factory=dict)
    ground_truth: dict | None = None

    def __post_init__(self):
        where = self.source
        try:
            self.mount = mount_named(self.mount)
        except CalibrationError as exc:
            raise CalibrationError(f"{where}: {exc}") from None
        if not self.cameras:
            raise CalibrationError(f"{where}: no cameras")
        names = [c.name for c in self.cameras]
        if len(set(names)) != len(names):
            raise CalibrationError(f"{where}: camera names repeat: {names}")
        if len(self.stops) < MIN_STOPS:
            raise CalibrationError(
                f"{where}: {len(self.stops)} robot stops; at least {MIN_STOPS} are needed"
                " (more, with varied rotations, for a good calibration)")
        for i, stop in enumerate(self.stops):
            stop.hand_T_base = _checked_pose(stop.hand_T_base, f"{where}: stop {i}: hand_T_base")
            for cam, obs in stop.observations.items():
                if cam not in names:
                    raise CalibrationError(
                        f"{where}: stop {i} has an observation for unknown camera {cam!r}"
                        f" (cameras: {names})")
                if obs.camera_T_world is not None:
                    obs.camera_T_world = _checked_pose(
                        obs.camera_T_world, f"{where}: stop {i}, camera {cam}: camera_T_world")
                if obs.corners is not None:
                    corners = np.asarray(obs.corners, dtype=float).reshape(-1, 2)
                    if corners.shape[0] != self.board.n_corners or not np.all(np.isfinite(corners)):
                        raise CalibrationError(
                            f"{where}: stop {i}, camera {cam}: expected {self.board.n_corners}"
                            f" finite corners, got {corners.shape[0]}")
                    obs.corners = corners

    # -- convenience views -------------------------------------------------

    @property
    def camera_names(self) -> list[str]:
        return [c.name for c in self.cameras]

    def camera(self, name: str) -> Camera:
        return self.cameras[self.camera_names.index(name)]

    def replace(self, **changes) -> "Problem":
        return dataclasses.replace(self, **changes)

    def pose_stops(self, camera: str) -> list[int]:
        """Indices of stops where ``camera`` has a board pose (its set S_d)."""
        return [i for i, s in enumerate(self.stops)
                if camera in s.observations and s.observations[camera].camera_T_world is not None]

    def corner_stops(self, camera: str) -> list[int]:
        return [i for i, s in enumerate(self.stops)
                if camera in s.observations and s.observations[camera].corners is not None]


def _checked_pose(matrix, what: str) -> np.ndarray:
    try:
        matrix = np.asarray(matrix, dtype=float)
    except (TypeError, ValueError) as exc:
        raise CalibrationError(f"{what}: not a numeric 4x4 matrix ({exc})") from None
    problem = rotation_problem(matrix)
    if problem:
        raise CalibrationError(f"{what}: {problem}; fix the pose in the file")
    return orthonormalize(matrix)

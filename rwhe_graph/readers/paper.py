"""The paper's layout, as the authors' program reads it (github amy-tabb/RWHEC-Tabb-AhmadYousef)::

    calibration_object.txt   chess_mm_height S_h / chess_mm_width S_w /
                             chess_height ROWS / chess_width COLS (order matters)
    robot_cali.txt           N, then N 4x4 matrices hand_T_base (B_i), row-major,
                             whitespace separated
    images/cameraK/*         one image per stop, in natural order (1, 2, ..., 10)
    internal_images/cameraK/ optional extra images, for intrinsics only
    ground_truth.json        optional (our simulators write it)

Poses: ``robot_cali.txt`` holds ``hand_T_base`` (base -> hand), which is what the
problem holds, so nothing is inverted.  The layout has no mount: it is eye-in-hand.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import CalibrationError
from ..problem import Camera, Observation, Problem, Stop
from ..targets import Chessboard
from ..writers import write_text_atomic
from . import ground_truth
from .common import images_in

NAME = "paper"
IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm"}
BOARD_FILE = "calibration_object.txt"
ROBOT_FILE = "robot_cali.txt"


def recognises(folder: Path) -> bool:
    return any((folder / name).exists() for name in (ROBOT_FILE, BOARD_FILE, "images"))


def _read_numbers(path: Path) -> list[str]:
    try:
        return path.read_text().split()
    except OSError as exc:
        raise CalibrationError(f"{path}: cannot read ({exc.strerror})") from None


def read_calibration_object(path: Path) -> Chessboard:
    tokens = _read_numbers(path)
    values = []
    for tok in tokens:
        try:
            values.append(float(tok))
        except ValueError:
            continue  # the labels (chess_mm_height ...) are ignored, the order matters
    if len(values) < 4:
        raise CalibrationError(
            f"{path}: expected four values (square height, square width, chess_height,"
            f" chess_width), found {len(values)}")
    square_h, square_w, rows, cols = values[:4]
    if rows != int(rows) or cols != int(cols):
        raise CalibrationError(f"{path}: chess_height and chess_width must be whole numbers")
    return Chessboard(rows=int(rows), cols=int(cols), square=square_w,
                      square_height=None if square_h == square_w else square_h)


def read_robot_cali(path: Path) -> list[np.ndarray]:
    """``robot_cali.txt`` -> list of hand_T_base (B_i)."""
    if not path.exists():
        raise CalibrationError(
            f"{path}: missing; the paper's layout needs robot_cali.txt with the robot poses"
            " (N, then N 4x4 hand_T_base matrices)")
    tokens = _read_numbers(path)
    try:
        values = [float(t) for t in tokens]
    except ValueError as exc:
        raise CalibrationError(f"{path}: non-numeric entry ({exc})") from None
    if not values or values[0] != int(values[0]) or values[0] < 0:
        raise CalibrationError(f"{path}: must start with the number of robot poses")
    n = int(values[0])
    if len(values) - 1 != 16 * n:
        raise CalibrationError(
            f"{path}: header says {n} poses ({16 * n} numbers) but {len(values) - 1} numbers"
            " follow")
    return [np.array(values[1 + 16 * i: 17 + 16 * i]).reshape(4, 4) for i in range(n)]


def _camera_dirs(folder: Path) -> list[Path]:
    if not folder.is_dir():
        return []
    dirs = [d for d in folder.iterdir() if d.is_dir() and d.name.startswith("camera")]

    def key(d: Path):
        suffix = d.name[len("camera"):]
        return (0, int(suffix), "") if suffix.isdigit() else (1, 0, d.name)

    return sorted(dirs, key=key)


def _images_in(folder: Path) -> list[Path]:
    # Natural order: 1.png ... 20.png in text order (1, 10, 11, ..., 2) would pair
    # images with the wrong robot poses.
    return images_in(folder)


def read(folder: Path) -> Problem:
    folder = Path(folder)
    board_file = folder / BOARD_FILE
    if not board_file.exists():
        raise CalibrationError(f"{board_file}: missing; it describes the chessboard")
    board = read_calibration_object(board_file)
    robot_file = folder / ROBOT_FILE
    hand_T_bases = read_robot_cali(robot_file)
    cam_dirs = _camera_dirs(folder / "images")
    if not cam_dirs:
        raise CalibrationError(f"{folder / 'images'}: no camera folders (images/camera0/...)")
    cameras, observations = [], [{} for _ in hand_T_bases]
    for cam_dir in cam_dirs:
        images = _images_in(cam_dir)
        if len(images) != len(hand_T_bases):
            raise CalibrationError(
                f"{cam_dir}: {len(images)} images but {robot_file.name} has"
                f" {len(hand_T_bases)} robot poses; each stop needs one image per camera")
        cameras.append(Camera(name=cam_dir.name))
        for seen, image in zip(observations, images):
            seen[cam_dir.name] = Observation(image=image)
    names = [c.name for c in cameras]
    internal = {d.name: _images_in(d) for d in _camera_dirs(folder / "internal_images")}
    return Problem(board=board, cameras=cameras,
                   stops=[Stop(b, seen) for b, seen in zip(hand_T_bases, observations)],
                   source=str(folder),
                   internal_images={k: v for k, v in internal.items() if k in names},
                   ground_truth=ground_truth.read(folder))


def write(problem: Problem, folder: str | os.PathLike) -> None:
    """Write ``calibration_object.txt`` and ``robot_cali.txt`` (images are the caller's)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    b = problem.board
    if not isinstance(b, Chessboard):
        raise CalibrationError(f"the paper's layout holds chessboards only, not a {b.describe()}")
    sh = b.square if b.square_height is None else b.square_height
    write_text_atomic(folder / BOARD_FILE,
                      f"chess_mm_height {sh!r}\nchess_mm_width {b.square!r}\n"
                      f"chess_height {b.rows}\nchess_width {b.cols}\n")
    lines = [str(len(problem.stops))]
    for stop in problem.stops:
        lines += [" ".join(repr(float(v)) for v in row) for row in stop.hand_T_base]
    write_text_atomic(folder / ROBOT_FILE, "\n".join(lines) + "\n")
    ground_truth.write(problem.ground_truth, folder)

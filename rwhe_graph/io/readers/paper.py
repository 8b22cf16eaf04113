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

from ...errors import CalibrationError
from ...model import checks, limits
from ...model.checks import shown
from ...model.problem import Camera, Observation, Problem, Stop
from ...model.targets import Chessboard
from .. import inputs
from ..writers import write_text_atomic
from . import ground_truth, validate
from .common import images_in

NAME = "paper"
IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm"}
BOARD_FILE = "calibration_object.txt"
ROBOT_FILE = "robot_cali.txt"
#: What this layout reads in a dataset folder (no output may be written there).
FILES = (BOARD_FILE, ROBOT_FILE)
DIRS = ("images", "internal_images")


def recognises(folder: Path) -> bool:
    return any(os.path.lexists(folder / name) for name in (ROBOT_FILE, BOARD_FILE, "images"))


def read_calibration_object(path: Path) -> Chessboard:
    """The board: the first four numbers (square height, square width, chess_height,
    chess_width); the labels between them are not read."""
    names = ("chess_mm_height", "chess_mm_width", "chess_height", "chess_width")
    values = []
    for line, token in validate.numbers_by_line(inputs.read_text(path)):
        try:
            float(token)
        except ValueError:
            continue  # the labels (chess_mm_height ...) are ignored, the order matters
        name = names[len(values)] if len(values) < 4 else "after the four values"
        values.append((validate.number_token(token, line, f"{shown(path)} ({name})"), line))
    if len(values) < 4:
        raise CalibrationError(
            f"{shown(path)}: expected four values (square height, square width, chess_height,"
            f" chess_width), found {len(values)}")
    where = [f"{shown(path)}: line {line} ({name})" for (_, line), name in zip(values, names)]
    square_h, square_w = (checks.square_size(v, w) for (v, _), w in zip(values[:2], where[:2]))
    rows, cols = (checks.whole(v, w, limits.MIN_BOARD_SIDE, limits.MAX_BOARD_SIDE,
                               "a whole number of inner corners")
                  for (v, _), w in zip(values[2:4], where[2:4]))
    try:
        return Chessboard(rows=rows, cols=cols, square=square_w,
                          square_height=None if square_h == square_w else square_h)
    except CalibrationError as exc:
        raise CalibrationError(f"{shown(path)}: {exc}") from None


def read_robot_cali(path: Path) -> list[np.ndarray]:
    """``robot_cali.txt`` -> list of hand_T_base (B_i)."""
    if not os.path.lexists(path):
        raise CalibrationError(
            f"{shown(path)}: missing; the paper's layout needs robot_cali.txt with the robot"
            " poses (N, then N 4x4 hand_T_base matrices)")
    tokens = validate.numbers_by_line(inputs.read_text(path))
    where = shown(path)
    if not tokens:
        raise CalibrationError(f"{where}: empty; it must start with the number of robot poses")
    line, first = tokens[0]
    count = validate.number_token(first, line, where, "the number of robot poses")
    n = checks.whole(count, f"{where}: line {line}", 0, limits.MAX_STOPS,
                     "the number of robot poses")
    if len(tokens) - 1 != 16 * n:
        raise CalibrationError(
            f"{where}: header says {n} poses ({16 * n} numbers) but {len(tokens) - 1} numbers"
            " follow")
    values = np.array([validate.number_token(t, ln, where) for ln, t in tokens[1:]])
    poses = []
    for i in range(n):
        lines = f"lines {tokens[1 + 16 * i][0]}-{tokens[16 + 16 * i][0]}"
        poses.append(checks.rigid(values[16 * i: 16 * i + 16].reshape(4, 4),
                                  f"{where}: stop {i} ({lines})", "hand_T_base"))
    return poses


def _camera_dirs(folder: Path) -> list[Path]:
    if not folder.is_dir():
        return []
    dirs = [d for d in folder.iterdir() if d.name.startswith("camera") and d.is_dir()]
    if len(dirs) > limits.MAX_CAMERAS:
        raise CalibrationError(f"{shown(folder)}: {len(dirs)} camera folders; at most"
                               f" {limits.MAX_CAMERAS} are accepted")

    def key(d: Path):
        suffix = d.name[len("camera"):]
        return (0, int(suffix), "") if suffix.isdigit() and suffix.isascii() else (1, 0, d.name)

    return sorted(dirs, key=key)


def _images_in(folder: Path, root: Path) -> list[Path]:
    """The image files of one camera folder in natural order (1.png ... 20.png in text
    order would pair images with the wrong robot poses), each a regular file inside the
    dataset folder ``root``."""
    return images_in(folder, root=root)


def read(folder: Path) -> Problem:
    folder = Path(folder)
    board_file = folder / BOARD_FILE
    if not os.path.lexists(board_file):
        raise CalibrationError(f"{shown(board_file)}: missing; it describes the chessboard")
    board = read_calibration_object(board_file)
    robot_file = folder / ROBOT_FILE
    hand_T_bases = read_robot_cali(robot_file)
    cam_dirs = _camera_dirs(folder / "images")
    if not cam_dirs:
        raise CalibrationError(f"{shown(folder / 'images')}: no camera folders"
                               " (images/camera0/...)")
    cameras, observations = [], [{} for _ in hand_T_bases]
    for cam_dir in cam_dirs:
        images = _images_in(cam_dir, folder)
        if len(images) != len(hand_T_bases):
            raise CalibrationError(
                f"{shown(cam_dir)}: {len(images)} images but {robot_file.name} has"
                f" {len(hand_T_bases)} robot poses; each stop needs one image per camera")
        # A folder name that is not UTF-8 becomes a printable camera name; the files are
        # still read by their own (bytes) names.
        name = shown(cam_dir.name)
        cameras.append(Camera(name=name))
        for seen, image in zip(observations, images):
            seen[name] = Observation(image=image)
    names = [c.name for c in cameras]
    internal = {shown(d.name): _images_in(d, folder)
                for d in _camera_dirs(folder / "internal_images")}
    return Problem(board=board, cameras=cameras,
                   stops=[Stop(b, seen) for b, seen in zip(hand_T_bases, observations)],
                   source=shown(folder),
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

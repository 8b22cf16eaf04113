"""A plain CSV of robot poses, with the images in ``images/cameraK/``::

    poses.csv          first line: "# DIRECTION UNIT", DIRECTION base_T_hand or
                       hand_T_base, UNIT m, cm, mm or in; then an optional header
                       row of column names; then one stop a line, either
                       x y z qx qy qz qw (a translation and a unit quaternion,
                       ROS's order) or 16 numbers (a row-major 4x4); commas or
                       spaces between them
    images/cameraK/*   one image a stop and camera, in natural order (optional)
    rwhe.json          the board, and the mount if not eye-in-hand

Poses: the direction the first line names is converted once: ``base_T_hand`` is
inverted into the problem's ``hand_T_base``.  Units: the file's unit becomes mm.
A file that does not say its direction is refused: guessing is the mistake the
convention checks exist for.

Validation (:mod:`.common`): ``poses.csv`` is a regular UTF-8 text file inside the
folder (64 MiB at most); every number finite; translations at most 1e9 mm;
quaternions of norm 1 (to 1e-3); 4x4 matrices rigid (orthonormal to 1e-4, last row
0 0 0 1); at most 100,000 poses and 64 camera folders, each inside the folder with
regular image files.
"""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path

import numpy as np

from ...errors import CalibrationError
from ...model import checks, limits
from ...model.checks import shown
from ...model.geometry import invert, rotation_to_quaternion
from ...model.problem import Camera, Observation, Problem, Stop
from ..writers import write_text_atomic
from . import ground_truth
from .common import (
    SETTINGS_FILE,
    board_of,
    images_in,
    line_numbers,
    lines_of,
    matrix_pose,
    pose_from_quaternion,
    scaled,
    settings,
    subfolders,
    unit_factor,
    write_settings,
)
from .validate import spells_number

NAME = "csv"
SETTINGS = True
FILE = "poses.csv"
DIRECTIONS = ("base_T_hand", "hand_T_base")
_SPLIT = re.compile(r"[,\s;]+")
#: What this layout reads in a dataset folder (no output may be written there).
FILES = (FILE, SETTINGS_FILE)
DIRS = ("images",)


def recognises(folder: Path) -> bool:
    return os.path.lexists(Path(folder) / FILE)


def _camera_dirs(folder: Path) -> list[Path]:
    root = folder / "images"
    if not os.path.lexists(root):
        return []
    if not root.is_dir():
        raise CalibrationError(f"{shown(root)}: not a folder; the CSV layout keeps its images"
                               " in images/cameraK/")
    return subfolders(root, folder)


def read_poses(path: Path, root: Path | None = None) -> tuple[list[np.ndarray], str, str]:
    """(poses in millimetres, in the direction the file says, direction, unit)."""
    root = Path(path).parent if root is None else root
    lines = lines_of(root, path)
    where = shown(path)
    head = lines[0].lstrip("#").replace(",", " ").split() if lines and \
        lines[0].startswith("#") else []
    if len(head) < 2 or head[0] not in DIRECTIONS:
        raise CalibrationError(
            f"{where}: line 1: the first line must say the poses' direction and unit, e.g."
            " '# base_T_hand m' (what robot controllers report) or '# hand_T_base mm'")
    direction, unit = head[0], head[1]
    factor = unit_factor(unit, f"{where}: line 1")
    poses = []
    for k, line in enumerate(lines[1:], 2):
        fields = line.strip()
        if not fields or fields.startswith("#"):
            continue
        here = f"{where}: line {k}"
        values = line_numbers(fields, here, _SPLIT.split)
        if values is None:
            if not poses and not any(spells_number(f) for f in _SPLIT.split(fields) if f):
                continue  # the header row of column names (none of them a number)
            raise CalibrationError(f"{here}: not numbers: {shown(fields[:60])!r}")
        if len(values) == 7:
            poses.append(pose_from_quaternion(values[:3], values[3:], here, factor))
        elif len(values) == 16:
            poses.append(matrix_pose(values, here, factor, direction))
        else:
            raise CalibrationError(f"{here}: {len(values)} numbers; a line holds x y z"
                                   " qx qy qz qw (7) or a row-major 4x4 (16)")
        if len(poses) > limits.MAX_STOPS:
            raise CalibrationError(f"{where}: more than {limits.MAX_STOPS} poses")
    if not poses:
        raise CalibrationError(f"{where}: no poses after its first line")
    return poses, direction, unit


def read(folder: Path, **given) -> Problem:
    folder = Path(folder)
    config = settings(folder, given)
    poses, direction, _ = read_poses(folder / FILE, folder)
    hand_T_bases = [p if direction == "hand_T_base" else invert(p) for p in poses]
    cameras, observations = [], [{} for _ in poses]
    for cam_dir in _camera_dirs(folder):
        images = images_in(cam_dir, root=folder)
        if len(images) != len(poses):
            raise CalibrationError(f"{shown(cam_dir)}: {len(images)} images but {FILE} has"
                                   f" {len(poses)} poses; each stop needs one image")
        name = shown(cam_dir.name)
        checks.text(name, f"{shown(cam_dir)}: camera name", name_like=True)
        cameras.append(Camera(name))
        for seen, image in zip(observations, images):
            seen[name] = Observation(image=image)
    if not cameras:
        raise CalibrationError(f"{shown(folder)}: no images/cameraK/ folders beside {FILE}")
    return Problem(board=board_of(folder, config, "CSV"), cameras=cameras,
                   stops=[Stop(b, o) for b, o in zip(hand_T_bases, observations)],
                   mount=config.get("mount", "eye-in-hand"), units="mm", source=shown(folder),
                   ground_truth=ground_truth.read(folder))


def write(problem: Problem, folder: str | os.PathLike) -> None:
    """poses.csv as '# base_T_hand m', x y z qx qy qz qw; images copied; rwhe.json."""
    folder = Path(folder)
    if problem.units != "mm":
        raise CalibrationError("the CSV writer needs a problem in mm (rwhe.json's board is"
                               " read in mm)")
    folder.mkdir(parents=True, exist_ok=True)
    factor = unit_factor(problem.units, "problem units")
    rows = ["# base_T_hand m", "x,y,z,qx,qy,qz,qw"]
    for stop in problem.stops:
        base_T_hand = scaled(invert(stop.hand_T_base), factor / 1000.0)
        w, x, y, z = rotation_to_quaternion(base_T_hand[:3, :3])
        rows.append(",".join(repr(float(v)) for v in [*base_T_hand[:3, 3], x, y, z, w]))
    write_text_atomic(folder / FILE, "\n".join(rows) + "\n")
    for cam in problem.cameras:
        for n, stop in enumerate(problem.stops):
            obs = stop.observations.get(cam.name)
            if obs is None or obs.image is None:
                raise CalibrationError(f"the CSV layout needs an image per stop and camera;"
                                       f" stop {n} has none for {cam.name}")
            target = folder / "images" / cam.name
            target.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(obs.image, target / f"{n:03d}{Path(obs.image).suffix.lower()}")
    write_settings(folder, problem)
    ground_truth.write(problem.ground_truth, folder)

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
"""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path

import numpy as np

from ..errors import CalibrationError
from ..geometry import invert, rotation_to_quaternion
from ..problem import Camera, Observation, Problem, Stop
from ..writers import write_text_atomic
from . import ground_truth
from .common import (board_of, checked_matrix, images_in, pose_from_quaternion, scaled,
                     settings, unit_factor, write_settings)

NAME = "csv"
SETTINGS = True
FILE = "poses.csv"
DIRECTIONS = ("base_T_hand", "hand_T_base")
_SPLIT = re.compile(r"[,\s;]+")


def recognises(folder: Path) -> bool:
    return (folder / FILE).is_file()


def _camera_dirs(folder: Path) -> list[Path]:
    root = folder / "images"
    if not root.is_dir():
        return []
    return sorted((d for d in root.iterdir() if d.is_dir()),
                  key=lambda d: (len(d.name), d.name))


def read_poses(path: Path) -> tuple[list[np.ndarray], str, str]:
    """(poses as written, direction, unit) of a poses.csv."""
    lines = path.read_text().splitlines()
    head = lines[0].lstrip("#").replace(",", " ").split() if lines and \
        lines[0].startswith("#") else []
    if len(head) < 2 or head[0] not in DIRECTIONS:
        raise CalibrationError(
            f"{path}: the first line must say the poses' direction and unit, e.g."
            " '# base_T_hand m' (what robot controllers report) or '# hand_T_base mm'")
    direction, unit = head[0], head[1]
    unit_factor(unit, str(path))
    poses = []
    for k, line in enumerate(lines[1:], 2):
        fields = [f for f in _SPLIT.split(line.strip()) if f]
        if not fields or fields[0].startswith("#"):
            continue
        try:
            values = [float(v) for v in fields]
        except ValueError:
            if not poses:
                continue  # the header row of column names
            raise CalibrationError(f"{path}:{k}: not numbers: {line!r}") from None
        if len(values) == 7:
            poses.append(pose_from_quaternion(values[:3], values[3:], f"{path}:{k}"))
        elif len(values) == 16:
            poses.append(checked_matrix(values, f"{path}:{k}"))
        else:
            raise CalibrationError(f"{path}:{k}: {len(values)} numbers; a line holds x y z"
                                   " qx qy qz qw (7) or a row-major 4x4 (16)")
    return poses, direction, unit


def read(folder: Path, **given) -> Problem:
    folder = Path(folder)
    config = settings(folder, given)
    poses, direction, unit = read_poses(folder / FILE)
    factor = unit_factor(unit, FILE)
    hand_T_bases = [scaled(p, factor) if direction == "hand_T_base" else
                    invert(scaled(p, factor)) for p in poses]
    cameras, observations = [], [{} for _ in poses]
    for cam_dir in _camera_dirs(folder):
        images = images_in(cam_dir)
        if len(images) != len(poses):
            raise CalibrationError(f"{cam_dir}: {len(images)} images but {FILE} has"
                                   f" {len(poses)} poses; each stop needs one image")
        cameras.append(Camera(cam_dir.name))
        for seen, image in zip(observations, images):
            seen[cam_dir.name] = Observation(image=image)
    if not cameras:
        raise CalibrationError(f"{folder}: no images/cameraK/ folders beside {FILE}")
    return Problem(board=board_of(folder, config, "CSV"), cameras=cameras,
                   stops=[Stop(b, o) for b, o in zip(hand_T_bases, observations)],
                   mount=config.get("mount", "eye-in-hand"), units="mm", source=str(folder),
                   ground_truth=ground_truth.read(folder))


def write(problem: Problem, folder: str | os.PathLike) -> None:
    """poses.csv as '# base_T_hand m', x y z qx qy qz qw; images copied; rwhe.json."""
    folder = Path(folder)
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

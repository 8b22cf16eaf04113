"""A plain CSV of robot poses, with the images in ``images/cameraK/``::

    poses.csv          first line: "# DIRECTION UNIT", DIRECTION base_T_hand or
                       hand_T_base, UNIT m, cm, mm or in; then an optional header
                       row of column names; then one stop a line, either
                       x y z qx qy qz qw (a translation and a unit quaternion,
                       ROS's order) or 16 numbers (a row-major 4x4); commas or
                       spaces between them.  With a robot model, the header may
                       name joint columns q1..qN (rad, the model's joint order)
                       among them; a line may then give its joints alone (the
                       pose is the model's nominal kinematics at them)
    images/cameraK/*   one image a stop and camera, in natural order (optional)
    rwhe.json          the board, the mount if not eye-in-hand, and the robot
                       model (dataset.json's "robot" entry) where there are joints

Poses: the direction the first line names is converted once: ``base_T_hand`` is
inverted into the problem's ``hand_T_base``.  Units: the file's unit becomes mm.
A file that does not say its direction is refused: guessing is the mistake the
convention checks exist for.  Joints and poses together are checked against each
other (:mod:`.robot`).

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
from . import robot as robot_io
from .common import (
    SETTINGS_FILE,
    board_of,
    images_in,
    line_numbers,
    lines_of,
    matrix_pose,
    mount_of,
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
_JOINT_COLUMN = re.compile(r"q([1-9][0-9]*)")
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
    poses, _, _, direction, unit = read_rows(path, root)
    if any(p is None for p in poses):
        raise CalibrationError(f"{shown(path)}: lines without a pose (joints alone) need a"
                               " robot model")
    return poses, direction, unit


def _joint_columns(header: list[str], where: str) -> list[int]:
    """Positions of the columns q1..qN of a header row, in joint order ([] without)."""
    found = {}
    for position, name in enumerate(header):
        match = _JOINT_COLUMN.fullmatch(name.strip().lower())
        if match:
            found.setdefault(int(match.group(1)), []).append(position)
    if not found:
        return []
    n = max(found)
    missing = [k for k in range(1, n + 1) if k not in found]
    repeated = [k for k, positions in found.items() if len(positions) > 1]
    if missing or repeated:
        raise CalibrationError(f"{where}: the joint columns must be q1..q{n}, each once"
                               f" ({'missing' if missing else 'repeated'}:"
                               f" q{(missing or repeated)[0]})")
    return [found[k][0] for k in range(1, n + 1)]


def read_rows(path: Path, root: Path | None = None):
    """(poses in millimetres in the file's direction, None on a line of joints alone;
    joint readings (N,) per line, None without joint columns; each pose's line number;
    direction; unit)."""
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
    poses, joints, numbers, header, columns = [], [], [], None, []
    for k, line in enumerate(lines[1:], 2):
        fields = line.strip()
        if not fields or fields.startswith("#"):
            continue
        here = f"{where}: line {k}"
        values = line_numbers(fields, here, _SPLIT.split)
        if values is None:
            names = [f for f in _SPLIT.split(fields) if f]
            if not poses and not any(spells_number(f) for f in names):
                if header is None:  # the header row of column names (none of them a number)
                    header, columns = names, _joint_columns(names, here)
                continue
            raise CalibrationError(f"{here}: not numbers: {shown(fields[:60])!r}")
        reading = None
        if columns:
            if len(values) != len(header):
                raise CalibrationError(f"{here}: {len(values)} numbers but the header names"
                                       f" {len(header)} columns; give one number a column")
            reading = np.array([values[c] for c in columns])
            values = [v for c, v in enumerate(values) if c not in set(columns)]
        if len(values) == 7:
            poses.append(pose_from_quaternion(values[:3], values[3:], here, factor))
        elif len(values) == 16:
            poses.append(matrix_pose(values, here, factor, direction))
        elif not values and reading is not None:
            poses.append(None)  # joints alone: the robot model gives the pose
        else:
            what = "pose numbers" if reading is not None else "numbers"
            raise CalibrationError(f"{here}: {len(values)} {what}; a line holds x y z"
                                   " qx qy qz qw (7) or a row-major 4x4 (16)"
                                   + (", beside its joints, or its joints alone"
                                      if reading is not None else ""))
        joints.append(reading)
        numbers.append(k)
        if len(poses) > limits.MAX_STOPS:
            raise CalibrationError(f"{where}: more than {limits.MAX_STOPS} poses")
    if not poses:
        raise CalibrationError(f"{where}: no poses after its first line")
    return poses, joints, numbers, direction, unit


def read(folder: Path, **given) -> Problem:
    folder = Path(folder)
    config = settings(folder, given, robot=True)
    path = folder / FILE
    poses, joints, lines, direction, _ = read_rows(path, folder)
    hand_T_bases = [p if direction == "hand_T_base" or p is None else invert(p) for p in poses]
    robot = None
    if "robot" in config:
        robot = robot_io.read_robot(config["robot"], folder, "mm", config.where("robot"),
                                    f"{shown(path)}: line 1")
    elif any(q is not None for q in joints):
        raise CalibrationError(f"{shown(path)}: joint columns q1..qN but no robot model; add"
                               f" \"robot\" (a DH table or a URDF file, as in dataset.json) to"
                               f" {SETTINGS_FILE}")
    joints = [None if q is None else
              robot_io.joint_readings(q.tolist(), robot, f"{shown(path)}: line {lines[i]}:"
                                      " joints q1..qN") for i, q in enumerate(joints)]
    hand_T_bases = robot_io.stop_poses(hand_T_bases, joints, robot,
                                       lambda i: f"{shown(path)}: line {lines[i]}",
                                       f"the pose ({direction})")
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
    mount, mount_from = mount_of(config)
    return Problem(board=board_of(folder, config, "CSV"), cameras=cameras,
                   stops=[Stop(b, o, q) for b, o, q in zip(hand_T_bases, observations, joints)],
                   mount=mount, mount_from=mount_from, units="mm", source=shown(folder),
                   ground_truth=ground_truth.read(folder), robot=robot)


def write(problem: Problem, folder: str | os.PathLike) -> None:
    """poses.csv as '# base_T_hand m', x y z qx qy qz qw (and q1..qN where the stops
    have joint readings); images copied; rwhe.json (with the robot model)."""
    folder = Path(folder)
    if problem.units != "mm":
        raise CalibrationError("the CSV writer needs a problem in mm (rwhe.json's board is"
                               " read in mm)")
    with_joints = sum(s.joints is not None for s in problem.stops)
    if 0 < with_joints < len(problem.stops):
        raise CalibrationError(f"the CSV layout holds joint readings at every stop or none;"
                               f" {with_joints} of {len(problem.stops)} stops have them")
    folder.mkdir(parents=True, exist_ok=True)
    factor = unit_factor(problem.units, "problem units")
    n_joints = problem.robot.n_joints if with_joints else 0
    rows = ["# base_T_hand m", ",".join(["x", "y", "z", "qx", "qy", "qz", "qw"]
                                        + [f"q{k + 1}" for k in range(n_joints)])]
    for stop in problem.stops:
        base_T_hand = scaled(invert(stop.hand_T_base), factor / 1000.0)
        w, x, y, z = rotation_to_quaternion(base_T_hand[:3, :3])
        joints = stop.joints.tolist() if n_joints else []
        rows.append(",".join(repr(float(v)) for v in [*base_T_hand[:3, 3], x, y, z, w,
                                                      *joints]))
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
    robot = {"robot": robot_io.robot_document(problem.robot, folder)} \
        if problem.robot is not None else {}
    write_settings(folder, problem, robot)
    ground_truth.write(problem.ground_truth, folder)

"""RWHE-Calib's layout (github ihtishamaliktk/RWHE-Calib, ``Datasets/*``)::

    RobotPosesVec.txt   one robot pose a line: 16 numbers, a row-major 4x4,
                        metres: base_T_hand (its MATLAB code's Hbase2hand)
    *.png / *.bmp ...   one image a stop, in natural order (im_01, im_02, ...)
    rwhe.json           the board (RWHE-Calib keeps it in its scripts), and the
                        mount if not eye-in-hand

Poses: ``base_T_hand`` is inverted here, once, into ``hand_T_base``.  Units: the
file's metres become millimetres (x 1000), the unit of the board in rwhe.json.

Validation (:mod:`.common`): the file is a regular UTF-8 text file inside the folder
(64 MiB at most), every line 16 finite numbers forming a rigid transform (rotation
orthonormal to 1e-4, last row 0 0 0 1, translation at most 1e9 mm), at most
100,000 poses; the images are regular files inside the folder.
"""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path

import numpy as np

from ...errors import CalibrationError
from ...model import limits
from ...model.checks import shown
from ...model.geometry import invert
from ...model.problem import Camera, Observation, Problem, Stop
from ..writers import write_text_atomic
from . import ground_truth
from .common import (
    IMAGE_SUFFIXES,
    SETTINGS_FILE,
    board_of,
    images_in,
    line_numbers,
    lines_of,
    matrix_pose,
    mount_of,
    scaled,
    settings,
    write_settings,
)

NAME = "rwhe-calib"
SETTINGS = True
FILE = "RobotPosesVec.txt"
CAMERA = "camera0"
MM_PER_M = 1000.0
#: What this layout reads in a dataset folder: its pose file, rwhe.json and the images.
FILES = (FILE, SETTINGS_FILE)
PATTERNS = (re.compile(r".*\.(?:" + "|".join(s[1:] for s in sorted(IMAGE_SUFFIXES)) + ")",
                       re.IGNORECASE),)
_SPLIT = re.compile(r"[,\s]+")


def recognises(folder: Path) -> bool:
    return os.path.lexists(Path(folder) / FILE)


def read_poses(path: Path, root: Path | None = None) -> list[np.ndarray]:
    """base_T_hand per line, in millimetres (the file's metres x 1000)."""
    root = Path(path).parent if root is None else root
    poses = []
    for k, line in enumerate(lines_of(root, path), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        where = f"{shown(path)}: line {k}"
        values = line_numbers(line.strip(), where, _SPLIT.split)
        if values is None:
            raise CalibrationError(f"{where}: not numbers: {shown(line.strip()[:60])!r}; each"
                                   " line holds a row-major 4x4 (16 numbers)")
        if len(values) != 16:
            raise CalibrationError(f"{where}: {len(values)} numbers; each line holds a"
                                   " row-major 4x4 (16 numbers)")
        poses.append(matrix_pose(values, where, MM_PER_M, "base_T_hand"))
        if len(poses) > limits.MAX_STOPS:
            raise CalibrationError(f"{shown(path)}: more than {limits.MAX_STOPS} poses")
    if not poses:
        raise CalibrationError(f"{shown(path)}: no poses; each line holds a row-major 4x4"
                               " base_T_hand in metres (16 numbers)")
    return poses


def read(folder: Path, **given) -> Problem:
    folder = Path(folder)
    config = settings(folder, given)
    poses = read_poses(folder / FILE, folder)
    images = images_in(folder)
    if images and len(images) != len(poses):
        raise CalibrationError(f"{shown(folder)}: {len(images)} images but {FILE} has"
                               f" {len(poses)} poses; each stop needs one image")
    stops = [Stop(invert(p), {CAMERA: Observation(image=images[i])} if images else {})
             for i, p in enumerate(poses)]
    mount, mount_from = mount_of(config)
    return Problem(board=board_of(folder, config, "RWHE-Calib"), cameras=[Camera(CAMERA)],
                   stops=stops, mount=mount, mount_from=mount_from, units="mm",
                   source=shown(folder), ground_truth=ground_truth.read(folder))


def write(problem: Problem, folder: str | os.PathLike) -> None:
    """RobotPosesVec.txt (base_T_hand, m), im_NN.* (the first camera's images), rwhe.json."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    if problem.units != "mm":
        raise CalibrationError("the RWHE-Calib writer needs a problem in mm (it writes m)")
    lines = [" ".join(repr(float(v)) for v in scaled(invert(s.hand_T_base), 1 / MM_PER_M)
                      .ravel()) for s in problem.stops]
    write_text_atomic(folder / FILE, "\n".join(lines) + "\n")
    cam = problem.cameras[0].name
    for n, stop in enumerate(problem.stops, 1):
        obs = stop.observations.get(cam)
        if obs is not None and obs.image is not None:
            shutil.copyfile(obs.image, folder / f"im_{n:02d}{Path(obs.image).suffix.lower()}")
    write_settings(folder, problem)
    ground_truth.write(problem.ground_truth, folder)

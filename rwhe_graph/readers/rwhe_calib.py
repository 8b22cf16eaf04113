"""RWHE-Calib's layout (github ihtishamaliktk/RWHE-Calib, ``Datasets/*``)::

    RobotPosesVec.txt   one robot pose a line: 16 numbers, a row-major 4x4,
                        metres: base_T_hand (its MATLAB code's Hbase2hand)
    *.png / *.bmp ...   one image a stop, in natural order (im_01, im_02, ...)
    rwhe.json           the board (RWHE-Calib keeps it in its scripts), and the
                        mount if not eye-in-hand

Poses: ``base_T_hand`` is inverted here, once, into ``hand_T_base``.  Units: the
file's metres become millimetres (x 1000), the unit of the board in rwhe.json.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np

from ..errors import CalibrationError
from ..geometry import invert
from ..problem import Camera, Observation, Problem, Stop
from ..writers import write_text_atomic
from . import ground_truth
from .common import board_of, checked_matrix, images_in, scaled, settings, write_settings

NAME = "rwhe-calib"
SETTINGS = True
FILE = "RobotPosesVec.txt"
CAMERA = "camera0"
MM_PER_M = 1000.0


def recognises(folder: Path) -> bool:
    return (folder / FILE).is_file()


def read_poses(path: Path) -> list[np.ndarray]:
    """base_T_hand per line, metres."""
    poses = []
    for k, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        try:
            values = [float(v) for v in line.replace(",", " ").split()]
        except ValueError:
            raise CalibrationError(f"{path}:{k}: not numbers") from None
        if len(values) != 16:
            raise CalibrationError(f"{path}:{k}: {len(values)} numbers; each line holds a"
                                   " row-major 4x4 (16 numbers)")
        poses.append(checked_matrix(values, f"{path}:{k}"))
    return poses


def read(folder: Path, **given) -> Problem:
    folder = Path(folder)
    config = settings(folder, given)
    poses = read_poses(folder / FILE)
    images = images_in(folder)
    if images and len(images) != len(poses):
        raise CalibrationError(f"{folder}: {len(images)} images but {FILE} has {len(poses)}"
                               " poses; each stop needs one image")
    stops = [Stop(invert(scaled(p, MM_PER_M)),
                  {CAMERA: Observation(image=images[i])} if images else {})
             for i, p in enumerate(poses)]
    return Problem(board=board_of(folder, config, "RWHE-Calib"), cameras=[Camera(CAMERA)],
                   stops=stops, mount=config.get("mount", "eye-in-hand"), units="mm",
                   source=str(folder), ground_truth=ground_truth.read(folder))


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

"""easy_handeye's (ROS 1) and easy_handeye2's (ROS 2) saved samples: a YAML file of
tf samples, no images (the tracking system measured the marker)::

    *.samples, *samples.yaml   {"parameters": {"eye_on_hand": bool, frames...},
                                "samples": [{"robot": T, "optical": T}, ...]}
                               or the bare list of samples; T is a transform
                               {"translation": {x, y, z}, "rotation": {x, y, z, w}}
                               (geometry_msgs/Transform) or {x, y, z, qx, qy, qz, qw};
                               "tracking" is read as "optical"
    rwhe.json                  optional: the marker board (only its size is used, in
                               messages), the unit if not metres ("source_units")

Poses (easy_handeye's sampler): ``robot`` is tf's lookup of the effector in the
robot base, ``base_T_hand``, when ``eye_on_hand``, and of the base in the effector,
``hand_T_base``, eye-on-base: the inverse of the paper's B either way, so it is
inverted here, once (frames.py says what B is for the mount); ``optical`` is the
marker in the tracking (camera) frame: the paper's A, as is.
Units: tf's metres become millimetres.  Mount: ``eye_on_hand`` false is eye-to-hand.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import CalibrationError
from ..frames import mount as mount_named
from ..geometry import invert, rotation_to_quaternion
from ..problem import Camera, Observation, Problem, Stop
from ..targets import TagGrid
from ..writers import write_text_atomic
from .common import pose_from_quaternion, scaled, settings, unit_factor

NAME = "easy_handeye"
SETTINGS = True
CAMERA = "camera0"
#: Stands for the marker when rwhe.json does not describe it: a pose-only set never
#: detects it, its size only scales warnings.
NOMINAL_MARKER = TagGrid(square=50.0)


def _files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.is_file() and (
        p.suffix == ".samples" or p.name.endswith("samples.yaml")
        or p.name.endswith("samples.yml")))


def recognises(folder: Path) -> bool:
    return folder.is_dir() and bool(_files(folder))


def _transform(entry, where: str) -> np.ndarray:
    if not isinstance(entry, dict):
        raise CalibrationError(f"{where}: expected a transform, got {entry!r}")
    entry = entry.get("transform", entry)  # a TransformStamped
    try:
        if "translation" in entry:
            t, r = entry["translation"], entry["rotation"]
            return pose_from_quaternion([t["x"], t["y"], t["z"]],
                                        [r["x"], r["y"], r["z"], r["w"]], where)
        return pose_from_quaternion([entry["x"], entry["y"], entry["z"]],
                                    [entry["qx"], entry["qy"], entry["qz"], entry["qw"]], where)
    except (KeyError, TypeError) as exc:
        raise CalibrationError(f"{where}: transform lacks {exc}") from None


def read(folder: Path, **given) -> Problem:
    import yaml

    from .common import board_of

    folder = Path(folder)
    config = settings(folder, given)
    path = _files(folder)[0]
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise CalibrationError(f"{path}: invalid YAML ({exc})") from None
    samples = doc.get("samples") if isinstance(doc, dict) else doc
    parameters = doc.get("parameters", {}) if isinstance(doc, dict) else {}
    if not isinstance(samples, list) or not samples:
        raise CalibrationError(f"{path}: no samples (a list of robot / optical transforms)")
    mount = mount_named(config.get("mount", "eye-in-hand"))
    if "eye_on_hand" in parameters:
        mount = mount_named("eye-in-hand" if parameters["eye_on_hand"] else "eye-to-hand")
    factor = unit_factor(config.get("source_units", "m"), f"{path}: source_units")
    stops = []
    for k, sample in enumerate(samples):
        where = f"{path}: sample {k}"
        if not isinstance(sample, dict) or "robot" not in sample:
            raise CalibrationError(f"{where}: expected robot and optical transforms")
        robot = scaled(_transform(sample["robot"], f"{where}: robot"), factor)
        optical = sample.get("optical", sample.get("tracking"))
        camera_T_board = scaled(_transform(optical, f"{where}: optical"), factor)
        hand_T_base = mount.hand_T_base(invert(robot))
        stops.append(Stop(hand_T_base, {CAMERA: Observation(camera_T_world=camera_T_board)}))
    board = board_of(folder, config, "easy_handeye") if "board" in config else NOMINAL_MARKER
    return Problem(board=board, cameras=[Camera(CAMERA)], stops=stops,
                   mount=mount, units="mm",
                   source=str(path))


def write(problem: Problem, folder: str | os.PathLike) -> None:
    """``rwhe.samples``: the first camera's board poses and the robot poses, metres."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    eye_on_hand = problem.mount.camera_on == "hand"  # easy_handeye's flag: camera on the hand
    metres = unit_factor(problem.units, "problem units") / 1000.0

    def transform(pose):
        pose = scaled(pose, metres)
        w, x, y, z = rotation_to_quaternion(pose[:3, :3])
        tx, ty, tz = pose[:3, 3]
        return {"translation": {"x": float(tx), "y": float(ty), "z": float(tz)},
                "rotation": {"x": float(x), "y": float(y), "z": float(z), "w": float(w)}}

    cam = problem.cameras[0].name
    samples = []
    for stop in problem.stops:
        obs = stop.observations.get(cam)
        if obs is None or obs.camera_T_world is None:
            continue
        robot = invert(problem.mount.robot_pose(stop.hand_T_base))
        samples.append({"robot": transform(robot), "optical": transform(obs.camera_T_world)})
    import yaml

    write_text_atomic(folder / "rwhe.samples", yaml.safe_dump(
        {"parameters": {"eye_on_hand": eye_on_hand}, "samples": samples}, sort_keys=False))

"""easy_handeye's (ROS 1) and easy_handeye2's (ROS 2) saved samples: a YAML file of
tf samples, no images (the tracking system measured the marker)::

    *.samples, *samples.yaml   {"parameters": {"calibration_type": "eye_in_hand" |
                                "eye_on_base" (easy_handeye2; "" says nothing), or
                                "eye_on_hand": bool (easy_handeye), frames...},
                                "samples": [{"robot": T, "optical": T}, ...]}
                               or the bare list of samples; T is a transform
                               {"translation": {x, y, z}, "rotation": {x, y, z, w}}
                               (geometry_msgs/Transform) or {x, y, z, qx, qy, qz, qw};
                               "tracking" is read as "optical"
    <name>.calib               optional: easy_handeye2's saved calibration; only its
                               calibration_type is read (its samples leave it empty)
    rwhe.json                  optional: the marker board (only its size is used, in
                               messages), the unit if not metres ("source_units"), the
                               mount

Poses (easy_handeye's sampler): ``robot`` is tf's lookup of the effector in the
robot base, ``base_T_hand``, when ``eye_on_hand``, and of the base in the effector,
``hand_T_base``, eye-on-base: the inverse of the paper's B either way, so it is
inverted here, once (frames.py says what B is for the mount); ``optical`` is the
marker in the tracking (camera) frame: the paper's A, as is.
Units: tf's metres become millimetres.  Mount, first found: ``--mount`` (the
keyword), the samples' parameters, the .calib beside them, rwhe.json.  None says it:
the problem's ``mount_from`` is None and calibrate tests both mounts (the loop fits
both alike here, as the poses turn with the mount: it refuses, naming the likelier).

Validation (:mod:`.common`): one samples file, a regular UTF-8 YAML file inside the
folder (16 MiB, 32 levels, 200,000 values at most, aliases counted as expanded: about
4,800 samples), read with the safe loader; every transform's numbers finite,
translations at most 1e9 mm, quaternions of norm 1 (to 1e-3); ``eye_on_hand`` a
boolean.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
import yaml

from ...errors import CalibrationError
from ...model import checks, limits
from ...model.checks import Where, shown
from ...model.frames import mount as mount_named
from ...model.geometry import invert, rotation_to_quaternion
from ...model.problem import Camera, Observation, Problem, Stop
from ...model.targets import TagGrid
from ..writers import write_text_atomic
from .common import (
    SETTINGS_FILE,
    board_of,
    load_yaml,
    matching,
    mount_of,
    pose_from_quaternion,
    scaled,
    settings,
    unit_factor,
)

NAME = "easy_handeye"
SETTINGS = True
CAMERA = "camera0"
SAMPLES = re.compile(r".*(?:\.samples|samples\.ya?ml)")
#: What a samples file's name ends with, for the name of its calibration beside it.
SAMPLES_SUFFIX = re.compile(r"(?:\.samples|[._-]?samples\.ya?ml)$")
#: easy_handeye2's saved calibration beside its samples (read for its mount only).
CALIB = re.compile(r".*\.calib")
#: What this layout reads in a dataset folder: rwhe.json and the samples file.
FILES = (SETTINGS_FILE,)
PATTERNS = (SAMPLES, CALIB)
#: Stands for the marker when rwhe.json does not describe it: a pose-only set never
#: detects it, its size only scales warnings.
NOMINAL_MARKER = TagGrid(square=50.0)


def _files(folder: Path) -> list[Path]:
    return sorted(matching(folder, (SAMPLES,)))


def recognises(folder: Path) -> bool:
    return folder.is_dir() and bool(_files(folder))


def _number(entry: dict, key: str, where) -> float:
    return checks.real(checks.require(entry, key, where), where / key)


def _transform(entry, where: Where, factor: float) -> np.ndarray:
    """A geometry_msgs/Transform (or TransformStamped, or flat x y z qx qy qz qw) in
    millimetres."""
    checks.obj(entry, where)
    if "transform" in entry:  # a TransformStamped
        where = where / "transform"
        entry = checks.obj(entry["transform"], where)
    if "translation" in entry or "rotation" in entry:
        t_at, r_at = where / "translation", where / "rotation"
        t = checks.obj(checks.require(entry, "translation", where), t_at)
        r = checks.obj(checks.require(entry, "rotation", where), r_at)
        return pose_from_quaternion([_number(t, k, t_at) for k in "xyz"],
                                    [_number(r, k, r_at) for k in "xyzw"], where, factor)
    return pose_from_quaternion([_number(entry, k, where) for k in "xyz"],
                                [_number(entry, k, where) for k in ("qx", "qy", "qz", "qw")],
                                where, factor)


def read(folder: Path, **given) -> Problem:
    folder = Path(folder)
    config = settings(folder, given)
    files = _files(folder)
    if len(files) > 1:
        raise CalibrationError(f"{shown(folder)}: {len(files)} samples files"
                               f" ({', '.join(shown(p.name) for p in files[:4])}); keep one"
                               " per folder")
    path = files[0]
    doc = load_yaml(folder, path)
    where = Where(path)
    if isinstance(doc, dict):
        samples = checks.require(doc, "samples", where)
        parameters = doc.get("parameters")
        parameters = {} if parameters is None else checks.obj(parameters, where / "parameters")
        samples_at = where / "samples"
    else:
        samples, parameters, samples_at = doc, {}, where
    samples = checks.items(samples, samples_at, limits.MAX_STOPS, 1,
                           "samples (robot and optical transforms)")
    name, mount_from = _mount(folder, path, parameters, where, config)
    mount = mount_named(name)
    factor = unit_factor(config.get("source_units", "m"), config.where("source_units"))
    stops = []
    for k, sample in enumerate(samples):
        here = samples_at / k
        checks.obj(sample, here)
        robot = _transform(checks.require(sample, "robot", here), here / "robot", factor)
        key = "optical" if "optical" in sample else "tracking"
        camera_T_board = _transform(checks.require(sample, key, here), here / key, factor)
        hand_T_base = mount.hand_T_base(invert(robot))
        stops.append(Stop(hand_T_base, {CAMERA: Observation(camera_T_world=camera_T_board)}))
    board = board_of(folder, config, "easy_handeye") if "board" in config else NOMINAL_MARKER
    return Problem(board=board, cameras=[Camera(CAMERA)], stops=stops, mount=mount,
                   units="mm", source=shown(path), mount_from=mount_from,
                   poses_follow_mount=True, board_given="board" in config)


#: easy_handeye2's ``calibration_type`` values, and easy_handeye's ``eye_on_hand``.
CALIBRATION_TYPES = {"eye_in_hand": "eye-in-hand", "eye_on_base": "eye-to-hand"}


def _stated(parameters: dict, where: Where) -> str | None:
    """The mount a file's ``parameters`` say (None: they do not; ``""`` is not saying);
    both keys, where both are given, must agree."""
    said = []
    if parameters.get("calibration_type") not in (None, ""):
        value = checks.text(parameters["calibration_type"], where / "calibration_type")
        if value not in CALIBRATION_TYPES:
            checks.fail(where / "calibration_type", f"{shown(value)!r} is not a calibration"
                        f" type; easy_handeye2 writes {' or '.join(CALIBRATION_TYPES)}")
        said.append(CALIBRATION_TYPES[value])
    if "eye_on_hand" in parameters:
        on_hand = checks.flag(parameters["eye_on_hand"], where / "eye_on_hand")
        said.append("eye-in-hand" if on_hand else "eye-to-hand")
    if len(set(said)) > 1:
        checks.fail(where, f"calibration_type says {said[0]} and eye_on_hand {said[1]};"
                    " keep the one that is right")
    return said[0] if said else None


def _mount(folder: Path, path: Path, parameters: dict, where: Where, config):
    """(mount, who said it): ``--mount`` (or the keyword), the samples' parameters, the
    calibration easy_handeye2 saved beside them (``<name>.calib``, whose parameters hold
    the calibration_type its samples file leaves empty), rwhe.json; else eye-in-hand
    and None (calibrate then tests both, :mod:`rwhe_graph.diagnostics.mounts`)."""
    given, origin = mount_of(config)
    if origin is not None and origin != SETTINGS_FILE:
        return given, origin
    stated = _stated(parameters, where / "parameters")
    if stated is not None:
        return stated, shown(path.name)
    calib = path.with_name(SAMPLES_SUFFIX.sub("", path.name) + ".calib")
    if os.path.lexists(calib):
        doc = load_yaml(folder, calib)
        calib_at = Where(calib)
        if isinstance(doc, dict) and isinstance(doc.get("parameters"), dict):
            stated = _stated(doc["parameters"], calib_at / "parameters")
            if stated is not None:
                return stated, shown(calib.name)
    return given, origin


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

    write_text_atomic(folder / "rwhe.samples", yaml.safe_dump(
        {"parameters": {"calibration_type": "eye_in_hand" if eye_on_hand else "eye_on_base",
                        "eye_on_hand": eye_on_hand}, "samples": samples}, sort_keys=False))

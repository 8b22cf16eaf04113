"""The native layout: one ``dataset.json`` (see datasets/README.md).

Poses: a stop gives ``hand_T_base`` (the paper's B, kept as is) or ``base_T_hand``
(what robot controllers report, inverted here, once).  ``corners`` per camera are
the full list of board points in order, or any subset with ``point_ids`` beside them.
With a ``robot`` model a stop may give its ``joints`` (rad) instead of, or beside, its
pose (:mod:`.robot`: the pose is then the nominal kinematics, or checked against them).
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np

from ...model import checks, limits
from ...model.checks import Where
from ...model.geometry import invert
from ...model.problem import Camera, Observation, Problem, Stop
from ...model.targets import target_from_dict
from .. import images
from ..writers import write_json_atomic
from . import ground_truth, validate
from . import robot as robot_io

NAME = "native"
FILE = "dataset.json"
#: What this layout reads in a dataset folder besides the files it names.
FILES = (FILE,)


def recognises(folder: Path) -> bool:
    return os.path.lexists(folder / FILE)


def _hand_T_base(stop: dict, where, joints: bool = False) -> np.ndarray | None:
    """The stop's pose as hand_T_base; None where it gives ``joints`` instead."""
    if "hand_T_base" in stop and "base_T_hand" in stop:  # both: they must say one pose
        return validate.one_pose(checks.rigid(stop["hand_T_base"], where / "hand_T_base"),
                                 invert(checks.rigid(stop["base_T_hand"], where / "base_T_hand")),
                                 where, ("hand_T_base", "base_T_hand"))
    if "hand_T_base" in stop:
        return checks.rigid(stop["hand_T_base"], where / "hand_T_base")
    if "base_T_hand" in stop:
        return invert(checks.rigid(stop["base_T_hand"], where / "base_T_hand"))
    if joints:
        return None
    checks.fail(where, "has neither hand_T_base nor base_T_hand; give the robot pose (or, with"
                " the dataset's \"robot\" model, its joints)")


def _observations(stop: dict, folder: Path, where, cameras: set[str],
                  n_points) -> dict[str, Observation]:
    fields: dict[str, dict] = {}
    for key in ("images", "camera_T_world", "corners", "point_ids"):
        if stop.get(key) is None:
            continue
        for cam, value in validate.per_camera(stop[key], where / key, cameras).items():
            fields.setdefault(cam, {})["image" if key == "images" else key] = \
                _field(key, value, folder, where / key / cam, n_points)
    return {cam: Observation(**f) for cam, f in fields.items()}


def _field(key: str, value, folder: Path, where, n_points):
    if key == "images":
        return validate.relative_file(value, folder, where)
    if key == "camera_T_world":
        return checks.rigid(value, where)
    if key == "corners":
        return validate.corners(value, where, n_points())
    return validate.point_ids(value, where, n_points())


def read(folder: Path) -> Problem:
    folder = Path(folder)
    path = folder / FILE
    doc = validate.load_json(path)
    where = Where(path)
    checks.obj(doc, where)
    board = target_from_dict(checks.require(doc, "board", where), str(where / "board"))
    cameras = validate.camera_entries(checks.require(doc, "cameras", where), where / "cameras")
    names = {c["name"] for c in cameras}
    raw_stops = checks.items(checks.require(doc, "stops", where), where / "stops",
                             limits.MAX_STOPS, 0, "stops")
    units = checks.length_unit(doc.get("units", "mm"), where / "units")
    robot = None
    if doc.get("robot") is not None:
        robot = robot_io.read_robot(doc["robot"], folder, units, where / "robot",
                                    where / "units")
    poses, joints, observations = [], [], []
    for i, s in enumerate(raw_stops):
        here = where / "stops" / i
        checks.obj(s, here)
        given = s.get("joints") is not None
        joints.append(robot_io.joint_readings(s["joints"], robot, here / "joints") if given
                      else None)
        poses.append(_hand_T_base(s, here, given))
        observations.append(_observations(s, folder, here, names, lambda: board.n_points))
    poses = robot_io.stop_poses(poses, joints, robot, lambda i: where / "stops" / i,
                                "the pose")
    stops = [Stop(b, o, q) for b, o, q in zip(poses, observations, joints)]
    internal = {}
    if doc.get("internal_images") is not None:
        here = where / "internal_images"
        for cam, paths in validate.per_camera(doc["internal_images"], here, names).items():
            internal[cam] = [validate.relative_file(p, folder, here / cam / k) for k, p in
                             enumerate(checks.items(paths, here / cam, limits.MAX_IMAGES, 0,
                                                    "image files"))]
    mount = checks.text(doc.get("mount", "eye-in-hand"), where / "mount")
    return Problem(board=board, cameras=[Camera(**c) for c in cameras], stops=stops,
                   mount=mount, units=units, source=str(where), internal_images=internal,
                   ground_truth=ground_truth.read(folder), robot=robot)


def to_document(problem: Problem, folder: Path) -> dict:
    """The ``dataset.json`` document; image paths relative to ``folder`` where possible."""
    def rel(p: Path) -> str:
        try:
            return str(Path(p).resolve().relative_to(folder.resolve()))
        except ValueError:
            return str(p)

    cameras = []
    for c in problem.cameras:
        entry: dict = {"name": c.name}
        if c.image_size is not None:
            entry["image_size"] = list(c.image_size)
        if c.K is not None:
            entry["K"] = c.K.tolist()
        if c.dist is not None:
            entry["dist"] = c.dist.tolist()
        cameras.append(entry)
    all_ids = np.arange(problem.board.n_points)
    stops = []
    for s in problem.stops:
        entry = {"hand_T_base": s.hand_T_base.tolist()}
        if s.joints is not None:
            entry["joints"] = s.joints.tolist()
        obs = s.observations
        images = {k: rel(o.image) for k, o in obs.items() if o.image is not None}
        poses = {k: o.camera_T_world.tolist() for k, o in obs.items()
                 if o.camera_T_world is not None}
        corners = {k: o.corners.tolist() for k, o in obs.items() if o.corners is not None}
        # Point ids only where a view is partial, so full views read as they always did.
        ids = {k: o.point_ids.tolist() for k, o in obs.items() if o.corners is not None
               and not np.array_equal(o.point_ids, all_ids)}
        for key, value in (("images", images), ("camera_T_world", poses), ("corners", corners),
                           ("point_ids", ids)):
            if value:
                entry[key] = value
        stops.append(entry)
    doc = {"units": problem.units, "mount": problem.mount.name,
           "board": problem.board.to_dict(), "cameras": cameras}
    if problem.robot is not None:
        doc["robot"] = robot_io.robot_document(problem.robot, folder)
    doc["stops"] = stops
    if problem.internal_images:
        doc["internal_images"] = {k: [rel(p) for p in v]
                                  for k, v in problem.internal_images.items()}
    return doc


def write(problem: Problem, folder: str | os.PathLike) -> None:
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    write_json_atomic(folder / FILE, to_document(problem, folder))
    ground_truth.write(problem.ground_truth, folder)


def copy_images(problem: Problem, folder: str | os.PathLike) -> Problem:
    """The problem with every image copied to ``folder/images/<camera>/NNN.ext`` (and the
    internal images to ``folder/internal_images/<camera>/``, a URDF robot file to
    ``folder/robot.urdf``), the layout's own names, so that :func:`write` can name them
    inside ``folder``."""
    folder = Path(folder)

    def place(src: Path, into: Path, k: int) -> Path:
        data = images.read_checked(src)  # a copy must load: no bomb, no damaged header
        into.mkdir(parents=True, exist_ok=True)
        dst = into / f"{k:03d}{Path(src).suffix.lower()}"
        dst.write_bytes(data)
        return dst

    stops = []
    for i, stop in enumerate(problem.stops):
        seen = {cam: dataclasses.replace(obs, image=place(obs.image, folder / "images" / cam, i))
                if obs.image is not None else obs for cam, obs in stop.observations.items()}
        stops.append(Stop(stop.hand_T_base, seen, stop.joints))
    internal = {cam: [place(p, folder / "internal_images" / cam, k) for k, p in enumerate(paths)]
                for cam, paths in problem.internal_images.items()}
    return problem.replace(stops=stops, internal_images=internal,
                           robot=robot_io.copy_robot(problem.robot, folder))

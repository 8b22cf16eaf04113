"""The native layout: one ``dataset.json`` (see datasets/README.md).

Poses: a stop gives ``hand_T_base`` (the paper's B, kept as is) or ``base_T_hand``
(what robot controllers report, inverted here, once).  ``corners`` per camera are
the full list of board points in order, or any subset with ``point_ids`` beside them.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from ..errors import CalibrationError
from ..geometry import invert, rotation_problem
from ..problem import Camera, Observation, Problem, Stop
from ..targets import target_from_dict
from ..writers import write_json_atomic
from . import ground_truth

NAME = "native"
FILE = "dataset.json"


def recognises(folder: Path) -> bool:
    return (folder / FILE).exists()


def _matrix(value, what: str) -> np.ndarray:
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise CalibrationError(f"{what}: not a numeric matrix") from None


def _hand_T_base(stop: dict, where: str) -> np.ndarray:
    if "hand_T_base" in stop:
        return _matrix(stop["hand_T_base"], f"{where}: hand_T_base")
    if "base_T_hand" in stop:
        base_T_hand = _matrix(stop["base_T_hand"], f"{where}: base_T_hand")
        problem = rotation_problem(base_T_hand)
        if problem:
            raise CalibrationError(f"{where}: base_T_hand: {problem}")
        return invert(base_T_hand)
    raise CalibrationError(f"{where} has neither hand_T_base nor base_T_hand")


def _observations(stop: dict, folder: Path, where: str) -> dict[str, Observation]:
    fields: dict[str, dict] = {}
    for cam, rel in (stop.get("images") or {}).items():
        if rel is not None:
            fields.setdefault(cam, {})["image"] = folder / rel
    for cam, pose in (stop.get("camera_T_world") or {}).items():
        if pose is not None:
            fields.setdefault(cam, {})["camera_T_world"] = _matrix(
                pose, f"{where}, camera {cam}: camera_T_world")
    for cam, corners in (stop.get("corners") or {}).items():
        if corners is not None:
            fields.setdefault(cam, {})["corners"] = _matrix(corners, f"{where}, camera {cam}:"
                                                            " corners")
    for cam, ids in (stop.get("point_ids") or {}).items():
        if ids is not None:
            fields.setdefault(cam, {})["point_ids"] = np.asarray(ids)
    return {cam: Observation(**f) for cam, f in fields.items()}


def read(folder: Path) -> Problem:
    folder = Path(folder)
    path = folder / FILE
    try:
        doc = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise CalibrationError(f"{path}: invalid JSON ({exc})") from None
    where = str(path)
    try:
        board = target_from_dict(doc["board"], f"{where}: board")
        cameras = [Camera(name=c["name"],
                          image_size=tuple(c["image_size"]) if c.get("image_size") else None,
                          K=c.get("K"), dist=c.get("dist")) for c in doc["cameras"]]
        raw_stops = doc["stops"]
    except KeyError as exc:
        raise CalibrationError(f"{where}: missing key {exc}") from None
    stops = [Stop(_hand_T_base(s, f"{where}: stop {i}"), _observations(s, folder,
                                                                       f"{where}: stop {i}"))
             for i, s in enumerate(raw_stops)]
    internal = {cam: [folder / p for p in paths]
                for cam, paths in (doc.get("internal_images") or {}).items()}
    return Problem(board=board, cameras=cameras, stops=stops, mount=doc.get("mount", "eye-in-hand"),
                   units=doc.get("units", "mm"), source=where, internal_images=internal,
                   ground_truth=ground_truth.read(folder))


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
           "board": problem.board.to_dict(), "cameras": cameras, "stops": stops}
    if problem.internal_images:
        doc["internal_images"] = {k: [rel(p) for p in v]
                                  for k, v in problem.internal_images.items()}
    return doc


def write(problem: Problem, folder: str | os.PathLike) -> None:
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    write_json_atomic(folder / FILE, to_document(problem, folder))
    ground_truth.write(problem.ground_truth, folder)

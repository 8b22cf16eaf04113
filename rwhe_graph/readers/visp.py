"""ViSP's hand-eye layout (``apps/calibration/hand-eye/data-eye-*`` and its tutorials)::

    [PREFIX]pose_rPe_N.yaml    robot pose of stop N (also pose_fPe_N.yaml): a
                               vpPoseVector [tx ty tz tux tuy tuz], metres and
                               theta-u (axis-angle) radians, of the end-effector
                               in the robot base: base_T_hand
    [PREFIX]image-N.png        the camera's image at stop N (optional)
    [PREFIX]pose_cPo_N.yaml    the board in the camera at stop N (optional, what
                               visp-compute-*-poses writes): camera_T_board
    *camera*.xml               vpXmlParserCamera intrinsics (optional)
    rwhe.json                  what ViSP keeps on its command line: the board (and
                               the mount, default eye-in-hand)

Poses: ``rPe`` is ``base_T_hand`` and is inverted here, once, into the problem's
``hand_T_base``; ``cPo`` is the paper's A (``camera_T_world``, or ``camera_T_board``
eye-to-hand) as is, used where a stop has no image (else the board is detected).
Units: ViSP's metres become millimetres (x 1000).  Camera: ViSP's
``perspectiveProjWithDistortion`` model has one radial term ``kud`` (undistorted to
distorted, on normalised coordinates), which is OpenCV's k1.
"""

from __future__ import annotations

import os
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from ..errors import CalibrationError
from ..geometry import invert
from ..problem import Camera, Observation, Problem, Stop
from ..writers import write_text_atomic
from . import ground_truth
from .common import (IMAGE_SUFFIXES, board_of, pose_from_thetau, scaled, settings,
                     write_settings)

NAME = "visp"
SETTINGS = True
POSE = re.compile(r"(?P<prefix>.*?)pose_(?P<frame>[rf])Pe_(?P<n>\d+)\.yaml")
CAMERA = "camera0"
MM_PER_M = 1000.0


def _pose_files(folder: Path) -> dict[int, Path]:
    found = {}
    for path in folder.iterdir():
        m = POSE.fullmatch(path.name)
        if m:
            found[int(m["n"])] = path
    return dict(sorted(found.items()))


def recognises(folder: Path) -> bool:
    return folder.is_dir() and bool(_pose_files(folder))


def read_pose_vector(path: Path) -> np.ndarray:
    """A vpPoseVector YAML file (``rows: 6, cols: 1, data: [[tx], ...]``) -> (4, 4), metres."""
    import yaml

    try:
        doc = yaml.safe_load(path.read_text())
        values = np.asarray(doc["data"], dtype=float).ravel()
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as exc:
        raise CalibrationError(f"{path}: not a ViSP vpPoseVector file ({exc})") from None
    return pose_from_thetau(values, str(path))


def write_pose_vector(path: Path, pose_m: np.ndarray) -> None:
    import cv2

    rvec = cv2.Rodrigues(np.ascontiguousarray(pose_m[:3, :3]))[0].ravel()
    values = list(pose_m[:3, 3]) + list(rvec)
    write_text_atomic(path, "rows: 6\ncols: 1\ndata:\n"
                      + "".join(f"  - [{v!r}]\n" for v in map(float, values)))


def read_camera_xml(path: Path) -> Camera:
    """vpXmlParserCamera's file -> Camera with K and OpenCV distortion (k1 = kud)."""
    try:
        camera = ET.parse(path).getroot().find("camera")
        size = (int(camera.findtext("image_width")), int(camera.findtext("image_height")))
        models = {m.findtext("type"): m for m in camera.findall("model")}
    except (ET.ParseError, AttributeError, TypeError, ValueError) as exc:
        raise CalibrationError(f"{path}: not a ViSP camera file ({exc})") from None
    model = models.get("perspectiveProjWithDistortion") or \
        models.get("perspectiveProjWithoutDistortion")
    if model is None:
        raise CalibrationError(f"{path}: no perspectiveProj model")
    try:
        px, py, u0, v0 = (float(model.findtext(k)) for k in ("px", "py", "u0", "v0"))
        kud = float(model.findtext("kud") or 0.0)
    except (TypeError, ValueError) as exc:
        raise CalibrationError(f"{path}: bad intrinsics ({exc})") from None
    return Camera(CAMERA, size, [[px, 0, u0], [0, py, v0], [0, 0, 1]], [kud, 0, 0, 0, 0])


def read(folder: Path, **given) -> Problem:
    folder = Path(folder)
    config = settings(folder, given)
    poses = _pose_files(folder)
    prefix = POSE.fullmatch(next(iter(poses.values())).name)["prefix"]
    xmls = sorted(folder.glob("*camera*.xml"))
    camera = read_camera_xml(xmls[0]) if xmls else Camera(CAMERA)
    stops = []
    for n, path in poses.items():
        base_T_hand = scaled(read_pose_vector(path), MM_PER_M)
        seen = {}
        image = next((folder / f"{prefix}image-{n}{s}" for s in sorted(IMAGE_SUFFIXES)
                      if (folder / f"{prefix}image-{n}{s}").exists()), None)
        cpo = folder / f"{prefix}pose_cPo_{n}.yaml"
        if image is not None or cpo.exists():
            seen[CAMERA] = Observation(
                image=image,
                camera_T_world=scaled(read_pose_vector(cpo), MM_PER_M) if cpo.exists() and
                image is None else None)
        stops.append(Stop(invert(base_T_hand), seen))
    return Problem(board=board_of(folder, config, "ViSP"), cameras=[camera], stops=stops,
                   mount=config.get("mount", "eye-in-hand"), units="mm", source=str(folder),
                   ground_truth=ground_truth.read(folder))


def write(problem: Problem, folder: str | os.PathLike) -> None:
    """pose_rPe_N.yaml (base_T_hand, m), image-N.* (copied), camera.xml, rwhe.json; one
    camera (the first), stops numbered from 1 as ViSP does."""
    import shutil

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    if problem.units != "mm":
        raise CalibrationError("the ViSP writer needs a problem in mm (it writes metres)")
    cam = problem.cameras[0]
    for n, stop in enumerate(problem.stops, 1):
        write_pose_vector(folder / f"pose_rPe_{n}.yaml",
                          scaled(invert(stop.hand_T_base), 1 / MM_PER_M))
        obs = stop.observations.get(cam.name)
        if obs is not None and obs.image is not None:
            shutil.copyfile(obs.image, folder / f"image-{n}{Path(obs.image).suffix.lower()}")
        elif obs is not None and obs.camera_T_world is not None:
            write_pose_vector(folder / f"pose_cPo_{n}.yaml",
                              scaled(obs.camera_T_world, 1 / MM_PER_M))
    if cam.K is not None and cam.image_size is not None:
        K = cam.K
        kud = float(cam.dist[0]) if cam.dist is not None else 0.0
        write_text_atomic(folder / "camera.xml", (
            '<?xml version="1.0"?>\n<root>\n  <camera>\n    <name>Camera</name>\n'
            f"    <image_width>{cam.image_size[0]}</image_width>\n"
            f"    <image_height>{cam.image_size[1]}</image_height>\n    <model>\n"
            "      <type>perspectiveProjWithDistortion</type>\n"
            f"      <px>{K[0, 0]!r}</px>\n      <py>{K[1, 1]!r}</py>\n"
            f"      <u0>{K[0, 2]!r}</u0>\n      <v0>{K[1, 2]!r}</v0>\n"
            f"      <kud>{kud!r}</kud>\n      <kdu>{-kud!r}</kdu>\n"
            "    </model>\n  </camera>\n</root>\n"))
    write_settings(folder, problem)
    ground_truth.write(problem.ground_truth, folder)

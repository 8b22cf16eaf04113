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

Validation (:mod:`.common`): every file is a regular file inside the folder, bounded
(YAML 16 MiB, XML 4 MiB) and UTF-8; YAML is read safely, bounded with aliases expanded; the XML may
hold no DTD or entity; every number is finite and in range (translations at most
1e9 mm, theta-u at most 1e3 rad, focal lengths in [1, 1e6] px, image sides in
[16, 65535]); numbers PyYAML leaves as text (YAML 1.1 reads ``1e-05``, what C++
writes, as a string) are read as the numbers they spell; stop numbers are unique, all
pose files share one prefix, and an image or board pose of a stop without a robot
pose is refused (the counts do not match).
"""

from __future__ import annotations

import os
import re
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import cv2
import numpy as np

from ...errors import CalibrationError
from ...model import checks, limits
from ...model.checks import Where, shown
from ...model.geometry import invert
from ...model.problem import Camera, Observation, Problem, Stop
from ..writers import write_text_atomic
from . import ground_truth
from .common import (
    IMAGE_SUFFIXES,
    SETTINGS_FILE,
    board_of,
    layout_file,
    load_yaml,
    matching,
    mount_of,
    pose_from_thetau,
    read_text,
    scaled,
    settings,
    text_number,
    write_settings,
    yaml_number,
)

NAME = "visp"
SETTINGS = True
POSE = re.compile(r"(?P<prefix>.*?)pose_(?P<frame>[rf])Pe_(?P<n>[0-9]+)\.yaml")
BOARD_POSE = re.compile(r"(?P<prefix>.*?)pose_cPo_(?P<n>[0-9]+)\.yaml")
IMAGE = re.compile(r"(?P<prefix>.*?)image-(?P<n>[0-9]+)\.(?:"
                   + "|".join(s[1:] for s in sorted(IMAGE_SUFFIXES)) + ")", re.IGNORECASE)
XML = re.compile(r".*camera.*\.xml")
CAMERA = "camera0"
MM_PER_M = 1000.0
#: What this layout reads in a dataset folder: rwhe.json, and every file matching
#: PATTERNS (outputs.py refuses to write onto any of them).
FILES = (SETTINGS_FILE,)
PATTERNS = (POSE, BOARD_POSE, IMAGE, XML)


def _pose_files(folder: Path) -> dict[int, Path]:
    """{stop number: robot pose file}; CalibrationError for two files of one stop, two
    prefixes, or more than MAX_STOPS files."""
    found: dict[int, Path] = {}
    prefixes = set()
    for path in matching(folder, (POSE,)):
        m = POSE.fullmatch(path.name)
        if len(m["n"]) > 9:
            raise CalibrationError(f"{shown(path)}: stop number of {len(m['n'])} digits;"
                                   " number the stops 1, 2, ...")
        n = int(m["n"])
        if n in found:
            raise CalibrationError(f"{shown(found[n])} and {shown(path.name)} are both the"
                                   f" pose of stop {n}; keep one")
        found[n] = path
        prefixes.add(m["prefix"])
        if len(found) > limits.MAX_STOPS:
            raise CalibrationError(f"{shown(folder)}: more than {limits.MAX_STOPS} pose files")
    if len(prefixes) > 1:
        raise CalibrationError(f"{shown(folder)}: pose files with {len(prefixes)} prefixes"
                               f" ({', '.join(repr(shown(p)) for p in sorted(prefixes))});"
                               " keep one set of pose files per folder")
    return dict(sorted(found.items()))


def recognises(folder: Path) -> bool:
    return folder.is_dir() and bool(matching(folder, (POSE,)))


def read_pose_vector(path: Path, root: Path | None = None) -> np.ndarray:
    """A vpPoseVector YAML file (``rows: 6, cols: 1, data: [[tx], ...]``) -> (4, 4), in
    millimetres (the file's metres x 1000)."""
    root = Path(path).parent if root is None else root
    doc = load_yaml(root, path)
    where = Where(path)
    checks.obj(doc, where)
    for key, want in (("rows", 6), ("cols", 1)):
        if key in doc and doc[key] != want:
            checks.whole(doc[key], where / key, want, want, "the vpPoseVector's size")
    data = checks.items(checks.require(doc, "data", where), where / "data", 6, 6,
                        "values tx ty tz tux tuy tuz (6 rows of 1)")
    values = []
    for k, row in enumerate(data):
        value = checks.items(row, where / "data" / k, 1, 1, "value (a row of 1)")[0] \
            if isinstance(row, list) else row
        values.append(yaml_number(value, where / "data" / k))
    return pose_from_thetau(values, where, MM_PER_M)


def write_pose_vector(path: Path, pose_m: np.ndarray) -> None:
    rvec = cv2.Rodrigues(np.ascontiguousarray(pose_m[:3, :3]))[0].ravel()
    values = list(pose_m[:3, 3]) + list(rvec)
    write_text_atomic(path, "rows: 6\ncols: 1\ndata:\n"
                      + "".join(f"  - [{v!r}]\n" for v in map(float, values)))


def read_camera_xml(path: Path, root: Path | None = None) -> Camera:
    """vpXmlParserCamera's file -> Camera with K and OpenCV distortion (k1 = kud)."""
    root = Path(path).parent if root is None else root
    text = read_text(root, path, limits.MAX_XML_BYTES, "camera XML file")
    where = shown(path)
    if "<!DOCTYPE" in text or "<!ENTITY" in text:
        raise CalibrationError(f"{where}: has a DTD or an entity declaration; a camera file"
                               " needs neither (they are refused): remove it")
    try:
        root_element = ET.fromstring(text)
    except (ET.ParseError, ValueError) as exc:
        raise CalibrationError(f"{where}: not XML ({exc})") from None
    camera = root_element.find("camera")
    if camera is None:
        raise CalibrationError(f"{where}: no <camera> element; not a ViSP camera file"
                               " (vpXmlParserCamera)")

    def value(element, tag, what, lo, hi, default=None):
        found = element.findtext(tag)
        if found is None:
            if default is not None:
                return default
            raise CalibrationError(f"{where}: <{tag}> missing; a ViSP camera file gives {what}")
        number = text_number(found.strip(), f"{where}: <{tag}>", what)
        return checks.real(number, f"{where}: <{tag}>", lo, hi, what=what)

    width, height = (checks.whole(value(camera, tag, "the image size in pixels", 0, 1e9),
                                  f"{where}: <{tag}>", limits.MIN_IMAGE_SIDE,
                                  limits.MAX_IMAGE_SIDE, "an image side in pixels")
                     for tag in ("image_width", "image_height"))
    models = {m.findtext("type"): m for m in camera.findall("model")}
    model = models.get("perspectiveProjWithDistortion") or \
        models.get("perspectiveProjWithoutDistortion")
    if model is None:
        raise CalibrationError(f"{where}: no perspectiveProjWithDistortion or"
                               " perspectiveProjWithoutDistortion <model>")
    px, py = (value(model, k, "a focal length in pixels", limits.MIN_FOCAL, limits.MAX_PIXEL)
              for k in ("px", "py"))
    u0, v0 = (value(model, k, "a principal point in pixels", -limits.MAX_PIXEL,
                    limits.MAX_PIXEL) for k in ("u0", "v0"))
    kud = value(model, "kud", "a distortion coefficient", -limits.MAX_DIST_COEFFICIENT,
                limits.MAX_DIST_COEFFICIENT, default=0.0)
    try:
        return Camera(CAMERA, (width, height), [[px, 0, u0], [0, py, v0], [0, 0, 1]],
                      [kud, 0, 0, 0, 0])
    except CalibrationError as exc:
        raise CalibrationError(f"{where}: {exc}") from None


def _image_of(folder: Path, prefix: str, n: int) -> Path | None:
    for suffix in sorted(IMAGE_SUFFIXES):
        path = folder / f"{prefix}image-{n}{suffix}"
        if os.path.lexists(path):
            return layout_file(folder, path, "image file")
    return None


def _orphans(folder: Path, prefix: str, poses: dict[int, Path]) -> None:
    """An image or a board pose of a stop that has no robot pose: the counts do not match
    (a pose file lost, or files of another run); CalibrationError naming the first."""
    for rx, what in ((IMAGE, "image"), (BOARD_POSE, "board pose")):
        for path in sorted(matching(folder, (rx,))):
            m = rx.fullmatch(path.name)
            if m["prefix"] != prefix:
                continue
            n = int(m["n"]) if len(m["n"]) <= 9 else -1
            if n not in poses:
                raise CalibrationError(
                    f"{shown(path)}: the {what} of stop {shown(m['n'])}, which has no robot"
                    f" pose ({shown(prefix)}pose_rPe_{shown(m['n'])}.yaml); {len(poses)} pose"
                    " files: give each stop its robot pose, or remove the file")


def read(folder: Path, **given) -> Problem:
    folder = Path(folder)
    config = settings(folder, given)
    poses = _pose_files(folder)
    prefix = POSE.fullmatch(next(iter(poses.values())).name)["prefix"]
    _orphans(folder, prefix, poses)
    xmls = sorted(p for p in matching(folder, (XML,)))
    camera = read_camera_xml(xmls[0], folder) if xmls else Camera(CAMERA)
    board = board_of(folder, config, "ViSP")
    stops = []
    for n, path in poses.items():
        base_T_hand = read_pose_vector(path, folder)
        seen = {}
        image = _image_of(folder, prefix, n)
        cpo = folder / f"{prefix}pose_cPo_{n}.yaml"
        if image is not None:
            seen[CAMERA] = Observation(image=image)
        elif os.path.lexists(cpo):
            seen[CAMERA] = Observation(camera_T_world=read_pose_vector(cpo, folder))
        stops.append(Stop(invert(base_T_hand), seen))
    mount, mount_from = mount_of(config)
    return Problem(board=board, cameras=[camera], stops=stops,
                   mount=mount, mount_from=mount_from, units="mm", source=shown(folder),
                   ground_truth=ground_truth.read(folder))


def write(problem: Problem, folder: str | os.PathLike) -> None:
    """pose_rPe_N.yaml (base_T_hand, m), image-N.* (copied), camera.xml, rwhe.json; one
    camera (the first), stops numbered from 1 as ViSP does."""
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
        K = cam.K.astype(float).tolist()  # Python floats: repr of np.float64 is not a number
        kud = float(cam.dist[0]) if cam.dist is not None else 0.0
        write_text_atomic(folder / "camera.xml", (
            '<?xml version="1.0"?>\n<root>\n  <camera>\n    <name>Camera</name>\n'
            f"    <image_width>{cam.image_size[0]}</image_width>\n"
            f"    <image_height>{cam.image_size[1]}</image_height>\n    <model>\n"
            "      <type>perspectiveProjWithDistortion</type>\n"
            f"      <px>{K[0][0]!r}</px>\n      <py>{K[1][1]!r}</py>\n"
            f"      <u0>{K[0][2]!r}</u0>\n      <v0>{K[1][2]!r}</v0>\n"
            f"      <kud>{kud!r}</kud>\n      <kdu>{-kud!r}</kdu>\n"
            "    </model>\n  </camera>\n</root>\n"))
    write_settings(folder, problem)
    ground_truth.write(problem.ground_truth, folder)

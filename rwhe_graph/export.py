"""A result as ROS and other tools read it: static tf, a launch file, URDF, easy_handeye.

Every transform is written as tf means it: ``parent_T_child``, the pose of the child frame
in the parent frame (p_parent = parent_T_child @ p_child), in metres, its rotation as a
unit quaternion (x, y, z, w; w >= 0) or URDF's roll-pitch-yaw.  Which transforms, by mount:

=============  ===========================================  ============================
mount          the cameras (one per camera)                 the board
=============  ===========================================  ============================
eye-in-hand    hand -> camera_d: hand_T_camera = Z_d^-1     base -> board: base_T_world
               (the inverse of result's camera_T_hand)      = X^-1 (world is the board)
eye-to-hand    base -> camera_d: base_T_camera = Z_d^-1     hand -> board: hand_T_board
=============  ===========================================  ============================
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import gtsam
import numpy as np
import yaml

from .errors import CalibrationError
from .io.readers.common import MM_PER
from .io.writers import json_text
from .model.frames import frames_of, reframe
from .model.geometry import rotation_to_quaternion
from .result_file import SavedResult

#: Metres per dataset unit.
METRES_PER = {unit: mm / 1000.0 for unit, mm in MM_PER.items()}
#: The formats, and what each is.
FORMATS = {
    "ros2-static-tf": "one `ros2 run tf2_ros static_transform_publisher` line per transform"
                      " (a .sh file runs them all)",
    "launch": "a ROS 2 Python launch file, a static_transform_publisher Node per transform",
    "urdf": "a fixed <joint> per transform (with its child <link>) to merge into the robot's"
            " URDF",
    "easy-handeye": "easy_handeye's calibration YAML (one camera)",
    "json": "every transform: matrix, translation, quaternion, rpy, sigmas; the intrinsics",
    "yaml": "the same as json, in YAML",
}
#: Output file endings and the format each means when --format is not given.
SUFFIXES = {"launch.py": "launch", ".urdf": "urdf", ".yaml": "yaml", ".yml": "yaml",
            ".json": "json", ".sh": "ros2-static-tf", ".txt": "ros2-static-tf"}
_ENDINGS = ".launch.py (or _launch.py), .urdf, .yaml/.yml, .json, .sh, .txt"
#: tf frame ids written here: no spaces, quotes or a leading slash (tf2 refuses that).
_FRAME_ID = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.\-/]*")


@dataclass(frozen=True)
class FrameNames:
    """The tf names of the frames; ``camera`` is a template: ``{camera}`` stands for the
    camera's name in result.json (camera0, ...) and ``{index}`` for its index (0, 1, ...)."""

    base: str = "base_link"
    hand: str = "tool0"
    camera: str = "{camera}_optical_frame"
    board: str = "board"

    def of(self, kind: str, camera: str | None = None, index: int | None = None) -> str:
        """The name of frame ``kind`` ("base", "hand", "camera", "board" or "world")."""
        if kind == "camera":
            try:
                return self.camera.format(camera=camera, index=index)
            except (KeyError, IndexError, ValueError):
                raise CalibrationError(f"camera frame {self.camera!r}: only {{camera}} and"
                                       " {index} may be written in braces") from None
        # The paper's eye-in-hand "world" is the board's own frame.
        return {"base": self.base, "hand": self.hand, "board": self.board,
                "world": self.board}[kind]


@dataclass(frozen=True)
class StaticTransform:
    """One fixed transform between two named frames.

    Attributes
    ----------
    parent, child : tf frame names
    parent_T_child : (4, 4) the child's pose in the parent, metres
    role : "camera" (a camera on its mount) or "board"
    camera : the camera's name for role "camera", else None
    origin : which frame of the result it is ("inverse of camera_T_hand[camera0]", ...)
    sigma : (6,) 1-sigma per axis of the right perturbation of ``parent_T_child``:
        rotation rad about the child's x, y, z, then translation m along them; None
        without a covariance
    """

    parent: str
    child: str
    parent_T_child: np.ndarray = field(repr=False)
    role: str
    camera: str | None
    origin: str
    sigma: np.ndarray | None = field(default=None, repr=False)

    @property
    def translation(self) -> np.ndarray:
        """(3,) the child's origin in the parent frame, metres."""
        return self.parent_T_child[:3, 3].copy()

    @property
    def quaternion_xyzw(self) -> np.ndarray:
        """(4,) the rotation as a unit quaternion (x, y, z, w), w >= 0 (tf's order)."""
        w, x, y, z = rotation_to_quaternion(self.parent_T_child[:3, :3])
        q = np.array([x, y, z, w])
        return q / np.linalg.norm(q)

    @property
    def rpy(self) -> np.ndarray:
        """(3,) URDF's roll, pitch, yaw (rad): R = Rz(yaw) Ry(pitch) Rx(roll)."""
        return np.asarray(gtsam.Rot3(self.parent_T_child[:3, :3]).rpy())

    @property
    def name(self) -> str:
        """A ROS name for it (node, joint): ``<parent>_to_<child>``."""
        return re.sub(r"\W", "_", f"{self.parent}_to_{self.child}")


def static_transforms(saved: SavedResult, names: FrameNames = FrameNames(),
                      cameras=None) -> list[StaticTransform]:
    """The transforms of the module docstring's table, cameras first (in result.json's
    order, or only ``cameras``, given by name), then the board; metres.

    Raises
    ------
    CalibrationError : unknown units or camera, a frame name tf cannot take, two
        transforms with one child
    """
    if saved.units not in METRES_PER:
        raise CalibrationError(f"{saved.source or 'result'}: units {saved.units!r} are not"
                               f" one of {', '.join(METRES_PER)}; cannot convert to metres")
    scale = METRES_PER[saved.units]
    wanted = list(saved.cameras) if not cameras else list(cameras)
    unknown = [c for c in wanted if c not in saved.cameras]
    if unknown:
        raise CalibrationError(f"--camera {', '.join(unknown)}: the result's cameras are"
                               f" {', '.join(saved.cameras)}")
    mount = saved.mount
    out = []
    for d, camera in enumerate(saved.cameras):
        if camera in wanted:
            link = (mount.camera_on, "camera")
            out.append(_transform(saved, "Z", d, link, names.of(mount.camera_on),
                                  names.of("camera", camera, d), "camera", camera, scale))
    link = (mount.board_on, mount.board)
    out.append(_transform(saved, "X", None, link, names.of(mount.board_on),
                          names.of(mount.board), "board", None, scale))
    _check_names(out)
    return out


def _transform(saved: SavedResult, symbol: str, d: int | None, link, parent: str, child: str,
               role: str, camera: str | None, scale: float) -> StaticTransform:
    """The paper's X or Z_d as ``parent_T_child`` in metres, with its sigmas."""
    mount = saved.mount
    pose, frames = (saved.X, mount.X) if symbol == "X" else (saved.Z[d], mount.Z)
    named = mount.x_name if symbol == "X" else mount.z_name
    result_name = named if symbol == "X" else f"{named}[{camera}]"
    parent_T_child = reframe(pose, frames, link)
    inverted = tuple(link) != tuple(frames)
    origin = result_name if tuple(link) == frames_of(named) else f"inverse of {result_name}"
    metres = parent_T_child.copy()
    metres[:3, 3] *= scale
    sigma = None
    block = saved.covariance.blocks.get(symbol if d is None else f"Z{d}") \
        if saved.covariance is not None else None
    if block is not None:
        if inverted:
            # (U Exp(xi))^-1 = U^-1 Exp(-Ad_U xi): the inverse's right tangent is Ad_U xi.
            adjoint = gtsam.Pose3(pose).AdjointMap()
            block = adjoint @ block @ adjoint.T
        sigma = np.sqrt(np.maximum(np.diag(block), 0.0)) * np.r_[np.ones(3), np.full(3, scale)]
    return StaticTransform(parent, child, metres, role, camera, origin, sigma)


def _check_names(transforms: list[StaticTransform]) -> None:
    children: dict[str, StaticTransform] = {}
    for t in transforms:
        for frame in (t.parent, t.child):
            if not _FRAME_ID.fullmatch(frame):
                raise CalibrationError(f"frame name {frame!r}: tf frame ids here are letters,"
                                       " digits and _ . - / (no spaces, no leading /)")
        if t.parent == t.child:
            raise CalibrationError(f"{t.origin}: parent and child are both {t.parent!r};"
                                   " give them different names")
        if t.child in children:
            raise CalibrationError(f"frame {t.child!r} would be the child of two transforms"
                                   f" ({children[t.child].origin} and {t.origin}); with"
                                   " several cameras put {camera} or {index} in the camera"
                                   " frame's name")
        children[t.child] = t


# -- formats ---------------------------------------------------------------------------

def format_for(path=None, given: str | None = None) -> str:
    """The format: ``given``, else the one ``path``'s ending names (:data:`SUFFIXES`)."""
    if given is not None:
        if given not in FORMATS:
            raise CalibrationError(f"--format {given}: use one of {', '.join(FORMATS)}")
        return given
    if path is None:
        raise CalibrationError(f"give --format (one of {', '.join(FORMATS)}), or -o FILE"
                               " whose ending names one")
    name = str(path).lower()
    for ending, fmt in SUFFIXES.items():
        if name.endswith(ending):
            return fmt
    suffix = Path(name).suffix
    ending = f"its suffix {suffix!r}" if suffix else "a name without a suffix"
    raise CalibrationError(f"-o {path}: cannot tell the format from {ending}; give --format"
                           f" ({', '.join(FORMATS)}) or end the file in {_ENDINGS}")


def render(fmt: str, saved: SavedResult, transforms: list[StaticTransform],
           script: bool = False) -> str:
    """The text of format ``fmt`` (:data:`FORMATS`); ``script``: ros2-static-tf as a shell
    script that runs every publisher."""
    if fmt == "ros2-static-tf":
        return ros2_static_tf(saved, transforms, script)
    if fmt == "launch":
        return launch_file(saved, transforms)
    if fmt == "urdf":
        return urdf(saved, transforms)
    if fmt == "easy-handeye":
        return easy_handeye(saved, transforms)
    if fmt == "json":
        return json_text(document(saved, transforms))
    if fmt == "yaml":
        return _header(saved, "# ") + yaml.safe_dump(document(saved, transforms),
                                                     sort_keys=False)
    raise CalibrationError(f"--format {fmt}: use one of {', '.join(FORMATS)}")


def _number(value: float) -> str:
    """The shortest text that reads back as the same double."""
    return repr(float(value))


def _header(saved: SavedResult, comment: str) -> str:
    source = f" from {saved.source!r}" if saved.source else ""
    return (f"{comment}rwhe export: {saved.method} ({saved.mount.name}){source}; metres;\n"
            f"{comment}each transform is parent_T_child, the child's pose in the parent.\n")


def static_tf_arguments(t: StaticTransform) -> list[str]:
    """static_transform_publisher's arguments (ROS 2 Humble and later's flags)."""
    x, y, z = t.translation
    qx, qy, qz, qw = t.quaternion_xyzw
    return ["--x", _number(x), "--y", _number(y), "--z", _number(z), "--qx", _number(qx),
            "--qy", _number(qy), "--qz", _number(qz), "--qw", _number(qw),
            "--frame-id", t.parent, "--child-frame-id", t.child]


def ros2_static_tf(saved: SavedResult, transforms, script: bool = False) -> str:
    """One ``ros2 run tf2_ros static_transform_publisher`` line per transform."""
    lines = (["#!/bin/sh"] if script else []) + _header(saved, "# ").splitlines()
    for t in transforms:
        lines.append(f"# {t.parent} -> {t.child} ({t.origin})")
        lines.append("ros2 run tf2_ros static_transform_publisher "
                     + " ".join(static_tf_arguments(t)) + (" &" if script else ""))
    if script:
        lines.append("wait")
    return "\n".join(lines) + "\n"


def launch_file(saved: SavedResult, transforms) -> str:
    """A ROS 2 Python launch file with a static_transform_publisher Node per transform."""
    nodes = []
    for t in transforms:
        arguments = static_tf_arguments(t)
        pairs = "".join(f"                {arguments[k]!r}, {arguments[k + 1]!r},\n"
                        for k in range(0, len(arguments), 2))
        nodes.append(f"        # {t.parent} -> {t.child} ({t.origin})\n"
                     "        Node(package='tf2_ros', executable='static_transform_publisher',\n"
                     f"             name={('rwhe_' + t.name)!r},\n"
                     f"             arguments=[\n{pairs}             ]),\n")
    return ('"""ROS 2 launch file: the static transforms of a hand-eye calibration."""\n\n'
            + _header(saved, "# ") + "\n"
            "from launch import LaunchDescription\n"
            "from launch_ros.actions import Node\n\n\n"
            "def generate_launch_description():\n"
            "    return LaunchDescription([\n" + "".join(nodes) + "    ])\n")


def urdf(saved: SavedResult, transforms) -> str:
    """A ``<robot>`` holding a fixed ``<joint>`` per transform and the child ``<link>``s: merge
    them into the robot's URDF (the parent links are the robot's own)."""
    robot = ET.Element("robot", name="rwhe_calibration")
    robot.append(ET.Comment(" " + " ".join(_header(saved, "").split()).replace("--", "- -")
                            + " Merge these links and joints into the robot's URDF: the"
                            " parent links are the robot's own. "))
    for t in transforms:
        ET.SubElement(robot, "link", name=t.child)
        joint = ET.SubElement(robot, "joint", name=t.name, type="fixed")
        joint.append(ET.Comment(f" {t.origin} "))
        ET.SubElement(joint, "parent", link=t.parent)
        ET.SubElement(joint, "child", link=t.child)
        ET.SubElement(joint, "origin", xyz=" ".join(map(_number, t.translation)),
                      rpy=" ".join(map(_number, t.rpy)))
    ET.indent(robot)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"


def easy_handeye(saved: SavedResult, transforms, namespace: str = "/rwhe_calibration/") -> str:
    """easy_handeye's calibration YAML: ``parameters`` and ``transformation`` (effector ->
    camera eye-in-hand, base -> camera eye-on-base, metres)."""
    cameras = [t for t in transforms if t.role == "camera"]
    if len(cameras) != 1:
        raise CalibrationError(f"easy_handeye holds one camera's calibration; this export has"
                               f" {len(cameras)} ({', '.join(saved.cameras)}): give --camera"
                               " NAME")
    camera, board = cameras[0], next(t for t in transforms if t.role == "board")
    on_hand = saved.mount.camera_on == "hand"
    robot_base = board.parent if on_hand else camera.parent
    effector = camera.parent if on_hand else board.parent
    x, y, z = camera.translation
    qx, qy, qz, qw = camera.quaternion_xyzw
    doc = {"parameters": {"eye_on_hand": on_hand, "freehand_robot_movement": False,
                          "move_group": "manipulator", "move_group_namespace": "/",
                          "namespace": namespace, "robot_base_frame": robot_base,
                          "robot_effector_frame": effector,
                          "tracking_base_frame": camera.child,
                          "tracking_marker_frame": board.child},
           "transformation": {"x": float(x), "y": float(y), "z": float(z), "qx": float(qx),
                              "qy": float(qy), "qz": float(qz), "qw": float(qw)}}
    return _header(saved, "# ") + yaml.safe_dump(doc, sort_keys=False)


def document(saved: SavedResult, transforms) -> dict:
    """Every transform with its matrix, translation, quaternion, rpy and sigmas, and each
    camera's intrinsics (the json and yaml formats)."""
    meaning = ("parent_T_child: the child's pose in the parent (tf's transform parent ->"
               " child), metres; quaternion_xyzw: its rotation, unit, w >= 0; rpy: URDF's roll,"
               " pitch, yaw (rad, R = Rz Ry Rx); sigma: 1-sigma per axis of its right"
               " perturbation, rotation deg about the child's x y z, translation m along them")
    items = []
    for t in transforms:
        sigma = None if t.sigma is None else {
            "rotation_deg": np.degrees(t.sigma[:3]).tolist(), "translation_m": t.sigma[3:].tolist()}
        items.append({"parent": t.parent, "child": t.child, "role": t.role, "camera": t.camera,
                      "from": t.origin, "parent_T_child": t.parent_T_child.tolist(),
                      "translation": t.translation.tolist(),
                      "quaternion_xyzw": t.quaternion_xyzw.tolist(), "rpy": t.rpy.tolist(),
                      "sigma": sigma})
    intrinsics = {name: {"K": None if K is None else K.tolist(),
                         "dist": None if dist is None else dist.tolist()}
                  for name, (K, dist) in zip(saved.cameras, saved.intrinsics)}
    return {"exported_by": "rwhe export", "source": saved.source, "method": saved.method,
            "mount": saved.mount.name, "units": "m", "dataset_units": saved.units,
            "meaning": meaning, "transforms": items, "intrinsics_px": intrinsics,
            "warnings": list(saved.warnings)}


__all__ = ["FORMATS", "METRES_PER", "SUFFIXES", "FrameNames", "StaticTransform", "document",
           "easy_handeye", "format_for", "launch_file", "render", "ros2_static_tf",
           "static_tf_arguments", "static_transforms", "urdf"]

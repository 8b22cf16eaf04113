"""ROS 1 (``.bag``) and ROS 2 (a folder with ``metadata.yaml``) bags, read with the
``rosbags`` package (``pip install 'rwhe-graph[ros]'``).

Settings (``rwhe.json`` beside the bag, or ``rwhe convert``'s flags): ``base_frame``
and ``hand_frame`` (tf frames; the chain between them may pass through other
frames), ``image_topic`` (one topic, or a list: one camera each, sensor_msgs/Image or
CompressedImage), ``tolerance`` (s, default 0.02: the largest gap between an image's
stamp and the tf samples it takes), ``stops`` ("still", default: one image per
stretch where the hand stands still, the robot's stops; "all": every image), the
board and the mount.

Poses: tf's transform of ``hand_frame`` in ``base_frame`` is ``base_T_hand``; it is
inverted here, once, into ``hand_T_base``.  Units: tf's metres become millimetres.
Images are decoded into a temporary folder that is removed when Python exits
(``rwhe convert`` copies them into the native layout).
"""

from __future__ import annotations

import atexit
import shutil
import tempfile
from collections import defaultdict
from pathlib import Path

import cv2
import numpy as np

from ..errors import CalibrationError
from ..geometry import invert, rotation_angle_deg
from ..problem import Camera, Observation, Problem, Stop
from .common import board_of, pose_from_quaternion, scaled, settings

NAME = "rosbag"
SETTINGS = True
MM_PER_M = 1000.0
TF_TOPICS = ("/tf", "/tf_static")
IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
#: The hand "stands still" while it moves less than this between images.
STILL_MM, STILL_DEG = 0.5, 0.05
#: A stop is a stretch of at least this many still images (fewer: the robot moved).
MIN_STILL_IMAGES = 3


def _bag_path(path: Path) -> Path | None:
    if path.is_file() and path.suffix == ".bag":
        return path
    if path.is_dir():
        if (path / "metadata.yaml").is_file():
            return path
        bags = sorted(path.glob("*.bag"))
        if len(bags) == 1:
            return bags[0]
    return None


def recognises(folder: Path) -> bool:
    return _bag_path(Path(folder)) is not None


def _stamp(header) -> float:
    return header.stamp.sec + 1e-9 * header.stamp.nanosec


class TfBuffer:
    """tf samples per edge (parent, child), looked up at a time with a tolerance."""

    def __init__(self):
        self.samples = defaultdict(list)   # (parent, child) -> [(t, parent_T_child)]
        self.static = {}                   # (parent, child) -> parent_T_child

    def add(self, transform, static: bool):
        t, r = transform.transform.translation, transform.transform.rotation
        pose = pose_from_quaternion([t.x, t.y, t.z], [r.x, r.y, r.z, r.w],
                                    f"tf {transform.header.frame_id} -> "
                                    f"{transform.child_frame_id}")
        edge = (transform.header.frame_id.lstrip("/"), transform.child_frame_id.lstrip("/"))
        if static:
            self.static[edge] = pose
        else:
            self.samples[edge].append((_stamp(transform.header), pose))

    def finish(self):
        for edge, samples in self.samples.items():
            samples.sort(key=lambda s: s[0])
            self.samples[edge] = (np.array([s[0] for s in samples]), [s[1] for s in samples])

    def _path(self, start: str, goal: str):
        """Edges from ``start`` to ``goal`` as (edge, forwards) along the tf tree."""
        links = defaultdict(list)
        for parent, child in list(self.samples) + list(self.static):
            links[parent].append((child, (parent, child), True))
            links[child].append((parent, (parent, child), False))
        seen, frontier = {start: []}, [start]
        while frontier:
            frame = frontier.pop(0)
            if frame == goal:
                return seen[frame]
            for other, edge, forwards in links[frame]:
                if other not in seen:
                    seen[other] = seen[frame] + [(edge, forwards)]
                    frontier.append(other)
        frames = sorted(links)
        raise CalibrationError(f"tf has no chain from {start!r} to {goal!r}; its frames:"
                               f" {', '.join(frames) if frames else 'none'}")

    def lookup(self, start: str, goal: str, t: float, tolerance: float):
        """start_T_goal at time t, or None when an edge has no sample within tolerance."""
        pose = np.eye(4)
        for edge, forwards in self._path(start, goal):
            if edge in self.static:
                link = self.static[edge]
            else:
                times, poses = self.samples[edge]
                k = int(np.argmin(np.abs(times - t)))
                if abs(times[k] - t) > tolerance:
                    return None
                link = poses[k]
            pose = pose @ (link if forwards else invert(link))
        return pose


def _decode(msg, msgtype: str) -> np.ndarray:
    data = np.asarray(msg.data, dtype=np.uint8)
    if msgtype.endswith("CompressedImage"):
        image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
        if image is None:
            raise CalibrationError(f"cannot decode a {msg.format!r} compressed image")
        return image
    encoding = msg.encoding.lower()
    channels = {"mono8": 1, "8uc1": 1, "bgr8": 3, "rgb8": 3, "bgra8": 4, "rgba8": 4,
                "mono16": 1, "16uc1": 1}.get(encoding)
    if channels is None:
        raise CalibrationError(f"image encoding {msg.encoding!r} is not supported (mono8,"
                               " mono16, bgr8, rgb8, bgra8, rgba8)")
    dtype = np.uint16 if "16" in encoding else np.uint8
    row = np.frombuffer(data.tobytes(), dtype=dtype).reshape(msg.height, -1)
    image = row[:, :msg.width * channels].reshape(msg.height, msg.width, channels).squeeze()
    if encoding.startswith("rgb"):
        image = cv2.cvtColor(image, cv2.COLOR_RGB2BGR if channels == 3 else cv2.COLOR_RGBA2BGRA)
    return image


def _still_groups(times, poses, mode: str):
    """Indices of the images to keep: the middle of each still stretch ("still"), or all."""
    if mode == "all":
        return list(range(len(times)))
    groups, current = [], [0]
    for k in range(1, len(times)):
        step = invert(poses[current[0]]) @ poses[k]
        if np.linalg.norm(step[:3, 3]) < STILL_MM and rotation_angle_deg(step[:3, :3]) < \
                STILL_DEG:
            current.append(k)
        else:
            groups.append(current)
            current = [k]
    groups.append(current)
    if all(len(g) == 1 for g in groups):
        return [g[0] for g in groups]  # one image a stop (triggered capture)
    return [g[len(g) // 2] for g in groups if len(g) >= MIN_STILL_IMAGES]


def read(folder: Path, **given) -> Problem:
    try:
        from rosbags.highlevel import AnyReader
    except ImportError:
        raise CalibrationError("reading ROS bags needs the rosbags package: pip install"
                               " 'rwhe-graph[ros]'") from None
    path = Path(folder)
    bag = _bag_path(path)
    config = settings(path if path.is_dir() else path.parent, given)
    missing = [k for k in ("base_frame", "hand_frame", "image_topic") if not config.get(k)]
    if missing:
        raise CalibrationError(f"{bag}: a bag needs {', '.join(missing)} (rwhe.json beside it,"
                               " or --base-frame, --hand-frame, --image-topic)")
    topics = config["image_topic"]
    topics = [topics] if isinstance(topics, str) else list(topics)
    tolerance = float(config.get("tolerance", 0.02))
    tf = TfBuffer()
    images = {topic: [] for topic in topics}   # topic -> [(t, msg, msgtype)]
    with AnyReader([bag]) as reader:
        known = {c.topic: c.msgtype for c in reader.connections}
        for topic in topics:
            if known.get(topic) not in IMAGE_TYPES:
                raise CalibrationError(f"{bag}: no image topic {topic!r}; its topics:"
                                       f" {', '.join(sorted(known))}")
        wanted = [c for c in reader.connections if c.topic in TF_TOPICS or c.topic in topics]
        for conn, _, raw in reader.messages(connections=wanted):
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic in TF_TOPICS:
                for transform in msg.transforms:
                    tf.add(transform, conn.topic == "/tf_static")
            else:
                images[conn.topic].append((_stamp(msg.header), msg, conn.msgtype))
    tf.finish()
    base, hand = config["base_frame"], config["hand_frame"]
    lead = sorted(images[topics[0]], key=lambda m: m[0])
    matched = [(t, msg, kind, tf.lookup(base, hand, t, tolerance)) for t, msg, kind in lead]
    matched = [m for m in matched if m[3] is not None]
    if len(matched) < 3:
        raise CalibrationError(f"{bag}: only {len(matched)} images of {topics[0]} have a tf"
                               f" {base} -> {hand} within {tolerance} s; raise --tolerance or"
                               " check the frames")
    keep = _still_groups([m[0] for m in matched], [m[3] for m in matched],
                         config.get("stops", "still"))
    out = Path(tempfile.mkdtemp(prefix="rwhe-bag-"))
    atexit.register(shutil.rmtree, out, ignore_errors=True)
    cameras = [Camera(f"camera{d}") for d in range(len(topics))]
    stops = []
    for n, k in enumerate(keep):
        t, msg, kind, base_T_hand = matched[k]
        seen = {}
        for d, topic in enumerate(topics):
            if d == 0:
                chosen = (msg, kind)
            else:  # the other cameras' image nearest in time, within the tolerance
                near = min(images[topic], key=lambda m: abs(m[0] - t), default=None)
                chosen = (near[1], near[2]) if near and abs(near[0] - t) <= tolerance else None
            if chosen is not None:
                file = out / f"camera{d}" / f"{n:04d}.png"
                file.parent.mkdir(exist_ok=True)
                cv2.imwrite(str(file), _decode(*chosen))
                seen[f"camera{d}"] = Observation(image=file)
        stops.append(Stop(invert(scaled(base_T_hand, MM_PER_M)), seen))
    return Problem(board=board_of(bag.parent if bag.is_file() else bag, config, "ROS bag"),
                   cameras=cameras, stops=stops, mount=config.get("mount", "eye-in-hand"),
                   units="mm", source=str(bag))

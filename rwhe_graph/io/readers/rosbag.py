"""ROS 1 (``.bag``) and ROS 2 (a folder with ``metadata.yaml``) bags, read with the
``rosbags`` package (``pip install 'rwhe-graph[ros]'``).

Settings (``rwhe.json`` in the folder given, inside a ROS 2 bag's folder or beside it;
or the flags of ``rwhe calibrate``, ``check``, ``convert``): ``base_frame``
and ``hand_frame`` (tf frames; the chain between them may pass through other
frames), ``image_topic`` (one topic, or a list: one camera each, sensor_msgs/Image or
CompressedImage), ``tolerance`` (s, default 0.02: the largest gap between an image's
stamp and the tf samples it takes), ``stops`` ("still", default: one image per
stretch where the hand stands still, the robot's stops; "all": every image), the
board and the mount, ``camera_info_topic`` / ``camera_info`` (:mod:`.camera_info`: each
camera's intrinsics as its driver publishes them, by default from the camera_info topic
beside its image topic where the bag has one).

Poses: tf's transform of ``hand_frame`` in ``base_frame`` is ``base_T_hand``; it is
inverted here, once, into ``hand_T_base``.  Units: tf's metres become millimetres.
Images are decoded into a temporary folder that is removed when Python exits
(``rwhe convert`` copies them into the native layout).

Validation: the bag's files (the ``.bag``, or ``metadata.yaml`` and the storage files
it lists) are regular files inside the dataset folder, at most MAX_BAG_BYTES
together; ``metadata.yaml`` is read like every YAML file (:func:`.common.load_yaml`)
before rosbags reads it.  The bag is read in two passes, so that memory holds the tf
samples (at most MAX_TF_SAMPLES) and one image at a time, never every image: the
first pass reads tf and the images' stamps, the second decodes only the images of
the stops.  What rosbags raises on a damaged or truncated bag becomes one
CalibrationError naming the file and the topic; every tf sample the chain uses is
checked (finite, a unit quaternion, translations at most 1e9 mm), and every image
(a known encoding, 16..65535 px a side, as many bytes as its size says; compressed
ones through :mod:`..images`).
"""

from __future__ import annotations

import array
import atexit
import contextlib
import os
import re
import shutil
import tempfile
from collections import defaultdict
from pathlib import Path, PurePath

import cv2
import numpy as np

from ...errors import CalibrationError
from ...model import checks, limits
from ...model.checks import Where, shown
from ...model.geometry import invert, rotation_angle_deg
from ...model.problem import Camera, Observation, Problem, Stop
from .. import images
from . import camera_info, joint_states
from . import robot as robot_io
from .common import (
    SETTINGS_FILE,
    board_of,
    layout_file,
    load_yaml,
    matching,
    mount_of,
    one_line,
    pose_from_quaternion,
    settings,
)

NAME = "rosbag"
SETTINGS = True
MM_PER_M = 1000.0
TF_TOPICS = ("/tf", "/tf_static")
TF_TYPES = ("tf2_msgs/msg/TFMessage", "tf/msg/tfMessage")
IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
#: The hand "stands still" while it moves less than this between images (mm, degrees).
STILL_MM, STILL_DEG = 0.5, 0.05
#: A stop is a stretch of at least this many still images (fewer: the robot moved).
MIN_STILL_IMAGES = 3
METADATA = "metadata.yaml"
BAG = re.compile(r".*\.bag")
#: What this layout reads in a dataset folder (no output may be written onto them).
FILES = (METADATA, SETTINGS_FILE)
PATTERNS = (BAG, re.compile(r".*\.db3"), re.compile(r".*\.mcap"))
#: Raw image encodings: (channels, dtype).
ENCODINGS = {"mono8": (1, np.uint8), "8uc1": (1, np.uint8), "bgr8": (3, np.uint8),
             "rgb8": (3, np.uint8), "8uc3": (3, np.uint8), "bgra8": (4, np.uint8),
             "rgba8": (4, np.uint8), "mono16": (1, np.uint16), "16uc1": (1, np.uint16)}


def _bag_path(path: Path) -> Path | None:
    if path.suffix == ".bag" and os.path.lexists(path) and not path.is_dir():
        return path
    if path.is_dir():
        if os.path.lexists(path / METADATA):
            return path
        bags = matching(path, (BAG,))
        if len(bags) == 1:
            return bags[0]
        if not bags:  # the folder that holds one ROS 2 bag (and rwhe.json beside it)
            inner = [p for p in sorted(path.iterdir())[:limits.MAX_CAMERAS * 16]
                     if p.is_dir() and not p.is_symlink() and os.path.lexists(p / METADATA)]
            if len(inner) == 1:
                return inner[0]
    return None


def recognises(folder: Path) -> bool:
    return _bag_path(Path(folder)) is not None




# -- the bag's files and rosbags' errors ---------------------------------------------

#: The storage plugins and the newest metadata version rosbags reads.
ROS2_STORAGE = ("sqlite3", "mcap")
ROS2_VERSION = 9


def _metadata(info: dict, where: Where) -> None:
    """The keys rosbags reads from a ROS 2 bag's metadata (its own message would be
    "A metadata key is missing", naming neither the file nor the key's place)."""
    checks.whole(checks.require(info, "version", where), where / "version", 1, ROS2_VERSION,
                 "a rosbag2 metadata version")
    checks.choice(checks.require(info, "storage_identifier", where),
                  where / "storage_identifier", ROS2_STORAGE)
    for key, sub in (("duration", "nanoseconds"), ("starting_time", "nanoseconds_since_epoch")):
        entry = checks.obj(checks.require(info, key, where), where / key)
        checks.whole(checks.require(entry, sub, where / key), where / key / sub, -2**63,
                     2**63 - 1, "nanoseconds")
    checks.whole(checks.require(info, "message_count", where), where / "message_count", 0,
                 2**63 - 1, "a message count")
    topics = checks.items(checks.require(info, "topics_with_message_count", where),
                          where / "topics_with_message_count", 100_000, 0, "topics")
    for k, topic in enumerate(topics):
        here = where / "topics_with_message_count" / k
        meta = checks.obj(checks.require(checks.obj(topic, here), "topic_metadata", here),
                          here / "topic_metadata")
        for key in ("name", "type", "serialization_format"):
            checks.text(checks.require(meta, key, here / "topic_metadata"),
                        here / "topic_metadata" / key, 4096)
        checks.whole(checks.require(topic, "message_count", here), here / "message_count", 0,
                     2**63 - 1, "a message count")


def _check_files(root: Path, bag: Path) -> None:
    """The files rosbags will open: regular, inside ``root``, MAX_BAG_BYTES in all."""
    if not bag.is_dir():
        layout_file(root, bag, "ROS bag", limits.MAX_BAG_BYTES)
        return
    meta = bag / METADATA
    doc = load_yaml(root, meta)
    where = Where(meta)
    info = checks.obj(checks.require(checks.obj(doc, where), "rosbag2_bagfile_information",
                                     where), where / "rosbag2_bagfile_information")
    where = where / "rosbag2_bagfile_information"
    names = checks.items(checks.require(info, "relative_file_paths", where),
                         where / "relative_file_paths", 10_000, 1, "storage files")
    total = 0
    for k, entry in enumerate(names):
        here = where / "relative_file_paths" / k
        name = checks.text(entry, here, 4096)
        if PurePath(name).name != name:  # rosbags opens bag/NAME's last part, whatever it says
            checks.fail(here, f"{shown(name)!r} is not a file name in the bag's folder (rosbags"
                        f" would read {shown(PurePath(name).name)!r} there); give the storage"
                        " file's name alone, and keep the file beside metadata.yaml")
        path = bag / name
        if not os.path.lexists(path):
            checks.fail(here, f"{shown(name)!r}: no such file in the bag's folder")
        total += layout_file(root, path, "bag storage file",
                             limits.MAX_BAG_BYTES).stat().st_size
    if total > limits.MAX_BAG_BYTES:
        raise CalibrationError(f"{shown(bag)}: {total} bytes of storage files; a bag may have"
                               f" at most {limits.MAX_BAG_BYTES} ({limits.MAX_BAG_BYTES >> 30}"
                               " GiB)")
    _metadata(info, where)


class _Place:
    """Where reading is, for the message of an error rosbags raises."""

    def __init__(self, bag: Path):
        self.bag = bag
        self.topic: str | None = None


def _stamp(header) -> float:
    stamp = float(header.stamp.sec) + 1e-9 * float(header.stamp.nanosec)
    if not np.isfinite(stamp):
        raise ValueError(f"a stamp of {stamp}")
    return stamp


@contextlib.contextmanager
def _fields(place: _Place):
    """Our reading of a message's fields: a message that lacks them, or has them of other
    types (its type's definition in the bag is damaged), is one CalibrationError."""
    try:
        yield
    except (AttributeError, TypeError, ValueError, OverflowError, IndexError) as exc:
        raise CalibrationError(one_line(
            f"{shown(place.bag)}: topic {shown(place.topic)}: a message without the fields"
            f" of its type ({type(exc).__name__}: {exc}); the bag's message definitions are"
            " damaged")[:1000]) from None


@contextlib.contextmanager
def _rosbags_errors(place: _Place, doing: str):
    """rosbags (and the decompressors, sqlite, the message parser it uses) raise many
    kinds of exceptions on a damaged bag: within this block each becomes one
    CalibrationError naming the file and the topic."""
    try:
        yield
    except CalibrationError:
        raise
    except MemoryError:
        raise CalibrationError(f"{shown(place.bag)}: out of memory while {doing}") from None
    except Exception as exc:  # library code on untrusted bytes: see the docstring
        topic = f" (topic {place.topic})" if place.topic else ""
        raise CalibrationError(one_line(
            f"{shown(place.bag)}: cannot read the bag{topic} while {doing}:"
            f" {type(exc).__name__}: {exc}; the bag is damaged, truncated or not a ROS bag"
        )[:1000]) from None


def _messages(reader, connections, place: _Place):
    """(connection, message) of ``connections``, in the bag's order, deserialized under
    :func:`_rosbags_errors`."""
    with _rosbags_errors(place, "reading its messages"):
        it = reader.messages(connections=connections)
    while True:
        place.topic = None
        with _rosbags_errors(place, "reading its messages"):
            item = next(it, None)
        if item is None:
            return
        conn, _, raw = item
        place.topic = conn.topic
        with _rosbags_errors(place, "decoding a message"):
            msg = reader.deserialize(raw, conn.msgtype)
        yield conn, msg


@contextlib.contextmanager
def _open(bag: Path, place: _Place):
    from rosbags.highlevel import AnyReader

    with _rosbags_errors(place, "opening it"):
        reader = AnyReader([bag])
        reader.__enter__()
    try:
        yield reader
    finally:
        with _rosbags_errors(place, "closing it"):
            reader.__exit__(None, None, None)


# -- tf ------------------------------------------------------------------------------

class TfBuffer:
    """tf samples per edge (parent, child), looked up at a time with a tolerance.

    Samples are kept as 8 doubles (t, x, y, z, qx, qy, qz, qw; metres) and checked only
    when a lookup uses them: a bad sample on an edge the chain does not take is harmless.
    """

    def __init__(self, where: str = "tf"):
        self.where = where
        self.raw: dict[tuple[str, str], array.array] = defaultdict(lambda: array.array("d"))
        self.static_raw: dict[tuple[str, str], tuple] = {}
        self.count = 0
        self.samples: dict[tuple[str, str], tuple[np.ndarray, np.ndarray]] = {}
        self.static: dict[tuple[str, str], np.ndarray] = {}
        self._poses: dict = {}

    def add(self, transform, static: bool):
        t, r = transform.transform.translation, transform.transform.rotation
        values = tuple(float(v) for v in (t.x, t.y, t.z, r.x, r.y, r.z, r.w))
        edge = (str(transform.header.frame_id).lstrip("/"),
                str(transform.child_frame_id).lstrip("/"))
        if static:
            self.static_raw[edge] = values
            return
        self.count += 1
        if self.count > limits.MAX_TF_SAMPLES:
            raise CalibrationError(f"{self.where}: more than {limits.MAX_TF_SAMPLES} tf"
                                   " samples; cut the bag to the calibration")
        self.raw[edge].extend((_stamp(transform.header), *values))

    def finish(self):
        for edge, flat in self.raw.items():
            rows = np.frombuffer(flat, dtype=float).reshape(-1, 8)
            rows = rows[np.argsort(rows[:, 0], kind="stable")]
            self.samples[edge] = (rows[:, 0].copy(), rows[:, 1:].copy())
        self.raw.clear()
        for edge, values in self.static_raw.items():
            self.static[edge] = self._pose(edge, np.asarray(values, float), "static")

    def _pose(self, edge, values: np.ndarray, when) -> np.ndarray:
        at = when if isinstance(when, str) else f"t={when:.6f} s"
        return pose_from_quaternion(values[:3], values[3:],
                                    f"{self.where}: tf {shown(edge[0])} -> {shown(edge[1])}"
                                    f" ({at})", MM_PER_M)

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
        shown_frames = ", ".join(shown(f) for f in frames[:40]) if frames else "none"
        raise CalibrationError(f"{self.where}: tf has no chain from {start!r} to {goal!r};"
                               f" its frames: {shown_frames}")

    def lookup(self, start: str, goal: str, t: float, tolerance: float):
        """start_T_goal (mm) at time t, or None when an edge has no sample within
        tolerance."""
        pose = np.eye(4)
        for edge, forwards in self._path(start, goal):
            if edge in self.static:
                link = self.static[edge]
            else:
                times, values = self.samples[edge]
                k = int(np.searchsorted(times, t))
                k = min((j for j in (k - 1, k) if 0 <= j < len(times)),
                        key=lambda j: abs(times[j] - t))
                if abs(times[k] - t) > tolerance:
                    return None
                if (edge, k) not in self._poses:
                    self._poses[edge, k] = self._pose(edge, values[k], float(times[k]))
                link = self._poses[edge, k]
            pose = pose @ (link if forwards else invert(link))
        return pose


# -- images --------------------------------------------------------------------------

def _raw_image(msg, where: str) -> np.ndarray:
    """A sensor_msgs/Image as an OpenCV image (BGR or grey), its size and data checked."""
    encoding = str(msg.encoding).lower()
    if encoding not in ENCODINGS:
        raise CalibrationError(f"{where}: image encoding {shown(msg.encoding)!r} is not"
                               f" supported ({', '.join(ENCODINGS)})")
    channels, dtype = ENCODINGS[encoding]
    width, height, step = int(msg.width), int(msg.height), int(msg.step)
    images.check_size((width, height), where)
    row = width * channels * np.dtype(dtype).itemsize
    if step < row:
        raise CalibrationError(f"{where}: step {step} is shorter than a row of a {width}x"
                               f"{height} {encoding} image ({row} bytes)")
    data = np.asarray(msg.data, dtype=np.uint8).ravel()
    if data.size < step * height:
        raise CalibrationError(f"{where}: {data.size} bytes of data; a {width}x{height}"
                               f" {encoding} image with step {step} needs {step * height}")
    rows = np.ascontiguousarray(data[:step * height].reshape(height, step)[:, :row])
    pixels = rows.view(np.dtype(dtype).newbyteorder(">" if msg.is_bigendian else "<")) \
        if dtype is np.uint16 else rows
    image = pixels.astype(dtype).reshape(height, width, channels)
    image = image[:, :, 0] if channels == 1 else image
    if encoding.startswith("rgb"):
        image = cv2.cvtColor(image, cv2.COLOR_RGB2BGR if channels == 3 else cv2.COLOR_RGBA2BGRA)
    return image


def _image_file(msg, msgtype: str, where: str, base: Path) -> Path:
    """The image of a message written under ``base`` (``.png``, or the compressed file's
    own bytes and suffix once :mod:`..images` has checked they decode)."""
    if msgtype.endswith("CompressedImage"):
        data = np.asarray(msg.data, dtype=np.uint8).tobytes()
        image = images.decode_gray(data, where)
        suffix = {"PNG": ".png", "JPEG": ".jpg"}.get(images.header_size(data, where)[0])
        if suffix is None:  # another format: written as the PNG of what it decodes to
            data, suffix = None, ".png"
    else:
        data, suffix, image = None, ".png", _raw_image(msg, where)
    if data is None:
        try:
            ok, buffer = cv2.imencode(".png", image)
        except cv2.error as exc:
            ok, buffer = False, str(exc)
        if not ok:
            raise CalibrationError(f"{where}: cannot write the image as PNG ({buffer})")
        data = buffer.tobytes()
    path = base.with_suffix(suffix)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    return path


def _still_groups(times, poses, mode: str):
    """Indices of the images to keep: the middle of each still stretch ("still"), or all.
    ``poses`` in millimetres."""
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


# -- reading -------------------------------------------------------------------------

def _scan(reader, bag: Path, topics: list[str], infos: list[str | None], place: _Place,
          infos_named: bool, joints: joint_states.JointSamples | None):
    """Pass 1: the tf samples, every image's stamp per topic (in the bag's order), the
    first CameraInfo of each of ``infos`` (one a camera, None: none read) and, into
    ``joints``, the joint states."""
    known = {}
    for c in reader.connections:
        if not isinstance(c.topic, str) or not isinstance(c.msgtype, str):
            raise CalibrationError(f"{shown(bag)}: a connection without a topic name or a type"
                                   f" ({c.topic!r}, {c.msgtype!r}); the bag's index is damaged")
        known[c.topic] = c.msgtype
    for topic in topics:
        if known.get(topic) not in IMAGE_TYPES:
            found = ", ".join(shown(t) for t in sorted(known)[:40]) or "none"
            what = f"of type {known[topic]}, not an image" if topic in known else "not found"
            raise CalibrationError(f"{shown(bag)}: image topic {shown(topic)!r} {what}; its"
                                   f" topics: {found}")
    camera_info.check_topics(known, infos, infos_named, shown(bag))
    info_topics = {t for t in infos if t is not None and known.get(t) in camera_info.TYPES}
    if joints is not None and known.get(joints.topic) not in joint_states.TYPES:
        what = f"is of type {known[joints.topic]}" if joints.topic in known else "is not found"
        raise CalibrationError(f"{shown(bag)}: the robot model's joint readings: topic"
                               f" {shown(joints.topic)} {what}, not sensor_msgs/JointState;"
                               " name it with joint_topic in rwhe.json (or give no robot"
                               " model)")
    joint_topic = joints.topic if joints is not None else None
    tf = TfBuffer(shown(bag))
    stamps: dict[str, list[float]] = {topic: [] for topic in topics}
    found: dict[str, camera_info.Intrinsics | None] = {}
    wanted = [c for c in reader.connections
              if (c.topic in TF_TOPICS and c.msgtype in TF_TYPES) or c.topic in topics
              or c.topic in info_topics or c.topic == joint_topic]
    for conn, msg in _messages(reader, wanted, place):
        with _fields(place):
            if conn.topic == joint_topic:
                joints.add(_stamp(msg.header), msg.name, msg.position)
            elif conn.topic in info_topics:
                if conn.topic not in found:
                    found[conn.topic] = camera_info.read(
                        msg, conn.topic, f"{shown(bag)}: topic {shown(conn.topic)}")
            elif conn.topic in topics:
                stamps[conn.topic].append(_stamp(msg.header))
                if len(stamps[conn.topic]) > limits.MAX_IMAGES:
                    raise CalibrationError(f"{shown(bag)}: more than {limits.MAX_IMAGES} images"
                                           f" on {shown(conn.topic)}; cut the bag to the"
                                           " calibration")
            else:
                for transform in msg.transforms:
                    tf.add(transform, conn.topic == "/tf_static")
    tf.finish()
    if joints is not None:
        joints.finish()
    return tf, {topic: np.asarray(s, float) for topic, s in stamps.items()}, found


def _decode_chosen(reader, topics, chosen: dict, out: Path, place: _Place) -> dict:
    """Pass 2: {(stop, camera index): image file} for ``chosen`` {(topic, message
    index): [(stop, camera index)]}."""
    files = {}
    counts = dict.fromkeys(topics, -1)
    wanted = [c for c in reader.connections if c.topic in topics]
    for conn, msg in _messages(reader, wanted, place):
        counts[conn.topic] += 1
        for n, d in chosen.get((conn.topic, counts[conn.topic]), ()):
            where = f"{shown(place.bag)}: topic {shown(conn.topic)}: message" \
                    f" {counts[conn.topic]}"
            with _fields(place):
                files[n, d] = _image_file(msg, conn.msgtype, where,
                                          out / f"camera{d}" / f"{n:04d}")
    return files


def read(folder: Path, **given) -> Problem:
    try:
        import rosbags.highlevel  # noqa: F401
    except ImportError:
        raise CalibrationError("reading ROS bags needs the rosbags package: pip install"
                               " 'rwhe-graph[ros]'") from None
    path = Path(folder)
    bag = _bag_path(path)
    root = path if path.is_dir() else path.parent
    config_folder = _settings_folder(root, bag)
    config = settings(config_folder, given, robot=True)
    missing = [k for k in ("base_frame", "hand_frame", "image_topic") if not config.get(k)]
    if missing:
        raise CalibrationError(f"{shown(bag)}: a bag needs {', '.join(missing)} (rwhe.json"
                               " in or beside the bag, or --base-frame, --hand-frame,"
                               " --image-topic)")
    _check_files(root, bag)
    topics = config["image_topic"]
    tolerance = config.get("tolerance", 0.02)
    base, hand = config["base_frame"], config["hand_frame"]
    board = board_of(bag.parent if not bag.is_dir() else bag, config, "ROS bag")
    place = _Place(bag)
    infos = camera_info.topics(topics, config.get("camera_info_topic",
                                                  config.get("camera_info", True)))
    robot = joints = None
    if "robot" in config:
        robot = robot_io.read_robot(config["robot"], config_folder, "mm", config.where("robot"),
                                    shown(bag))
        joints = joint_states.JointSamples(shown(bag), config.get(
            "joint_topic", joint_states.DEFAULT_TOPIC), config.get("joint_names",
                                                                   robot.joint_names))
        if len(joints.wanted) != robot.n_joints:
            checks.fail(config.where("joint_names"), f"{len(joints.wanted)} joint names for"
                        f" a robot model of {robot.n_joints} joints")
    with _open(bag, place) as reader:
        tf, stamps, intrinsics = _scan(reader, bag, topics, infos, place,
                                       "camera_info_topic" in config, joints)
    order = np.argsort(stamps[topics[0]], kind="stable")
    matched = []  # (stamp, message index on the lead topic, base_T_hand in mm)
    for k in order:
        t = float(stamps[topics[0]][k])
        pose = tf.lookup(base, hand, t, tolerance)
        if pose is not None:
            matched.append((t, int(k), pose))
    if len(matched) < 3:
        raise CalibrationError(f"{shown(bag)}: only {len(matched)} images of"
                               f" {shown(topics[0])} have a tf {base} -> {hand} within"
                               f" {tolerance} s; raise --tolerance or check the frames")
    keep = _still_groups([m[0] for m in matched], [m[2] for m in matched],
                         config.get("stops", "still"))
    chosen = defaultdict(list)
    for n, k in enumerate(keep):
        t, index, _ = matched[k]
        chosen[topics[0], index].append((n, 0))
        for d, topic in enumerate(topics[1:], 1):  # the nearest image within the tolerance
            times = stamps[topic]
            if times.size:
                j = int(np.argmin(np.abs(times - t)))
                if abs(times[j] - t) <= tolerance:
                    chosen[topic, j].append((n, d))
    out = Path(tempfile.mkdtemp(prefix="rwhe-bag-"))
    atexit.register(shutil.rmtree, out, ignore_errors=True)
    try:
        with _open(bag, place) as reader:
            files = _decode_chosen(reader, topics, chosen, out, place)
    except BaseException:
        shutil.rmtree(out, ignore_errors=True)
        raise
    cameras, used = [], []
    for d, topic in enumerate(topics):
        got = intrinsics.get(infos[d])
        cameras.append(Camera(f"camera{d}") if got is None else
                       Camera(f"camera{d}", got.image_size, got.K, got.dist))
        used.append(f"{topic}" + (f" (intrinsics from {got.topic})" if got else ""))
    readings = [None] * len(keep) if joints is None else \
        joints.at_stops([matched[k][0] for k in keep], tolerance)
    poses = robot_io.stop_poses([invert(matched[k][2]) for k in keep], readings, robot,
                                lambda n: f"{shown(bag)}: stop {n}", f"tf {base} -> {hand}")
    stops = []
    for n in range(len(keep)):
        seen = {f"camera{d}": Observation(image=files[n, d]) for d in range(len(topics))
                if (n, d) in files}
        stops.append(Stop(poses[n], seen, readings[n]))
    mount, mount_from = mount_of(config)
    reading = (f"tf {base} -> {hand}, images {', '.join(used)}"
               + (f", joints from {joints.topic}" if joints is not None else "")
               + f": {len(stops)} stops of"
               f" {len(stamps[topics[0]])} images"
               + (" (where the hand stood still)" if config.get("stops", "still") == "still"
                  else ""))
    return Problem(board=board, cameras=cameras, stops=stops, mount=mount,
                   mount_from=mount_from, units="mm", source=shown(bag), reading=reading,
                   robot=robot)


def _settings_folder(root: Path, bag: Path) -> Path:
    """Where rwhe.json is: in the folder given, else inside the ROS 2 bag folder, else
    beside it."""
    for folder in dict.fromkeys([root, bag if bag.is_dir() else root,
                                 bag.parent if bag.is_dir() else root]):
        if os.path.lexists(folder / SETTINGS_FILE):
            return folder
    return root

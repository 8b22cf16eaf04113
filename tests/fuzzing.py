"""Seeded mutations of datasets, and the contract every run must keep (issue 11).

Used by tests/app/test_fuzz.py (a few hundred mutations) and benchmarks/fuzz.py (thousands).
A mutation changes one dataset file: its bytes, one of its tokens, one JSON value, or
the file itself (gone, a folder, a FIFO, a symlink out of the dataset, a name that is
not UTF-8, an image of another size...).  The contract: loading raises nothing but
CalibrationError; the CLI exits 0, or 2 with exactly one ``rwhe: error:`` line that is
not an "internal error", within a timeout, and writes its output only on success.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import random
import re
import shutil
import signal
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import hostile
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "datasets" / "sample"

NASTY_TOKENS = ["nan", "NaN", "-nan", "inf", "-inf", "Infinity", "1e308", "-1e308", "1e-308",
                "1e400", "-1", "0", "-0", "1", "2", "3.5", "100000", "1e12", "1e200", "abc", "",
                "null", "true", "[]", "{}", '""', "9" * 400, "0x10", "1_000", "\u0661\u0662",
                "\x00", "\ufeff1", "1e5", "-2147483649", "18446744073709551616"]
NASTY_VALUES = [None, True, False, "abc", "", 0, -1, 1, 2, 1.5, 1e308, -1e308, 1e-308, 1e12,
                1e200, float("nan"), float("inf"), [], {}, [1], [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
                [[0.0] * 4] * 4, {"a": 1}, "../outside.png", "/etc/hostname", "\udcff",
                10 ** 30, [None] * 4, list(range(50))]


# -- seed datasets -------------------------------------------------------------------

def paper_subset(folder: Path, n_stops: int = 4, cameras=("camera0",)) -> Path:
    """A paper-layout copy of the sample's first stops and cameras, with its truth."""
    folder = Path(folder)
    lines = (SAMPLE / "robot_cali.txt").read_text().split("\n")
    for cam in cameras:
        (folder / "images" / cam).mkdir(parents=True)
        for i in range(n_stops):
            shutil.copy(SAMPLE / "images" / cam / f"{i:03d}.png", folder / "images" / cam)
    (folder / "robot_cali.txt").write_text("\n".join([str(n_stops)] + lines[1:1 + 4 * n_stops])
                                           + "\n")
    shutil.copy(SAMPLE / "calibration_object.txt", folder)
    gt = json.loads((SAMPLE / "ground_truth.json").read_text())
    index = [int(c[len("camera"):]) for c in cameras]
    gt["camera_T_hand"] = [gt["camera_T_hand"][d] for d in index]
    gt["intrinsics"] = [gt["intrinsics"][d] for d in index]
    gt["hand_T_base"] = gt["hand_T_base"][:n_stops]
    (folder / "ground_truth.json").write_text(json.dumps(gt))
    return folder


def pose_only(folder: Path, n_stops: int = 6, seed: int = 1) -> Path:
    """A native pose-only set (rwhe simulate shah) with its ground truth."""
    from rwhe_graph.io.readers import native
    from rwhe_graph.sim.simulate import shah_protocol

    native.write(shah_protocol(n_stops=n_stops, eta=0.01, translation_scale=1000, seed=seed),
                 folder)
    return Path(folder)


def native_images(folder: Path, paper: Path) -> Path:
    """A native set of the paper subset's images with K, dist, and the corners and poses
    of detection at every other stop (image paths relative to the folder)."""
    from rwhe_graph.io.readers import load_dataset, native
    from rwhe_graph.model.problem import Observation, Stop
    from rwhe_graph.vision.detect import detect

    folder = Path(folder)
    shutil.copytree(paper / "images", folder / "images")
    detected, _ = detect(load_dataset(paper))
    stops = []
    for i, s in enumerate(detected.stops):
        obs = {}
        for cam, o in s.observations.items():
            image = folder / o.image.relative_to(paper)
            obs[cam] = Observation(image=image) if i % 2 else Observation(
                image=image, corners=o.corners, point_ids=o.point_ids,
                camera_T_world=o.camera_T_world)
        stops.append(Stop(s.hand_T_base, obs))
    native.write(detected.replace(stops=stops), folder)
    return folder


def seeds(base: Path, with_native_images: bool = False) -> dict[str, Path]:
    """The seed datasets under ``base``: {name: folder}."""
    base = Path(base)
    out = {"paper": paper_subset(base / "paper"), "poses": pose_only(base / "poses", n_stops=12)}
    if with_native_images:
        out["native"] = native_images(base / "native", out["paper"])
    (base / "outside.txt").write_text("a text file outside the dataset folder\n")
    return out


#: The board of the sample (and of every seed made from it), for rwhe.json.
SAMPLE_BOARD = {"type": "chessboard", "rows": 6, "cols": 8, "square": 25.0}
#: The seeds of other tools' layouts (readers/visp.py ... rosbag.py).
FOREIGN = ("visp", "rwhe_calib", "easy_handeye", "csv", "rosbag1", "rosbag2")


def _with_intrinsics(problem):
    """The problem with camera0's K, dist and image size from the sample's truth."""
    from rwhe_graph.model.problem import Camera

    truth = json.loads((SAMPLE / "ground_truth.json").read_text())["intrinsics"][0]
    cam = Camera("camera0", (512, 384), truth["K"], truth["dist"])
    return problem.replace(cameras=[cam])


def foreign_seeds(base: Path, names=FOREIGN) -> dict[str, Path]:
    """Small samples of other tools' layouts, written by the layouts' own writers (and
    a ROS bag by rosbags) from a 4-stop paper subset and a pose-only set; each with an
    ``rwhe.json`` that names the board.  {name: folder}."""
    from rwhe_graph.io.readers import csv_poses, easy_handeye, load_dataset, rwhe_calib, visp
    from rwhe_graph.model.problem import Observation, Stop

    base = Path(base)
    paper = load_dataset(paper_subset(base / "_paper"))
    paper = _with_intrinsics(paper)
    poses = load_dataset(pose_only(base / "_poses"))
    out = {}
    for name in names:
        folder = base / name
        if name == "visp":  # stop 1 with an image, the others with pose_cPo files
            stops = [Stop(s.hand_T_base, {"camera0": Observation(
                image=paper.stops[0].observations["camera0"].image)} if i == 0 else
                dict(s.observations)) for i, s in enumerate(poses.stops)]
            visp.write(_with_intrinsics(poses).replace(stops=stops, board=paper.board), folder)
        elif name == "rwhe_calib":
            rwhe_calib.write(paper, folder)
        elif name == "csv":
            csv_poses.write(paper, folder)
        elif name == "easy_handeye":
            easy_handeye.write(poses, folder)
            (folder / "rwhe.json").write_text(json.dumps({"board": SAMPLE_BOARD,
                                                          "source_units": "m"}))
        elif name in ("rosbag1", "rosbag2"):
            try:
                import rosbags  # noqa: F401
            except ImportError:
                continue
            folder.mkdir(parents=True)
            ros1 = name == "rosbag1"
            write_bag(folder / "calib.bag" if ros1 else folder / "bag", paper, ros1)
            settings = {"board": SAMPLE_BOARD, "base_frame": "base", "hand_frame": "tool0",
                        "image_topic": "/cam/image", "tolerance": 0.01}
            (folder / ("rwhe.json" if ros1 else "bag/rwhe.json")).write_text(
                json.dumps(settings))
            folder = folder if ros1 else folder / "bag"
        out[name] = folder
    (base / "outside.txt").write_text("a text file outside the dataset folder\n")
    return out


def ros_messages(typestore, problem, ros1: bool, frames_per_stop: int = 1, moving: int = 0):
    """(topic, msgtype, time ns, message) of a recording of ``problem``: the hand through
    base -> link1 (static) -> tool0 (moving, ``moving`` blurred frames between stops),
    and camera0's images (mono8), ``frames_per_stop`` still frames a stop."""
    import cv2

    from rwhe_graph.model.geometry import invert, make_pose, rotation_to_quaternion

    T = typestore.types
    Time = T["builtin_interfaces/msg/Time"]

    def header(t, frame):
        stamp = Time(sec=int(t), nanosec=round((t % 1) * 1e9))
        if ros1:
            return T["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id=frame)
        return T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    def transform(t, parent, child, pose_mm):
        w, x, y, z = rotation_to_quaternion(pose_mm[:3, :3])
        tx, ty, tz = pose_mm[:3, 3] / 1000.0
        return T["geometry_msgs/msg/TransformStamped"](
            header=header(t, parent), child_frame_id=child,
            transform=T["geometry_msgs/msg/Transform"](
                translation=T["geometry_msgs/msg/Vector3"](x=tx, y=ty, z=tz),
                rotation=T["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w)))

    def tf(t, parent, child, pose_mm):
        return T["tf2_msgs/msg/TFMessage"](transforms=[transform(t, parent, child, pose_mm)])

    def image(t, gray):
        return T["sensor_msgs/msg/Image"](header=header(t, "cam"), height=gray.shape[0],
                                           width=gray.shape[1], encoding="mono8",
                                           is_bigendian=0, step=gray.shape[1],
                                           data=gray.ravel())

    base_T_link = make_pose(cv2.Rodrigues(np.array([0.0, 0.0, 0.5]))[0], [0.0, 0.0, 300.0])
    out = [("/tf_static", "tf2_msgs/msg/TFMessage", 0, tf(0.5, "base", "link1", base_T_link))]
    t = 1.0
    for k, stop in enumerate(problem.stops):
        link_T_tool = invert(base_T_link) @ invert(stop.hand_T_base)
        gray = cv2.imread(str(stop.observations["camera0"].image), cv2.IMREAD_GRAYSCALE)
        for _ in range(moving if k else 0):  # moving between stops: tf changes, blur
            wobble = make_pose(np.eye(3), np.random.default_rng(k).normal(scale=20, size=3))
            out.append(("/tf", "tf2_msgs/msg/TFMessage", int(t * 1e9),
                        tf(t, "link1", "tool0", link_T_tool @ wobble)))
            out.append(("/cam/image", "sensor_msgs/msg/Image", int(t * 1e9),
                        image(t, cv2.blur(gray, (9, 9)))))
            t += 0.1
        for _ in range(frames_per_stop):
            out.append(("/tf", "tf2_msgs/msg/TFMessage", int(t * 1e9),
                        tf(t + 0.004, "link1", "tool0", link_T_tool)))
            out.append(("/cam/image", "sensor_msgs/msg/Image", int(t * 1e9), image(t, gray)))
            t += 0.1
    return out


def write_bag(path: Path, problem, ros1: bool, frames_per_stop: int = 1, moving: int = 0,
              edit=None):
    """A ROS 1 ``.bag`` or a ROS 2 bag folder of :func:`ros_messages` (changed by
    ``edit(types, messages)`` when given), with rosbags."""
    from rosbags.typesys import Stores, get_typestore

    typestore = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if ros1:  # rosbags' ROS 1 store lacks tf2_msgs
        from rosbags.typesys import get_types_from_msg
        typestore.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms",
                                              "tf2_msgs/msg/TFMessage"))
    messages = ros_messages(typestore, problem, ros1, frames_per_stop, moving)
    if edit is not None:
        messages = edit(typestore.types, messages)
    if ros1:
        from rosbags.rosbag1 import Writer
        serialize = typestore.serialize_ros1
        writer = Writer(path)
    else:
        from rosbags.rosbag2 import Writer
        serialize = typestore.serialize_cdr
        writer = Writer(path, version=9)
    with writer:
        connections = {}
        for topic, msgtype, _, _ in messages:
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, msgtype, typestore=typestore)
        for topic, msgtype, stamp, msg in sorted(messages, key=lambda m: m[2]):
            writer.write(connections[topic], stamp, serialize(msg, msgtype))
    return path


# -- mutations -----------------------------------------------------------------------

def _files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*") if p.is_file() and not p.is_symlink())


TEXT_SUFFIXES = (".txt", ".json", ".yaml", ".yml", ".csv", ".xml", ".samples")


def _text_files(folder: Path) -> list[Path]:
    return [p for p in _files(folder) if p.suffix in TEXT_SUFFIXES]


def mutate_bytes(folder: Path, rng: random.Random) -> str:
    path = rng.choice(_files(folder))
    data = bytearray(path.read_bytes())
    how = rng.choice(["flip", "insert", "delete", "truncate", "append", "latin1", "nul", "bom",
                      "empty"])
    if how == "flip" and data:
        for _ in range(rng.randint(1, 8)):
            data[rng.randrange(len(data))] = rng.randrange(256)
    elif how == "insert":
        pos = rng.randint(0, len(data))
        data[pos:pos] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 16)))
    elif how == "delete" and data:
        pos = rng.randrange(len(data))
        del data[pos:pos + rng.randint(1, 64)]
    elif how == "truncate":
        del data[rng.randint(0, len(data)):]
    elif how == "append":
        data += bytes(rng.randrange(256) for _ in range(rng.randint(1, 64)))
    elif how == "latin1":
        data += "\ncaf\xe9 \xff\n".encode("latin-1")
    elif how == "nul":
        data[rng.randint(0, len(data)):rng.randint(0, len(data))] = b"\x00"
    elif how == "bom":
        data[:0] = b"\xef\xbb\xbf"
    else:
        data = bytearray()
    path.write_bytes(bytes(data))
    return f"bytes:{how}:{path.name}"


_TOKEN = re.compile(r'"(?:[^"\\]|\\.)*"|-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?|true|false|null|\S+')


def mutate_token(folder: Path, rng: random.Random) -> str:
    path = rng.choice(_text_files(folder))
    text = path.read_text(encoding="utf-8", errors="surrogateescape")
    tokens = list(_TOKEN.finditer(text))
    if not tokens:
        return "token:none"
    m = rng.choice(tokens)
    how = rng.choice(["replace", "replace", "replace", "delete", "duplicate", "scale", "scale"])
    numbers = [t for t in tokens if _is_number(t.group(0))]
    if how == "scale" and numbers:
        # A plausible value changed: the run goes on to the solve and the metrics.
        m = rng.choice(numbers)
        factor = rng.choice([1.0001, 1.01, 1.1, -1.0, 0.0, 2.0, 10.0, 1e3, 1e6, 1e9, 1e-3])
        new = repr(float(m.group(0)) * factor)
    else:
        new = {"replace": rng.choice(NASTY_TOKENS), "delete": "", "scale": "1",
               "duplicate": m.group(0) + " " + m.group(0)}[how]
    path.write_text(text[:m.start()] + new + text[m.end():], encoding="utf-8",
                    errors="surrogateescape")
    return f"token:{how}:{path.name}:{new[:20]!r}"


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _paths(doc, prefix=()):
    yield prefix
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield from _paths(v, (*prefix, i))


def mutate_json(folder: Path, rng: random.Random) -> str:
    candidates = [p for p in _files(folder) if p.suffix == ".json"]
    if not candidates:
        return mutate_token(folder, rng)
    path = rng.choice(candidates)
    doc = json.loads(path.read_text())
    paths = list(_paths(doc))
    where = rng.choice(paths)
    how = rng.choice(["value", "value", "value", "delete", "wrap", "swap", "deep", "extra",
                      "long"])
    value = rng.choice(NASTY_VALUES)
    if how == "deep":
        value = json.loads("[" * 40 + "1" + "]" * 40)
    elif how == "long":
        value = [[1.0, 2.0]] * rng.choice([0, 3, 47, 49, 5000])
    if not where:
        doc = {"value": value, "delete": {}, "wrap": [doc], "swap": list(doc) if isinstance(
            doc, dict) else {}, "deep": value, "extra": doc, "long": value}[how]
    else:
        parent, key = _slot(doc, where)
        if how == "delete":
            del parent[key]
        elif how == "wrap":
            parent[key] = [parent[key]]
        elif how == "swap":
            old = parent[key]
            parent[key] = list(old.values()) if isinstance(old, dict) else \
                {str(i): v for i, v in enumerate(old)} if isinstance(old, list) else [old]
        elif how == "extra" and isinstance(parent, dict):
            parent["unexpected_key"] = value
        else:
            parent[key] = value
    path.write_text(json.dumps(doc, allow_nan=True, ensure_ascii=True))
    return f"json:{how}:{path.name}:{'/'.join(map(str, where))[:40]}"


def _slot(doc, where):
    """The container holding the value at path ``where`` in a JSON / YAML document, and
    its key there."""
    parent = doc
    for key in where[:-1]:
        parent = parent[key]
    return parent, where[-1]


def _png(width: int, height: int, value: int = 128) -> bytes:
    """A grey PNG; its header may claim any size (the data stays tiny)."""
    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(
            ">I", zlib.crc32(kind + data))
    raw = b"".join(b"\x00" + bytes([value]) * width for _ in range(min(height, 64))) \
        if width * height <= 1 << 22 else b"\x00"
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 0, 0,
                                                            0, 0)) \
        + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b"")


def mutate_file(folder: Path, rng: random.Random) -> str:
    files = _files(folder)
    images = [p for p in files if p.suffix == ".png"]
    path = rng.choice(files)
    outside = folder.parent / "outside.txt"
    how = rng.choice(["remove", "folder", "fifo", "symlink-out", "symlink-dangling",
                      "symlink-loop", "devzero", "bad-name", "image-1x1", "image-size",
                      "image-huge", "image-text", "image-jpeg-cut", "camera-bad-name",
                      "unreadable", "extra-image"])
    if how in ("image-1x1", "image-size", "image-huge", "image-text", "image-jpeg-cut",
               "extra-image") and images:
        path = rng.choice(images)
        if how == "image-1x1":
            path.write_bytes(_png(1, 1))
        elif how == "image-size":
            import cv2

            gray = cv2.imdecode(np.frombuffer(path.read_bytes(), np.uint8), 0)
            path.write_bytes(cv2.imencode(".png", cv2.resize(gray, (300, 200)))[1].tobytes())
        elif how == "image-huge":
            path.write_bytes(_png(100_000, 100_000))
        elif how == "image-text":
            path.write_text("not an image\n")
        elif how == "image-jpeg-cut":
            import cv2

            gray = cv2.imdecode(np.frombuffer(path.read_bytes(), np.uint8), 0)
            data = cv2.imencode(".jpg", gray)[1].tobytes()
            path.write_bytes(data[:len(data) // 2])
        else:
            shutil.copy(path, path.with_name("zzz.png"))
        return f"file:{how}:{path.name}"
    if how == "remove":
        path.unlink()
    elif how == "folder":
        path.unlink()
        path.mkdir()
    elif how == "fifo":
        path.unlink()
        os.mkfifo(path)
    elif how == "symlink-out":
        path.unlink()
        path.symlink_to(outside)
    elif how == "symlink-dangling":
        path.unlink()
        path.symlink_to(folder / "no-such-file")
    elif how == "symlink-loop":
        path.unlink()
        path.symlink_to(path)
    elif how == "devzero":
        path.unlink()
        path.symlink_to("/dev/zero")
    elif how == "bad-name":
        os.rename(path, os.path.join(os.fsencode(path.parent), b"\xff" + os.fsencode(path.name)))
    elif how == "camera-bad-name" and (folder / "images" / "camera0").is_dir():
        os.rename(folder / "images" / "camera0", os.fsencode(folder / "images") + b"/camera\xff0")
    elif how == "unreadable":
        path.chmod(0)
    else:
        path.write_bytes(b"")
    return f"file:{how}:{path.name}"


_NUMBER = re.compile(r"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")


def mutate_number(folder: Path, rng: random.Random) -> str:
    """One number of a text file replaced, wherever it stands (inside an XML element, a
    comma-separated row, a YAML flow list), by a nasty token or a scaled value."""
    path = rng.choice(_text_files(folder))
    text = path.read_text(encoding="utf-8", errors="surrogateescape")
    numbers = list(_NUMBER.finditer(text))
    if not numbers:
        return mutate_token(folder, rng)
    m = rng.choice(numbers)
    if rng.random() < 0.5:
        new = rng.choice(NASTY_TOKENS)
    else:
        new = repr(float(m.group(0)) * rng.choice([-1.0, 0.0, 2.0, 1e3, 1e6, 1e12, 1e-3]))
    path.write_text(text[:m.start()] + new + text[m.end():], encoding="utf-8",
                    errors="surrogateescape")
    return f"number:{path.name}:{new[:20]!r}"


def _yaml_bomb(levels: int = 9) -> str:
    lines = ['lol0: &lol0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    lines += [f"lol{k}: &lol{k} [" + ", ".join([f"*lol{k - 1}"] * 9) + "]"
              for k in range(1, levels)]
    return "\n".join(lines) + "\n"


#: Whole YAML documents (or their starts) that a safe, bounded loader must refuse.
NASTY_YAML = [_yaml_bomb(), "a: &a [*a]\n", "[" * 200 + "]" * 200, "- " * 100 + "1\n",
              "!!python/object/apply:os.system ['true']\n", "a: !!binary AAAA\n",
              "a: 1\n---\nb: 2\n", "a: 2001-13-45\n", "a: " + "9" * 5000 + "\n",
              "? [1, 2]\n: x\n", "a:\tb\n", "a: 1\na: 2\n", "\x00", "{", "'", "*x\n",
              "data: &d [[0.1]]\nrows: 6\ncols: 1\nx: [*d, *d, *d]\n"]


def mutate_yaml(folder: Path, rng: random.Random) -> str:
    """A YAML file's value changed (as mutate_json does), or the file replaced by (or
    prefixed with) a document a safe, bounded loader must refuse."""
    import yaml

    candidates = [p for p in _files(folder) if p.suffix in (".yaml", ".yml", ".samples")]
    if not candidates:
        return mutate_number(folder, rng)
    path = rng.choice(candidates)
    how = rng.choice(["value", "value", "value", "delete", "wrap", "nasty", "nasty",
                      "prefix", "alias"])
    try:
        doc = yaml.safe_load(path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError, ValueError):
        doc, how = None, "nasty"
    if how in ("nasty", "prefix"):
        nasty = rng.choice(NASTY_YAML)
        text = nasty if how == "nasty" else nasty + path.read_text(errors="replace")
        path.write_text(text, encoding="utf-8", errors="surrogateescape")
        return f"yaml:{how}:{path.name}:{nasty[:20]!r}"
    paths = [w for w in _paths(doc) if w]
    if not paths:
        path.write_text(yaml.safe_dump(rng.choice(NASTY_VALUES)))
        return f"yaml:root:{path.name}"
    where = rng.choice(paths)
    parent, key = _slot(doc, where)
    if how == "delete":
        del parent[key]
    elif how == "wrap":
        parent[key] = [parent[key]]
    elif how == "alias":  # the same object twice: the dumper writes an anchor and an alias
        parent[key] = [parent[key]] * rng.choice([2, 3])
    else:
        value = rng.choice(NASTY_VALUES)
        parent[key] = value if not (isinstance(value, str) and "\udcff" in value) else "\xff"
    try:
        text = yaml.safe_dump(doc, allow_unicode=True)
    except (yaml.YAMLError, RecursionError, ValueError):
        return f"yaml:skipped:{path.name}"
    path.write_text(text)
    return f"yaml:{how}:{path.name}:{'/'.join(map(str, where))[:40]}"


#: Issue 20's families (tests/hostile.py): images whose header declares more than they
#: hold, in every format OpenCV decodes; duplicate keys, booleans for numbers, lone
#: surrogates, NUL characters, YAML 1.1 number forms, names in two Unicode forms.
HOSTILE_MUTATIONS = (hostile.mutate_bomb, hostile.mutate_strict, hostile.mutate_stops)
MUTATIONS = (mutate_bytes, mutate_token, mutate_json, mutate_file, *HOSTILE_MUTATIONS)
#: For the other tools' layouts: numbers wherever they stand, and YAML structure.
FOREIGN_MUTATIONS = (mutate_bytes, mutate_token, mutate_number, mutate_json, mutate_yaml,
                     mutate_file, *HOSTILE_MUTATIONS)



def cases(seeds: dict, work: Path, count: int, seed0: int, names=None):
    """``count`` seeded mutations, case k from ``random.Random(seed0 + k)`` of the seed
    folder ``names[k % len(names)]`` (default: every seed, sorted), each copied into
    ``work`` (replaced case by case) with an empty ``out/`` beside it: yields (seed, name,
    what was mutated, folder, out/result.json, the case's rng)."""
    names = list(names or sorted(seeds))
    for k in range(count):
        rng = random.Random(seed0 + k)
        name = names[k % len(names)]
        folder, what = mutated_copy(seeds[name], work, rng)
        out = work / "out" / "result.json"
        out.parent.mkdir()
        yield seed0 + k, name, what, folder, out, rng


def mutated_copy(seed_folder: Path, work: Path, rng: random.Random,
                 mutations=None) -> tuple[Path, str]:
    """A copy of ``seed_folder`` under ``work`` with one to three of ``mutations``
    (default: MUTATIONS, or FOREIGN_MUTATIONS for a seed of another tool's layout)."""
    if mutations is None:
        mutations = FOREIGN_MUTATIONS if _is_foreign(seed_folder) else MUTATIONS
    if work.exists():
        _force_rmtree(work)
    work.mkdir(parents=True)
    folder = work / seed_folder.name
    shutil.copytree(seed_folder, folder, symlinks=True)
    (work / "outside.txt").write_text("a text file outside the dataset folder\n")
    done = []
    for _ in range(rng.choice([1, 1, 1, 2, 3])):
        try:
            done.append(rng.choice(mutations)(folder, rng))
        except Exception as exc:  # a mutation that does not apply (an image already broken)
            done.append(f"skipped:{type(exc).__name__}")
    return folder, "+".join(done)


def _is_foreign(folder: Path) -> bool:
    return not (Path(folder) / "dataset.json").exists() and not (
        Path(folder) / "robot_cali.txt").exists()


def _force_rmtree(path: Path) -> None:
    for p in path.rglob("*"):
        with contextlib.suppress(OSError):
            if not p.is_symlink():
                p.chmod(0o755 if p.is_dir() else 0o644)
    shutil.rmtree(path, ignore_errors=True)


# -- the contract --------------------------------------------------------------------

class Hang(BaseException):
    """A run took longer than its timeout."""


@contextlib.contextmanager
def time_limit(seconds: float):
    def on_alarm(signum, frame):
        raise Hang(f"no answer after {seconds} s")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def load_case(folder: Path, timeout: float = 20.0) -> str | None:
    """Load a mutated dataset and decode its images; None when the contract held, else why."""
    from rwhe_graph.errors import CalibrationError
    from rwhe_graph.io.images import read_gray
    from rwhe_graph.io.readers import load_dataset

    try:
        with time_limit(timeout):
            problem = load_dataset(folder)
            for s in problem.stops:
                for o in s.observations.values():
                    if o.image is not None:
                        read_gray(o.image)
    except CalibrationError as exc:
        return None if str(exc).strip() and "\n" not in str(exc) else f"message {exc!r}"
    except Hang as exc:
        return f"hang: {exc}"
    except Exception as exc:  # the contract: nothing but CalibrationError
        return f"{type(exc).__name__}: {exc}"
    return None


METHODS = ("c2", "c1-separable", "rp1", "geodesic", "shah", "c2", "rp2")


def cli_args(folder: Path, out: Path, rng: random.Random, recording: float = 0.0) -> list[str]:
    """A command on a mutated dataset: mostly calibrate with one of METHODS, sometimes
    compare; with probability ``recording`` also a rerun recording (a second output)."""
    method = rng.choice(METHODS)
    record = ["--rerun", str(out.with_suffix(".rrd"))] if rng.random() < recording else []
    if rng.random() < 0.1:
        return ["compare", str(folder), "--output-dir", str(out.parent), "--methods", "c2",
                "c1-separable", "shah", "-q", *record]
    return ["calibrate", str(folder), "--method", method, "--output", str(out), "-q", *record]


def _outputs(out: Path) -> list[Path]:
    names = (out.name, out.with_suffix(".rrd").name, "compare.csv", "compare.json")
    return [p for p in out.parent.iterdir() if p.name in names or p.name.startswith(".")]


def check_outcome(code, stderr: str, out: Path, what: str = "") -> str | None:
    """None when the CLI kept the contract: exit 0 with its outputs, or exit 2 with one
    error line (not an internal error) and no output, and no temporary left; and where
    ``what`` made stops wrong (hostile.mutate_stops), refused or those stops named."""
    lines = [line for line in stderr.splitlines() if line.strip()]
    left = _outputs(out)
    if any(p.name.startswith(".") for p in left):
        return f"temporary left: {left}"
    if code == 0:
        return (check_named(what, out) if left else "exit 0 without output")
    if code != 2:
        return f"exit {code}: {stderr[-300:]!r}"
    if len(lines) != 1 or not lines[0].startswith("rwhe: error:"):
        return f"stderr not one error line: {stderr[-500:]!r}"
    if "internal error" in lines[0]:
        return lines[0]
    if left:
        return f"exit 2 but wrote {left}"
    return None


_NUMBERS = re.compile(r"\d+")


def check_named(what: str, out: Path) -> str | None:
    """After exit 0: at least half of the stops a ``stops:`` mutation made wrong named in
    the result's warnings (stop consistency, the loop test) or its outliers."""
    made = [part.split(":")[2] for part in what.split("+")
            if part.startswith("stops:") and part.count(":") == 2]
    if len(made) != 1:  # none, or two that may undo each other (reversed twice)
        return None
    bad = {int(k) for k in made[0].split(",")}
    if not out.is_file():  # compare: its JSON has no warnings to read
        return None
    doc = json.loads(out.read_text())
    named = set((doc.get("outliers") or {}).get("stops") or [])
    for warning in doc.get("warnings") or []:
        if warning.startswith(("stop consistency", "stops:")):
            named |= {int(k) for k in _NUMBERS.findall(warning.split(" move unlike")[0]
                                                            .split(" do not fit")[0])}
    if 2 * len(named & bad) < len(bad):
        return f"answered (exit 0) with {len(named & bad)} of the wrong stops {sorted(bad)} named"
    return None


def cli_case(args: list[str], out: Path, timeout: float = 60.0,
             what: str = "") -> tuple[int | str, str | None]:
    """Run ``rwhe ARGS`` in this process; (exit code, None or why the contract failed)."""
    from rwhe_graph.app.cli import main

    stdout, stderr = io.StringIO(), io.StringIO()
    try:
        with time_limit(timeout), contextlib.redirect_stdout(stdout), \
                contextlib.redirect_stderr(stderr):
            code = main(args)
    except Hang as exc:
        return "hang", str(exc)
    except SystemExit as exc:
        code = exc.code
    except BaseException as exc:  # the contract: main returns
        return "raised", f"{type(exc).__name__}: {exc}"
    return code, check_outcome(code, stderr.getvalue(), out, what)


def subprocess_case(args: list[str], out: Path, timeout: float = 120.0, what: str = ""
                    ) -> tuple[int | str, str | None]:
    """Run ``python -m rwhe_graph.app.cli ARGS``: real stderr, signals and hangs show."""
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    try:
        proc = subprocess.run([sys.executable, "-m", "rwhe_graph.app.cli", *args],
                              capture_output=True, timeout=timeout, env=env)
    except subprocess.TimeoutExpired:
        return "hang", f"no answer after {timeout} s"
    stderr = proc.stderr.decode("utf-8", "replace")
    if proc.returncode < 0:
        return proc.returncode, f"killed by signal {-proc.returncode}: {stderr[-300:]!r}"
    return proc.returncode, check_outcome(proc.returncode, stderr, out, what)

"""sensor_msgs/CameraInfo in a bag: a camera's intrinsics as its driver publishes them.

The topic beside an image topic is ROS's convention (image_transport): ``/ns/image_raw``
and ``/ns/image_raw/compressed`` have theirs at ``/ns/camera_info``; rwhe.json's
``camera_info_topic`` (one a camera, in the image topics' order) names others, and
``"camera_info": false`` ignores them (the intrinsics are then calibrated from the
images).  The first message of each topic is read: ``K`` (ROS 1) or ``k`` (ROS 2) row-major,
``D``/``d`` with ``distortion_model`` plumb_bob (OpenCV's k1 k2 p1 p2 k3) or
rational_polynomial (k1 k2 p1 p2 k3 k4 k5 k6), and the image size.  An all-zero K is
what an uncalibrated driver publishes: no intrinsics.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...errors import CalibrationError
from ...model import checks
from ...model.checks import shown

TYPES = ("sensor_msgs/msg/CameraInfo",)
#: distortion_model values whose D is OpenCV's vector (an empty one: no distortion).
MODELS = ("plumb_bob", "rational_polynomial", "")


@dataclass(frozen=True)
class Intrinsics:
    """One camera's intrinsics from its CameraInfo topic."""

    topic: str
    K: np.ndarray
    dist: np.ndarray
    image_size: tuple[int, int]


def topic_for(image_topic: str) -> str:
    """The CameraInfo topic image_transport pairs with ``image_topic``."""
    parts = image_topic.rstrip("/").split("/")
    if parts[-1] in ("compressed", "compressedDepth", "theora") and len(parts) > 2:
        parts = parts[:-1]
    return "/".join(parts[:-1] + ["camera_info"]) or "/camera_info"


def topics(image_topics: list[str], given) -> list[str | None]:
    """Per camera, the CameraInfo topic to read (None: read none)."""
    if given is False:
        return [None] * len(image_topics)
    if isinstance(given, list):
        if len(given) != len(image_topics):
            raise CalibrationError(f"camera_info_topic names {len(given)} topics for"
                                   f" {len(image_topics)} image topics; give one a camera,"
                                   " in the image topics' order")
        return list(given)
    return [topic_for(t) for t in image_topics]


def check_topics(known: dict, infos: list[str | None], named: bool, bag: str) -> None:
    """Refuse a CameraInfo topic of another type, or a named one the bag lacks (the
    default topic beside an image topic may be absent: the intrinsics are then
    calibrated)."""
    for topic in (t for t in infos if t is not None):
        if known.get(topic) not in TYPES and (named or topic in known):
            what = f"of type {known[topic]}" if topic in known else "not found"
            raise CalibrationError(f"{bag}: camera info topic {shown(topic)} {what}, not"
                                   " sensor_msgs/CameraInfo; name it with camera_info_topic"
                                   " in rwhe.json, or set \"camera_info\": false")


def _field(msg, *names):
    for name in names:
        if hasattr(msg, name):
            return getattr(msg, name)
    raise AttributeError(f"CameraInfo without {' or '.join(names)}")


def read(msg, topic: str, where: str) -> Intrinsics | None:
    """The intrinsics a CameraInfo message holds, checked; None for an all-zero K."""
    K = np.asarray(_field(msg, "k", "K"), float).reshape(-1)
    if K.size != 9:
        raise CalibrationError(f"{where}: CameraInfo K holds {K.size} numbers, not 9")
    if not np.any(K):
        return None
    model = str(_field(msg, "distortion_model"))
    if model not in MODELS:
        raise CalibrationError(
            f"{where}: CameraInfo distortion_model {shown(model)!r} is not one rwhe models"
            f" ({', '.join(m for m in MODELS if m)}); set \"camera_info\": false in"
            " rwhe.json to calibrate the intrinsics from the images instead")
    D = np.asarray(_field(msg, "d", "D"), float).reshape(-1)
    dist = np.zeros(5) if D.size == 0 else D
    size = (int(_field(msg, "width")), int(_field(msg, "height")))
    K = checks.intrinsic_matrix(K.reshape(3, 3), f"{where}: CameraInfo K")
    dist = checks.distortion(dist, f"{where}: CameraInfo D")
    if min(size) <= 0:
        size = None
    return Intrinsics(topic, K, dist, size)

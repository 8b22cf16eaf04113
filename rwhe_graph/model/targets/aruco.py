"""OpenCV's ArUco dictionaries by name, and the detector settings the tag targets share."""

from __future__ import annotations

from functools import cache

import cv2
import numpy as np

from ...errors import CalibrationError

#: Short names people write (the AprilTag family names too) -> OpenCV's dictionary.
ALIASES = {"tag36h11": "DICT_APRILTAG_36h11", "tag36h10": "DICT_APRILTAG_36h10",
           "tag25h9": "DICT_APRILTAG_25h9", "tag16h5": "DICT_APRILTAG_16h5"}

REFINEMENTS = {"none": cv2.aruco.CORNER_REFINE_NONE, "subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
               "contour": cv2.aruco.CORNER_REFINE_CONTOUR,
               "apriltag": cv2.aruco.CORNER_REFINE_APRILTAG}


def dictionary_names() -> list[str]:
    # OpenCV binds some names twice (DICT_APRILTAG_36H11 and _36h11): list one of each.
    names = {n for n in dir(cv2.aruco) if n.startswith("DICT_")}
    return sorted(n for n in names if n[:-3] + n[-3:].lower() in (n,) or
                  n[:-3] + n[-3:].lower() not in names)


def dictionary_name(name: str) -> str:
    """OpenCV's spelling of a dictionary (``"DICT_5X5_100"``, ``"5X5_100"``, ``"tag36h11"``)."""
    if not isinstance(name, str):
        raise CalibrationError(f"board dictionary must be a name such as 'DICT_5X5_100', got"
                               f" {name!r}")
    full = ALIASES.get(name, name if name.startswith("DICT_") else "DICT_" + name)
    if not hasattr(cv2.aruco, full):
        raise CalibrationError(f"board dictionary {name!r} is not one of OpenCV's; use one of"
                               f" {', '.join(dictionary_names())}")
    return full


@cache
def dictionary(name: str):
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary_name(name)))


def dictionary_size(name: str) -> int:
    """How many markers the dictionary holds."""
    return int(dictionary(name).bytesList.shape[0])


def detector_parameters(refinement: str = "none", border_bits: int = 1):
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = REFINEMENTS[refinement]
    params.markerBorderBits = int(border_bits)
    return params


def marker_bits(name: str, marker_id: int, border_bits: int = 1) -> np.ndarray:
    """(n, n) array, 1 white, 0 black: OpenCV's image of one marker with its border, one
    cell a bit; row 0 is the marker's top as OpenCV draws it (its corner 0 at top left)."""
    d = dictionary(name)
    side = d.markerSize + 2 * border_bits
    image = cv2.aruco.generateImageMarker(d, int(marker_id), side, borderBits=border_bits)
    return (image > 127).astype(np.uint8)

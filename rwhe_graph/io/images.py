"""Images from bytes: read with a bound, the header checked, then decoded by OpenCV.

``cv2.imread`` takes a file name (it crashes on a str with surrogate escapes, and would
open a FIFO); here the bytes come from :func:`.inputs.read_bytes` and
``cv2.imdecode`` decodes them.  Before that, the header (:mod:`.image_headers`, every
format this OpenCV decodes; others are refused) gives the size and what the decoder
will hold, so that no decoder allocates more than :data:`.limits.MAX_DECODED_BYTES`
(nor more than :data:`.limits.MAX_IMAGE_PIXELS` pixels), and a PNG's chunks (CRCs,
IEND) or a JPEG's end marker are checked: a truncated or damaged file becomes one
clear error instead of libpng's warnings on stderr.  What a decoder still prints on
stderr is captured and folded into the message when decoding fails.
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
import threading

from ..model import limits

# OpenCV's own bound on the pixels it decodes, read at its first decode: a second line
# behind the header checks (it counts pixels, not bytes).
os.environ.setdefault("OPENCV_IO_MAX_IMAGE_PIXELS", str(limits.MAX_IMAGE_PIXELS))

import cv2
import numpy as np

from ..errors import CalibrationError
from ..model.checks import shown
from .image_headers import Header, UnreadFormat, read_header
from .inputs import read_bytes

_STDERR_LOCK = threading.Lock()


class Captured:
    """Text a C library wrote on stderr within :func:`captured_stderr`."""

    text = ""


@contextlib.contextmanager
def captured_stderr():
    """Redirect file descriptor 2 (where libpng and libtiff write) into a temporary file;
    the text is on the yielded object afterwards.  One block at a time (the descriptor
    is the process's)."""
    box = Captured()
    with _STDERR_LOCK:
        try:
            sys.stderr.flush()
            saved = os.dup(2)
        except (OSError, ValueError, AttributeError):
            yield box
            return
        try:
            tmp = tempfile.TemporaryFile()
        except OSError:  # no descriptor left: decode uncaptured, the next open says why
            os.close(saved)
            yield box
            return
        with tmp:
            os.dup2(tmp.fileno(), 2)
            try:
                yield box
            finally:
                os.dup2(saved, 2)
                os.close(saved)
                tmp.seek(0)
                box.text = " ".join(tmp.read(2000).decode("utf-8", "replace").split())


def header_size(data: bytes, where: str) -> tuple[str, tuple[int, int]]:
    """(format, (width, height)) from the file's header (:func:`.image_headers.read_header`:
    CalibrationError when the header is damaged or the format not one read)."""
    header = read_header(data, where)
    return header.format, (header.width, header.height)


def check_size(size: tuple[int, int], where: str) -> None:
    width, height = size
    if min(width, height) < limits.MIN_IMAGE_SIDE:
        raise CalibrationError(f"{where}: image is {width}x{height} pixels; images must be at"
                               f" least {limits.MIN_IMAGE_SIDE}x{limits.MIN_IMAGE_SIDE}")
    if max(width, height) > limits.MAX_IMAGE_SIDE or width * height > limits.MAX_IMAGE_PIXELS:
        raise CalibrationError(f"{where}: image is {width}x{height} pixels; at most"
                               f" {limits.MAX_IMAGE_PIXELS} pixels and"
                               f" {limits.MAX_IMAGE_SIDE} a side are accepted")


def check_header(header: Header, where: str) -> None:
    """The header's size, and what the decoder would hold, within the limits."""
    check_size((header.width, header.height), where)
    if header.decoded_bytes > limits.MAX_DECODED_BYTES:
        raise CalibrationError(
            f"{where}: {header.format} image of {header.width}x{header.height} pixels"
            f" decodes to {header.decoded_bytes / 2**20:.0f} MiB ({header.channels} x"
            f" {header.sample_bytes} bytes a pixel as the decoder holds it); at most"
            f" {limits.MAX_DECODED_BYTES / 2**20:.0f} MiB are accepted: save it smaller, as"
            " 8-bit grey or colour (PNG or JPEG)")


def decode_gray(data: bytes, where: str) -> np.ndarray:
    """(H, W) uint8 grey image from a file's bytes; CalibrationError when it is not one,
    or when its header declares more than the limits (checked before decoding)."""
    header = read_header(data, where)
    check_header(header, where)
    fmt = header.format
    with captured_stderr() as captured:
        try:
            gray = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_GRAYSCALE)
        except cv2.error as exc:
            gray, captured.text = None, str(exc).strip().splitlines()[-1]
    if gray is None:
        said = f": {captured.text}" if captured.text else ""
        raise CalibrationError(f"{where}: cannot decode the {fmt}{said}; the file is damaged"
                               " or not what its header says: copy it again, or save it as PNG")
    check_size((gray.shape[1], gray.shape[0]), where)
    return _grey_bytes(gray)


def _grey_bytes(image: np.ndarray) -> np.ndarray:
    """(H, W) uint8 whatever the decoder gave (OpenCV's PFM decoder returns colour,
    whatever the flag asks)."""
    if image.ndim == 3:
        code = cv2.COLOR_BGRA2GRAY if image.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        image = cv2.cvtColor(image, code) if image.shape[2] in (3, 4) else image[..., 0]
    if image.dtype == np.uint16:
        image = (image >> 8).astype(np.uint8)
    elif image.dtype != np.uint8:
        image = (np.clip(image, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    return np.ascontiguousarray(image)


def read_gray(path) -> np.ndarray:
    """(H, W) uint8 grey image of a regular file of at most MAX_IMAGE_BYTES."""
    return decode_gray(read_bytes(path, limits.MAX_IMAGE_BYTES, "image file"), shown(path))


def read_checked(path) -> bytes:
    """The bytes of an image file with the checks of :func:`read_gray` but no decoding
    (its size, its header, what the decoder would hold): what a copy of it may hold."""
    data = read_bytes(path, limits.MAX_IMAGE_BYTES, "image file")
    check_header(read_header(data, shown(path)), shown(path))
    return data


MEDIA_TYPES = {"PNG": "image/png", "JPEG": "image/jpeg"}


def read_encoded(path) -> tuple[bytes, str | None]:
    """(bytes, media type) of an image file for a recording, with the checks of
    :func:`read_gray`; the media type is None for formats a viewer may not show."""
    data = read_bytes(path, limits.MAX_IMAGE_BYTES, "image file")
    try:
        header = read_header(data, shown(path))  # a damaged header is an error here too
    except UnreadFormat:
        return data, None
    try:
        check_header(header, shown(path))
    except CalibrationError:  # a viewer would decode it: no bomb goes into a recording
        return data, None
    return data, MEDIA_TYPES.get(header.format)

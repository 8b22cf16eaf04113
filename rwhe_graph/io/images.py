"""Images from bytes: read with a bound, the header checked, then decoded by OpenCV.

``cv2.imread`` takes a file name (it crashes on a str with surrogate escapes, and would
open a FIFO); here the bytes come from :func:`.inputs.read_bytes` and
``cv2.imdecode`` decodes them.  Before that, the header gives the size (PNG, JPEG, BMP,
PNM) so that no decoder allocates more than :data:`.limits.MAX_IMAGE_PIXELS`, and a
PNG's chunks (CRCs, IEND) or a JPEG's end marker are checked: a truncated or damaged
file becomes one clear error instead of libpng's warnings on stderr.  What a decoder
still prints on stderr is captured and folded into the message when decoding fails.
"""

from __future__ import annotations

import contextlib
import os
import struct
import sys
import tempfile
import threading
import zlib

import cv2
import numpy as np

from ..errors import CalibrationError
from ..model import limits
from ..model.checks import shown
from .inputs import read_bytes

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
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


def header_size(data: bytes, where: str) -> tuple[str, tuple[int, int] | None]:
    """(format, (width, height) or None) from the file's header; CalibrationError when the
    header says the file is damaged or truncated."""
    if data.startswith(PNG_SIGNATURE):
        return "PNG", _png_size(data, where)
    if data.startswith(b"\xff\xd8"):
        return "JPEG", _jpeg_size(data, where)
    if data.startswith(b"BM") and len(data) >= 26:
        width, height = struct.unpack_from("<ii", data, 18)
        return "BMP", (abs(width), abs(height))
    if len(data) >= 2 and data[:1] == b"P" and data[1:2] in b"123456":
        return "PNM", _pnm_size(data)
    if data[:4] in (b"II*\x00", b"MM\x00*"):
        return "TIFF", None
    return "unknown", None


def _png_size(data: bytes, where: str) -> tuple[int, int]:
    pos, size, seen = len(PNG_SIGNATURE), None, set()
    while True:
        if pos + 12 > len(data):
            raise CalibrationError(f"{where}: PNG file is truncated (no IEND chunk); the file"
                                   " is incomplete, copy it again")
        length, kind = struct.unpack_from(">I4s", data, pos)
        end = pos + 12 + length
        if end > len(data):
            raise CalibrationError(f"{where}: PNG file is truncated inside its"
                                   f" {kind.decode('latin-1')!r} chunk; copy it again")
        crc = struct.unpack_from(">I", data, end - 4)[0]
        if zlib.crc32(data[pos + 4:end - 4]) != crc:
            raise CalibrationError(f"{where}: PNG file is damaged (bad checksum in its"
                                   f" {kind.decode('latin-1')!r} chunk)")
        if size is None:
            if kind != b"IHDR" or length != 13:
                raise CalibrationError(f"{where}: PNG file is damaged (no IHDR header)")
            size = struct.unpack_from(">II", data, pos + 8)
        seen.add(kind)
        if kind == b"IEND":
            break
        pos = end
    if b"IDAT" not in seen:
        raise CalibrationError(f"{where}: PNG file has no image data (IDAT)")
    return size


def _jpeg_size(data: bytes, where: str) -> tuple[int, int] | None:
    pos, size = 2, None
    while pos + 4 <= len(data):
        if data[pos] != 0xFF:
            break
        marker = data[pos + 1]
        if marker == 0xFF:
            pos += 1
            continue
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            pos += 2
            continue
        length = struct.unpack_from(">H", data, pos + 2)[0]
        if marker in (0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE,
                      0xCF) and pos + 9 <= len(data):
            height, width = struct.unpack_from(">HH", data, pos + 5)
            size = (width, height)
        if marker == 0xDA:  # start of scan: entropy-coded data follows
            break
        pos += 2 + length
    if data.rfind(b"\xff\xd9") <= pos:
        raise CalibrationError(f"{where}: JPEG file is truncated (no end-of-image marker);"
                               " copy it again")
    return size


def _pnm_size(data: bytes) -> tuple[int, int] | None:
    tokens = []
    for line in data[2:4096].split(b"\n"):
        tokens += line.split(b"#")[0].split()
        if len(tokens) >= 2:
            break
    try:
        return int(tokens[0]), int(tokens[1])
    except (IndexError, ValueError):
        return None


def check_size(size: tuple[int, int], where: str) -> None:
    width, height = size
    if min(width, height) < limits.MIN_IMAGE_SIDE:
        raise CalibrationError(f"{where}: image is {width}x{height} pixels; images must be at"
                               f" least {limits.MIN_IMAGE_SIDE}x{limits.MIN_IMAGE_SIDE}")
    if max(width, height) > limits.MAX_IMAGE_SIDE or width * height > limits.MAX_IMAGE_PIXELS:
        raise CalibrationError(f"{where}: image is {width}x{height} pixels; at most"
                               f" {limits.MAX_IMAGE_PIXELS} pixels and"
                               f" {limits.MAX_IMAGE_SIDE} a side are accepted")


def decode_gray(data: bytes, where: str) -> np.ndarray:
    """(H, W) uint8 grey image from a file's bytes; CalibrationError when it is not one."""
    fmt, size = header_size(data, where)
    if size is not None:
        check_size(size, where)
    with captured_stderr() as captured:
        try:
            gray = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_GRAYSCALE)
        except cv2.error as exc:
            gray, captured.text = None, str(exc).strip().splitlines()[-1]
    if gray is None:
        said = f": {captured.text}" if captured.text else ""
        what = "not an image OpenCV can read" if fmt == "unknown" else f"cannot decode the {fmt}"
        raise CalibrationError(f"{where}: {what}{said}")
    check_size((gray.shape[1], gray.shape[0]), where)
    return gray


def read_gray(path) -> np.ndarray:
    """(H, W) uint8 grey image of a regular file of at most MAX_IMAGE_BYTES."""
    return decode_gray(read_bytes(path, limits.MAX_IMAGE_BYTES, "image file"), shown(path))


MEDIA_TYPES = {"PNG": "image/png", "JPEG": "image/jpeg"}


def read_encoded(path) -> tuple[bytes, str | None]:
    """(bytes, media type) of an image file for a recording, with the checks of
    :func:`read_gray`; the media type is None for formats a viewer may not show."""
    data = read_bytes(path, limits.MAX_IMAGE_BYTES, "image file")
    fmt, _ = header_size(data, shown(path))
    return data, MEDIA_TYPES.get(fmt)

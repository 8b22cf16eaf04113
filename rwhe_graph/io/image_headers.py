"""What an image file will decode to, read from its header before any decoder runs.

OpenCV's ``imdecode`` takes a dozen formats and allocates what the header declares: a
1 MB TIFF declaring 32000 x 32000 pixels reached 2.1 GB before its refusal, a WebP of
16383^2 1.2 GB.  :func:`read_header` reads the header of every format this build of
OpenCV decodes (PNG, JPEG, JPEG 2000, BMP, TIFF and BigTIFF, WebP, PNM / PAM / PFM,
Radiance HDR, Sun raster, GIF) and gives the width, the height, the channels and the
bytes per sample the decoder will hold, so that the image is refused by the bytes it
would take (:data:`~rwhe_graph.model.limits.MAX_DECODED_BYTES`); a file whose header
says it is damaged or truncated is refused with what is wrong, and a format whose
header is not read here (AVIF, OpenEXR, anything else) is refused before decoding.

Channels and sample sizes are the decoder's, not the file's where they differ: a
palette expands to colour, Radiance HDR and PFM decode to 32-bit floats, OpenJPEG
holds every sample as a 32-bit integer, WebP and GIF decode to BGRA.
"""

from __future__ import annotations

import re
import struct
import zlib
from dataclasses import dataclass

from ..errors import CalibrationError

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
JP2_SIGNATURE = b"\x00\x00\x00\x0cjP  \r\n\x87\n"
#: What OpenCV's imdecode also takes and is refused here, by its first bytes.
REFUSED = ((b"\x76\x2f\x31\x01", "OpenEXR"), (b"\xff\x0a", "JPEG XL"),
           (b"\x00\x00\x00\x0cJXL ", "JPEG XL"))
ACCEPTED = ("PNG, JPEG, JPEG 2000, BMP, TIFF, WebP, PNM/PAM/PFM, Radiance HDR, Sun raster"
            " and GIF")


class UnreadFormat(CalibrationError):
    """The bytes are no image format whose header is read here."""


@dataclass(frozen=True)
class Header:
    """What the decoder will hold: ``width`` x ``height`` pixels of ``channels`` samples
    of ``sample_bytes`` each."""

    format: str
    width: int
    height: int
    channels: int = 1
    sample_bytes: int = 1

    @property
    def decoded_bytes(self) -> int:
        return self.width * self.height * self.channels * self.sample_bytes


def read_header(data: bytes, where: str) -> Header:
    """The :class:`Header` of an image file's bytes; CalibrationError when the header is
    damaged or truncated, or the format is not one read here."""
    for test, reader in _READERS:
        if test(data):
            return reader(data, where)
    for magic, name in REFUSED:
        if data.startswith(magic):
            raise UnreadFormat(f"{where}: {name} images are not read (their header is not"
                               " checked before decoding); convert it to PNG")
    if data[4:12] in (b"ftypavif", b"ftypavis", b"ftypheic", b"ftypmif1"):
        raise UnreadFormat(f"{where}: AVIF / HEIF images are not read (their header is not"
                           " checked before decoding); convert it to PNG")
    raise UnreadFormat(f"{where}: not an image file rwhe reads (the formats are {ACCEPTED})")


def _damaged(where: str, what: str) -> CalibrationError:
    return CalibrationError(f"{where}: {what}; the file is damaged or incomplete: copy it"
                            " again")


# -- PNG ---------------------------------------------------------------------------------

def _png(data: bytes, where: str) -> Header:
    """Every chunk's length and CRC, IHDR first, IDAT present, IEND last."""
    pos, header, seen = len(PNG_SIGNATURE), None, set()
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
        if header is None:
            if kind != b"IHDR" or length != 13:
                raise CalibrationError(f"{where}: PNG file is damaged (no IHDR header)")
            header = struct.unpack_from(">IIBB", data, pos + 8)
        seen.add(kind)
        if kind == b"IEND":
            break
        pos = end
    if b"IDAT" not in seen:
        raise CalibrationError(f"{where}: PNG file has no image data (IDAT)")
    width, height, depth, colour = header
    # A palette becomes BGR (BGRA with transparency); an animated PNG is composed on a
    # BGRA canvas.
    channels = {0: 1, 2: 3, 3: 3, 4: 2, 6: 4}.get(colour, 4)
    if (colour == 3 and b"tRNS" in seen) or b"acTL" in seen:
        channels = 4
    return Header("PNG", width, height, channels, 2 if depth > 8 else 1)


# -- JPEG ------------------------------------------------------------------------------

_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}
_PROGRESSIVE = {0xC2, 0xC6, 0xCA, 0xCE}


def _jpeg(data: bytes, where: str) -> Header:
    """The frame header (SOFn) before the first scan, and an end-of-image marker after it."""
    pos, frame = 2, None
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
        if marker in _SOF and pos + 10 <= len(data):
            precision, height, width, components = struct.unpack_from(">BHHB", data, pos + 4)
            frame = (marker, precision, width, height, components)
        if marker == 0xDA:  # start of scan: entropy-coded data follows
            break
        pos += 2 + length
    if data.rfind(b"\xff\xd9") <= pos:
        raise CalibrationError(f"{where}: JPEG file is truncated (no end-of-image marker);"
                               " copy it again")
    if frame is None:
        raise _damaged(where, "JPEG file has no frame header (SOF) before its image data")
    marker, precision, width, height, components = frame
    # A progressive image keeps every DCT coefficient (2 bytes a sample) until the end.
    sample = 2 if precision > 8 or marker in _PROGRESSIVE else 1
    return Header("JPEG", width, height, max(components, 1), sample)


# -- JPEG 2000 -------------------------------------------------------------------------

def _siz(data: bytes, pos: int, where: str) -> Header:
    """A codestream's SIZ marker segment at ``pos`` (after SOC): the image area and the
    components; OpenJPEG holds every sample as a 32-bit integer."""
    if data[pos:pos + 4] != b"\xff\x4f\xff\x51" or pos + 42 > len(data):
        raise _damaged(where, "JPEG 2000 file has no image size (SIZ) where it should")
    x, y, x0, y0 = struct.unpack_from(">IIII", data, pos + 8)
    components = struct.unpack_from(">H", data, pos + 40)[0]
    return Header("JPEG 2000", max(x - x0, 0), max(y - y0, 0), max(components, 1), 4)


def _jp2(data: bytes, where: str) -> Header:
    if data.startswith(b"\xff\x4f"):
        return _siz(data, 0, where)
    pos = 0
    while pos + 8 <= len(data):  # boxes: the codestream is in 'jp2c'
        length, kind = struct.unpack_from(">I4s", data, pos)
        head = 8
        if length == 1 and pos + 16 <= len(data):
            length, head = struct.unpack_from(">Q", data, pos + 8)[0], 16
        if kind == b"jp2c":
            return _siz(data, pos + head, where)
        if length < head:
            break
        pos += length
    raise _damaged(where, "JPEG 2000 file has no codestream (jp2c)")


# -- BMP, Sun raster, GIF, WebP ---------------------------------------------------------

def _bmp(data: bytes, where: str) -> Header:
    if len(data) < 30:
        raise _damaged(where, "BMP file is shorter than its header")
    info = struct.unpack_from("<I", data, 14)[0]
    if info == 12:  # OS/2 BITMAPCOREHEADER
        width, height, _, bits = struct.unpack_from("<HHHH", data, 18)
    else:
        width, height = struct.unpack_from("<ii", data, 18)
        bits = struct.unpack_from("<H", data, 28)[0]
    return Header("BMP", abs(width), abs(height), 4 if bits == 32 else 3)


def _sun_raster(data: bytes, where: str) -> Header:
    if len(data) < 32:
        raise _damaged(where, "Sun raster file is shorter than its header")
    width, height, depth = struct.unpack_from(">III", data, 4)
    return Header("Sun raster", width, height, 4 if depth == 32 else 3)


def _gif(data: bytes, where: str) -> Header:
    """The logical screen, or the first frame where it reaches past it (BGRA canvas)."""
    if len(data) < 13:
        raise _damaged(where, "GIF file is shorter than its header")
    width, height, flags = struct.unpack_from("<HHB", data, 6)
    pos = 13 + (3 << ((flags & 7) + 1) if flags & 0x80 else 0)
    while pos < len(data):
        block = data[pos]
        if block == 0x2C and pos + 10 <= len(data):
            left, top, w, h = struct.unpack_from("<HHHH", data, pos + 1)
            width, height = max(width, left + w), max(height, top + h)
            break
        if block != 0x21 or pos + 2 > len(data):
            break
        pos += 2  # an extension: its sub-blocks until an empty one
        while pos < len(data) and data[pos]:
            pos += data[pos] + 1
        pos += 1
    # The decoder's canvases and frame hold about 10 bytes a pixel (measured).
    return Header("GIF", width, height, 4, 2)


def _webp(data: bytes, where: str) -> Header:
    """The canvas (VP8X) or the bitstream's own size (VP8L, VP8); decoded to BGRA."""
    kind = data[12:16]
    body = 20
    if kind == b"VP8X" and len(data) >= body + 10:
        w = int.from_bytes(data[body + 4:body + 7], "little") + 1
        h = int.from_bytes(data[body + 7:body + 10], "little") + 1
        return Header("WebP", w, h, 4)
    if kind == b"VP8L" and len(data) >= body + 5 and data[body] == 0x2F:
        bits = int.from_bytes(data[body + 1:body + 5], "little")
        return Header("WebP", (bits & 0x3FFF) + 1, ((bits >> 14) & 0x3FFF) + 1, 4)
    if kind == b"VP8 " and len(data) >= body + 10 and data[body + 3:body + 6] == b"\x9d\x01\x2a":
        w, h = struct.unpack_from("<HH", data, body + 6)
        return Header("WebP", w & 0x3FFF, h & 0x3FFF, 4)
    raise _damaged(where, "WebP file has no image size (VP8X, VP8L or VP8 chunk)")


# -- TIFF ------------------------------------------------------------------------------

#: TIFF field types: bytes per value.
_TIFF_SIZES = {1: 1, 2: 1, 3: 2, 4: 4, 5: 8, 6: 1, 7: 1, 8: 2, 9: 4, 10: 8, 11: 4, 12: 8,
               16: 8, 17: 8, 18: 8}
_TIFF_CODES = {1: "B", 3: "H", 4: "I", 6: "b", 8: "h", 9: "i", 16: "Q", 17: "q", 18: "Q"}


def _tiff(data: bytes, where: str) -> Header:
    """The first directory's width, height, samples and bits (TIFF and BigTIFF)."""
    order = "<" if data[:2] == b"II" else ">"
    big = struct.unpack_from(order + "H", data, 2)[0] == 43
    try:
        if big:
            ifd = struct.unpack_from(order + "Q", data, 8)[0]
            count = struct.unpack_from(order + "Q", data, ifd)[0]
            entry, first, inline = 20, ifd + 8, 8
        else:
            ifd = struct.unpack_from(order + "I", data, 4)[0]
            count = struct.unpack_from(order + "H", data, ifd)[0]
            entry, first, inline = 12, ifd + 2, 4
        fields = {}
        for k in range(min(count, 4096)):
            pos = first + k * entry
            tag, kind = struct.unpack_from(order + "HH", data, pos)
            n = struct.unpack_from(order + ("Q" if big else "I"), data, pos + 4)[0]
            if tag not in (256, 257, 258, 277) or kind not in _TIFF_CODES or n == 0:
                continue
            at = pos + (12 if big else 8)
            if n * _TIFF_SIZES[kind] > inline:
                at = struct.unpack_from(order + ("Q" if big else "I"), data, at)[0]
            fields[tag] = struct.unpack_from(order + _TIFF_CODES[kind] * min(n, 64), data, at)
    except struct.error:
        raise _damaged(where, "TIFF file is truncated inside its first directory") from None
    if 256 not in fields or 257 not in fields:
        raise _damaged(where, "TIFF file has no image width or length")
    samples = max(fields.get(277, (1,))[0], 1)
    bits = max(fields.get(258, (1,)))
    # libtiff's RGBA path (for what OpenCV cannot read directly) holds 4 bytes a pixel.
    return Header("TIFF", fields[256][0], fields[257][0], max(samples, 4),
                  max(1, (bits + 7) // 8))


# -- PNM, PAM, PFM, Radiance HDR ---------------------------------------------------------

def _tokens(data: bytes, count: int, start: int = 2) -> list[bytes]:
    """The first ``count`` tokens of a Netpbm header (comments skipped)."""
    tokens: list[bytes] = []
    for line in data[start:4096].split(b"\n"):
        tokens += line.split(b"#")[0].split()
        if len(tokens) >= count:
            break
    return tokens[:count]


def _whole(tokens: list[bytes], where: str, fmt: str) -> list[int]:
    try:
        return [int(t) for t in tokens]
    except ValueError:
        raise _damaged(where, f"{fmt} header's size is not a number") from None


def _pnm(data: bytes, where: str) -> Header:
    kind = data[1:2]
    bitmap = kind in b"14"
    tokens = _tokens(data, 2 if bitmap else 3)
    if len(tokens) < (2 if bitmap else 3):
        raise _damaged(where, "PNM header is truncated")
    width, height, *maxval = _whole(tokens, where, "PNM")
    sample = 2 if maxval and maxval[0] > 255 else 1
    return Header("PNM", width, height, 3 if kind in b"36" else 1, sample)


def _pam(data: bytes, where: str) -> Header:
    fields = {}
    for line in data[3:4096].split(b"\n"):
        words = line.split(b"#")[0].split()
        if words and words[0] == b"ENDHDR":
            break
        if len(words) >= 2:
            fields[words[0]] = words[1]
    try:
        width, height = int(fields[b"WIDTH"]), int(fields[b"HEIGHT"])
        depth, maxval = int(fields.get(b"DEPTH", 1)), int(fields.get(b"MAXVAL", 255))
    except (KeyError, ValueError):
        raise _damaged(where, "PAM header has no WIDTH and HEIGHT") from None
    return Header("PAM", width, height, max(depth, 1), 2 if maxval > 255 else 1)


def _pfm(data: bytes, where: str) -> Header:
    tokens = _tokens(data, 2)
    if len(tokens) < 2:
        raise _damaged(where, "PFM header is truncated")
    width, height = _whole(tokens, where, "PFM")
    return Header("PFM", width, height, 3 if data[1:2] == b"F" else 1, 4)


_HDR_SIZE = re.compile(rb"[-+][XY] +(\d{1,10}) +[-+][XY] +(\d{1,10})")


def _hdr(data: bytes, where: str) -> Header:
    """The resolution line after the header's empty line; decoded to 3 floats a pixel."""
    end = data.find(b"\n\n", 0, 65536)
    line = data[end + 2:end + 64].split(b"\n")[0] if end >= 0 else b""
    m = _HDR_SIZE.match(line)
    if m is None:
        raise _damaged(where, "Radiance HDR file has no resolution line after its header")
    rows, columns = int(m[1]), int(m[2])
    if line.lstrip(b"-+")[:1] == b"X":
        rows, columns = columns, rows
    return Header("HDR", columns, rows, 3, 4)


_READERS = (
    (lambda d: d.startswith(PNG_SIGNATURE), _png),
    (lambda d: d.startswith(b"\xff\xd8"), _jpeg),
    (lambda d: d.startswith((JP2_SIGNATURE, b"\xff\x4f\xff\x51")), _jp2),
    (lambda d: d.startswith(b"BM"), _bmp),
    (lambda d: d[:4] in (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+"), _tiff),
    (lambda d: d[:4] == b"RIFF" and d[8:12] == b"WEBP", _webp),
    (lambda d: len(d) > 2 and d[:1] == b"P" and d[1:2] in b"123456", _pnm),
    (lambda d: d.startswith(b"P7"), _pam),
    (lambda d: d[:2] in (b"PF", b"Pf"), _pfm),
    (lambda d: d.startswith((b"#?RADIANCE", b"#?RGBE")), _hdr),
    (lambda d: d.startswith(b"\x59\xa6\x6a\x95"), _sun_raster),
    (lambda d: d[:6] in (b"GIF87a", b"GIF89a"), _gif),
)

__all__ = ["ACCEPTED", "Header", "UnreadFormat", "read_header"]

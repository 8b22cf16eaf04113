"""Issue 20's hostile inputs, for the tests and the fuzzers (tests/fuzzing.py): image
files whose header declares more than their data holds (decompression bombs) in every
format OpenCV decodes, and documents that a lenient parser would take (duplicate keys,
booleans for numbers, lone surrogates, NUL bytes, YAML 1.1 number forms, names that need
Unicode normalisation)."""

from __future__ import annotations

import json
import random
import re
import struct
import unicodedata
import zlib
from pathlib import Path

# -- image headers that declare more than they hold ------------------------------------


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def deflated_zeros(count: int, step: int = 1 << 24) -> bytes:
    """zlib data of ``count`` zero bytes, made in pieces (1 GB gives about 1 MB)."""
    out, z, zeros = [], zlib.compressobj(9), bytes(min(step, count))
    left = count
    while left > 0:
        out.append(z.compress(zeros[:min(step, left)]))
        left -= step
    return b"".join(out) + z.flush()


def png(width: int, height: int, depth: int = 16, colour: int = 6, body: bytes = b"") -> bytes:
    """A PNG whose IHDR says ``width`` x ``height`` (16-bit RGBA by default) and whose
    image data is ``body`` (a few zero bytes when not given): valid chunks, no pixels."""
    ihdr = struct.pack(">IIBBBBB", width, height, depth, colour, 0, 0, 0)
    palette = _chunk(b"PLTE", bytes(range(48))) if colour == 3 else b""
    return b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", ihdr) + palette + _chunk(
        b"IDAT", body or zlib.compress(b"\x00" * 64)) + _chunk(b"IEND", b"")


def jpeg(width: int, height: int, components: int = 3, progressive: bool = False) -> bytes:
    sof = 0xC2 if progressive else 0xC0
    frame = struct.pack(">BHHB", 8, height, width, components) + b"".join(
        bytes([k + 1, 0x11, 0]) for k in range(components))
    return (b"\xff\xd8" + bytes([0xFF, sof]) + struct.pack(">H", len(frame) + 2) + frame
            + b"\xff\xda\x00\x08\x01\x01\x00\x00\x3f\x00" + b"\x00" * 64 + b"\xff\xd9")


def tiff(width: int, height: int, samples: int = 1, bits: int = 8, big: bool = False,
         body: bytes | None = None) -> bytes:
    """A little-endian TIFF (or BigTIFF) of one deflated strip; ``body`` defaults to a
    few zero bytes (give :func:`deflated_zeros` of the whole image for a real bomb)."""
    body = zlib.compress(b"\x00" * 64) if body is None else body
    tags = [(256, 4, width), (257, 4, height), (258, 3, bits), (259, 3, 8),
            (262, 3, 2 if samples >= 3 else 1), (273, 4, 0), (277, 3, samples),
            (278, 4, height), (279, 4, len(body))]
    if big:
        head, entry, count = b"II+\x00\x08\x00\x00\x00" + struct.pack("<Q", 16), "<HHQQ", "<Q"
        first = 16
    else:
        head, entry, count = b"II*\x00" + struct.pack("<I", 8), "<HHII", "<H"
        first = 8
    size = struct.calcsize(entry)
    data_at = first + struct.calcsize(count) + size * len(tags) + (8 if big else 4)
    fields = b"".join(struct.pack(entry, tag, 16 if big and kind == 4 else kind, 1,
                                  data_at if tag == 273 else value)
                      for tag, kind, value in tags)
    return head + struct.pack(count, len(tags)) + fields + bytes(8 if big else 4) + body


def webp(width: int, height: int, kind: str = "VP8L") -> bytes:
    if kind == "VP8X":
        chunk = b"VP8X" + struct.pack("<I", 10) + b"\x10\x00\x00\x00" + \
            (width - 1).to_bytes(3, "little") + (height - 1).to_bytes(3, "little")
    else:
        bits = (width - 1) | ((height - 1) << 14) | (1 << 28)
        payload = b"\x2f" + bits.to_bytes(4, "little") + b"\x00" * 64
        chunk = b"VP8L" + struct.pack("<I", len(payload)) + payload
    return b"RIFF" + struct.pack("<I", 4 + len(chunk)) + b"WEBP" + chunk


def hdr(width: int, height: int) -> bytes:
    return (b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n" + f"-Y {height} +X {width}\n".encode()
            + b"\x02\x02" + b"\x00" * 64)


def pam(width: int, height: int, depth: int = 4, maxval: int = 65535) -> bytes:
    return (f"P7\nWIDTH {width}\nHEIGHT {height}\nDEPTH {depth}\nMAXVAL {maxval}\n"
            "TUPLTYPE RGB_ALPHA\nENDHDR\n").encode() + b"\x00" * 64


def pnm(width: int, height: int, kind: str = "6", maxval: int = 65535) -> bytes:
    return f"P{kind}\n{width} {height}\n{maxval}\n".encode() + b"\x00" * 64


def pfm(width: int, height: int) -> bytes:
    return f"PF\n{width} {height}\n-1.0\n".encode() + b"\x00" * 64


def bmp(width: int, height: int, bits: int = 32) -> bytes:
    info = struct.pack("<IiiHHIIiiII", 40, width, height, 1, bits, 0, 0, 2835, 2835, 0, 0)
    return b"BM" + struct.pack("<IHHI", 54 + 64, 0, 0, 54) + info + b"\x00" * 64


def sun_raster(width: int, height: int) -> bytes:
    return struct.pack(">IIIIIIII", 0x59A66A95, width, height, 24, 0, 1, 0, 0) + b"\x00" * 64


def gif(width: int, height: int) -> bytes:
    screen = b"GIF89a" + struct.pack("<HHBBB", width, height, 0, 0, 0)
    return screen + b"\x2c" + struct.pack("<HHHHB", 0, 0, width, height, 0) + \
        b"\x02\x02\x44\x01\x00\x3b"


def jpeg2000(width: int, height: int, components: int = 3) -> bytes:
    siz = struct.pack(">HHIIIIIIIIH", 38 + 3 * components, 0, width, height, 0, 0, width,
                      height, 0, 0, components) + b"\x07\x01\x01" * components
    return b"\xff\x4f\xff\x51" + siz + b"\xff\xd9"


#: One bomb per format: (name, bytes) declaring about 1e9 decoded bytes or more, none
#: over a few hundred bytes of data.
BOMBS = {
    "png": lambda: png(10_000, 10_000), "png-palette": lambda: png(20_000, 5_000, 8, 3),
    "jpeg": lambda: jpeg(10_000, 10_000), "jpeg-progressive": lambda: jpeg(9_000, 9_000, 3, True),
    "tiff": lambda: tiff(32_000, 32_000), "bigtiff": lambda: tiff(9_000, 9_000, 4, 16, True),
    "webp": lambda: webp(16_383, 16_383), "webp-vp8x": lambda: webp(16_383, 16_383, "VP8X"),
    "hdr": lambda: hdr(9_000, 9_000), "pam": lambda: pam(9_000, 9_000),
    "pnm": lambda: pnm(9_000, 9_000), "pfm": lambda: pfm(9_000, 9_000),
    "bmp": lambda: bmp(9_000, 9_000), "sun-raster": lambda: sun_raster(9_999, 9_999),
    "gif": lambda: gif(9_000, 9_000), "jpeg2000": lambda: jpeg2000(9_000, 9_000),
}
#: Formats OpenCV decodes whose header is not read: refused before decoding.
UNREAD = {"openexr": b"\x76\x2f\x31\x01" + b"\x00" * 64,
          "avif": b"\x00\x00\x00\x1cftypavif" + b"\x00" * 64}


def mutate_bomb(folder: Path, rng: random.Random) -> str:
    """An image replaced by a bomb of one format (or a format whose header is not read)."""
    images = sorted(p for p in folder.rglob("*") if p.suffix.lower() in
                    (".png", ".jpg", ".tif", ".tiff", ".bmp", ".pgm", ".ppm") and p.is_file()
                    and not p.is_symlink())
    if not images:
        return "bomb:none"
    path = rng.choice(images)
    name = rng.choice(sorted(BOMBS) + sorted(UNREAD))
    path.write_bytes(BOMBS[name]() if name in BOMBS else UNREAD[name])
    return f"bomb:{name}:{path.name}"


# -- documents a lenient parser would take ---------------------------------------------

_KEY = re.compile(r'"([A-Za-z_][A-Za-z0-9_]*)"\s*:\s*')


def duplicate_json_key(text: str, rng: random.Random) -> str | None:
    """The text with one key of an object written a second time, before the first, with
    another value (a lenient parser keeps the second)."""
    keys = list(_KEY.finditer(text))
    if not keys:
        return None
    m = rng.choice(keys)
    value = rng.choice(['0', '"other"', "[[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]",
                        "null", "{}"])
    return text[:m.start()] + f'"{m[1]}": {value}, ' + text[m.start():]


def with_booleans(doc, rng: random.Random):
    """A JSON document with one number inside a list (a matrix row, a corner) made a
    boolean; None when it holds no such number."""
    slots = []

    def walk(node):
        if isinstance(node, list):
            for k, v in enumerate(node):
                if isinstance(v, (int, float)) and not isinstance(v, bool):
                    slots.append((node, k))
                else:
                    walk(v)
        elif isinstance(node, dict):
            for v in node.values():
                walk(v)

    walk(doc)
    if not slots:
        return None
    node, k = rng.choice(slots)
    node[k] = rng.choice([True, False])
    return doc


def with_surrogate(text: str, rng: random.Random) -> str | None:
    """A JSON text with a string value's content replaced by a lone surrogate escape."""
    strings = list(re.finditer(r':\s*"([^"\\]*)"', text))
    if not strings:
        return None
    m = rng.choice(strings)
    escape = rng.choice(["\\ud800", "\\udfff", "x\\udc80y"])
    return text[:m.start(1)] + escape + text[m.end(1):]


def with_nul(text: str, rng: random.Random) -> str:
    """A text with a NUL character put inside (a JSON one as an escape in a string, or
    raw anywhere)."""
    pos = rng.randrange(len(text) + 1)
    return text[:pos] + "\x00" + text[pos:]


#: Number forms YAML 1.1 reads that ViSP never writes (what PyYAML made of them).
YAML11_NUMBERS = ["1_0", "0x10", "1:30", "0o17", "017", "0b101", "+.5e3_0", "1__0.5", "0x_1"]


def yaml11_number(text: str, rng: random.Random) -> str | None:
    numbers = list(re.finditer(r"(?<![\w.])-?\d+(?:\.\d+)?(?:e[-+]?\d+)?(?![\w.])", text))
    if not numbers:
        return None
    m = rng.choice(numbers)
    return text[:m.start()] + rng.choice(YAML11_NUMBERS) + text[m.end():]


#: A camera name with a letter that has two Unicode forms (NFC: one code point; NFD: e and
#: a combining accent).
NFC_NAME = "cam\u00e9ra0"


def decomposed(name: str) -> str:
    """``name`` in NFD (é as e + combining acute): the same name to a reader, other bytes."""
    return unicodedata.normalize("NFD", name)


def mutate_strict(folder: Path, rng: random.Random) -> str:
    """One of the lenient-parser families on a JSON, YAML or text file of the dataset."""
    files = sorted(p for p in folder.rglob("*") if p.is_file() and not p.is_symlink()
                   and p.suffix in (".json", ".yaml", ".yml", ".samples", ".csv", ".txt"))
    if not files:
        return "strict:none"
    path = rng.choice(files)
    text = path.read_text(encoding="utf-8", errors="surrogateescape")
    how = rng.choice(["duplicate-key", "boolean", "surrogate", "nul", "yaml11", "nfd-name"])
    new = None
    if how == "duplicate-key" and path.suffix == ".json":
        new = duplicate_json_key(text, rng)
    elif how == "duplicate-key" and path.suffix in (".yaml", ".yml", ".samples"):
        lines = text.splitlines()
        keyed = [k for k, line in enumerate(lines) if re.match(r"\s*[A-Za-z_]+:", line)]
        if keyed:
            k = rng.choice(keyed)
            lines.insert(k, lines[k])
            new = "\n".join(lines) + "\n"
    elif how == "boolean" and path.suffix == ".json":
        try:
            doc = with_booleans(json.loads(text), rng)
        except ValueError:
            doc = None
        new = None if doc is None else json.dumps(doc)
    elif how == "surrogate" and path.suffix == ".json":
        new = with_surrogate(text, rng)
    elif how == "yaml11" and path.suffix in (".yaml", ".yml", ".samples"):
        new = yaml11_number(text, rng)
    elif how == "nfd-name" and path.suffix == ".json" and '"camera0"' in text:
        first = text.index('"camera0"')  # one place named in NFC, the others in NFD
        new = text[:first] + f'"{NFC_NAME}"' + text[first + 9:]
        new = new.replace('"camera0"', f'"{decomposed(NFC_NAME)}"')
    if new is None:
        how, new = "nul", with_nul(text, rng)
    path.write_text(new, encoding="utf-8", errors="surrogateescape")
    return f"strict:{how}:{path.name}"


# -- running rwhe as a user does, under limits -----------------------------------------

#: The child of :func:`rwhe_measured`: runs ``rwhe`` (as ``python -m rwhe_graph.app.cli``
#: does) and writes its peak resident memory (bytes) to the file given first.
#: Issue 20's wrong stops.
#: (One wrong translation is benchmarks/consistency.py's: in these seeds' Shah-style
#: poses, a degree of rotation noise on half-metre arms, it hides in the pitch's noise.)
STOP_MISTAKES = ("shuffled", "transposed", "inverted", "reversed")


def mutate_stops(folder: Path, rng: random.Random) -> str:
    """Robot poses that do not go with their images in a native dataset.json: a third of
    the stops shuffled among themselves, transposed or inverted, or all of them reversed:
    ``stops:<mistake>:<stops made wrong>``; the contract (fuzzing.check_named): refused,
    or those stops named."""
    import numpy as np

    path = folder / "dataset.json"
    if not path.is_file():
        return "stops:none"
    doc = json.loads(path.read_text())
    stops = [s for s in doc.get("stops", []) if isinstance(s, dict) and "hand_T_base" in s]
    if len(stops) != len(doc.get("stops", [])) or len(stops) < 10:
        return "stops:none"
    n, mistake = len(stops), rng.choice(STOP_MISTAKES)
    poses = [np.array(s["hand_T_base"], float) for s in stops]
    bad = sorted(rng.sample(range(n), max(2, n // 3)))
    if mistake == "shuffled":
        new = list(poses)
        for a, b in zip(bad, bad[1:] + bad[:1]):
            new[a] = poses[b]
    elif mistake in ("transposed", "inverted"):
        new = [p.copy() for p in poses]
        for k in bad:
            if mistake == "transposed":
                new[k][:3, :3] = poses[k][:3, :3].T
            else:
                new[k] = np.linalg.inv(poses[k])
    else:
        new, bad = poses[::-1], list(range(n))
    for s, pose in zip(stops, new):
        s["hand_T_base"] = pose.tolist()
    path.write_text(json.dumps(doc))
    return f"stops:{mistake}:{','.join(map(str, bad))}"


_PEAK_CHILD = """
import atexit, resource, runpy, sys
out = sys.argv.pop(1)
atexit.register(lambda: open(out, "w").write(
    str(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024)))
sys.argv[0] = "rwhe"
runpy.run_module("rwhe_graph.app.cli", run_name="__main__", alter_sys=True)
"""


def _limits(rlimits: dict):
    """A preexec_fn that sets ``{"NOFILE": 20, "AS": bytes, "FSIZE": bytes}``."""
    import resource

    def apply():
        for name, value in rlimits.items():
            kind = getattr(resource, f"RLIMIT_{name}")
            resource.setrlimit(kind, (value, resource.getrlimit(kind)[1]))
    return apply


def environment() -> dict:
    import os

    return dict(os.environ, OPENBLAS_NUM_THREADS="1")


def rwhe(*args, rlimits=None, timeout: float = 180, **popen):
    """``rwhe ARGS`` in a process of its own (``python -m rwhe_graph.app.cli``), under
    ``rlimits`` (see :func:`_limits`); a CompletedProcess of text."""
    import subprocess
    import sys

    if "stdout" not in popen and "stderr" not in popen:
        popen["capture_output"] = True
    return subprocess.run([sys.executable, "-m", "rwhe_graph.app.cli", *map(str, args)],
                          text=True, timeout=timeout, env=environment(),
                          preexec_fn=_limits(rlimits or {}), **popen)


def rwhe_measured(tmp: Path, *args, rlimits=None, timeout: float = 180):
    """:func:`rwhe`, and the process's peak resident memory in bytes (getrusage).  Linux
    keeps a process's peak across exec (a child of this big test process would report
    its size): the run is a child of a shell, which is small."""
    import subprocess
    import sys

    peak = tmp / "peak-rss"
    proc = subprocess.run(["sh", "-c", '"$0" "$@"; exit $?', sys.executable, "-c",
                           _PEAK_CHILD, str(peak), *map(str, args)], capture_output=True,
                          text=True, timeout=timeout, env=environment(),
                          preexec_fn=_limits(rlimits or {}))
    return proc, int(peak.read_text()) if peak.exists() else None


#: Runs ``rwhe`` once per case in one process (the libraries load once): prints
#: {case: [exit code, stderr, stdout]} as JSON.  C-level output would reach the real stderr.
_BATCH_CHILD = """
import contextlib, io, json, sys
from rwhe_graph.app.cli import main
done = {}
for case, args in json.loads(sys.argv[1]):
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            code = main(args)
        except SystemExit as exc:
            code = exc.code
    done[case] = [code, err.getvalue(), out.getvalue()]
print(json.dumps(done))
"""


def rwhe_batch(cases: dict, rlimits=None, timeout: float = 600) -> dict:
    """``{case: args}`` each through the CLI's main in one process of its own (under
    ``rlimits``); {case: (exit code, stderr, stdout)}.  The process's own stderr must stay empty
    (no library noise)."""
    import subprocess
    import sys

    runs = [(case, [str(a) for a in args]) for case, args in cases.items()]
    proc = subprocess.run([sys.executable, "-c", _BATCH_CHILD, json.dumps(runs)],
                          capture_output=True, text=True, timeout=timeout, env=environment(),
                          preexec_fn=_limits(rlimits or {}))
    assert proc.returncode == 0 and not proc.stderr.strip(), proc.stderr[-2000:]
    return {case: tuple(v) for case, v in json.loads(proc.stdout).items()}


def families(what: str) -> list[str]:
    """The mutation families of a fuzz case's description (``bytes``, ``bomb:tiff``,
    ``strict:nul`` ...): what benchmarks/fuzz.py counts."""
    out = []
    for part in what.split("+"):
        head, _, rest = part.partition(":")
        out.append(f"{head}:{rest.partition(':')[0]}" if head in ("strict", "bomb", "stops")
                   else head)
    return out

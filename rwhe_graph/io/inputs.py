"""Reading input files: regular files only, inside the dataset folder, size-bounded.

Every file a run reads goes through :func:`read_bytes` (images, JSON, text layouts):
``os.stat`` first, so that a FIFO, a device or a directory is refused before it is
ever opened (opening a FIFO blocks forever); the file is then opened non-blocking,
checked again on its descriptor and read up to a bound.  File names stay what the OS
gave (str with surrogate escapes for bytes that are not UTF-8, turned back into the
same bytes by ``os.fsencode``), so no name reaches a library that cannot take it
(OpenCV's ``imread`` crashes on such a str: images are decoded from bytes instead).

A dataset's files must lie inside its folder once symlinks are resolved
(:func:`inside`); :func:`reading_policy` (``--allow-outside``) lifts that for those who
mean it.
"""

from __future__ import annotations

import contextlib
import contextvars
import os
import stat
from pathlib import Path

from ..errors import CalibrationError
from ..model import limits
from ..model.checks import shown
from . import oserrors

_ALLOW_OUTSIDE: contextvars.ContextVar[bool] = contextvars.ContextVar("allow_outside",
                                                                      default=False)


@contextlib.contextmanager
def reading_policy(allow_outside: bool = False):
    """Within the block, files outside the dataset folder are accepted when asked."""
    token = _ALLOW_OUTSIDE.set(bool(allow_outside))
    try:
        yield
    finally:
        _ALLOW_OUTSIDE.reset(token)


def outside_allowed() -> bool:
    return _ALLOW_OUTSIDE.get()


def file_kind(mode: int) -> str:
    """What a file that is not a regular file is, for messages."""
    for test, name in ((stat.S_ISREG, "a file"), (stat.S_ISDIR, "a directory"),
                       (stat.S_ISFIFO, "a FIFO (named pipe)"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a regular file"


def regular_file(path, limit: int | None = None, what: str = "file") -> os.stat_result:
    """``os.stat`` of a regular file of at most ``limit`` bytes; CalibrationError otherwise
    (never opens the file)."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        if os.path.lexists(path):
            raise CalibrationError(f"{shown(path)}: broken symbolic link (its target does"
                                   " not exist)") from None
        raise CalibrationError(f"{shown(path)}: no such {what}") from None
    except ValueError:
        raise CalibrationError(f"{shown(path)}: file name has a NUL character") from None
    except OSError as exc:
        raise oserrors.error(exc, path, "read") from None
    if not stat.S_ISREG(st.st_mode):
        raise CalibrationError(f"{shown(path)}: is {file_kind(st.st_mode)}, not a regular"
                               f" {what}")
    if limit is not None and st.st_size > limit:
        raise CalibrationError(f"{shown(path)}: {st.st_size} bytes; a {what} may have at most"
                               f" {limit} ({limit / 2**20:.0f} MiB)")
    return st


def read_bytes(path, limit: int, what: str = "file") -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes."""
    regular_file(path, limit, what)
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0) | \
        getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(path, flags)
    except OSError as exc:
        raise oserrors.error(exc, path, "read") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):  # replaced between stat and open
            raise CalibrationError(f"{shown(path)}: is {file_kind(st.st_mode)}, not a regular"
                                   f" {what}")
        chunks, size = [], 0
        while size <= limit:
            chunk = os.read(fd, min(1 << 20, limit + 1 - size))
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
    except OSError as exc:
        raise oserrors.error(exc, path, "read") from None
    finally:
        os.close(fd)
    if size > limit:
        raise CalibrationError(f"{shown(path)}: more than {limit} bytes; a {what} may have at"
                               f" most {limit}")
    return b"".join(chunks)


def read_text(path, limit: int = limits.MAX_TEXT_BYTES, what: str = "text file") -> str:
    """A UTF-8 text file (a byte-order mark is allowed) without NUL bytes, bounded."""
    data = read_bytes(path, limit, what)
    nul = data.find(b"\x00")
    if nul >= 0:  # a text format holds none; one read as text ends a line or a number
        line = data.count(b"\n", 0, nul) + 1
        raise CalibrationError(f"{shown(path)}: a NUL byte at offset {nul}, line {line}; a"
                               " text file holds none: the file is damaged (or not text),"
                               " copy it again")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise CalibrationError(
            f"{shown(path)}: not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start},"
            f" line {line}); save the file as UTF-8") from None


def inside(folder: Path, path: Path, where) -> Path:
    """``path`` (absolute, or relative to ``folder``), refused unless it resolves inside
    ``folder`` (symlinks followed) or the policy allows outside files.  Returns the path
    as given, joined to the folder."""
    joined = Path(folder) / path
    if outside_allowed():
        return joined
    try:
        real = joined.resolve()
        root = Path(folder).resolve()
    except (OSError, RuntimeError) as exc:  # a symlink loop
        raise CalibrationError(f"{where}: cannot resolve {shown(joined)} ({exc})") from None
    if not real.is_relative_to(root):
        raise CalibrationError(
            f"{where}: {shown(path)} resolves to {shown(real)}, outside the dataset folder"
            f" {shown(root)}; move the file into the folder or pass --allow-outside")
    return joined

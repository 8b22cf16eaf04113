"""What an operating-system error means for the user, and what fixes it.

A write that fails with ENOSPC or EFBIG, a read with EMFILE, a pipe closed by its
reader (EPIPE): each is one :class:`~rwhe_graph.errors.CalibrationError` line that
names the path (or stream) and the fix, instead of an "internal error".  The messages
read the process's limits (``ulimit -n``, ``-f``, ``-v``) so that the fix can name the
number to raise.  Standard library only at the top: the CLI's start-up guard uses it
before anything heavy is loaded.
"""

from __future__ import annotations

import errno
import os
import sys

from ..errors import CalibrationError

try:
    import resource
except ImportError:  # not POSIX: the messages name no limit
    resource = None


def limit(name: str) -> int | None:
    """The soft limit ``resource.RLIMIT_<name>`` (bytes or a count), None when unlimited."""
    if resource is None or not hasattr(resource, f"RLIMIT_{name}"):
        return None
    soft = resource.getrlimit(getattr(resource, f"RLIMIT_{name}"))[0]
    return None if soft == resource.RLIM_INFINITY else soft


def _size(n: int) -> str:
    for unit, scale in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= scale:
            return f"{n / scale:.4g} {unit}"
    return f"{n} bytes"


def fix(code: int | None, action: str = "write") -> str:
    """What to do about an error of ``errno`` ``code`` met while doing ``action``."""
    if code in (errno.ENOSPC, getattr(errno, "EDQUOT", -1)):
        return "free space on that disk (or within your quota) or write elsewhere"
    if code == errno.EFBIG:
        fsize = limit("FSIZE")
        return ("the file-size limit (ulimit -f) is " + _size(fsize) + ": raise it"
                if fsize is not None else "the file system cannot hold a file this large"
                " (ulimit -f is unlimited): write it elsewhere")
    if code == errno.EPIPE:
        return ("the program reading rwhe's output stopped before the end: pipe it into one"
                " that reads everything")
    if code in (errno.EMFILE, errno.ENFILE):
        files = limit("NOFILE")
        now = f" (ulimit -n is {files})" if files is not None else ""
        return f"raise the limit of open files{now}, e.g. ulimit -n 4096, or pass --jobs 1"
    if code in (errno.EACCES, errno.EPERM):
        return "permission denied: change the permissions or use another path"
    if code == errno.EROFS:
        return "the file system is read-only: write elsewhere"
    if code in (errno.ENOMEM, errno.EAGAIN):
        return memory_fix()
    if code == errno.EIO:
        return "the disk or device failed: check it and copy the files again"
    if code == errno.ENAMETOOLONG:
        return "give a shorter name"
    if code == errno.EBADF:
        return "it is closed (>&-): give it somewhere to write, e.g. > /dev/null"
    return f"check that you can {action} it"


def memory_fix() -> str:
    """What to do when memory (or a process, a thread) could not be had."""
    space = limit("AS")
    if space is not None:
        return (f"the address-space limit (ulimit -v) is {_size(space)}: raise it (ulimit -v"
                " unlimited), or use fewer --jobs and smaller images")
    return "free memory (close other programs), or use fewer --jobs and smaller images"


def describe(exc: OSError, path=None, action: str | None = "write") -> str:
    """``PATH: cannot ACTION (reason); fix`` for an OSError; the path is the error's own
    when none is given (and left out when neither names one), and without ``action``
    (not known where the error was met) the reason stands alone."""
    from ..model.checks import shown  # here: the CLI's start-up guard imports this module

    path = path if path is not None else exc.filename
    reason = exc.strerror or type(exc).__name__
    head = f"{shown(path)}: " if path not in (None, "") else ""
    said = f"cannot {action} ({reason})" if action else reason
    return f"{head}{said}; {fix(exc.errno, action or 'use')}"


def error(exc: OSError, path=None, action: str = "write") -> CalibrationError:
    """:func:`describe` as a CalibrationError (``raise error(exc, path) from None``)."""
    return CalibrationError(describe(exc, path, action))


def silence_stdout() -> None:
    """Point file descriptor 1 at /dev/null once stdout has failed, so that the
    interpreter's last flush at exit adds no "Exception ignored" lines (only when
    ``sys.stdout`` is that descriptor: not a test's captured stream)."""
    try:
        if sys.stdout.fileno() != 1:
            return
        fd = os.open(os.devnull, os.O_WRONLY)
        os.dup2(fd, 1)
        os.close(fd)
    except (OSError, ValueError, AttributeError):
        pass


class Stream:
    """A text stream (stdout) whose write errors become a CalibrationError naming it.

    Everything else is the wrapped stream's.
    """

    def __init__(self, stream, name: str):
        self._stream, self._name = stream, name

    def write(self, text):
        try:
            return self._open().write(text)
        except OSError as exc:
            raise StreamError(describe(exc, self._name)) from None

    def flush(self):
        if self._stream is None:  # nothing was written (write raised)
            return None
        try:
            return self._stream.flush()
        except OSError as exc:
            raise StreamError(describe(exc, self._name)) from None

    def _open(self):
        """The stream; Python gives None for one the shell closed (``>&-``)."""
        if self._stream is None:
            raise OSError(errno.EBADF, os.strerror(errno.EBADF))
        return self._stream

    def __getattr__(self, name):
        return getattr(self._stream, name)


class StreamError(CalibrationError):
    """stdout could not be written; the CLI silences it after its error line."""


__all__ = ["Stream", "StreamError", "describe", "error", "fix", "limit", "memory_fix",
           "silence_stdout"]

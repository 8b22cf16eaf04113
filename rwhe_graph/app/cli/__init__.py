"""The ``rwhe`` command.  Known errors become one line on stderr and exit status 2.

:func:`main` is the entry point and guards everything, the imports and the parser's
build included (they load gtsam, OpenCV and rerun: seconds, and most of the memory):
Ctrl-C at any moment ends with ``rwhe: error: interrupted`` and exit status 130, a
failed import or allocation with one line that says which limit to raise, never a
traceback.  This module imports only the standard library and light modules of
rwhe_graph at its top, so that the guard is in place within milliseconds of the start.
The parser and the run of a command: :mod:`.dispatch`.
"""

from __future__ import annotations

import atexit
import os
import signal
import sys

from ...errors import CalibrationError
from ...io import oserrors, signals
from ...model import limits


def main(argv: list[str] | None = None) -> int:
    """Run ``rwhe ARGV``; returns the exit status (0, 1 for findings, 2 for errors, 130
    when interrupted)."""
    entry = argv is None  # the process's own command (not a test calling main)
    argv = sys.argv[1:] if argv is None else list(argv)
    given = sys.stdout
    code = 2
    if entry:
        atexit.register(_blocked_to_the_end)  # first registered: the last to run
        signals.note_interrupts()
    try:
        for stream in (sys.stdout, sys.stderr):  # names the OS gave as bytes print as \xff
            if hasattr(stream, "reconfigure"):
                stream.reconfigure(errors="backslashreplace")
        # A full disk or a closed pipe on stdout is one line naming stdout.
        sys.stdout = oserrors.Stream(given, "stdout")
        _check_limits()
        from .dispatch import run

        code = run(argv)
    except KeyboardInterrupt:
        code = fail("interrupted", 130)
    except CalibrationError as exc:  # raised before the command ran (--help to /dev/full)
        code = fail(str(exc), 2, isinstance(exc, oserrors.StreamError))
    except Exception as exc:  # before the command ran: loading the libraries, the parser
        if signals.interrupted(exc):  # Ctrl-C inside a library's C initialisation
            code = fail("interrupted", 130)
        elif isinstance(exc, MemoryError):
            code = fail(f"out of memory while starting; {oserrors.memory_fix()}", 2)
        elif isinstance(exc, ImportError):
            code = fail(_import_failure(exc), 2)
        elif isinstance(exc, OSError):
            code = fail(oserrors.describe(exc, action=None), 2)
        else:
            code = fail(f"internal error while starting ({type(exc).__name__}: {exc}); report"
                         " it", 2)
    finally:
        if isinstance(sys.stdout, oserrors.Stream):
            sys.stdout = given
        if entry:
            _late_interrupts()
        # CPython notes a KeyboardInterrupt that passed through exec() of a string
        # (dataclasses and namedtuples build their methods so) and, caught or not, ends
        # the process by SIGINT instead of our exit status; evaluating a string resets it.
        exec("None")
    return code



def _check_limits() -> None:
    """Below :data:`~rwhe_graph.model.limits.MIN_ADDRESS_SPACE` or MIN_OPEN_FILES the
    libraries fail while loading (OpenBLAS exits, OpenCV crashes, rerun's runtime aborts)
    in ways no handler sees: refuse first."""
    space = oserrors.limit("AS")
    if space is not None and space < limits.MIN_ADDRESS_SPACE:
        raise CalibrationError(
            f"the address-space limit (ulimit -v) is {space // 1024} KiB; rwhe needs at least"
            f" {limits.MIN_ADDRESS_SPACE // 1024} KiB to load its libraries: raise it (ulimit"
            " -v unlimited)")
    files = oserrors.limit("NOFILE")
    if files is not None and files < limits.MIN_OPEN_FILES:
        raise CalibrationError(
            f"the limit of open files (ulimit -n) is {files}; rwhe needs at least"
            f" {limits.MIN_OPEN_FILES}: raise it (ulimit -n 4096)")


def _import_failure(exc: ImportError) -> str:
    """A library that could not be loaded: out of address space, or not installed."""
    name = exc.name or "a library"
    reason = " ".join(str(exc).split())
    if "failed to map" in reason or "cannot allocate" in reason.lower():
        return f"cannot load {name} ({reason}); {oserrors.memory_fix()}"
    return (f"cannot load {name} ({reason}); reinstall rwhe-graph (pip install --force-reinstall"
            " rwhe-graph)")


def fail(message: str, code: int = 2, stdout_failed: bool = False) -> int:
    """The one error line on stderr (a stderr that cannot be written is let be); returns
    ``code``, the exit status that goes with it."""
    if stdout_failed:
        oserrors.silence_stdout()
    try:
        print("rwhe: error: " + " ".join(message.split()), file=sys.stderr, flush=True)
    except (OSError, ValueError):
        pass
    return code


def _late_interrupts() -> None:
    """After the run, while the interpreter exits (its at-exit hooks join worker processes
    and threads): Ctrl-C ends it at once with the one line and 130, not a traceback of
    those hooks."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        return
    try:
        signal.signal(signal.SIGINT, _interrupted_at_exit)
    except (ValueError, OSError):
        pass


def _blocked_to_the_end() -> None:
    """The last at-exit hook: from here the interpreter only tears itself down, and puts
    the default SIGINT back on the way; a Ctrl-C then ended the process by the signal
    (status -2, no line) after its outputs were complete.  Blocked, it is not delivered."""
    try:
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    except (AttributeError, OSError, ValueError):  # not POSIX
        pass


def _interrupted_at_exit(signum, frame) -> None:
    try:
        sys.stdout.flush()
    except (OSError, ValueError, AttributeError):
        pass
    # Straight to the descriptor: while the interpreter exits, sys.stderr may be gone
    # already (the line was lost, the status 130 alone).
    try:
        os.write(2, b"rwhe: error: interrupted\n")
    except OSError:
        pass
    os._exit(130)


__all__ = ["main"]

"""The ``rwhe`` parser and the run of one command, its errors each made one line.

One module per command (``calibrate``, ``validate``, ``export``, ``calibrate_many``,
``suggest``, ``view``, ``compare``, ``experiment``, ``simulate``, ``check``, ``convert``), each with
``add_parser(sub, recording_flags)`` and ``run(args)``, glue over a library call; what
several share is in :mod:`.common`.  Start-up: these modules import only the standard
library and :mod:`rwhe_graph.errors` at their top, and each ``run`` imports the library
it calls, so a command loads only what it runs; rerun is imported only to record.  The
parser builds in full only the command being run (its choices and help come from the
registries, ``--method`` from :data:`rwhe_graph.methods.METHODS`, which load gtsam and
OpenCV); the others get their one help line, so ``rwhe --help`` and ``--version`` load
neither.

Outputs: ``-o/--output FILE`` where a command writes one file, ``--output-dir DIR`` where
it writes several; recordings go where rerun's own flags (``--save``, ``--connect``,
``--serve``, ``--stdout``) or ``--rerun FILE`` / ``--rerun-spawn`` say.
"""

from __future__ import annotations

import argparse
import sys
import warnings

from ...errors import CalibrationError
from ...io import oserrors, signals
from ...io.signals import Terminated
from . import (
    calibrate,
    calibrate_many,
    check,
    compare,
    convert,
    experiment,
    export,
    fail,  # the start-up guard's: one line for every error
    simulate,
    suggest,
    validate,
    view,
)

#: The subcommands, in the order ``rwhe --help`` lists them.
COMMANDS = (calibrate, validate, export, calibrate_many, suggest, view, compare, experiment,
            simulate, check, convert)
#: Subcommands that can write a rerun recording.
RECORDING_COMMANDS = tuple(c.NAME for c in COMMANDS if c.RECORDING)
#: Arguments that name a file or a folder: an empty one would be the current folder (a
#: dataset) or nothing at all (``-o ''`` wrote nothing and exited 0).
PATH_ARGUMENTS = {"dataset": "the dataset", "root": "DIR", "out_dir": "OUT",
                  "output": "-o/--output", "output_dir": "--output-dir", "rerun": "--rerun",
                  "save": "--save"}


class _Parser(argparse.ArgumentParser):
    """argparse with the one-line error of every other failure (exit status 2)."""

    def error(self, message):
        self.exit(2, f"rwhe: error: {message} (see {self.prog} --help)\n")


def build_parser(recording_flags_for: str | None = None,
                 only: str | None = None) -> argparse.ArgumentParser:
    """The ``rwhe`` parser; rerun's own flags are added to ``recording_flags_for`` only.
    ``only``: the command being run gets its arguments and the others their one help line
    (their arguments take the registries, which load gtsam and OpenCV: ``rwhe --help``
    and ``--version`` need none); None: every command in full."""
    from ... import __version__

    parser = _Parser(prog="rwhe", description="Robot-world hand-eye(s) calibration"
                                     " on a gtsam factor graph (Tabb & Ahmad Yousef 2017).")
    parser.add_argument("--version", action="version", version=f"rwhe {__version__}")
    parser.add_argument("--debug", action="store_true",
                        help="show the traceback of an unexpected error")
    parser.add_argument("-v", "--verbose", action="store_true",
                        help="say more: each stage's time, and auto's held-out table in full")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in COMMANDS:
        if only is None or only == command.NAME:
            command.add_parser(sub, recording_flags_for == command.NAME)
        else:
            sub.add_parser(command.NAME, help=command.HELP)
    return parser


def _command_of(argv: list[str]) -> str | None:
    return next((a for a in argv if not a.startswith("-")), None)


def _check_paths(args) -> None:
    """An empty file or folder name is refused: it means the current folder or nothing."""
    for dest, flag in PATH_ARGUMENTS.items():
        if getattr(args, dest, None) == "":
            raise CalibrationError(f"{flag}: empty name; give a file or folder name")


def run(argv: list[str]) -> int:
    """Parse ``argv`` and run the command; every error becomes one line (see
    :func:`rwhe_graph.app.cli.main` for what can fail before)."""
    command = _command_of(argv)
    args = build_parser(command if command in RECORDING_COMMANDS else None,
                        only=command or "").parse_args(argv)
    # Library warnings (numpy's RuntimeWarnings, OpenCV's log) must not come before the
    # one error line: they are kept, and shown after it with --debug.
    _quiet_opencv()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            _check_paths(args)
            code = args.func(args)
            sys.stdout.flush()  # a full disk or a closed pipe is this run's error
            return code
        except CalibrationError as exc:
            fail(str(exc), stdout_failed=isinstance(exc, oserrors.StreamError))
            return 2
        except KeyboardInterrupt:
            fail("interrupted")
            return 130
        except Terminated as exc:
            fail(f"terminated by signal {exc.signum}")
            return 128 + exc.signum
        except MemoryError:
            fail(f"out of memory; {oserrors.memory_fix()}")
            return 2
        except OSError as exc:  # not met where it happened (a library's own write)
            if args.debug:
                raise
            fail(oserrors.describe(exc, action=None))
            return 2
        except Exception as exc:  # one line, not a traceback (unless asked)
            if signals.interrupted(exc):  # Ctrl-C inside a library's C code
                fail("interrupted")
                return 130
            if args.debug:
                raise
            fail(f"internal error ({type(exc).__name__}: {exc}); run with --debug for the"
                 " traceback and report it")
            return 2
        finally:
            if args.debug:
                for w in caught:
                    print(f"rwhe: warning: {w.category.__name__}: {w.message} ({w.filename}:"
                          f"{w.lineno})", file=sys.stderr)


def _quiet_opencv() -> None:
    """OpenCV's own warnings (on stderr, from C++) only for errors; ours say what failed."""
    try:
        import cv2

        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)
    except (ImportError, AttributeError):
        pass

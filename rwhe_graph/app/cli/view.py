"""``rwhe view``: replay a recording in the rerun viewer."""

from __future__ import annotations

from pathlib import Path

from ...errors import CalibrationError
from . import common

NAME = "view"
#: The line ``rwhe --help`` lists it with.
HELP = "open a recording in the rerun viewer"
RECORDING = False


def add_parser(sub, recording_flags: bool) -> None:
    """Add ``view`` to the ``rwhe`` parser's subcommands."""
    view = sub.add_parser(NAME, help=HELP,
                          description="Replay a recording written with --rerun (same as"
                          " `rerun FILE`).")
    view.add_argument("recording", help="an .rrd file")
    view.set_defaults(func=run)


def run(args) -> int:
    """The viewer's exit status."""
    import subprocess

    if not Path(args.recording).is_file():
        raise CalibrationError(f"{args.recording}: no such recording")
    return subprocess.call([common.viewer(), str(args.recording)])

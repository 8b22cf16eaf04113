"""``rwhe check``: look for convention mistakes in a dataset before calibrating it."""

from __future__ import annotations

from ...errors import CalibrationError
from . import common
from .progress import ProgressBar

NAME = "check"
#: The line ``rwhe --help`` lists it with.
HELP = "look for convention mistakes before calibrating"
RECORDING = False


def add_parser(sub, recording_flags: bool) -> None:
    """Add ``check`` to the ``rwhe`` parser's subcommands."""
    chk = sub.add_parser(
        NAME, help=HELP,
        description="Detect the board, then test the robot pose direction (both ways, by the"
        " loop residual), the board's units against the robot's (a scale fit), the board's"
        " layout (mirrored: rows and cols swapped; the square's aspect), image sizes per"
        " camera, which image belongs to which stop (names sorted as text or by number, and"
        " a residual per stop), whether the stops agree with each other. Prints each finding"
        " with its evidence and fix; exit status 1 when it found a problem, 0 otherwise"
        " (warnings alone: 0; with --strict, 1).")
    chk.add_argument("dataset", help="dataset folder (any layout rwhe reads)")
    chk.add_argument("--strict", action="store_true",
                     help="exit status 1 on warnings too (for scripts that gate on them)")
    common.add_detection(chk)
    common.add_reader_flags(chk)
    chk.set_defaults(func=run)


def run(args) -> int:
    """Print the findings; 1 when one is a problem (or, with --strict, a warning), else 0."""
    from ...diagnostics.conventions import PROBLEM, WARNING, Finding, check
    from ...io.readers import load_dataset

    try:
        problem = load_dataset(args.dataset, **common.reader_settings(args))
    except CalibrationError as exc:  # a dataset that does not read is a finding too
        findings = [Finding("dataset", PROBLEM, str(exc), "fix the dataset as the message says")]
        problem = None
    else:
        findings = check(problem, distortion=args.distortion, jobs=args.jobs,
                         progress=ProgressBar("detecting"))
    if problem is not None:
        cams = len(problem.cameras)
        said = f" ({problem.mount_from})" if problem.mount_from not in (None, "given") else \
            " (not said: tested below)" if problem.mount_from is None else ""
        print(f"rwhe check {args.dataset}: {problem.mount.name}{said}, {cams} camera"
              f"{'s' if cams > 1 else ''}, {len(problem.stops)} stops,"
              f" {problem.board_shown}, units {problem.units}")
    for finding in findings:
        print("  " + finding.line().replace("\n", "\n  "))
    bad = [f for f in findings if f.level in (PROBLEM, WARNING)]
    problems = sum(f.level == PROBLEM for f in bad)
    if not bad:
        print("found nothing wrong")
        return 0
    print(f"found {problems} problem(s) and {len(bad) - problems} warning(s)")
    return 1 if problems or args.strict else 0

"""``rwhe validate``: how well each method predicts stops it has not seen."""

from __future__ import annotations

import sys

from . import common

NAME = "validate"
#: The line ``rwhe --help`` lists it with.
HELP = "cross-validate methods by held-out stops"
#: Takes rerun's own recording flags when it is the command being run.
RECORDING = True


def add_parser(sub, recording_flags: bool) -> None:
    """Add ``validate`` to the ``rwhe`` parser's subcommands."""
    from ...diagnostics.heldout import FOLDS
    from ...methods import METHODS
    from ...selection import CANDIDATES

    val = sub.add_parser(NAME, help=HELP,
                         description="K-fold cross-validation by stops: every fold held out"
                         " once, the rest calibrated from scratch (intrinsics estimated again"
                         " from the training stops), the held-out stops' board corners"
                         " predicted through the robot's reported poses. Prints per method and"
                         " camera the held-out RMS and the RMS the folds predicted; the"
                         " reported method is the one `rwhe calibrate` (auto) would choose.")
    val.add_argument("dataset", help="dataset folder (with images or corners)")
    val.add_argument("--method", nargs="+", choices=list(METHODS), metavar="METHOD",
                     dest="methods", help="the methods to validate (default: auto's"
                     f" candidates, {' '.join(CANDIDATES)})")
    val.add_argument("--folds", type=common.bounded(int, 2, 1000, "a whole number"),
                     default=FOLDS, metavar="K", help=f"folds of the stops (default {FOLDS};"
                     " more with few stops, so that every training set keeps enough)")
    val.add_argument("--seed", type=common.bounded(int, 0, 2**63 - 1, "a whole number"),
                     default=0, help="seed of the stops' shuffle into folds")
    val.add_argument("-o", "--output", metavar="FILE",
                     help="write the validation JSON here (atomically)")
    common.add_reader_flags(val)
    val.add_argument("--no-weights", action="store_true",
                     help="turn off the per-camera weights w_d = min_s/|S_d| (paper Eq. 23)")
    common.add_allow_outside(val)
    common.add_detection(val)
    val.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    common.add_recording(val, recording_flags, "observed against predicted per stop")
    val.set_defaults(func=run)


def run(args) -> int:
    """Validate, write the file and the recording, print the table."""
    from ...io.writers import json_text
    from ...validation import validate
    from .progress import ProgressBar

    sink = common.recording_sink(args)
    with common.output_plan(args) as plan:
        out = plan.file("--output", args.output) if args.output else None
        sink = common.planned_sink(plan, sink)
        problem = common.load_planned(args, plan)
        result = validate(problem, args.methods, folds=args.folds, seed=args.seed,
                          weights=not args.no_weights, distortion=args.distortion,
                          jobs=args.jobs, progress=None if args.quiet else ProgressBar())
        if out is not None:
            out.write_text(json_text(result.to_dict()))
        if sink:
            from ..viz import log_validation
            log_validation(result, sink)
        plan.publish()
    if not args.quiet:
        print(result.table(), file=sys.stderr if sink and sink.kind == "stdout" else sys.stdout)
    if args.output:
        common.say(args, sink, f"wrote {args.output}")
    common.wrote(args, sink)
    return 0

"""``rwhe compare``: every method on one dataset, in one table."""

from __future__ import annotations

import sys

from . import common

NAME = "compare"
#: The line ``rwhe --help`` lists it with.
HELP = "run every method on a dataset and tabulate"
#: Takes rerun's own recording flags when it is the command being run.
RECORDING = True


def add_parser(sub, recording_flags: bool) -> None:
    """Add ``compare`` to the ``rwhe`` parser's subcommands."""
    from ...methods import METHODS

    cmp_ = sub.add_parser(NAME, help=HELP,
                          description="Every method of the paper (and, on one-camera datasets,"
                          " the seven comparison methods) with the paper's metrics; prints a"
                          " table and, with --output-dir, writes compare.csv and compare.json.")
    cmp_.add_argument("dataset", help="dataset folder")
    cmp_.add_argument("--output-dir", metavar="DIR",
                      help="write compare.csv and compare.json here (an existing folder)")
    cmp_.add_argument("--methods", nargs="+", choices=list(METHODS), metavar="METHOD",
                      help="only these methods (default: all that apply)")
    cmp_.add_argument("--all", action="store_true",
                      help="run the comparison methods on multi-camera datasets too (per camera)")
    common.add_common_solve(cmp_)
    common.add_allow_outside(cmp_)
    cmp_.add_argument("-q", "--quiet", action="store_true", help="no progress lines")
    common.add_recording(cmp_, recording_flags, "every method's result")
    cmp_.set_defaults(func=run)


def run(args) -> int:
    """Run the methods, write the table's files and the recording, print the table."""
    from ...io.writers import csv_text, json_text
    from ..compare import CSV_FIELDS_LAST, columns, compare, format_table, methods_for

    sink = common.recording_sink(args)
    with common.output_plan(args) as plan:
        out = plan.folder("--output-dir", args.output_dir) if args.output_dir else None
        files = [plan.file("--output-dir", out / name) for name in
                 ("compare.csv", "compare.json")] if out is not None else []
        sink = common.planned_sink(plan, sink)
        problem = common.load_planned(args, plan)
        methods = args.methods or methods_for(problem, True if args.all else None)
        preload = common.preload_rerun() if sink else None
        rows, results = compare(problem, methods, start=args.start,
                                record_history=sink is not None,
                                progress=None if args.quiet else
                                lambda m: print(f"  running {m} ...", file=sys.stderr))
        if files:
            files[0].write_text(csv_text(rows, columns(rows) + CSV_FIELDS_LAST))
            files[1].write_text(json_text({"dataset": str(args.dataset), "rows": rows,
                                           "results": [r.to_json() for r in results]}))
        if sink and results:
            from ..viz import log_comparison
            preload.join()
            log_comparison(results, sink)
        elif sink is not None and sink.output is not None:
            plan.drop(sink.output)  # no method succeeded: nothing to record
        plan.publish()
    print(format_table(rows), file=sys.stderr if sink and sink.kind == "stdout" else sys.stdout)
    if files:
        common.say(args, sink, f"wrote {files[0].path} and {files[1].path}")
    if results:
        common.wrote(args, sink)
    return 0

"""``rwhe calibrate-many``: every dataset folder in a folder (a fleet of cells), in parallel."""

from __future__ import annotations

import argparse
import os
import sys

from . import common
from .progress import ProgressBar

NAME = "calibrate-many"
#: The line ``rwhe --help`` lists it with.
HELP = "calibrate every dataset folder in a folder"
RECORDING = False


def add_parser(sub, recording_flags: bool) -> None:
    """Add ``calibrate-many`` to the ``rwhe`` parser's subcommands."""
    many = sub.add_parser(NAME, help=HELP,
                          formatter_class=argparse.RawDescriptionHelpFormatter,
                          description="Every dataset folder directly under DIR (a fleet of"
                          " robot cells), calibrated as `rwhe calibrate` would, in parallel"
                          " (Dask, or a process pool): OUT/<name>/result.json for each that"
                          " succeeds, and OUT/summary.csv and OUT/summary.json for all (status,"
                          " the error line, method, rrmse per camera, e_R2, e_t, time). Exit"
                          " status 1 if any dataset failed.", epilog=common.methods_epilog())
    many.add_argument("root", metavar="DIR", help="folder holding one dataset folder per cell")
    many.add_argument("--output-dir", metavar="OUT", required=True,
                      help="write <name>/result.json per dataset and summary.csv,"
                      " summary.json here; made if missing")
    common.add_calibration_options(many, "as for rwhe calibrate (default auto)")
    many.add_argument("--jobs", type=common.bounded(int, 1, 256, "a whole number"), default=None,
                      metavar="N", help="datasets calibrated at once: worker processes of the"
                      " local cluster (default: every core; 1 runs them in this process)")
    common.add_scheduler(many, "datasets")
    many.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    many.set_defaults(func=run)


def run(args) -> int:
    """Calibrate every dataset, write the results and the summaries; 1 if any failed."""
    from ...io.outputs import OutputPlan
    from ...io.readers import input_paths
    from ...io.writers import csv_text, json_text
    from ..fleet import DatasetJob, calibrate_one, csv_rows, dataset_folders, format_table
    from ..jobs import runner

    own = common.method_options(args)
    folders = dataset_folders(args.root, exclude=[args.output_dir])
    with runner(args.jobs, args.scheduler) as jobs, OutputPlan() as plan:
        for folder in folders:  # nothing is written into a dataset folder
            files, dirs = input_paths(folder)
            plan.add_inputs(files, [folder, *dirs])
        out = plan.folder("--output-dir", args.output_dir, create=True)
        names = [os.fsdecode(f.name) for f in folders]
        results = []
        for name in names:
            sub_folder = plan.folder("--output-dir", out / name, create=True)
            results.append(plan.file("--output-dir", sub_folder / "result.json"))
        summary_csv = plan.file("--output-dir", out / "summary.csv")
        summary_json = plan.file("--output-dir", out / "summary.json")
        todo = [DatasetJob(name, os.fspath(folder), None if args.method == "auto" else
                           args.method, own, args.start, not args.no_weights, args.distortion,
                           args.mount, args.allow_outside, None if jobs.kind == "serial" else 1)
                for name, folder in zip(names, folders)]
        outcomes = jobs.map(calibrate_one, todo,
                            progress=None if args.quiet else ProgressBar("datasets"))
        rows = _summary_rows(args, plan, todo, results, outcomes)
        flat, fields = csv_rows(rows)
        summary_csv.write_text(csv_text(flat, fields))
        summary_json.write_text(json_text({"root": os.fsdecode(os.path.abspath(args.root)),
                                           "method": args.method, "datasets": rows}))
        plan.publish()
    failed = sum(r["status"] != "ok" for r in rows)
    if not args.quiet:
        print(format_table(rows))
        print(f"wrote {len(rows) - failed} result(s), {summary_csv.path} and {summary_json.path}")
    if failed:
        print(f"rwhe: {failed} of {len(rows)} dataset(s) failed (see {summary_csv.path})",
              file=sys.stderr)
    return 1 if failed else 0


def _summary_rows(args, plan, todo, results, outcomes) -> list[dict]:
    """A summary row per dataset; writes the result of each that succeeded and drops the
    result file of each that failed (with its error line on stderr)."""
    from ..fleet import error_row
    from ..jobs import Failed

    rows = []
    for job, result_file, got in zip(todo, results, outcomes):
        outcome = got if not isinstance(got, Failed) else {
            "status": "error", "error": f"job failed: {got.error}",
            "row": error_row(job, f"job failed: {got.error}"), "warnings": []}
        if args.debug:
            for line in outcome["warnings"]:
                print(f"rwhe: warning: {job.name}: {line}", file=sys.stderr)
        row = dict(outcome["row"])
        if outcome["status"] == "ok":
            plan.add_inputs(outcome["inputs"])
            result_file.write_text(outcome["document"])
            row["result"] = f"{job.name}/result.json"
        else:
            plan.drop(result_file)
            row["result"] = None
            print(f"rwhe: {job.name}: {outcome['error']}", file=sys.stderr)
        rows.append(row)
    return rows

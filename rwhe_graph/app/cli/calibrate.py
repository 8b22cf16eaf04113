"""``rwhe calibrate``: one dataset, batch or replayed stop by stop (``--online``)."""

from __future__ import annotations

import argparse
import sys

from ...errors import CalibrationError
from . import common
from .progress import ProgressBar

NAME = "calibrate"
#: The line ``rwhe --help`` lists it with.
HELP = "calibrate a dataset folder"
#: Takes rerun's own recording flags when it is the command being run.
RECORDING = True


def add_parser(sub, recording_flags: bool) -> None:
    """Add ``calibrate`` to the ``rwhe`` parser's subcommands."""
    cal = sub.add_parser(NAME, help=HELP,
                         formatter_class=argparse.RawDescriptionHelpFormatter,
                         description="Detect the board, calibrate intrinsics, solve for X"
                         " (world_T_base) and every Z (camera_T_hand); prints a summary.\n\n"
                         "Reads a dataset folder in any layout: native (dataset.json), the"
                         " paper's (robot_cali.txt,\nimages/cameraK/), ViSP's (pose_fPe_N.yaml),"
                         " RWHE-Calib's, easy_handeye's samples (*.samples),\nposes.csv with"
                         " images, or a ROS 1/2 bag of tf and images (--base-frame,"
                         " --hand-frame,\n--image-topic, --board; or rwhe.json in or beside"
                         " it). What a layout does not say (the\nboard, the mount) comes from"
                         " the flags or rwhe.json.",
                         epilog=common.methods_epilog())
    cal.add_argument("dataset", help="dataset folder (any layout above) or a ROS bag")
    cal.add_argument("-o", "--output", metavar="FILE",
                     help="write the result JSON here (atomically)")
    cal.add_argument("--report", metavar="FILE.html",
                     help="write one self-contained HTML page of the calibration: frames,"
                     " sigmas, per-stop reprojection errors, the robot pose corrections,"
                     " residual histograms, board coverage, outliers, auto's choice (needs"
                     " matplotlib: pip install 'rwhe-graph[plots]')")
    common.add_calibration_options(cal, "one of the methods listed below; default auto: joint"
                                   " on datasets with images (or corners), c2-separable on"
                                   " robot and board poses alone")
    cal.add_argument("--jobs", type=int, default=None, metavar="N",
                     help="processes that search the images (default: every core)")
    cal.add_argument("--online", action="store_true",
                     help="replay the stops one by one through the online calibrator (the"
                     " joint method in ISAM2, rwhe_graph.OnlineCalibrator): a line per stop,"
                     " and result.json's \"online\" list holds the estimate and sigmas after"
                     " each stop; the final estimate is the batch joint's with the noise"
                     " levels it fixed at its start")
    cal.add_argument("--window", type=int, default=None, metavar="N",
                     help="--online: the newest stops whose robot poses stay ISAM2 variables"
                     " (default 10; 0 keeps every stop)")
    cal.add_argument("--min-stops", type=int, default=None, metavar="N",
                     help="--online: stops with the board before the first solve (default 10,"
                     " 3 when --robot-noise and --pixel-noise are both given)")
    cal.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    common.add_recording(cal, recording_flags, "the calibration")
    cal.set_defaults(func=run)


def run(args) -> int:
    """Calibrate, write the result and the recording, print the summary."""
    from ...io.writers import json_text

    sink = common.recording_sink(args)
    own = common.method_options(args)
    online_options = _online_options(args, own)  # flags only: refused before any work
    if args.report:
        from ..report import require_matplotlib
        require_matplotlib()
    with common.output_plan(args) as plan:
        result_file = plan.file("--output", args.output) if args.output else None
        report_file = plan.file("--report", args.report) if args.report else None
        sink = common.planned_sink(plan, sink)
        problem = common.load_planned(args, plan)
        preload = common.preload_rerun() if sink else None
        online, result = _solve(args, problem, sink, preload, own, online_options)
        if result_file is not None:
            doc = result.to_json()
            if online is not None:
                doc["online"] = online.history()
                doc["online_mode"] = online.summary_document()
            result_file.write_text(json_text(doc))
        if report_file is not None:
            from ..report import report_html
            report_file.write_text(report_html(result))
        if sink and online is None:  # the online run recorded itself as it went
            from ..viz import log_calibration
            preload.join()
            log_calibration(result, sink)
        plan.publish()
    common.say(args, sink, result.summary())
    if args.verbose:
        common.say(args, sink, _details(result))
    for written in (args.output, args.report):
        if written:
            common.say(args, sink, f"wrote {written}")
    common.wrote(args, sink)
    return 0


def _details(result) -> str:
    """What ``-v`` adds: every stage's seconds, and every candidate's held-out scores."""
    lines = ["stages (s): " + ", ".join(f"{k} {v:.3f}" for k, v in result.timing.stages.items())]
    if result.selection is not None:
        lines.append("held-out prediction (RMS px per camera; predicted; obs/pred median):")
        for method, score in result.selection.scores.items():
            doc = score.to_dict()
            lines.append(f"  {method:14s} {doc['rms_px']} {doc['predicted_rms_px']}"
                         f" {doc['median_observed_over_predicted']}"
                         + (f" failed: {score.failed}" if score.failed else ""))
    return "\n".join(lines)


def _solve(args, problem, sink, preload, own: dict, online_options: dict | None):
    """``(online, result)``: the OnlineCalibrator (None for a batch run) and the result."""
    if args.online and sink:
        from ..viz import log_calibration_live
        preload.join()
        runs = []

        def replay_logged(log_update):
            runs.append(_calibrate_online(args, problem, online_options, log_update))
            return runs[0][1]

        log_calibration_live(problem, sink, replay_logged)
        return runs[0]
    if args.online:
        return _calibrate_online(args, problem, online_options)
    from ...pipeline import calibrate

    method = None if args.method == "auto" else args.method
    return None, calibrate(problem, method, start=args.start, weights=not args.no_weights,
                           distortion=args.distortion, record_history=sink is not None,
                           jobs=args.jobs, progress=None if args.quiet else ProgressBar(),
                           **own)


def _online_options(args, own: dict) -> dict | None:
    """``calibrate --online``'s options for the OnlineCalibrator, checked from the flags
    alone (None without --online)."""
    if not args.online:
        if args.window is not None or args.min_stops is not None:
            raise CalibrationError("--window and --min-stops apply to --online only")
        return None
    if args.method not in ("auto", "joint"):
        raise CalibrationError(f"--online runs the joint method, not {args.method}: drop"
                               " --method or give --method joint")
    unsupported = sorted(set(own) - {"robot_noise", "pixel_noise", "refine_intrinsics",
                                     "robust", "robust_threshold"})
    if unsupported:
        flags = ", ".join("--" + n.replace("_", "-") for n in unsupported)
        raise CalibrationError(f"{flags}: not available with --online (the online graph has"
                               " no outlier dropping and starts from the closed form)")
    if args.start != "closed-form":
        raise CalibrationError("--online starts from the closed form; drop --start")
    options = dict(own)
    if args.window is not None:
        options["window"] = None if args.window == 0 else args.window
    if args.min_stops is not None:
        options["min_stops"] = args.min_stops
    return options


def _calibrate_online(args, problem, options: dict, log_update=None):
    """``calibrate --online``: the stops replayed one by one through an OnlineCalibrator
    (``log_update(document)`` after each: the live recording)."""
    import time

    from ...online.calibrator import replay

    t0 = time.perf_counter()

    def progress(update):
        if log_update is not None:
            log_update(update.to_dict())
        if not args.quiet:
            print(f"stop {update.stop}: {update.message}", file=sys.stderr, flush=True)

    online = replay(problem, progress=progress, distortion=args.distortion, **options)
    return online, online.result(problem.ground_truth, start_time=t0)

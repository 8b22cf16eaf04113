"""The ``rwhe`` command.  Known errors become one line on stderr and exit status 2.

Built from the registries: ``--method`` choices, the methods' own options and the
help text come from :data:`rwhe_graph.methods.METHODS`.  Outputs: ``-o/--output FILE``
where a command writes one file, ``--output-dir DIR`` where it writes several;
recordings go where rerun's own flags (``--save``, ``--connect``, ``--serve``,
``--stdout``) or ``--rerun FILE`` / ``--rerun-spawn`` say.
"""

from __future__ import annotations

import argparse
import os
import sys
import textwrap
import warnings
from pathlib import Path

from ...errors import CalibrationError

#: Subcommands that can write a rerun recording.
RECORDING_COMMANDS = ("calibrate", "compare", "experiment", "suggest")


class _Parser(argparse.ArgumentParser):
    """argparse with the one-line error of every other failure (exit status 2)."""

    def error(self, message):
        self.exit(2, f"rwhe: error: {message} (see {self.prog} --help)\n")


def _bounded(kind, lo, hi, what: str):
    """An argparse type: a finite ``kind`` (int or float) in [lo, hi]."""
    def convert(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if not (lo <= value <= hi):  # NaN fails both comparisons
            raise argparse.ArgumentTypeError(f"expected {what} in [{lo:g}, {hi:g}], got {text}")
        return value

    convert.__name__ = what
    return convert


def _viewer() -> str:
    import shutil

    viewer = shutil.which("rerun")
    if viewer is None:
        raise CalibrationError("the rerun viewer is not on PATH (it ships with rerun-sdk);"
                               " write a file with --rerun out.rrd and open it elsewhere")
    return viewer


# -- recordings ----------------------------------------------------------------------

def _sink(args):
    """The one place a recording goes, from --rerun/--save, --rerun-spawn, --connect/--url,
    --serve, --stdout; None when none was asked for."""
    from ..viz import Sink

    files = {p for p in (args.rerun, getattr(args, "save", None)) if p}
    wanted = []
    if files:
        if len(files) > 1:
            raise CalibrationError(f"--rerun and --save name different files: {sorted(files)};"
                                   " give one")
        wanted.append(Sink("file", Path(files.pop())))
    if args.rerun_spawn:
        _viewer()
        wanted.append(Sink("spawn"))
    if getattr(args, "connect", False) or getattr(args, "url", None):
        wanted.append(Sink("connect", url=args.url))
    if getattr(args, "serve", False):
        wanted.append(Sink("serve"))
    if getattr(args, "stdout", False):
        wanted.append(Sink("stdout"))
    if len(wanted) > 1:
        raise CalibrationError("give one place for the recording: a file (--rerun/--save),"
                               " --rerun-spawn, --connect, --serve or --stdout")
    return wanted[0] if wanted else None


def _preload_rerun():
    """Import rerun (about 0.4 s) in a thread while detection runs; OpenCV releases the GIL."""
    import threading

    def load():
        import rerun
        import rerun.blueprint  # noqa: F401

    thread = threading.Thread(target=load, daemon=True)
    thread.start()
    return thread


def _say(args, sink, text: str) -> None:
    """Print unless --quiet; to stderr when the recording streams to stdout."""
    if not args.quiet:
        print(text, file=sys.stderr if sink is not None and sink.kind == "stdout" else sys.stdout)


def _wrote(args, sink) -> None:
    if sink is not None and sink.kind == "file":
        _say(args, sink, f"wrote {sink.path} (open it with: rwhe view {sink.path})")


# -- outputs -------------------------------------------------------------------------

def _plan(args):
    """The run's output plan, refusing the dataset's own files and image folders."""
    from ...io.outputs import OutputPlan
    from ...io.readers import input_paths

    dataset = getattr(args, "dataset", None)
    return OutputPlan(*input_paths(dataset)) if dataset else OutputPlan()


def _planned_sink(plan, sink):
    """A file sink writes into a temporary of the plan, published with the other outputs."""
    import dataclasses

    if sink is None or sink.kind != "file":
        return sink
    return dataclasses.replace(sink, output=plan.file("--rerun", sink.path))


def _loaded(args, plan):
    """The dataset, checked; its files join the plan's inputs before any work."""
    from ...io.readers import input_paths

    problem = _load(args)
    plan.add_inputs(*input_paths(args.dataset, problem))
    return problem


# -- commands ------------------------------------------------------------------------

def _method_options(args) -> dict:
    """The chosen method's own options that were given; others are refused."""
    from ...methods import METHODS

    given = {o.name: getattr(args, o.name) for m in METHODS.values() for o in m.options
             if getattr(args, o.name, None) is not None}
    if args.method == "auto":  # calibrate() checks them once it knows the method
        return {k: tuple(v) if isinstance(v, list) else v for k, v in given.items()}
    own = {o.name for o in METHODS[args.method].options}
    for name in given:
        if name not in own:
            flag = "--" + name.replace("_", "-")
            users = [m.name for m in METHODS.values() if name in {o.name for o in m.options}]
            raise CalibrationError(f"{flag} applies to {', '.join(users)}, not {args.method}")
    return {k: tuple(v) if isinstance(v, list) else v for k, v in given.items()}


def _load(args):
    from ...io.readers import load_dataset

    problem = load_dataset(args.dataset, allow_outside=getattr(args, "allow_outside", False))
    return problem.replace(mount=args.mount) if args.mount else problem


def cmd_calibrate(args) -> int:
    from ...pipeline import calibrate
    from ...io.writers import json_text

    sink = _sink(args)
    own = _method_options(args)
    online_options = _online_options(args, own)  # flags only: refused before any work
    with _plan(args) as plan:
        result_file = plan.file("--output", args.output) if args.output else None
        sink = _planned_sink(plan, sink)
        problem = _loaded(args, plan)
        preload = _preload_rerun() if sink else None
        from .progress import ProgressBar
        method = None if args.method == "auto" else args.method
        online = None
        if args.online and sink:
            from ..viz import log_calibration_live
            preload.join()
            runs = []

            def run(log_update):
                runs.append(_calibrate_online(args, problem, online_options, log_update))
                return runs[0][1]

            log_calibration_live(problem, sink, run)
            online, result = runs[0]
        elif args.online:
            online, result = _calibrate_online(args, problem, online_options)
        else:
            result = calibrate(problem, method, start=args.start, weights=not args.no_weights,
                               distortion=args.distortion, record_history=sink is not None,
                               jobs=args.jobs, progress=None if args.quiet else ProgressBar(),
                               **own)
        if result_file is not None:
            doc = result.to_json()
            if online is not None:
                doc["online"] = online.history()
                doc["online_mode"] = online.summary_document()
            result_file.write_text(json_text(doc))
        if sink and online is None:
            from ..viz import log_calibration
            preload.join()
            log_calibration(result, sink)
        plan.publish()
    _say(args, sink, result.summary())
    if args.output:
        _say(args, sink, f"wrote {args.output}")
    _wrote(args, sink)
    return 0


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


def cmd_suggest(args) -> int:
    """``rwhe suggest``: rank candidate robot poses by what they would add."""

    import numpy as np

    from ...vision.detect import detect
    from ...online.suggest import read_candidates, rank, sample_candidates, state_of
    from ...io.writers import json_text

    sink = _sink(args)
    if args.count < 1:
        raise CalibrationError(f"--count: give a positive number of picks, not {args.count}")
    with _plan(args) as plan:
        if args.candidates:  # an input: no output may overwrite it
            plan.add_inputs([args.candidates])
        order_file = plan.file("--output", args.output) if args.output else None
        sink = _planned_sink(plan, sink)
        candidates = None
        if args.candidates:  # read before the dataset's detection: a bad file fails fast
            from ...io.readers.validate import load_json

            path = Path(args.candidates)
            candidates = read_candidates(load_json(path), str(path))
        problem = _loaded(args, plan)
        problem, _ = detect(problem, distortion=args.distortion, jobs=args.jobs)
        state = state_of(problem, robot_noise=args.robot_noise, pixel_noise=args.pixel_noise)
        if candidates is not None:
            sampled = False
        else:
            n = args.samples or max(60, 6 * args.count)
            candidates = sample_candidates(state, problem, n, np.random.default_rng(args.seed))
            sampled = True
        ranking = rank(state, candidates, args.count, args.criterion)
        doc = ranking.to_dict(problem.camera_names)
        doc["criterion"] = args.criterion
        if sampled:
            doc["candidates"] = {"hand_T_base": [c.tolist() for c in candidates],
                                 "sampled": f"around the stops so far, seed {args.seed}"}
        if order_file is not None:
            order_file.write_text(json_text(doc))
        if sink:
            from ..viz import log_suggestion
            log_suggestion(state, candidates, ranking, sink)
        plan.publish()
    lines = [f"{len(candidates)} candidate stops ({'sampled' if sampled else args.candidates}),"
             f" {sum(bool(v) for v in ranking.visible)} from which a camera sees the board"]
    names = ["X"] + [f"Z{d}" for d in range(len(problem.cameras))]

    def largest(sigma):
        return ", ".join(f"{n} {np.degrees(max(sigma[n][:3])):.4f} deg"
                         f" {max(sigma[n][3:]):.4g} {problem.units}" for n in names)

    lines.append(f"now: largest 1-sigma {largest(ranking.current_sigma)}")
    for r, (k, gain, sigma) in enumerate(zip(ranking.order, ranking.gain,
                                             ranking.expected_sigma)):
        lines.append(f"pick {r + 1}: candidate {k} (gain {gain:.2f} nats) -> {largest(sigma)}")
    if len(ranking.order) < args.count:
        lines.append(f"only {len(ranking.order)} candidates add anything")
    _say(args, sink, "\n".join(lines))
    if args.output:
        _say(args, sink, f"wrote {args.output}")
    _wrote(args, sink)
    return 0


def cmd_view(args) -> int:
    import subprocess

    if not Path(args.recording).is_file():
        raise CalibrationError(f"{args.recording}: no such recording")
    return subprocess.call([_viewer(), str(args.recording)])


def cmd_simulate(args) -> int:
    out = Path(args.out_dir)
    if os.path.lexists(out) and not out.is_dir():
        raise CalibrationError(f"{out}: exists and is not a folder; choose a new folder")
    if out.is_dir() and any(out.iterdir()):
        if not args.force:
            raise CalibrationError(f"{out}: not empty; choose a new folder or pass --force")
        _simulate(args, out)  # into the folder as asked; each file is written atomically
    else:
        from ...io.outputs import OutputPlan

        with OutputPlan() as plan:
            _simulate(args, plan.new_folder("OUT", out).temporary)
            plan.publish()
    print(f"wrote {args.kind} dataset to {out}")
    return 0


def _simulate(args, out: Path) -> None:
    from ...io.readers import native

    if args.kind == "shah":
        from ...sim.simulate import shah_protocol
        problem = shah_protocol(n_stops=args.stops, eta=args.eta,
                                translation_scale=args.translation_scale, seed=args.seed)
        native.write(problem, out)
    else:
        from ...sim.simulate import RenderConfig, write_rendered
        from .tools import board_argument
        board = {"board": board_argument(args.board)} if args.board else {}
        cfg = RenderConfig(n_stops=args.stops, n_cameras=args.cameras, **board,
                           partial_views=args.partial_views,
                           image_size=tuple(args.image_size), pixel_noise=args.pixel_noise,
                           blur_px=args.blur, robot_rotation_noise_deg=args.robot_rotation_noise,
                           robot_translation_noise_mm=args.robot_translation_noise,
                           miss_fraction=args.miss_fraction, mount=args.mount, seed=args.seed)
        write_rendered(cfg, out)


def cmd_compare(args) -> int:
    from ..compare import CSV_FIELDS_LAST, columns, compare, format_table, methods_for
    from ...io.writers import csv_text, json_text

    sink = _sink(args)
    with _plan(args) as plan:
        out = plan.folder("--output-dir", args.output_dir) if args.output_dir else None
        files = [plan.file("--output-dir", out / name) for name in
                 ("compare.csv", "compare.json")] if out is not None else []
        sink = _planned_sink(plan, sink)
        problem = _loaded(args, plan)
        methods = args.methods or methods_for(problem, True if args.all else None)
        preload = _preload_rerun() if sink else None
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
        _say(args, sink, f"wrote {files[0].path} and {files[1].path}")
    if results:
        _wrote(args, sink)
    return 0


def cmd_calibrate_many(args) -> int:
    from ..fleet import (DatasetJob, calibrate_one, csv_rows, dataset_folders, error_row,
                         format_table)
    from ..jobs import Failed, runner
    from ...io.outputs import OutputPlan
    from ...io.readers import input_paths
    from .progress import ProgressBar
    from ...io.writers import csv_text, json_text

    own = _method_options(args)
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


def cmd_experiment(args) -> int:
    from ..experiment import PLOT_KEYS, plot_name
    from ..jobs import runner
    from ...io.outputs import OutputPlan

    if args.plots and args.output_dir is None:
        raise CalibrationError("--plots writes PNG figures: give --output-dir DIR")
    if args.plots:
        try:
            import matplotlib  # noqa: F401 (before minutes of trials, not after)
        except ImportError:
            raise CalibrationError("--plots needs matplotlib: pip install 'rwhe-graph[plots]'"
                                   ) from None
    sink = _sink(args)  # before minutes of trials, not after
    with runner(args.workers, args.scheduler) as jobs, OutputPlan() as plan:
        out = plan.folder("--output-dir", args.output_dir, create=True) \
            if args.output_dir else None
        trials = plan.file("--output-dir", out / "shah_trials.csv") if out else None
        figures = {plot_name(d, k): None for d in args.datasets
                   for k in PLOT_KEYS} if args.plots else {}
        for name in figures:
            figures[name] = plan.file("--plots", out / name)
        sink = _planned_sink(plan, sink)
        failed = _experiment(args, sink, trials, figures, jobs)
        plan.publish()
    if trials is not None:
        _say(args, sink, f"wrote {trials.path}")
    if figures:
        _say(args, sink, "wrote " + ", ".join(figures))
    _wrote(args, sink)
    if failed:
        print(f"rwhe: {failed} trial(s) failed; their rows hold the error", file=sys.stderr)
    return 1 if failed else 0


def _experiment(args, sink, trials, figures, jobs) -> int:
    """Run the trials on ``jobs`` (a Runner) and write the outputs; returns the failed trials."""
    import numpy as np

    from .. import experiment
    from .progress import ProgressBar
    from ...io.writers import csv_text

    failed = []

    def on_failure(job, error):
        dataset, eta, trial = job[:3]
        failed.append(job)
        print(f"rwhe: trial failed: dataset {dataset}, eta {eta:g}, trial {trial}: {error}",
              file=sys.stderr)

    rows = experiment.run(datasets=args.datasets, n_eta=args.n_eta, trials=args.trials,
                          n_stops=args.stops, jobs_runner=jobs, on_failure=on_failure,
                          progress=None if args.quiet else ProgressBar("trials"))
    if trials is not None:
        trials.write_text(csv_text(rows, list(experiment.FIELDS)))
    stats = experiment.summary(rows)
    lines = []
    for d in args.datasets:
        lines.append(f"Simulated Dataset {d}: mean over trials and eta")
        lines.append(f"  {'method':26s} {'e_RX':>10s} {'e_RZ':>10s} {'e_tX':>10s} {'e_tZ':>10s}")
        for (dd, m), st in stats.items():
            if dd == d:
                lines.append(f"  {m:26s} " + " ".join(f"{np.mean(st[k]):10.4g}"
                                                      for k in ("e_RX", "e_RZ", "e_tX", "e_tZ")))
    print("\n".join(lines), file=sys.stderr if sink and sink.kind == "stdout" else sys.stdout)
    if figures:
        experiment.plot(rows, None, path_for=lambda name: figures[name].temporary)
    if sink:
        from ..viz import log_experiment
        log_experiment(rows, sink)
    return len(failed)


# -- the parser ----------------------------------------------------------------------

def _methods_epilog() -> str:
    from ...diagnostics.metrics import UNITS
    from ...methods import METHODS

    width = 16
    lines = ["methods:"]
    for name, m in METHODS.items():
        wrapped = textwrap.wrap(m.help + (f" (paper {m.reference})" if m.reference else ""),
                                76 - width)
        if len(name) >= width:
            lines.append(f"  {name}")
            lines += [" " * (width + 2) + w for w in wrapped]
            continue
        lines.append(f"  {name:{width}s}{wrapped[0]}")
        lines += [" " * (width + 2) + w for w in wrapped[1:]]
    lines.append("")
    lines.append("metrics in the summary and result.json:")
    for name, text in UNITS.items():
        wrapped = textwrap.wrap(text, 62)
        lines.append(f"  {name:10s}  {wrapped[0]}")
        lines += [" " * 14 + w for w in wrapped[1:]]
    return "\n".join(lines)


def _add_recording(parser, with_rerun_flags: bool, what: str) -> None:
    group = parser.add_argument_group("recording (rerun)")
    group.add_argument("--rerun", metavar="RRD", help=f"write a rerun recording of {what} to"
                       " this .rrd file (the same as --save)")
    group.add_argument("--rerun-spawn", action="store_true",
                       help="open a rerun viewer and stream the recording to it")
    if with_rerun_flags:
        import rerun as rr

        rr.script_add_args(group)


def _add_common_solve(parser) -> None:
    from ...model.frames import MOUNTS
    from ...estimation.starts import STARTS

    parser.add_argument("--start", default="closed-form", choices=STARTS,
                        help="initial X and Z: closed-form (Shah's, as OpenCV's; default) or"
                        " identity (the paper's)")
    parser.add_argument("--mount", choices=MOUNTS,
                        help="override the dataset's mount: eye-in-hand (cameras on the hand)"
                        " or eye-to-hand (cameras fixed, board on the hand)")


def _add_calibration_options(parser, method_help: str) -> None:
    """What `calibrate` and `calibrate-many` both take: the method and how it solves."""
    from ...vision.detect import DISTORTION_MODELS
    from ...methods import METHODS

    parser.add_argument("--method", default="auto", choices=["auto", *METHODS],
                        metavar="METHOD", help=method_help)
    _add_common_solve(parser)
    _add_allow_outside(parser)
    parser.add_argument("--distortion", default="k1k2p1p2", choices=sorted(DISTORTION_MODELS),
                        help="lens model for intrinsic calibration (default k1k2p1p2 ="
                        " Cal3DS2)")
    parser.add_argument("--no-weights", action="store_true",
                        help="turn off the per-camera weights w_d = min_s/|S_d| (paper Eq. 23)")
    _add_method_options(parser)


def _add_method_options(parser) -> None:
    """Every method's own options (``--geodesic-sigmas``, ``--robot-noise``, ...)."""
    from ...methods import METHODS

    seen = set()
    for m in METHODS.values():
        for option in m.options:
            if option.name in seen:
                continue
            seen.add(option.name)
            if option.type is bool:
                parser.add_argument(option.flag, dest=option.name, default=None,
                                    action=argparse.BooleanOptionalAction, help=option.help)
                continue
            default = option.default
            if option.nargs and default is not None:
                default = " ".join(str(v) for v in default)
            shown = "" if default is None else f" (default {default})"
            parser.add_argument(option.flag, dest=option.name, type=option.type,
                                nargs=option.nargs, metavar=option.metavar, default=None,
                                help=option.help + shown)


def _add_scheduler(parser, what: str) -> None:
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help=f"run the {what} on the Dask cluster at ADDRESS (tcp://host:8786;"
                        " its workers must import rwhe_graph); default: a local cluster (or,"
                        " without pip install 'rwhe-graph[dask]', a process pool)")


def _add_allow_outside(parser) -> None:
    parser.add_argument("--allow-outside", action="store_true",
                        help="read images and other files the dataset names outside its folder"
                        " (absolute paths, ../, symlinks); refused by default")


def build_parser(recording_flags_for: str | None = None) -> argparse.ArgumentParser:
    """The ``rwhe`` parser; rerun's own flags are added to ``recording_flags_for`` only,
    so that other commands need not import rerun."""
    from ... import __version__
    from ...vision.detect import DISTORTION_MODELS
    from ...model.frames import MOUNTS
    from ...model.limits import MAX_CAMERAS
    from ...methods import METHODS
    from ...model.problem import MIN_STOPS

    parser = _Parser(prog="rwhe", description="Robot-world hand-eye(s) calibration"
                                     " on a gtsam factor graph (Tabb & Ahmad Yousef 2017).")
    parser.add_argument("--version", action="version", version=f"rwhe {__version__}")
    parser.add_argument("--debug", action="store_true",
                        help="show the traceback of an unexpected error")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    raw = argparse.RawDescriptionHelpFormatter

    cal = sub.add_parser("calibrate", help="calibrate a dataset folder", formatter_class=raw,
                         description="Detect the board, calibrate intrinsics, solve for X"
                         " (world_T_base) and every Z (camera_T_hand); prints a summary.",
                         epilog=_methods_epilog())
    cal.add_argument("dataset", help="dataset folder (native dataset.json or the paper's layout)")
    cal.add_argument("-o", "--output", metavar="FILE",
                     help="write the result JSON here (atomically)")
    _add_calibration_options(cal, "one of the methods listed below; default auto: joint on"
                             " datasets with images (or corners), c2-separable on robot and"
                             " board poses alone")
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
    _add_recording(cal, recording_flags_for == "calibrate", "the calibration")
    cal.set_defaults(func=cmd_calibrate)

    many = sub.add_parser("calibrate-many", help="calibrate every dataset folder in a folder",
                          formatter_class=raw,
                          description="Every dataset folder directly under DIR (a fleet of"
                          " robot cells), calibrated as `rwhe calibrate` would, in parallel"
                          " (Dask, or a process pool): OUT/<name>/result.json for each that"
                          " succeeds, and OUT/summary.csv and OUT/summary.json for all (status,"
                          " the error line, method, rrmse per camera, e_R2, e_t, time). Exit"
                          " status 1 if any dataset failed.", epilog=_methods_epilog())
    many.add_argument("root", metavar="DIR", help="folder holding one dataset folder per cell")
    many.add_argument("--output-dir", metavar="OUT", required=True,
                      help="write <name>/result.json per dataset and summary.csv,"
                      " summary.json here; made if missing")
    _add_calibration_options(many, "as for rwhe calibrate (default auto)")
    many.add_argument("--jobs", type=_bounded(int, 1, 256, "a whole number"), default=None,
                      metavar="N", help="datasets calibrated at once: worker processes of the"
                      " local cluster (default: every core; 1 runs them in this process)")
    _add_scheduler(many, "datasets")
    many.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    many.set_defaults(func=cmd_calibrate_many)

    sug = sub.add_parser("suggest", help="rank candidate robot stops by what they would add",
                         description="Calibrate the stops so far (the joint method), then rank"
                         " candidate robot poses by the expected information gain on X and"
                         " every Z: each candidate's board views are predicted through the"
                         " estimate (a camera that would not see the whole board adds"
                         " nothing) and the picks are made greedily by log det of the"
                         " posterior covariance. Prints the picks with the 1-sigma expected"
                         " after each.")
    sug.add_argument("dataset", help="dataset folder: the stops so far")
    sug.add_argument("--candidates", metavar="POSES",
                     help="JSON file {\"hand_T_base\": [4x4, ...]} or {\"base_T_hand\": [...]}"
                     " (dataset units); default: sampled around the stops so far")
    sug.add_argument("--count", type=int, default=5, metavar="K", help="picks (default 5)")
    sug.add_argument("-o", "--output", metavar="FILE",
                     help="write {\"order\": [candidate indices, best first],"
                     " \"expected_sigma\": [...], ...} here (atomically)")
    sug.add_argument("--criterion", default="d-optimal", choices=("d-optimal", "groups"),
                     help="d-optimal: log det of the joint covariance of X and the Z_d"
                     " (default); groups: the sum of log dets of every rotation and"
                     " translation block")
    sug.add_argument("--samples", type=int, default=None, metavar="N",
                     help="candidates to sample without --candidates (default max(60, 6 K))")
    sug.add_argument("--seed", type=int, default=0, help="seed of the sampled candidates")
    sug.add_argument("--robot-noise", type=float, nargs=2, default=None,
                     metavar=("DEG", "UNITS"), help="the robot's noise per axis (default:"
                     " estimated, as the joint method does)")
    sug.add_argument("--pixel-noise", type=float, default=None, metavar="PX",
                     help="the corners' noise (default: estimated)")
    sug.add_argument("--mount", choices=MOUNTS, help="override the dataset's mount")
    _add_allow_outside(sug)
    sug.add_argument("--distortion", default="k1k2p1p2", choices=sorted(DISTORTION_MODELS),
                     help="lens model for intrinsic calibration")
    sug.add_argument("--jobs", type=int, default=None, metavar="N",
                     help="processes that search the images (default: every core)")
    sug.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    _add_recording(sug, recording_flags_for == "suggest", "the candidates")
    sug.set_defaults(func=cmd_suggest)

    view = sub.add_parser("view", help="open a recording in the rerun viewer",
                          description="Replay a recording written with --rerun (same as"
                          " `rerun FILE`).")
    view.add_argument("recording", help="an .rrd file")
    view.set_defaults(func=cmd_view)

    cmp_ = sub.add_parser("compare", help="run every method on a dataset and tabulate",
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
    _add_common_solve(cmp_)
    _add_allow_outside(cmp_)
    cmp_.add_argument("-q", "--quiet", action="store_true", help="no progress lines")
    _add_recording(cmp_, recording_flags_for == "compare", "every method's result")
    cmp_.set_defaults(func=cmd_compare)

    exp = sub.add_parser("experiment", help="the paper's simulated experiments",
                         description="shah: Simulated Datasets I and II (paper Sect. 4): 25"
                         " stops, 19 eta values in (0, 0.25], 10 trials; a summary, and with"
                         " --output-dir the per-trial CSV and (--plots) the four figures per"
                         " dataset.")
    exp.add_argument("kind", choices=("shah",), help="which experiment (shah: Sect. 4)")
    exp.add_argument("--output-dir", metavar="DIR",
                     help="write shah_trials.csv (and --plots' PNGs) here; made if missing")
    exp.add_argument("--datasets", nargs="+", choices=("I", "II"), default=["I", "II"],
                     help="Simulated Dataset I (translations in (0, 1)), II (in (0, 1000))")
    exp.add_argument("--n-eta", type=_bounded(int, 1, 1000, "a whole number"), default=19,
                     help="noise levels in (0, 0.25]")
    exp.add_argument("--trials", type=_bounded(int, 1, 10_000, "a whole number"), default=10,
                     help="trials per noise level")
    exp.add_argument("--stops", type=_bounded(int, MIN_STOPS, 10_000, "a whole number"),
                     default=25, help="robot stops per trial")
    exp.add_argument("--workers", type=_bounded(int, 1, 256, "a whole number"), default=None,
                     help="worker processes of the local cluster (default: all cores; 1 runs"
                     " the trials in this process)")
    _add_scheduler(exp, "trials")
    exp.add_argument("--plots", action="store_true", help="draw PNG figures (needs matplotlib)")
    exp.add_argument("-q", "--quiet", action="store_true", help="no progress lines")
    _add_recording(exp, recording_flags_for == "experiment", "the error curves")
    exp.set_defaults(func=cmd_experiment)

    sim = sub.add_parser("simulate", help="write a simulated dataset",
                         description="shah: pose-only data (paper Sect. 4), native layout."
                         " rendered: images of any target (--board) + ground_truth.json, in"
                         " the paper's layout for a chessboard, else the native one.")
    sim.add_argument("kind", choices=("shah", "rendered"), help="which simulator")
    sim.add_argument("out_dir", help="the dataset folder to write (new or empty)")
    sim.add_argument("--stops", type=_bounded(int, MIN_STOPS, 10_000, "a whole number"),
                     default=None, help="robot stops (shah 25, rendered 20)")
    sim.add_argument("--seed", type=_bounded(int, 0, 2**63 - 1, "a whole number"), default=0,
                     help="random seed")
    sim.add_argument("--force", action="store_true", help="write into a non-empty folder")
    sim.add_argument("--eta", type=_bounded(float, 0.0, 10.0, "a number"), default=0.0,
                     help="shah: quaternion noise on B (the paper's eta)")
    sim.add_argument("--translation-scale", type=_bounded(float, 1e-6, 1e6, "a number"),
                     default=1.0,
                     help="shah: translations U(0, scale); 1 = Dataset I, 1000 = Dataset II")
    sim.add_argument("--cameras", type=_bounded(int, 1, MAX_CAMERAS, "a whole number"),
                     default=1, help="rendered: cameras")
    sim.add_argument("--image-size", type=_bounded(int, 64, 8192, "a whole number of pixels"),
                     nargs=2, default=(640, 480), metavar=("W", "H"),
                     help="rendered: image width and height, pixels")
    sim.add_argument("--pixel-noise", type=_bounded(float, 0.0, 255.0, "a number"),
                     default=2.0,
                     help="rendered: grey-level noise std")
    sim.add_argument("--blur", type=_bounded(float, 0.0, 50.0, "a number"), default=0.7,
                     help="rendered: blur sigma, px")
    sim.add_argument("--robot-rotation-noise", type=_bounded(float, 0.0, 180.0, "a number"),
                     default=0.0,
                     help="rendered: robot pose noise, rotation std, deg")
    sim.add_argument("--robot-translation-noise", type=_bounded(float, 0.0, 1e6, "a number"),
                     default=0.0,
                     help="rendered: robot pose noise, translation std per axis, mm")
    sim.add_argument("--miss-fraction", type=_bounded(float, 0.0, 1.0, "a number"),
                     default=0.0,
                     help="rendered: share of stops where the last camera misses the board")
    sim.add_argument("--mount", choices=MOUNTS, default="eye-in-hand",
                     help="rendered: eye-in-hand (cameras on the hand) or eye-to-hand")
    sim.add_argument("--board", metavar="JSON",
                     help="rendered: the target, as dataset.json's board entry (JSON text or a"
                     " .json file), e.g. '{\"type\": \"charuco\", \"squares_x\": 7,"
                     " \"squares_y\": 5, \"square\": 30, \"marker\": 22}'")
    sim.add_argument("--partial-views", type=float, default=0.0, metavar="SHARE",
                     help="rendered: share of stops whose views cut the board (ChArUco, tags)")
    sim.set_defaults(func=cmd_simulate)

    from .tools import add_commands
    add_commands(sub)
    return parser


def _command_of(argv: list[str]) -> str | None:
    return next((a for a in argv if not a.startswith("-")), None)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    for stream in (sys.stdout, sys.stderr):  # names the OS gave as bytes print as \xff
        if hasattr(stream, "reconfigure"):
            stream.reconfigure(errors="backslashreplace")
    command = _command_of(argv)
    args = build_parser(command if command in RECORDING_COMMANDS else None).parse_args(argv)
    if getattr(args, "stops", "unset") is None:
        args.stops = 25 if args.kind == "shah" else 20
    from ...io.signals import Terminated

    # Library warnings (numpy's RuntimeWarnings, OpenCV's log) must not come before the
    # one error line: they are kept, and shown after it with --debug.
    _quiet_opencv()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            return args.func(args)
        except CalibrationError as exc:
            _fail(str(exc))
            return 2
        except KeyboardInterrupt:
            _fail("interrupted")
            return 130
        except Terminated as exc:
            _fail(f"terminated by signal {exc.signum}")
            return 128 + exc.signum
        except Exception as exc:  # one line, not a traceback (unless asked)
            if args.debug:
                raise
            _fail(f"internal error ({type(exc).__name__}: {exc}); run with --debug for the"
                  " traceback and report it")
            return 2
        finally:
            if args.debug:
                for w in caught:
                    print(f"rwhe: warning: {w.category.__name__}: {w.message} ({w.filename}:"
                          f"{w.lineno})", file=sys.stderr)


def _fail(message: str) -> None:
    print("rwhe: error: " + " ".join(message.split()), file=sys.stderr)


def _quiet_opencv() -> None:
    """OpenCV's own warnings (on stderr, from C++) only for errors; ours say what failed."""
    try:
        import cv2

        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)
    except (ImportError, AttributeError):
        pass


if __name__ == "__main__":
    sys.exit(main())

"""The ``rwhe`` command.  Known errors become one line on stderr and exit status 2.

Built from the registries: ``--method`` choices, the methods' own options and the
help text come from :data:`rwhe_graph.methods.METHODS`.  Outputs: ``-o/--output FILE``
where a command writes one file, ``--output-dir DIR`` where it writes several;
recordings go where rerun's own flags (``--save``, ``--connect``, ``--serve``,
``--stdout``) or ``--rerun FILE`` / ``--rerun-spawn`` say.
"""

from __future__ import annotations

import argparse
import sys
import textwrap
from pathlib import Path

from .errors import CalibrationError

#: Subcommands that can write a rerun recording.
RECORDING_COMMANDS = ("calibrate", "compare", "experiment")


def _require_folder(flag: str, path) -> None:
    """Fail before any work when an output would land in a folder that is not there."""
    if path and not Path(path).resolve().parent.is_dir():
        raise CalibrationError(f"{flag} {path}: folder does not exist")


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
    from .viz import Sink

    files = {p for p in (args.rerun, getattr(args, "save", None)) if p}
    wanted = []
    if files:
        if len(files) > 1:
            raise CalibrationError(f"--rerun and --save name different files: {sorted(files)};"
                                   " give one")
        path = files.pop()
        _require_folder("--rerun", path)
        wanted.append(Sink("file", Path(path)))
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


# -- commands ------------------------------------------------------------------------

def _method_options(args) -> dict:
    """The chosen method's own options that were given; others are refused."""
    from .methods import METHODS

    given = {o.name: getattr(args, o.name) for m in METHODS.values() for o in m.options
             if getattr(args, o.name, None) is not None}
    own = {o.name for o in METHODS[args.method].options}
    for name in given:
        if name not in own:
            flag = "--" + name.replace("_", "-")
            users = [m.name for m in METHODS.values() if name in {o.name for o in m.options}]
            raise CalibrationError(f"{flag} applies to {', '.join(users)}, not {args.method}")
    return {k: tuple(v) if isinstance(v, list) else v for k, v in given.items()}


def _load(args):
    from .readers import load_dataset

    problem = load_dataset(args.dataset)
    return problem.replace(mount=args.mount) if args.mount else problem


def cmd_calibrate(args) -> int:
    from .calibrate import calibrate
    from .writers import write_json_atomic

    _require_folder("--output", args.output)
    sink = _sink(args)
    own = _method_options(args)
    problem = _load(args)
    preload = _preload_rerun() if sink else None
    from .search import ProgressBar
    result = calibrate(problem, args.method, start=args.start, weights=not args.no_weights,
                       distortion=args.distortion, record_history=sink is not None,
                       jobs=args.jobs, progress=None if args.quiet else ProgressBar(), **own)
    _say(args, sink, result.summary())
    if args.output:
        write_json_atomic(args.output, result.to_json())
        _say(args, sink, f"wrote {args.output}")
    if sink:
        from .viz import log_calibration
        preload.join()
        log_calibration(result, sink)
        _wrote(args, sink)
    return 0


def cmd_view(args) -> int:
    import subprocess

    if not Path(args.recording).is_file():
        raise CalibrationError(f"{args.recording}: no such recording")
    return subprocess.call([_viewer(), str(args.recording)])


def cmd_simulate(args) -> int:
    from .readers import native

    out = Path(args.out_dir)
    if out.exists() and any(out.iterdir()) and not args.force:
        raise CalibrationError(f"{out}: not empty; choose a new folder or pass --force")
    if args.kind == "shah":
        from .simulate import shah_protocol
        problem = shah_protocol(n_stops=args.stops, eta=args.eta,
                                translation_scale=args.translation_scale, seed=args.seed)
        native.write(problem, out)
    else:
        from .simulate import RenderConfig, write_rendered
        from .cli_tools import board_argument
        board = {"board": board_argument(args.board)} if args.board else {}
        cfg = RenderConfig(n_stops=args.stops, n_cameras=args.cameras, **board,
                           partial_views=args.partial_views,
                           image_size=tuple(args.image_size), pixel_noise=args.pixel_noise,
                           blur_px=args.blur, robot_rotation_noise_deg=args.robot_rotation_noise,
                           robot_translation_noise_mm=args.robot_translation_noise,
                           miss_fraction=args.miss_fraction, mount=args.mount, seed=args.seed)
        write_rendered(cfg, out)
    print(f"wrote {args.kind} dataset to {out}")
    return 0


def cmd_compare(args) -> int:
    from .compare import CSV_FIELDS_LAST, columns, compare, format_table, methods_for
    from .writers import write_csv_atomic, write_json_atomic

    out = Path(args.output_dir) if args.output_dir else None
    if out is not None and not out.is_dir():
        raise CalibrationError(f"--output-dir {out}: folder does not exist")
    sink = _sink(args)
    problem = _load(args)
    methods = args.methods or methods_for(problem, True if args.all else None)
    preload = _preload_rerun() if sink else None
    rows, results = compare(problem, methods, start=args.start, record_history=sink is not None,
                            progress=None if args.quiet else
                            lambda m: print(f"  running {m} ...", file=sys.stderr))
    print(format_table(rows), file=sys.stderr if sink and sink.kind == "stdout" else sys.stdout)
    if out is not None:
        write_csv_atomic(out / "compare.csv", rows, columns(rows) + CSV_FIELDS_LAST)
        write_json_atomic(out / "compare.json", {"dataset": str(args.dataset), "rows": rows,
                                                 "results": [r.to_json() for r in results]})
        _say(args, sink, f"wrote {out / 'compare.csv'} and {out / 'compare.json'}")
    if sink and results:
        from .viz import log_comparison
        preload.join()
        log_comparison(results, sink)
        _wrote(args, sink)
    return 0


def cmd_experiment(args) -> int:
    import numpy as np

    from . import experiment
    from .writers import write_csv_atomic

    out = Path(args.output_dir) if args.output_dir else None
    if args.plots and out is None:
        raise CalibrationError("--plots writes PNG figures: give --output-dir DIR")
    sink = _sink(args)  # before minutes of trials, not after
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)

    def progress(done, total):
        if not args.quiet and (done == total or done % max(1, total // 20) == 0):
            print(f"  {done}/{total} trials", file=sys.stderr)

    rows = experiment.run(datasets=args.datasets, n_eta=args.n_eta, trials=args.trials,
                          n_stops=args.stops, workers=args.workers, progress=progress)
    if out is not None:
        write_csv_atomic(out / "shah_trials.csv", rows, list(experiment.FIELDS))
        _say(args, sink, f"wrote {out / 'shah_trials.csv'} ({len(rows)} rows)")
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
    if args.plots:
        try:
            files = experiment.plot(rows, out)
        except ImportError:
            raise CalibrationError("--plots needs matplotlib: pip install 'rwhe-graph[plots]'"
                                   ) from None
        _say(args, sink, "wrote " + ", ".join(Path(f).name for f in files))
    if sink:
        from .viz import log_experiment
        log_experiment(rows, sink)
        _wrote(args, sink)
    return 0


# -- the parser ----------------------------------------------------------------------

def _methods_epilog() -> str:
    from .metrics import UNITS
    from .methods import METHODS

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
    from .frames import MOUNTS
    from .init import STARTS

    parser.add_argument("--start", default="closed-form", choices=STARTS,
                        help="initial X and Z: closed-form (OpenCV's Shah, default) or"
                        " identity (the paper's)")
    parser.add_argument("--mount", choices=MOUNTS,
                        help="override the dataset's mount: eye-in-hand (cameras on the hand)"
                        " or eye-to-hand (cameras fixed, board on the hand)")


def build_parser(recording_flags_for: str | None = None) -> argparse.ArgumentParser:
    """The ``rwhe`` parser; rerun's own flags are added to ``recording_flags_for`` only,
    so that other commands need not import rerun."""
    from . import __version__
    from .detect import DISTORTION_MODELS
    from .frames import MOUNTS
    from .methods import METHODS

    parser = argparse.ArgumentParser(prog="rwhe", description="Robot-world hand-eye(s) calibration"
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
    cal.add_argument("--method", default="c2", choices=list(METHODS), metavar="METHOD",
                     help="one of the methods listed below (default c2)")
    cal.add_argument("-o", "--output", metavar="FILE",
                     help="write the result JSON here (atomically)")
    _add_common_solve(cal)
    cal.add_argument("--distortion", default="k1k2p1p2", choices=sorted(DISTORTION_MODELS),
                     help="lens model for intrinsic calibration (default k1k2p1p2 = Cal3DS2)")
    cal.add_argument("--no-weights", action="store_true",
                     help="turn off the per-camera weights w_d = min_s/|S_d| (paper Eq. 23)")
    seen = set()
    for m in METHODS.values():
        for option in m.options:
            if option.name in seen:
                continue
            seen.add(option.name)
            default = " ".join(str(v) for v in option.default) if option.nargs else option.default
            cal.add_argument(option.flag, dest=option.name, type=option.type, nargs=option.nargs,
                             metavar=option.metavar, default=None,
                             help=f"{option.help} (default {default})")
    cal.add_argument("--jobs", type=int, default=None, metavar="N",
                     help="processes that search the images (default: every core)")
    cal.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    _add_recording(cal, recording_flags_for == "calibrate", "the calibration")
    cal.set_defaults(func=cmd_calibrate)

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
    exp.add_argument("--n-eta", type=int, default=19, help="noise levels in (0, 0.25]")
    exp.add_argument("--trials", type=int, default=10, help="trials per noise level")
    exp.add_argument("--stops", type=int, default=25, help="robot stops per trial")
    exp.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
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
    sim.add_argument("--stops", type=int, default=None, help="robot stops (shah 25, rendered 20)")
    sim.add_argument("--seed", type=int, default=0, help="random seed")
    sim.add_argument("--force", action="store_true", help="write into a non-empty folder")
    sim.add_argument("--eta", type=float, default=0.0,
                     help="shah: quaternion noise on B (the paper's eta)")
    sim.add_argument("--translation-scale", type=float, default=1.0,
                     help="shah: translations U(0, scale); 1 = Dataset I, 1000 = Dataset II")
    sim.add_argument("--cameras", type=int, default=1, help="rendered: cameras")
    sim.add_argument("--image-size", type=int, nargs=2, default=(640, 480), metavar=("W", "H"),
                     help="rendered: image width and height, pixels")
    sim.add_argument("--pixel-noise", type=float, default=2.0,
                     help="rendered: grey-level noise std")
    sim.add_argument("--blur", type=float, default=0.7, help="rendered: blur sigma, px")
    sim.add_argument("--robot-rotation-noise", type=float, default=0.0,
                     help="rendered: robot pose noise, rotation std, deg")
    sim.add_argument("--robot-translation-noise", type=float, default=0.0,
                     help="rendered: robot pose noise, translation std per axis, mm")
    sim.add_argument("--miss-fraction", type=float, default=0.0,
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

    from .cli_tools import add_commands
    add_commands(sub)
    return parser


def _command_of(argv: list[str]) -> str | None:
    return next((a for a in argv if not a.startswith("-")), None)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    command = _command_of(argv)
    args = build_parser(command if command in RECORDING_COMMANDS else None).parse_args(argv)
    if getattr(args, "stops", "unset") is None:
        args.stops = 25 if args.kind == "shah" else 20
    try:
        return args.func(args)
    except CalibrationError as exc:
        print(f"rwhe: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("rwhe: error: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # one line, not a traceback (unless asked)
        if args.debug:
            raise
        print(f"rwhe: error: internal error ({type(exc).__name__}: {exc}); run with --debug for"
              " the traceback and report it", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

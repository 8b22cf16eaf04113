"""The ``rwhe`` command.  Known errors become one line on stderr and exit status 2."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from .errors import CalibrationError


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


def cmd_calibrate(args) -> int:
    from .calibrate import calibrate
    from .readers import load_dataset
    from .writers import write_json_atomic

    _require_folder("--output", args.output)
    problem = load_dataset(args.dataset)
    if args.mount:
        problem = problem.replace(mount=args.mount)
    _check_rerun_target(args)
    preload = _preload_rerun() if (args.rerun or args.rerun_spawn) else None
    own = {"geodesic_sigmas": tuple(args.geodesic_sigmas)} if args.method == "geodesic" else {}
    result = calibrate(problem, args.method, start=args.start, weights=not args.no_weights,
                       distortion=args.distortion,
                       record_history=bool(args.rerun or args.rerun_spawn), **own)
    doc = result.to_json()
    if not args.quiet:
        print(result.summary())
    if args.output:
        write_json_atomic(args.output, doc)
        if not args.quiet:
            print(f"wrote {args.output}")
    if args.rerun or args.rerun_spawn:
        from .viz import log_calibration
        preload.join()
        log_calibration(result, args.rerun, spawn=args.rerun_spawn)
        if args.rerun and not args.quiet:
            print(f"wrote {args.rerun} (open it with: rwhe view {args.rerun})")
    return 0


def _preload_rerun():
    """Import rerun (about 0.4 s) in a thread while detection runs; OpenCV releases the GIL."""
    import threading

    def load():
        import rerun
        import rerun.blueprint  # noqa: F401

    thread = threading.Thread(target=load, daemon=True)
    thread.start()
    return thread


def _check_rerun_target(args):
    _require_folder("--rerun", args.rerun)
    if args.rerun_spawn:
        _viewer()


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
        cfg = RenderConfig(n_stops=args.stops, n_cameras=args.cameras,
                           image_size=tuple(args.image_size), pixel_noise=args.pixel_noise,
                           blur_px=args.blur, robot_rotation_noise_deg=args.robot_rotation_noise,
                           robot_translation_noise_mm=args.robot_translation_noise,
                           miss_fraction=args.miss_fraction, mount=args.mount, seed=args.seed)
        write_rendered(cfg, out)
    print(f"wrote {args.kind} dataset to {out}")
    return 0


def cmd_compare(args) -> int:
    from .compare import CSV_FIELDS_LAST, columns, compare, format_table, methods_for
    from .readers import load_dataset
    from .writers import write_csv_atomic, write_json_atomic

    out = Path(args.output_dir)
    if not out.is_dir():
        raise CalibrationError(f"--output-dir {out}: folder does not exist")
    problem = load_dataset(args.dataset)
    if args.mount:
        problem = problem.replace(mount=args.mount)
    methods = args.methods or methods_for(problem, True if args.all else None)
    _check_rerun_target(args)
    preload = _preload_rerun() if (args.rerun or args.rerun_spawn) else None
    rows, results = compare(problem, methods, start=args.start,
                            record_history=bool(args.rerun or args.rerun_spawn),
                            progress=None if args.quiet else
                            lambda m: print(f"  running {m} ...", file=sys.stderr))
    print(format_table(rows))
    write_csv_atomic(out / "compare.csv", rows, columns(rows) + CSV_FIELDS_LAST)
    write_json_atomic(out / "compare.json", {"dataset": str(args.dataset), "rows": rows,
                                             "results": [r.to_json() for r in results]})
    print(f"wrote {out / 'compare.csv'} and {out / 'compare.json'}")
    if (args.rerun or args.rerun_spawn) and results:
        from .viz import log_comparison
        preload.join()
        log_comparison(results, args.rerun, spawn=args.rerun_spawn)
        if args.rerun:
            print(f"wrote {args.rerun}")
    return 0


def cmd_experiment(args) -> int:
    from . import experiment
    from .writers import write_csv_atomic

    _require_folder("--rerun", args.rerun)  # before minutes of trials, not after
    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)

    def progress(done, total):
        if not args.quiet and (done == total or done % max(1, total // 20) == 0):
            print(f"  {done}/{total} trials", file=sys.stderr)

    rows = experiment.run(datasets=args.datasets, n_eta=args.n_eta, trials=args.trials,
                          n_stops=args.stops, workers=args.workers, progress=progress)
    write_csv_atomic(out / "shah_trials.csv", rows, list(experiment.FIELDS))
    print(f"wrote {out / 'shah_trials.csv'} ({len(rows)} rows)")
    stats = experiment.summary(rows)
    for d in args.datasets:
        print(f"Simulated Dataset {d}: mean over trials and eta")
        print(f"  {'method':26s} {'e_RX':>10s} {'e_RZ':>10s} {'e_tX':>10s} {'e_tZ':>10s}")
        for (dd, m), st in stats.items():
            if dd == d:
                print(f"  {m:26s} " + " ".join(f"{np.mean(st[k]):10.4g}"
                                               for k in ("e_RX", "e_RZ", "e_tX", "e_tZ")))
    if args.plots:
        try:
            files = experiment.plot(rows, out)
        except ImportError:
            raise CalibrationError("--plots needs matplotlib: pip install 'rwhe-graph[plots]'"
                                   ) from None
        print("wrote " + ", ".join(Path(f).name for f in files))
    if args.rerun:
        from .viz import log_experiment
        log_experiment(rows, args.rerun)
        print(f"wrote {args.rerun}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from .methods import METHODS
    from .detect import DISTORTION_MODELS
    from .init import STARTS
    from .frames import MOUNTS

    parser = argparse.ArgumentParser(prog="rwhe", description="Robot-world hand-eye(s) calibration"
                                     " on a gtsam factor graph (Tabb & Ahmad Yousef 2017).")
    sub = parser.add_subparsers(dest="command", required=True)

    cal = sub.add_parser("calibrate", help="calibrate a dataset folder",
                         description="Detect the board, calibrate intrinsics, solve for X"
                         " (world_T_base) and every Z (camera_T_hand).")
    cal.add_argument("dataset", help="dataset folder (native dataset.json or the paper's layout)")
    cal.add_argument("--method", default="c2", choices=METHODS,
                     help="c1, c2, geodesic (simultaneous), c1-/c2-separable, rp1 (reprojection,"
                     " fixed intrinsics), rp2 (refined intrinsics); default c2")
    cal.add_argument("--output", "-o", help="write the result JSON here (atomically)")
    cal.add_argument("--start", default="closed-form", choices=STARTS,
                     help="initial X and Z (default closed-form: OpenCV's Shah)")
    cal.add_argument("--mount", choices=MOUNTS, help="override the dataset's mount")
    cal.add_argument("--distortion", default="k1k2p1p2", choices=sorted(DISTORTION_MODELS),
                     help="lens model for intrinsic calibration (default k1k2p1p2 = Cal3DS2)")
    cal.add_argument("--geodesic-sigmas", type=float, nargs=2, default=(0.573, 1.0),
                     metavar=("ROT_DEG", "TRANS"),
                     help="geodesic: expected loop error per stop, rotation (deg) and"
                     " translation (dataset units); default 0.573 deg (0.01 rad) and 1")
    cal.add_argument("--no-weights", action="store_true",
                     help="turn off the per-camera weights w_d = min_s/|S_d| (paper Eq. 23)")
    cal.add_argument("--rerun", metavar="RRD", help="write a rerun recording of the run")
    cal.add_argument("--rerun-spawn", action="store_true", help="open the rerun viewer instead")
    cal.add_argument("--quiet", "-q", action="store_true", help="print nothing on success")
    cal.set_defaults(func=cmd_calibrate)

    view = sub.add_parser("view", help="open a recording in the rerun viewer",
                          description="Replay a recording written with --rerun (same as"
                          " `rerun FILE`).")
    view.add_argument("recording")
    view.set_defaults(func=cmd_view)

    cmp_ = sub.add_parser("compare", help="run every method on a dataset and tabulate",
                          description="Every method of the paper (and, on one-camera datasets,"
                          " the seven comparison methods) with the paper's metrics; writes"
                          " compare.csv and compare.json.")
    cmp_.add_argument("dataset")
    cmp_.add_argument("--output-dir", default=".", help="where compare.csv/json go (default .)")
    cmp_.add_argument("--methods", nargs="+", choices=METHODS, help="only these methods")
    cmp_.add_argument("--all", action="store_true",
                      help="run the comparison methods on multi-camera datasets too (per camera)")
    cmp_.add_argument("--start", default="closed-form", choices=STARTS)
    cmp_.add_argument("--mount", choices=MOUNTS)
    cmp_.add_argument("--rerun", metavar="RRD", help="write every method's result to a recording")
    cmp_.add_argument("--rerun-spawn", action="store_true", help="open the rerun viewer instead")
    cmp_.add_argument("--quiet", "-q", action="store_true")
    cmp_.set_defaults(func=cmd_compare)

    exp = sub.add_parser("experiment", help="the paper's simulated experiments",
                         description="shah: Simulated Datasets I and II (paper Sect. 4): 25"
                         " stops, 19 eta values in (0, 0.25], 10 trials; per-trial CSV, a summary,"
                         " and the four figures per dataset with --plots.")
    exp.add_argument("kind", choices=("shah",))
    exp.add_argument("out_dir")
    exp.add_argument("--datasets", nargs="+", choices=("I", "II"), default=["I", "II"])
    exp.add_argument("--n-eta", type=int, default=19)
    exp.add_argument("--trials", type=int, default=10)
    exp.add_argument("--stops", type=int, default=25)
    exp.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    exp.add_argument("--plots", action="store_true", help="draw PNG figures (needs matplotlib)")
    exp.add_argument("--rerun", metavar="RRD", help="also log the curves to a rerun recording")
    exp.add_argument("--quiet", "-q", action="store_true")
    exp.set_defaults(func=cmd_experiment)

    sim = sub.add_parser("simulate", help="write a simulated dataset",
                         description="shah: pose-only data (paper Sect. 4), native layout."
                         " rendered: chessboard images in the paper's layout + ground_truth.json.")
    sim.add_argument("kind", choices=("shah", "rendered"))
    sim.add_argument("out_dir")
    sim.add_argument("--stops", type=int, default=None, help="robot stops (shah 25, rendered 20)")
    sim.add_argument("--seed", type=int, default=0)
    sim.add_argument("--force", action="store_true", help="write into a non-empty folder")
    sim.add_argument("--eta", type=float, default=0.0, help="shah: quaternion noise on B")
    sim.add_argument("--translation-scale", type=float, default=1.0,
                     help="shah: translations U(0, scale); 1 = Dataset I, 1000 = Dataset II")
    sim.add_argument("--cameras", type=int, default=1, help="rendered: cameras on the hand")
    sim.add_argument("--image-size", type=int, nargs=2, default=(640, 480), metavar=("W", "H"))
    sim.add_argument("--pixel-noise", type=float, default=2.0,
                     help="rendered: grey-level noise std")
    sim.add_argument("--blur", type=float, default=0.7, help="rendered: blur sigma, px")
    sim.add_argument("--robot-rotation-noise", type=float, default=0.0, help="deg std on B")
    sim.add_argument("--robot-translation-noise", type=float, default=0.0, help="mm std on B")
    sim.add_argument("--miss-fraction", type=float, default=0.0,
                     help="rendered: share of stops where some camera misses the board")
    sim.add_argument("--mount", choices=MOUNTS, default="eye-in-hand",
                     help="rendered: eye-in-hand (cameras on the hand) or eye-to-hand")
    sim.set_defaults(func=cmd_simulate)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if getattr(args, "stops", "unset") is None:
        args.stops = 25 if args.kind == "shah" else 20
    try:
        return args.func(args)
    except CalibrationError as exc:
        print(f"rwhe: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

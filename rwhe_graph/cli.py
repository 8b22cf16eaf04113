"""The ``rwhe`` command.  Known errors become one line on stderr and exit status 2."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np


def _matrix_text(name: str, matrix) -> str:
    rows = "\n".join("   " + " ".join(f"{v:12.6f}" for v in row) for row in np.asarray(matrix))
    return f"{name}\n{rows}"


def summary(doc: dict) -> str:
    start = f", start: {doc['start']}" if doc["start"] else ""
    lines = [f"method {doc['method']} ({doc['mount']}{start}), units {doc['units']}"]
    if doc["mount"] == "eye-in-hand":
        lines.append(_matrix_text("world_T_base (X)", doc["world_T_base"]))
        for name, z in zip(doc["cameras"], doc["camera_T_hand"]):
            lines.append(_matrix_text(f"camera_T_hand (Z) {name}", z))
    else:
        lines.append(_matrix_text("hand_T_board", doc["hand_T_board"]))
        for name, z in zip(doc["cameras"], doc["camera_T_base"]):
            lines.append(_matrix_text(f"camera_T_base {name}", z))
    m = doc["metrics"]
    for name, value in zip(doc["cameras"], m["rrmse_px"]):
        lines.append(f"reprojection RMSE {name}: "
                     + ("n/a (no corners)" if value is None else f"{value:.4f} px"))
    lines.append(f"e_R2 {m['e_R2_deg']:.4f} deg   e_t {m['e_t']:.4f}   rae "
                 + ("n/a" if m.get("rae") is None else f"{m['rae']:.4f}"))
    gt = m.get("ground_truth")
    if gt:
        lines.append(f"vs ground truth: X {gt['X']['angle_deg']:.4f} deg {gt['X']['e_t']:.4f}; "
                     + "; ".join(f"Z{d} {z['angle_deg']:.4f} deg {z['e_t']:.4f}"
                                 for d, z in enumerate(gt["Z"])))
    for name, det in (doc.get("detection") or {}).items():
        if det["missing_images"]:
            lines.append(f"{name}: board not found in {len(det['missing_images'])} images: "
                         + ", ".join(Path(p).name for p in det["missing_images"]))
    t = doc["timing_s"]
    lines.append(f"time: detection {t['detection']:.3f} s, intrinsics {t['intrinsics']:.3f} s,"
                 f" solve {t['solve']:.4f} s, total {t['total']:.3f} s")
    return "\n".join(lines)


def cmd_calibrate(args) -> int:
    from .calibrate import calibrate
    from .io import load_dataset, write_json_atomic

    if args.output and not Path(args.output).resolve().parent.is_dir():
        from .errors import CalibrationError
        raise CalibrationError(f"--output {args.output}: folder does not exist")
    problem = load_dataset(args.dataset)
    if args.mount:
        problem = problem.replace(mount=args.mount)
    result = calibrate(problem, args.method, start=args.start, weights=not args.no_weights,
                       distortion=args.distortion)
    doc = result.document()
    if not args.quiet:
        print(summary(doc))
    if args.output:
        write_json_atomic(args.output, doc)
        if not args.quiet:
            print(f"wrote {args.output}")
    return 0


def cmd_simulate(args) -> int:
    from .io import write_native

    out = Path(args.out_dir)
    if out.exists() and any(out.iterdir()) and not args.force:
        from .errors import CalibrationError
        raise CalibrationError(f"{out}: not empty; choose a new folder or pass --force")
    if args.kind == "shah":
        from .simulate import shah_protocol
        problem = shah_protocol(n_stops=args.stops, eta=args.eta,
                                translation_scale=args.translation_scale, seed=args.seed)
        write_native(problem, out)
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


def build_parser() -> argparse.ArgumentParser:
    from .calibrate import METHODS
    from .detect import DISTORTION_MODELS
    from .init import STARTS
    from .problem import MOUNTS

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
    cal.add_argument("--no-weights", action="store_true",
                     help="turn off the per-camera weights w_d = min_s/|S_d| (paper Eq. 23)")
    cal.add_argument("--quiet", "-q", action="store_true", help="print nothing on success")
    cal.set_defaults(func=cmd_calibrate)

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
    sim.add_argument("--pixel-noise", type=float, default=2.0, help="rendered: grey-level noise std")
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
    os.environ.setdefault("RERUN_ANALYTICS", "0")  # never phone home
    args = build_parser().parse_args(argv)
    if getattr(args, "stops", "unset") is None:
        args.stops = 25 if args.kind == "shah" else 20
    from .errors import CalibrationError
    try:
        return args.func(args)
    except CalibrationError as exc:
        print(f"rwhe: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

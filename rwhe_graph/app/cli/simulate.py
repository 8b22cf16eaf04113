"""``rwhe simulate``: write a simulated dataset (poses only, or rendered images)."""

from __future__ import annotations

import os
from pathlib import Path

from ...errors import CalibrationError
from . import common

NAME = "simulate"
#: The line ``rwhe --help`` lists it with.
HELP = "write a simulated dataset"
RECORDING = False
#: Robot stops without --stops, per simulator.
DEFAULT_STOPS = {"shah": 25, "rendered": 20}


def add_parser(sub, recording_flags: bool) -> None:
    """Add ``simulate`` to the ``rwhe`` parser's subcommands."""
    from ...model.frames import MOUNTS
    from ...model.limits import MAX_CAMERAS
    from ...model.problem import MIN_STOPS
    from ...sim.arm import ARMS

    whole, number, bounded = "a whole number", "a number", common.bounded
    sim = sub.add_parser(NAME, help=HELP,
                         description="shah: pose-only data (paper Sect. 4), native layout."
                         " rendered: images of any target (--board) + ground_truth.json, in"
                         " the paper's layout for a chessboard, else the native one.  With"
                         " --arm the hand is held by a simulated 6-axis arm: dataset.json"
                         " then holds the robot's nominal DH table and each stop's joint"
                         " readings (rad, encoder noise 0.005 deg) with the pose the"
                         " controller reports (the nominal kinematics at the readings), while"
                         " the images are taken where the arm's true kinematics (per-seed DH"
                         " errors, gravity sag) put the hand; ground_truth.json adds the true"
                         " table, its deviations and the true joint angles.")
    sim.add_argument("kind", choices=("shah", "rendered"), help="which simulator")
    sim.add_argument("out_dir", help="the dataset folder to write (new or empty)")
    sim.add_argument("--stops", type=bounded(int, MIN_STOPS, 10_000, whole),
                     default=None, help="robot stops (shah 25, rendered 20)")
    sim.add_argument("--seed", type=bounded(int, 0, 2**63 - 1, whole), default=0,
                     help="random seed")
    sim.add_argument("--force", action="store_true", help="write into a non-empty folder")
    sim.add_argument("--eta", type=bounded(float, 0.0, 10.0, number), default=0.0,
                     help="shah: quaternion noise on B (the paper's eta)")
    sim.add_argument("--translation-scale", type=bounded(float, 1e-6, 1e6, number),
                     default=1.0,
                     help="shah: translations U(0, scale); 1 = Dataset I, 1000 = Dataset II")
    sim.add_argument("--cameras", type=bounded(int, 1, MAX_CAMERAS, whole),
                     default=1, help="rendered: cameras")
    sim.add_argument("--image-size", type=bounded(int, 64, 8192, "a whole number of pixels"),
                     nargs=2, default=(640, 480), metavar=("W", "H"),
                     help="rendered: image width and height, pixels")
    sim.add_argument("--pixel-noise", type=bounded(float, 0.0, 255.0, number),
                     default=2.0,
                     help="rendered: grey-level noise std")
    sim.add_argument("--blur", type=bounded(float, 0.0, 50.0, number), default=0.7,
                     help="rendered: blur sigma, px")
    sim.add_argument("--robot-rotation-noise", type=bounded(float, 0.0, 180.0, number),
                     default=0.0,
                     help="rendered: robot pose noise, rotation std, deg")
    sim.add_argument("--robot-translation-noise", type=bounded(float, 0.0, 1e6, number),
                     default=0.0,
                     help="rendered: robot pose noise, translation std per axis, mm")
    sim.add_argument("--miss-fraction", type=bounded(float, 0.0, 1.0, number),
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
    sim.add_argument("--arm", choices=tuple(ARMS), default=None,
                     help="rendered: the hand held by a simulated arm (ur5e: the UR5e's"
                     " standard DH table), its joint readings in dataset.json; not with"
                     " --robot-rotation-noise / --robot-translation-noise")
    sim.add_argument("--kinematic-error", choices=("small", "none"), default="small",
                     help="rendered --arm: small (default: the true table off the nominal"
                     " one by 0.02-0.1 deg per zero offset and twist and 0.2-1 mm per link"
                     " length, gravity sag of a few hundredths of a degree) or none (the"
                     " nominal model exact; only the encoder noise is left)")
    sim.set_defaults(func=run)


def run(args) -> int:
    """Write the dataset into a new folder whole (one rename), or with --force into a
    non-empty one file by file."""
    if args.stops is None:
        args.stops = DEFAULT_STOPS[args.kind]
    if args.kind != "rendered" and args.arm is not None:
        raise CalibrationError("--arm is for the rendered simulator: rwhe simulate rendered"
                               " OUT --arm ur5e")
    out = Path(args.out_dir)
    if os.path.lexists(out) and not out.is_dir():
        raise CalibrationError(f"{out}: exists and is not a folder; choose a new folder")
    if out.is_dir() and any(out.iterdir()):
        if not args.force:
            raise CalibrationError(f"{out}: not empty; choose a new folder or pass --force")
        from ...io.outputs import refuse_foreign_dataset

        refuse_foreign_dataset("OUT", out, native_ok=False)  # written file by file
        _written(args, out, out)  # into the folder as asked; each file is written atomically
    else:
        from ...io.outputs import OutputPlan

        with OutputPlan() as plan:
            _written(args, plan.new_folder("OUT", out).temporary, out)
            plan.publish()
    print(f"wrote {args.kind} dataset to {out}")
    return 0


def _written(args, into: Path, out: Path) -> None:
    """:func:`_simulate` into ``into``; an OS error names the output folder ``out``."""
    from ...io import oserrors
    from ...model.checks import shown

    try:
        _simulate(args, into)
    except OSError as exc:  # a full disk, a file-size limit
        raise oserrors.error(exc, f"OUT {shown(out)}", "write the dataset") from None


def _simulate(args, out: Path) -> None:
    """Write ``args.kind``'s dataset into ``out``."""
    from ...io.readers import native

    if args.kind == "shah":
        from ...sim.simulate import shah_protocol
        problem = shah_protocol(n_stops=args.stops, eta=args.eta,
                                translation_scale=args.translation_scale, seed=args.seed)
        native.write(problem, out)
    else:
        import dataclasses

        from ...sim.arm import ARMS
        from ...sim.simulate import RenderConfig, write_rendered
        extra = {"board": common.board_argument(args.board)} if args.board else {}
        if args.arm is not None:
            scale = {"small": 1.0, "none": 0.0}[args.kinematic_error]
            extra["arm"] = dataclasses.replace(ARMS[args.arm], error_scale=scale)
        cfg = RenderConfig(n_stops=args.stops, n_cameras=args.cameras, **extra,
                           partial_views=args.partial_views,
                           image_size=tuple(args.image_size), pixel_noise=args.pixel_noise,
                           blur_px=args.blur, robot_rotation_noise_deg=args.robot_rotation_noise,
                           robot_translation_noise_mm=args.robot_translation_noise,
                           miss_fraction=args.miss_fraction, mount=args.mount, seed=args.seed)
        write_rendered(cfg, out)

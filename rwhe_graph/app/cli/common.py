"""What several ``rwhe`` commands share: argument types and groups, the recording's sink,
the output plan and the messages on success."""

from __future__ import annotations

import argparse
import json
import sys
import textwrap
from pathlib import Path

from ...errors import CalibrationError

#: Reader settings the CLI can give (they override the input's ``rwhe.json``).
SETTING_FLAGS = {
    "base_frame": "bags: the robot base's tf frame",
    "hand_frame": "bags: the hand's (end-effector's) tf frame",
    "image_topic": "bags: the image topic (sensor_msgs/Image or CompressedImage); repeat it"
                   " per camera",
    "tolerance": "bags: largest gap between an image and the robot pose it takes, seconds",
    "camera_info_topic": "bags: a camera's sensor_msgs/CameraInfo topic, in the image topics'"
                         " order (default: camera_info beside each image topic, read where"
                         " the bag has it)",
}


def bounded(kind, lo, hi, what: str):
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


def board_argument(text: str):
    """A target from dataset.json's ``board`` entry given as JSON text or a .json file."""
    from ...model.targets import target_from_dict

    path = Path(text)
    try:
        entry = json.loads(path.read_text() if text.endswith(".json") and path.is_file()
                           else text)
    except (OSError, json.JSONDecodeError) as exc:
        raise CalibrationError(f"--board: not a board entry in JSON ({exc})") from None
    if isinstance(entry, dict) and "board" in entry and "type" not in entry:
        entry = entry["board"]
    return target_from_dict(entry, "--board")


def reader_settings(args) -> dict:
    """The reader settings given as flags (``--board``, ``--mount``, the bags' flags)."""
    settings = {}
    if getattr(args, "board", None):
        settings["board"] = board_argument(args.board).to_dict()
    for key in ("mount", *SETTING_FLAGS):
        value = getattr(args, key, None)
        if value is not None:
            settings[key] = value
    return settings


# -- recordings ----------------------------------------------------------------------

def viewer() -> str:
    """The rerun viewer's executable."""
    import shutil

    found = shutil.which("rerun")
    if found is None:
        raise CalibrationError("the rerun viewer is not on PATH (it ships with rerun-sdk);"
                               " write a file with --rerun out.rrd and open it elsewhere")
    return found


def recording_sink(args):
    """The one place a recording goes, from --rerun/--save, --rerun-spawn, --connect/--url,
    --serve, --stdout; None when none was asked for (and nothing of rerun imported)."""
    files = {p for p in (args.rerun, getattr(args, "save", None)) if p}
    wanted = []
    if files:
        if len(files) > 1:
            raise CalibrationError(f"--rerun and --save name different files: {sorted(files)};"
                                   " give one")
        wanted.append(("file", {"path": Path(files.pop())}))
    if args.rerun_spawn:
        viewer()
        wanted.append(("spawn", {}))
    if getattr(args, "connect", False) or getattr(args, "url", None):
        wanted.append(("connect", {"url": args.url}))
    if getattr(args, "serve", False):
        wanted.append(("serve", {}))
    if getattr(args, "stdout", False):
        wanted.append(("stdout", {}))
    if len(wanted) > 1:
        raise CalibrationError("give one place for the recording: a file (--rerun/--save),"
                               " --rerun-spawn, --connect, --serve or --stdout")
    if not wanted:
        return None
    from ..viz import Sink

    kind, fields = wanted[0]
    return Sink(kind, **fields)


def preload_rerun():
    """Import rerun (about 0.4 s) in a thread while detection runs; OpenCV releases the GIL."""
    import threading

    def load():
        import rerun
        import rerun.blueprint  # noqa: F401

    thread = threading.Thread(target=load, daemon=True)
    thread.start()
    return thread


def say(args, sink, text: str) -> None:
    """Print unless --quiet; to stderr when the recording streams to stdout."""
    if not args.quiet:
        print(text, file=sys.stderr if sink is not None and sink.kind == "stdout" else sys.stdout)


def wrote(args, sink) -> None:
    """Say where a recording file went."""
    if sink is not None and sink.kind == "file":
        say(args, sink, f"wrote {sink.path} (open it with: rwhe view {sink.path})")


# -- outputs -------------------------------------------------------------------------

def output_plan(args):
    """The run's output plan, refusing the dataset's own files and image folders."""
    from ...io.outputs import OutputPlan
    from ...io.readers import input_paths

    dataset = getattr(args, "dataset", None)
    return OutputPlan(*input_paths(dataset)) if dataset else OutputPlan()


def planned_sink(plan, sink):
    """A file sink writes into a temporary of the plan, published with the other outputs."""
    import dataclasses

    if sink is None or sink.kind != "file":
        return sink
    return dataclasses.replace(sink, output=plan.file("--rerun/--save", sink.path))


def load_planned(args, plan):
    """The dataset, checked; its files join the plan's inputs before any work."""
    from ...io.readers import input_paths, load_dataset

    # The mount goes to the reader: a layout whose poses turn with it reads them its way.
    problem = load_dataset(args.dataset, allow_outside=getattr(args, "allow_outside", False),
                           **reader_settings(args))
    plan.add_inputs(*input_paths(args.dataset, problem))
    return problem


def method_options(args) -> dict:
    """The chosen method's own options that were given; others are refused."""
    from ...methods import METHODS

    given = {o.name: getattr(args, o.name) for m in METHODS.values() for o in m.options
             if getattr(args, o.name, None) is not None}
    if args.method != "auto":  # with auto, calibrate() checks them once it knows the method
        own = {o.name for o in METHODS[args.method].options}
        for name in given:
            if name not in own:
                flag = "--" + name.replace("_", "-")
                users = [m.name for m in METHODS.values() if name in {o.name for o in m.options}]
                raise CalibrationError(f"{flag} applies to {', '.join(users)}, not {args.method}")
    return {k: tuple(v) if isinstance(v, list) else v for k, v in given.items()}


# -- argument groups -----------------------------------------------------------------

def methods_epilog() -> str:
    """The methods and the metrics, for the help of the commands that calibrate."""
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


def add_recording(parser, with_rerun_flags: bool, what: str) -> None:
    """``--rerun`` and ``--rerun-spawn``, and for the command being run rerun's own script
    flags (the names ``rr.script_add_args`` gives them; rerun is imported only to record)."""
    group = parser.add_argument_group("recording (rerun)")
    group.add_argument("--rerun", metavar="RRD", help=f"write a rerun recording of {what} to"
                       " this .rrd file (the same as --save)")
    group.add_argument("--rerun-spawn", action="store_true",
                       help="open a rerun viewer and stream the recording to it")
    if with_rerun_flags:  # rerun's own script flags (rr.script_add_args), without importing it
        group.add_argument("--headless", action="store_true",
                           help="show no viewer (none opens without --rerun-spawn)")
        group.add_argument("--connect", action="store_true",
                           help="stream the recording to a running viewer (--url, or the"
                           " default one)")
        group.add_argument("--serve", action="store_true",
                           help="host a gRPC and web server and open a web viewer on it")
        group.add_argument("--url", default=None, help="the viewer to --connect to")
        group.add_argument("--save", default=None, metavar="RRD",
                           help="write the recording to this .rrd file (as --rerun)")
        group.add_argument("--stdout", action="store_true",
                           help="write the recording to standard output, for a viewer to read")


def add_common_solve(parser) -> None:
    """``--start``, and what a dataset's files may not say (:func:`add_reader_flags`)."""
    from ...estimation.starts import STARTS

    parser.add_argument("--start", default="closed-form", choices=STARTS,
                        help="initial X and Z: closed-form (Shah's, as OpenCV's; default) or"
                        " identity (the paper's)")
    add_reader_flags(parser)


def add_calibration_options(parser, method_help: str) -> None:
    """What `calibrate` and `calibrate-many` both take: the method and how it solves."""
    from ...methods import METHODS
    from ...vision.detect import DISTORTION_MODELS

    parser.add_argument("--method", default="auto", choices=["auto", *METHODS],
                        metavar="METHOD", help=method_help)
    add_common_solve(parser)
    add_allow_outside(parser)
    parser.add_argument("--distortion", default="k1k2p1p2", choices=sorted(DISTORTION_MODELS),
                        help="lens model for intrinsic calibration (default k1k2p1p2 ="
                        " Cal3DS2)")
    parser.add_argument("--no-weights", action="store_true",
                        help="turn off the per-camera weights w_d = min_s/|S_d| (paper Eq. 23)")
    add_method_options(parser)


def add_method_options(parser) -> None:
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


def add_scheduler(parser, what: str) -> None:
    """``--scheduler``: a Dask cluster to run ``what`` on."""
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help=f"run the {what} on the Dask cluster at ADDRESS (tcp://host:8786;"
                        " its workers must import rwhe_graph); default: a local cluster (or,"
                        " without pip install 'rwhe-graph[dask]', a process pool)")


def add_allow_outside(parser) -> None:
    """``--allow-outside``."""
    parser.add_argument("--allow-outside", action="store_true",
                        help="read images and other files the dataset names outside its folder"
                        " (absolute paths, ../, symlinks); refused by default")


def add_detection(parser) -> None:
    """``--distortion`` and ``--jobs`` of the commands that detect the board before their own
    work."""
    from ...vision.detect import DISTORTION_MODELS

    parser.add_argument("--distortion", default="k1k2p1p2", choices=sorted(DISTORTION_MODELS),
                        help="lens model for intrinsic calibration")
    parser.add_argument("--jobs", type=int, default=None, metavar="N",
                        help="processes that search the images (default: every core)")


def add_reader_flags(parser) -> None:
    """``--board``, ``--mount`` and the bags' settings, for layouts that do not say them."""
    from ...model.frames import MOUNTS

    parser.add_argument("--board", metavar="JSON",
                        help="the target, as dataset.json's board entry (JSON text or a"
                        " .json file), for layouts that do not say it")
    parser.add_argument("--mount", choices=MOUNTS,
                        help="eye-in-hand (cameras on the hand) or eye-to-hand (cameras fixed,"
                        " board on the hand); over what the dataset says, read before any"
                        " pose is turned (without it, a layout that does not say is tested"
                        " both ways)")
    group = parser.add_argument_group("ROS bags")
    for key, text in SETTING_FLAGS.items():
        flag = "--" + key.replace("_", "-")
        if key in ("image_topic", "camera_info_topic"):
            group.add_argument(flag, action="append", metavar="TOPIC", help=text)
        elif key == "tolerance":
            group.add_argument(flag, type=float, metavar="S", help=text)
        else:
            group.add_argument(flag, metavar="FRAME", help=text)

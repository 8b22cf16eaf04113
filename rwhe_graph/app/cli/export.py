"""``rwhe export``: a result.json as ROS and other tools read it (static tf, launch, URDF,
easy_handeye, JSON/YAML of every frame)."""

from __future__ import annotations

import argparse

from ...errors import CalibrationError

NAME = "export"
HELP = "write a result as ROS static tf, launch, URDF, easy_handeye"
#: Takes rerun's own recording flags when it is the command being run.
RECORDING = False

#: The formats and the -o endings that name them; :mod:`rwhe_graph.export` holds the
#: same (kept here too so that ``rwhe --help`` imports nothing).
FORMATS = ("ros2-static-tf", "launch", "urdf", "easy-handeye", "json", "yaml")

_EPILOG = """\
transforms (parent -> child, each the child's pose in the parent, metres):
  eye-in-hand   HAND -> CAMERA per camera (hand_T_camera, the inverse of camera_T_hand)
                BASE -> BOARD (base_T_world, the inverse of world_T_base)
  eye-to-hand   BASE -> CAMERA per camera (base_T_camera, the inverse of camera_T_base)
                HAND -> BOARD (hand_T_board)

frame names: --base-frame (base_link), --hand-frame (tool0), --board-frame (board) and
--camera-frame (default {camera}_optical_frame: {camera} is the camera's name in
result.json, {index} its index 0, 1, ...; with several cameras the name must hold one of
them). --parent and --child name the camera transform's two frames: --parent is the hand
(eye-in-hand) or the base (eye-to-hand), --child the camera frame (the same template).

formats (-o picks one from the file's ending when --format is not given):
  ros2-static-tf  a `ros2 run tf2_ros static_transform_publisher` line per transform
                  (.txt; .sh: a script that starts them all)
  launch          a ROS 2 Python launch file, a Node per transform (.launch.py, _launch.py)
  urdf            a fixed <joint> (and child <link>) per transform to merge into the
                  robot's URDF (.urdf)
  easy-handeye    easy_handeye's calibration YAML, one camera (--camera NAME with several)
  json, yaml      every transform with quaternion, rpy and sigmas, and the intrinsics
                  (.json, .yaml/.yml)
"""


def add_parser(sub, recording_flags: bool) -> None:
    """Add ``export`` to the ``rwhe`` parser's subcommands."""
    exp = sub.add_parser(NAME, help=HELP,
                         formatter_class=argparse.RawDescriptionHelpFormatter,
                         description="The calibrated transforms of a result.json (rwhe"
                         " calibrate -o) in metres,\nas ROS and other tools read them; to -o"
                         " FILE (atomically) or to stdout.", epilog=_EPILOG)
    exp.add_argument("result", help="result.json written by rwhe calibrate -o")
    exp.add_argument("--format", choices=FORMATS, default=None,
                     help="what to write (default: from -o's ending)")
    exp.add_argument("-o", "--output", metavar="FILE", help="write here instead of stdout")
    exp.add_argument("--parent", metavar="FRAME",
                     help="the camera transform's parent: the hand eye-in-hand, the base"
                     " eye-to-hand")
    exp.add_argument("--child", metavar="FRAME",
                     help="the camera frame (a template, as --camera-frame)")
    exp.add_argument("--base-frame", metavar="FRAME", help="the robot base (base_link)")
    exp.add_argument("--hand-frame", metavar="FRAME", help="the hand, tool or flange (tool0)")
    exp.add_argument("--camera-frame", metavar="TEMPLATE",
                     help="each camera's frame ({camera}_optical_frame)")
    exp.add_argument("--board-frame", metavar="FRAME", help="the board (board)")
    exp.add_argument("--camera", action="append", metavar="NAME", dest="cameras",
                     help="only this camera (repeat for several; default: every camera)")
    exp.add_argument("-q", "--quiet", action="store_true",
                     help="with -o, print nothing on success")
    exp.set_defaults(func=run)


def run(args) -> int:
    """Read the result, write the transforms in the format asked for."""
    from ...export import format_for, render, static_transforms
    from ...io.outputs import OutputPlan
    from ...result_file import read_result

    fmt = format_for(args.output, args.format)  # refused before any reading
    with OutputPlan(inputs=[args.result]) as plan:
        out = plan.file("--output", args.output) if args.output else None
        saved = read_result(args.result)
        names = frame_names(args, saved.mount)
        transforms = static_transforms(saved, names, args.cameras)
        script = fmt == "ros2-static-tf" and str(args.output or "").lower().endswith(".sh")
        text = render(fmt, saved, transforms, script)
        if out is None:
            print(text, end="")
            return 0
        out.write_text(text)
        plan.publish()
    if not args.quiet:
        print(f"wrote {args.output} ({fmt}: " + ", ".join(f"{t.parent} -> {t.child}"
                                                         for t in transforms) + ")")
    return 0


def frame_names(args, mount):
    """The frame names from the flags; --parent / --child as the camera transform's frames
    for the mount."""
    from ...export import FrameNames

    given = {"base": args.base_frame, "hand": args.hand_frame, "camera": args.camera_frame,
             "board": args.board_frame}
    for flag, kind, value in (("--parent", mount.camera_on, args.parent),
                              ("--child", "camera", args.child)):
        if value is None:
            continue
        if given[kind] is not None and given[kind] != value:
            raise CalibrationError(f"{flag} {value} and --{kind}-frame {given[kind]} name the"
                                   f" same frame ({kind}, {mount.name}) differently; give one")
        given[kind] = value
    return FrameNames(**{k: v for k, v in given.items() if v is not None})

"""``rwhe check`` and ``rwhe convert``: look at a dataset before calibrating it, and bring
other tools' files into the native layout.  (Registered by :func:`add_commands`.)"""

from __future__ import annotations

import json
from pathlib import Path

from ...errors import CalibrationError

#: Reader settings the CLI can give (they override the input's ``rwhe.json``).
SETTING_FLAGS = {
    "base_frame": "bags: the robot base's tf frame",
    "hand_frame": "bags: the hand's (end-effector's) tf frame",
    "image_topic": "bags: the image topic (sensor_msgs/Image or CompressedImage); repeat it"
                   " per camera",
    "tolerance": "bags: largest gap between an image and the robot pose it takes, seconds",
}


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


def _settings(args) -> dict:
    settings = {}
    if getattr(args, "board", None):
        settings["board"] = board_argument(args.board).to_dict()
    for key in ("mount", *SETTING_FLAGS):
        value = getattr(args, key, None)
        if value is not None:
            settings[key] = value
    return settings


def cmd_check(args) -> int:
    from ...diagnostics.conventions import PROBLEM, WARNING, Finding, check
    from ...io.readers import load_dataset
    from .progress import ProgressBar

    try:
        problem = load_dataset(args.dataset, **_settings(args))
    except CalibrationError as exc:
        findings = [Finding("dataset", PROBLEM, str(exc), "fix the dataset as the message says")]
        problem = None
    else:
        findings = check(problem, distortion=args.distortion, jobs=args.jobs,
                         progress=ProgressBar("detecting"))
    if problem is not None:
        cams = len(problem.cameras)
        print(f"rwhe check {args.dataset}: {problem.mount.name}, {cams} camera"
              f"{'s' if cams > 1 else ''}, {len(problem.stops)} stops,"
              f" {problem.board.describe()}, units {problem.units}")
    for finding in findings:
        print("  " + finding.line().replace("\n", "\n  "))
    bad = [f for f in findings if f.level in (PROBLEM, WARNING)]
    problems = sum(f.level == PROBLEM for f in bad)
    if not bad:
        print("found nothing wrong")
        return 0
    print(f"found {problems} problem(s) and {len(bad) - problems} warning(s)")
    return 1


def cmd_convert(args) -> int:
    """OUT is written whole into a temporary folder beside it and published by one rename
    when everything is written (a failed or killed run leaves no half-converted OUT); with
    ``--force`` into an existing folder, file by file.  Either way OUT may not be the
    dataset folder, nor lie inside a folder a layout reads (its image folders), nor be a
    file a layout reads: the conversion never changes the dataset it reads."""
    import os

    from ...model.checks import shown
    from ...io.outputs import OutputPlan
    from ...io.readers import input_paths, load_dataset, native

    out = Path(args.out_dir)
    if os.path.lexists(out) and not out.is_dir():
        raise CalibrationError(f"{shown(out)}: exists and is not a folder; choose a new folder")
    dataset = Path(args.dataset)
    folder = dataset if dataset.is_dir() else dataset.parent
    files, dirs = input_paths(dataset)
    in_place = out.is_dir() and any(out.iterdir())
    if in_place and not args.force:
        raise CalibrationError(f"{shown(out)}: not empty; choose a new folder or pass --force")
    if in_place and out.resolve() == folder.resolve():
        raise CalibrationError(f"OUT {shown(out)}: is the dataset folder; writing the native"
                               " layout there would change the dataset: write it elsewhere")
    with OutputPlan(files, dirs) as plan:
        if in_place:
            plan.folder("OUT", out)
            for path in (out, out / native.FILE, out / "images", out / "internal_images"):
                plan.refuse_input("OUT", path)
            target = out
        else:
            target = plan.new_folder("OUT", out).temporary
        problem = load_dataset(args.dataset, **_settings(args))
        plan.add_inputs(*input_paths(dataset, problem))
        problem = native.copy_images(problem, target)
        native.write(problem, target)
        plan.publish()
    images = sum(o.image is not None for s in problem.stops for o in s.observations.values())
    print(f"wrote {out / native.FILE}: {len(problem.stops)} stops, {len(problem.cameras)}"
          f" camera(s), {images} images, {problem.board.describe()}")
    return 0


def add_commands(sub) -> None:
    """Add ``check`` and ``convert`` to the ``rwhe`` parser's subcommands."""
    from ...vision.detect import DISTORTION_MODELS
    from ...model.frames import MOUNTS

    def reader_flags(parser):
        parser.add_argument("--board", metavar="JSON",
                            help="the target, as dataset.json's board entry (JSON text or a"
                            " .json file), for layouts that do not say it")
        parser.add_argument("--mount", choices=MOUNTS,
                            help="the mount, for layouts that do not say it")
        group = parser.add_argument_group("ROS bags")
        for key, text in SETTING_FLAGS.items():
            flag = "--" + key.replace("_", "-")
            if key == "image_topic":
                group.add_argument(flag, action="append", metavar="TOPIC", help=text)
            elif key == "tolerance":
                group.add_argument(flag, type=float, metavar="S", help=text)
            else:
                group.add_argument(flag, metavar="FRAME", help=text)

    chk = sub.add_parser(
        "check", help="look for convention mistakes before calibrating",
        description="Detect the board, then test the robot pose direction (both ways, by the"
        " loop residual), the board's units against the robot's (a scale fit), the board's"
        " layout (mirrored: rows and cols swapped; the square's aspect), image sizes per"
        " camera, which image belongs to which stop (names sorted as text or by number, and"
        " a residual per stop). Prints each finding with its evidence and fix; exit status 0"
        " when it found nothing, 1 otherwise.")
    chk.add_argument("dataset", help="dataset folder (any layout rwhe reads)")
    chk.add_argument("--distortion", default="k1k2p1p2", choices=sorted(DISTORTION_MODELS),
                     help="lens model for intrinsic calibration")
    chk.add_argument("--jobs", type=int, default=None, metavar="N",
                     help="processes that search the images (default: every core)")
    reader_flags(chk)
    chk.set_defaults(func=cmd_check)

    conv = sub.add_parser(
        "convert", help="write any readable dataset in the native layout",
        description="Read IN in any layout rwhe knows (native, the paper's, ViSP, RWHE-Calib,"
        " easy_handeye, CSV, ROS bags) and write OUT/dataset.json with the images copied"
        " to OUT/images/<camera>/; poses become hand_T_base in the dataset's unit.")
    conv.add_argument("dataset", metavar="IN", help="dataset folder or bag")
    conv.add_argument("out_dir", metavar="OUT", help="the folder to write (new or empty)")
    conv.add_argument("--force", action="store_true", help="write into a non-empty folder")
    reader_flags(conv)
    conv.set_defaults(func=cmd_convert)

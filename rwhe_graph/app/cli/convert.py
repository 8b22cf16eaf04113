"""``rwhe convert``: bring other tools' files into the native layout."""

from __future__ import annotations

from pathlib import Path

from ...errors import CalibrationError
from . import common

NAME = "convert"
#: The line ``rwhe --help`` lists it with.
HELP = "write any readable dataset in the native layout"
RECORDING = False


def add_parser(sub, recording_flags: bool) -> None:
    """Add ``convert`` to the ``rwhe`` parser's subcommands."""
    conv = sub.add_parser(
        NAME, help=HELP,
        description="Read IN in any layout rwhe knows (native, the paper's, ViSP, RWHE-Calib,"
        " easy_handeye, CSV, ROS bags) and write OUT/dataset.json with the images copied"
        " to OUT/images/<camera>/; poses become hand_T_base in the dataset's unit.")
    conv.add_argument("dataset", metavar="IN", help="dataset folder or bag")
    conv.add_argument("out_dir", metavar="OUT", help="the folder to write (new or empty)")
    conv.add_argument("--force", action="store_true", help="write into a non-empty folder")
    common.add_reader_flags(conv)
    conv.set_defaults(func=run)


def run(args) -> int:
    """OUT is written whole into a temporary folder beside it and published by one rename
    when everything is written (a failed or killed run leaves no half-converted OUT); with
    ``--force`` into an existing folder, file by file.  Either way OUT may not be the
    dataset folder, nor lie inside a folder a layout reads (its image folders), nor be a
    file a layout reads: the conversion never changes the dataset it reads."""
    import os

    from ...io import oserrors
    from ...io.outputs import OutputPlan
    from ...io.readers import input_paths, load_dataset, native
    from ...model.checks import shown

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
            plan.folder("OUT", out, dataset_ok=True)  # --force: over an earlier conversion
            for path in (out, out / native.FILE, out / "images", out / "internal_images"):
                plan.refuse_input("OUT", path)
            target = out
        else:
            target = plan.new_folder("OUT", out).temporary
        problem = load_dataset(args.dataset, **common.reader_settings(args))
        plan.add_inputs(*input_paths(dataset, problem))
        try:
            problem = native.copy_images(problem, target)
            native.write(problem, target)
        except OSError as exc:  # a full disk, a file-size limit: named as the output
            raise oserrors.error(exc, f"OUT {shown(out)}", "write the dataset") from None
        plan.publish()
    images = sum(o.image is not None for s in problem.stops for o in s.observations.values())
    print(f"wrote {out / native.FILE}: {len(problem.stops)} stops, {len(problem.cameras)}"
          f" camera(s), {images} images, {problem.board_shown}")
    return 0

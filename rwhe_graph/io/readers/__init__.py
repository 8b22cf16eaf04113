"""Dataset readers, one module per file layout, and the dispatcher that recognises a folder.

Each reader module has ``NAME``, ``recognises(folder) -> bool``, ``read(folder) ->
Problem`` and, where the layout can hold a problem, ``write(problem, folder)``; it
converts its file's pose convention once, and its docstring says which direction
its poses have.  Readers of layouts that do not say everything (the board, the mount)
set ``SETTINGS = True`` and take them as keywords or from ``rwhe.json`` beside the
data (:mod:`.common`).  To add a layout: write the module and add it to ``READERS``
(first match wins: each layout is recognised by a file of its own, and the paper's,
which also takes a bare ``images/`` folder, comes last).
"""

from __future__ import annotations

import os
from pathlib import Path

from ...errors import CalibrationError
from ...model.checks import shown
from ...model.problem import Problem
from ..inputs import reading_policy
from . import csv_poses, easy_handeye, ground_truth, native, paper, rosbag, rwhe_calib, visp
from .common import matching
from .robot import robot_files

READERS = (native, rosbag, visp, rwhe_calib, easy_handeye, csv_poses, paper)


def load_dataset(path: str | os.PathLike, *, allow_outside: bool = False,
                 **settings) -> Problem:
    """Load a dataset folder (or a ROS 1 ``.bag`` file) in any known layout.

    Every file is checked before any work (:mod:`.validate`): regular files only, inside
    the folder once symlinks are resolved, sizes and numbers bounded (:mod:`..limits`).

    Parameters
    ----------
    path : folder of a dataset: ``dataset.json`` (native), the paper's layout
        (``calibration_object.txt``, ``robot_cali.txt``, ``images/cameraK/``), ViSP's,
        RWHE-Calib's, easy_handeye's samples, ``poses.csv``, or a ROS bag
    allow_outside : accept files (images, symlinks) that lie outside the folder
    **settings : what a foreign layout does not say (``board``: a board entry,
        ``mount``, bag frames and topics); they override its ``rwhe.json``

    Returns
    -------
    Problem - validated; raises :class:`~rwhe_graph.CalibrationError` on bad input
    """
    folder = Path(path)
    if not folder.exists():
        raise CalibrationError(f"{shown(folder)}: no such dataset folder")
    settings = {k: v for k, v in settings.items() if v is not None}
    with reading_policy(allow_outside):
        for reader in READERS:
            if not reader.recognises(folder):
                continue
            if getattr(reader, "SETTINGS", False):
                return reader.read(folder, **settings)
            extra = sorted(set(settings) - {"mount"})
            if extra:
                raise CalibrationError(f"{shown(folder)}: the {reader.NAME} layout says its own"
                                       f" {', '.join(extra)}; those settings are for layouts"
                                       " that do not")
            problem = reader.read(folder)
            return problem.with_mount(settings["mount"], "--mount") if "mount" in settings \
                else problem
    raise CalibrationError(
        f"{shown(folder)}: not a dataset: expected {native.FILE} (native layout),"
        " robot_cali.txt, calibration_object.txt and images/ (the paper's layout),"
        f" pose_rPe_N.yaml (ViSP), {rwhe_calib.FILE} (RWHE-Calib), *.samples (easy_handeye),"
        f" {csv_poses.FILE} or a ROS bag")


def layout_of(folder: str | os.PathLike) -> str | None:
    """The name of the layout ``folder`` holds (the first reader that recognises it), or
    None: what an output plan asks before it writes into a folder."""
    folder = Path(folder)
    if not folder.is_dir():
        return None
    return next((reader.NAME for reader in READERS if reader.recognises(folder)), None)


def input_paths(folder: str | os.PathLike, problem: Problem | None = None):
    """(files, folders) a run must never write onto or into: every layout's own files in
    the dataset folder (``FILES``, present or not, so that no output turns the folder
    into another layout; and the files there that match a layout's ``PATTERNS``, such
    as ViSP's pose files or a bag), ``ground_truth.json``, the layouts' image folders
    (``DIRS``) and every file ``problem`` reads (its images, its robot's URDF file).
    ``folder`` may be a bag file: then its folder holds the layouts' files, and the bag
    is an input."""
    given = Path(folder)
    folder = given.parent if given.suffix == ".bag" and not given.is_dir() else given
    files = {folder / ground_truth.FILE}
    if folder != given:
        files.add(given)
    dirs = set()
    patterns = []
    for reader in READERS:
        files.update(folder / name for name in getattr(reader, "FILES", ()))
        dirs.update(folder / name for name in getattr(reader, "DIRS", ()))
        patterns += getattr(reader, "PATTERNS", ())
    files.update(matching(folder, patterns))
    if problem is not None:
        files.update(o.image for s in problem.stops for o in s.observations.values()
                     if o.image is not None)
        files.update(p for paths in problem.internal_images.values() for p in paths)
        files.update(robot_files(problem.robot))
    return files, dirs


__all__ = ["READERS", "input_paths", "layout_of", "load_dataset", "csv_poses", "easy_handeye",
           "native", "paper", "rosbag", "rwhe_calib", "visp"]

"""Dataset readers, one module per file layout, and the dispatcher that recognises a folder.

Each reader module has ``NAME``, ``recognises(folder) -> bool``, ``read(folder) ->
Problem`` and, where the layout can hold a problem, ``write(problem, folder)``; it
converts its file's pose convention once, and its docstring says which direction
its poses have.  To add a layout: write the module and add it to ``READERS``
(first match wins, so a layout with a file of its own comes first).
"""

from __future__ import annotations

import os
from pathlib import Path

from ..checks import shown
from ..errors import CalibrationError
from ..inputs import reading_policy
from ..problem import Problem
from . import ground_truth, native, paper

READERS = (native, paper)


def load_dataset(path: str | os.PathLike, *, allow_outside: bool = False) -> Problem:
    """Load a dataset folder in any known layout.

    Every file is checked before any work (:mod:`.validate`): regular files only, inside
    the folder once symlinks are resolved, sizes and numbers bounded (:mod:`..limits`).

    Parameters
    ----------
    path : folder of a dataset: ``dataset.json`` (native) or the paper's layout
        (``calibration_object.txt``, ``robot_cali.txt``, ``images/cameraK/``)
    allow_outside : accept files (images, symlinks) that lie outside the folder

    Returns
    -------
    Problem - validated; raises :class:`~rwhe_graph.CalibrationError` on bad input
    """
    folder = Path(path)
    if not folder.is_dir():
        raise CalibrationError(f"{shown(folder)}: no such dataset folder")
    with reading_policy(allow_outside):
        for reader in READERS:
            if reader.recognises(folder):
                return reader.read(folder)
    raise CalibrationError(
        f"{shown(folder)}: not a dataset: expected {native.FILE} (native layout) or"
        " robot_cali.txt, calibration_object.txt and images/ (the paper's layout)")


def input_paths(folder: str | os.PathLike, problem: Problem | None = None):
    """(files, folders) a run must never write onto or into: every layout's own files in
    ``folder`` (present or not, so that no output turns the folder into another layout),
    ``ground_truth.json``, the layouts' image folders and every file ``problem`` reads."""
    folder = Path(folder)
    files = {folder / ground_truth.FILE}
    dirs = set()
    for reader in READERS:
        files.update(folder / name for name in getattr(reader, "FILES", ()))
        dirs.update(folder / name for name in getattr(reader, "DIRS", ()))
    if problem is not None:
        files.update(o.image for s in problem.stops for o in s.observations.values()
                     if o.image is not None)
        files.update(p for paths in problem.internal_images.values() for p in paths)
    return files, dirs


__all__ = ["READERS", "input_paths", "load_dataset", "native", "paper"]

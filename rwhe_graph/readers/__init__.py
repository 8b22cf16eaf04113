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

from ..errors import CalibrationError
from ..problem import Problem
from . import native, paper

READERS = (native, paper)


def load_dataset(path: str | os.PathLike) -> Problem:
    """Load a dataset folder in any known layout.

    Parameters
    ----------
    path : folder of a dataset: ``dataset.json`` (native) or the paper's layout
        (``calibration_object.txt``, ``robot_cali.txt``, ``images/cameraK/``)

    Returns
    -------
    Problem - validated; raises :class:`~rwhe_graph.CalibrationError` on bad input
    """
    folder = Path(path)
    if not folder.is_dir():
        raise CalibrationError(f"{folder}: no such dataset folder")
    for reader in READERS:
        if reader.recognises(folder):
            return reader.read(folder)
    raise CalibrationError(
        f"{folder}: not a dataset: expected {native.FILE} (native layout) or robot_cali.txt,"
        " calibration_object.txt and images/ (the paper's layout)")


__all__ = ["READERS", "load_dataset", "native", "paper"]

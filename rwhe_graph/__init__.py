"""rwhe-graph: robot-world hand-eye(s) calibration on a gtsam factor graph.

Solves the paper's ``A_i X = Z_d B_i`` (Tabb & Ahmad Yousef 2017) for one robot and
any number of cameras.  Frames are named ``a_T_b`` (maps frame b to frame a):
eye-in-hand ``X = world_T_base``, ``Z_d = camera_T_hand``; eye-to-hand
``X = board_T_hand`` (reported as ``hand_T_board``), ``Z_d = camera_T_base``.

Data flows one way::

    load_dataset(folder) -> Problem -> calibrate(problem, method) -> Result
                                      -> validate(problem, methods) -> Validation
    read_result("result.json") -> SavedResult (the frames, intrinsics and sigmas again)

The pipeline's names are here; the rest lives in subpackages by role:
``rwhe_graph.graph`` (factor builders and keys for your own gtsam graph),
``rwhe_graph.estimation`` (the optimiser, starts, covariances), ``rwhe_graph.vision``
(detection, PnP), ``model``, ``methods``, ``diagnostics``, ``io``, ``online``, ``sim``,
``app``.  Names load on first use, so that ``import rwhe_graph`` (and ``rwhe --help``)
stays cheap.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

__version__ = "0.2.0"

#: public name -> the module that defines it
_WHERE = {
    "calibrate": ".pipeline", "validate": ".validation", "Result": ".result",
    "read_result": ".result_file", "SavedResult": ".result_file",
    "CalibrationError": ".errors",
    "load_dataset": ".io.readers", "READERS": ".io.readers",
    "Problem": ".model.problem", "Stop": ".model.problem", "Observation": ".model.problem",
    "Camera": ".model.problem",
    "Target": ".model.targets", "Chessboard": ".model.targets", "Detection": ".model.targets",
    "TARGETS": ".model.targets",
    "METHODS": ".methods", "Method": ".methods",
    "Mount": ".model.frames", "EYE_IN_HAND": ".model.frames", "EYE_TO_HAND": ".model.frames",
    "OnlineCalibrator": ".online",
}

__all__ = ["calibrate", "validate", "Result", "read_result", "SavedResult", "CalibrationError",
           "load_dataset", "READERS",
           "Problem", "Stop", "Observation", "Camera", "Target", "Chessboard", "Detection",
           "TARGETS", "METHODS", "Method", "Mount", "EYE_IN_HAND", "EYE_TO_HAND",
           "OnlineCalibrator", "__version__"]

if TYPE_CHECKING:
    from .errors import CalibrationError
    from .io.readers import READERS, load_dataset
    from .methods import METHODS, Method
    from .model.frames import EYE_IN_HAND, EYE_TO_HAND, Mount
    from .model.problem import Camera, Observation, Problem, Stop
    from .model.targets import TARGETS, Chessboard, Detection, Target
    from .online import OnlineCalibrator
    from .pipeline import calibrate
    from .result import Result
    from .result_file import SavedResult, read_result
    from .validation import validate


def __getattr__(name: str):
    if name not in _WHERE:
        raise AttributeError(f"module 'rwhe_graph' has no attribute {name!r}")
    value = getattr(importlib.import_module(_WHERE[name], __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_WHERE))

"""rwhe-graph: robot-world hand-eye(s) calibration on a gtsam factor graph.

Data flows one way: files (:mod:`.io`) -> :class:`.problem.Problem` ->
detection (:mod:`.detect`) -> graph (:mod:`.graph`) -> results and metrics.
"""

from .calibrate import METHODS, Calibration, calibrate
from .errors import CalibrationError
from .readers import load_dataset
from .problem import Camera, Observation, Problem, Stop
from .targets import Chessboard, Target

__version__ = "0.1.0"
__all__ = ["METHODS", "Calibration", "calibrate", "CalibrationError", "load_dataset", "Chessboard", "Target",
           "Camera", "Observation", "Problem", "Stop"]

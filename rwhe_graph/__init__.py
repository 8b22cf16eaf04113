"""rwhe-graph: robot-world hand-eye(s) calibration on a gtsam factor graph.

Solves the paper's ``A_i X = Z_d B_i`` (Tabb & Ahmad Yousef 2017) for one robot and
any number of cameras.  Frames are named ``a_T_b`` (maps frame b to frame a):
eye-in-hand ``X = world_T_base``, ``Z_d = camera_T_hand``; eye-to-hand
``X = board_T_hand`` (reported as ``hand_T_board``), ``Z_d = camera_T_base``.

Data flows one way::

    load_dataset(folder) -> Problem -> calibrate(problem, method) -> Result

Public names
------------
calibrate, Result : one calibration, and its typed result (``summary()``, ``to_json()``)
load_dataset, READERS : read a dataset folder in any supported layout
Problem, Stop, Observation, Camera : the data model
Target, Chessboard, Detection, TARGETS : calibration targets
METHODS, Method : the method registry
Mount, EYE_IN_HAND, EYE_TO_HAND : which frames A, B, X, Z are
Keys, Loop, ImageCorners, add_loop_factors, add_reprojection_factors,
    add_joint_reprojection_factors, add_robot_priors, ... : factor builders for your own
    gtsam graph, with your keys and noise models (see also the ``factors`` package and
    examples/mobile_manipulator.py)
loops_of, corner_images, loops_per_camera : a problem's measurements in the paper's symbols
closed_form_start, starting_point, opencv_robot_world_hand_eye : initial X and Z_d
find_target, solve_pnp : the board's corners in an image, and its pose from them
levenberg_marquardt, pose_covariances : the solver and covariance steps
CalibrationError : the one exception for bad input and degenerate data
OnlineCalibrator : calibration while collecting (ISAM2, stop by stop; see rwhe_graph.online)
rank_candidates : the next best stops (rwhe_graph.suggest.rank; ``OnlineCalibrator.suggest``)
"""

from .builders import (ImageCorners, Loop, add_intrinsics, add_joint_reprojection_factors,
                       add_loop_factors, add_reprojection_factors, add_robot_priors,
                       add_rotation_factors, calibration_of, camera_weights, loop_noise,
                       loop_noise_models, pose_values)
from .calibrate import calibrate
from .covariance import pose_covariances
from .detect import solve_pnp
from .search import find_target
from .init import closed_form_start, opencv_robot_world_hand_eye, starting_point
from .measurements import corner_images, loops_of, loops_per_camera
from .errors import CalibrationError
from .frames import EYE_IN_HAND, EYE_TO_HAND, Mount
from .keys import KEYS, Keys
from .methods import METHODS, Method
from .online import OnlineCalibrator
from .suggest import rank as rank_candidates
from .problem import Camera, Observation, Problem, Stop
from .readers import READERS, load_dataset
from .result import Result
from .solvers import levenberg_marquardt
from .targets import TARGETS, Chessboard, Detection, Target

__version__ = "0.2.0"
__all__ = ["calibrate", "Result", "load_dataset", "READERS", "Problem", "Stop", "Observation",
           "Camera", "Target", "Chessboard", "Detection", "TARGETS", "METHODS", "Method",
           "Mount", "EYE_IN_HAND", "EYE_TO_HAND", "Keys", "KEYS", "Loop", "ImageCorners",
           "add_loop_factors", "add_rotation_factors", "add_reprojection_factors",
           "add_joint_reprojection_factors", "add_robot_priors", "add_intrinsics",
           "calibration_of", "camera_weights", "loop_noise", "loop_noise_models", "pose_values",
           "loops_of", "corner_images", "loops_per_camera", "closed_form_start",
           "opencv_robot_world_hand_eye", "starting_point", "find_target", "solve_pnp",
           "levenberg_marquardt", "pose_covariances", "CalibrationError", "OnlineCalibrator",
           "rank_candidates", "__version__"]

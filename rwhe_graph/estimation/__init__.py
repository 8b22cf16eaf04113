"""Estimation: the optimiser, starting points, closed forms, covariances.

:func:`levenberg_marquardt` (gtsam's, or the project's loop where gtsam would copy the
Values per Python factor call), the closed-form starts (:func:`closed_form_start`,
:func:`opencv_robot_world_hand_eye`) and :func:`pose_covariances`.
"""

from .covariance import pose_covariances
from .lm import levenberg_marquardt
from .starts import closed_form_start, opencv_robot_world_hand_eye, starting_point

__all__ = ["levenberg_marquardt", "pose_covariances", "closed_form_start",
           "opencv_robot_world_hand_eye", "starting_point"]

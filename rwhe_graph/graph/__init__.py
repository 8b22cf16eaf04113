"""Graph building: the paper's measurements as gtsam factors, with your keys and noise models.

Everything needed to put the calibration's factors into a gtsam graph of your own: the
measurements (:class:`Loop`, :class:`ImageCorners`, and :func:`loops_of`,
:func:`corner_images` from a Problem), the keys (:class:`Keys`) and the builders
(``add_*``).  Starts and the optimiser are in :mod:`rwhe_graph.estimation`, PnP in
:mod:`rwhe_graph.vision`; the factors themselves in the ``factors`` package.
"""

from .builders import (
    ImageCorners,
    Loop,
    add_intrinsics,
    add_joint_reprojection_factors,
    add_loop_factors,
    add_reprojection_factors,
    add_robot_priors,
    add_rotation_factors,
    add_start_priors,
    calibration_of,
    camera_weights,
    corner_noise,
    loop_noise,
    loop_noise_models,
    pose_values,
)
from .keys import KEYS, Keys
from .measurements import corner_images, loops_of, loops_per_camera

__all__ = ["Keys", "KEYS", "Loop", "ImageCorners", "add_loop_factors", "add_rotation_factors",
           "add_reprojection_factors", "add_joint_reprojection_factors", "add_robot_priors",
           "add_start_priors", "corner_noise", "add_intrinsics", "calibration_of",
           "camera_weights", "loop_noise", "loop_noise_models", "pose_values", "loops_of",
           "corner_images", "loops_per_camera"]

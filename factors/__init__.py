"""Custom gtsam factors for robot-world hand-eye calibration, usable in any gtsam graph.

Each factory returns a ``gtsam.CustomFactor`` with analytic Jacobians; the
residuals are pure numpy functions of 4x4 poses (see each module).
"""

from .kinematics import (
                         kinematic_residual,
                         make_kinematic_factor,
                         make_kinematic_prior,
                         make_shared_kinematic_factors,
)
from .loop import (
                         c1_residual,
                         c2_residual,
                         geodesic_residual,
                         make_c1_factor,
                         make_c2_factor,
                         make_geodesic_factor,
                         make_loop_factor,
)
from .reprojection import (
                         CheiralityError,
                         make_joint_reprojection_factor,
                         make_reprojection_factor,
                         reprojection_residual,
)
from .rotation import c1_rotation_residual, c2_rotation_residual, make_rotation_factor

__all__ = ["c1_residual", "c2_residual", "geodesic_residual", "make_c1_factor",
           "make_c2_factor", "make_geodesic_factor", "make_loop_factor",
           "make_reprojection_factor", "make_joint_reprojection_factor", "CheiralityError",
           "reprojection_residual", "c1_rotation_residual", "c2_rotation_residual",
           "make_rotation_factor", "kinematic_residual", "make_kinematic_factor",
           "make_kinematic_prior", "make_shared_kinematic_factors"]

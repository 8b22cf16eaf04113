"""Robot-kinematics factor: a stop's robot pose B_i against the forward kinematics of its
joint readings under the kinematic deviations ``delta``.

Variables: B_i, a ``gtsam.Pose3`` (the paper's B: ``hand_T_base`` eye-in-hand,
``base_T_hand`` eye-to-hand), and ``delta``, a gtsam Vector of size P shared by all stops.
Residual (6,): ``Log(B_fk(q_i, delta)^-1 B_i)``, gtsam's PriorFactorPose3 with the
measurement B_fk, so the robot's noise models carry over unchanged.

The chain math is not here: the caller passes ``forward(q, delta) -> (base_T_hand (4, 4),
d base_T_hand / d delta (6, P))`` in gtsam's right tangent (rwhe_graph's
``KinematicModel.forward`` or ``forward_function``).
"""

from __future__ import annotations

from collections.abc import Callable

import gtsam
import numpy as np

from .lie import invert

#: Which pose the robot variable is: the paper's B for eye-in-hand and for eye-to-hand.
ROBOT_POSES = ("hand_T_base", "base_T_hand")

Forward = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


def kinematic_residual(robot_pose: np.ndarray, delta: np.ndarray, joints: np.ndarray,
                       forward: Forward, robot_frames: str = "hand_T_base", jacobians=False):
    """``Log(B_fk^-1 B)`` (6,), ``[rot (rad), trans (units)]``.

    Parameters
    ----------
    robot_pose : ndarray, (4, 4)
        B, the stop's robot pose variable: hand_T_base or base_T_hand (``robot_frames``).
    delta : ndarray, (P,)
        Kinematic deviations (the units ``forward`` takes).
    joints : ndarray, (J,)
        The stop's joint readings.
    forward : callable
        ``forward(joints, delta) -> (base_T_hand (4, 4), jacobian (6, P))``.
    robot_frames : str
        ``"hand_T_base"`` or ``"base_T_hand"``: which pose B is.
    jacobians : bool
        Also return d/dB (6, 6) in B's right tangent and d/ddelta (6, P).
    """
    base_T_hand, d_base_T_hand = forward(joints, delta)
    if robot_frames == "hand_T_base":
        robot_fk = invert(base_T_hand)
        # (T Exp(J e))^-1 = Exp(-J e) T^-1 = T^-1 Exp(-Ad(T) J e).
        d_robot_fk = -gtsam.Pose3(base_T_hand).AdjointMap() @ d_base_T_hand
    else:
        robot_fk, d_robot_fk = base_T_hand, d_base_T_hand
    error = gtsam.Pose3(invert(robot_fk) @ robot_pose)
    residual = gtsam.Pose3.Logmap(error)
    if not jacobians:
        return residual
    log_derivative = gtsam.Pose3.LogmapDerivative(residual)
    # B_fk -> B_fk Exp(D e) turns E = B_fk^-1 B into Exp(-D e) E = E Exp(-Ad(E^-1) D e).
    d_delta = -log_derivative @ error.inverse().AdjointMap() @ d_robot_fk
    return residual, log_derivative, d_delta


def make_kinematic_factor(noise: gtsam.noiseModel.Base, key_robot_pose: int, key_delta: int,
                          joints, forward: Forward, robot_frames: str = "hand_T_base"
                          ) -> gtsam.CustomFactor:
    """A CustomFactor on (B_i Pose3, delta Vector) for one stop: :func:`kinematic_residual`.

    Parameters
    ----------
    noise : gtsam.noiseModel.Base
        6-dimensional, in B's right tangent (as a PriorFactorPose3 on B would take).
    key_robot_pose, key_delta : int
        The stop's pose variable and the shared deviation vector (size P).
    joints : array_like, (J,)
        The stop's joint readings (rad, or units for prismatic joints).
    forward : callable
        ``forward(joints, delta) -> (base_T_hand (4, 4), jacobian (6, P))``.
    robot_frames : str
        ``"hand_T_base"`` (eye-in-hand) or ``"base_T_hand"`` (eye-to-hand): what B is.
    """
    if robot_frames not in ROBOT_POSES:
        raise ValueError(f"robot_frames must be one of {ROBOT_POSES}, got {robot_frames!r}")
    joints = np.asarray(joints, dtype=float)

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H) -> np.ndarray:
        robot_pose = values.atPose3(key_robot_pose).matrix()
        delta = values.atVector(key_delta)
        if H is None:
            return kinematic_residual(robot_pose, delta, joints, forward, robot_frames)
        residual, d_robot, d_delta = kinematic_residual(robot_pose, delta, joints, forward,
                                                        robot_frames, jacobians=True)
        H[0] = np.asfortranarray(d_robot)
        H[1] = np.asfortranarray(d_delta)
        return residual

    return gtsam.CustomFactor(noise, [key_robot_pose, key_delta], error)


class SharedKinematics:
    """Every stop's forward kinematics at one ``delta``, computed once per ``delta``: the
    factors of :func:`make_shared_kinematic_factors` read their stop's from it (one
    vectorised pass over the stops instead of a chain evaluation per factor call).

    ``forwards(joints (n, J), delta) -> (base_T_hand (n, 4, 4), jacobian (n, 6, P))``.
    """

    def __init__(self, joints, forwards):
        self.joints = np.asarray(joints, dtype=float)
        self.forwards = forwards
        self._delta: bytes | None = None
        self._poses = self._jacobians = None

    def at(self, k: int, delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Stop ``k``'s (base_T_hand (4, 4), jacobian (6, P)) at ``delta``."""
        key = np.asarray(delta, dtype=float).tobytes()
        if key != self._delta:
            self._poses, self._jacobians = self.forwards(self.joints, np.asarray(delta, float))
            self._delta = key
        return self._poses[k], self._jacobians[k]


def make_shared_kinematic_factors(noises, keys_robot_pose, key_delta: int, joints, forwards,
                                  robot_frames: str = "hand_T_base") -> list[gtsam.CustomFactor]:
    """One :func:`make_kinematic_factor` per stop (``noises``, ``keys_robot_pose`` and the
    rows of ``joints`` (n, J) in order), all reading one :class:`SharedKinematics`."""
    shared = SharedKinematics(joints, forwards)
    return [make_kinematic_factor(noise, key, key_delta, q,
                                  lambda _q, delta, k=k: shared.at(k, delta), robot_frames)
            for k, (noise, key, q) in enumerate(zip(noises, keys_robot_pose, shared.joints))]


def make_kinematic_prior(key_delta: int, sigmas, mean=None) -> gtsam.PriorFactorVector:
    """A prior on the deviations: delta ~ N(``mean`` (default 0), diag(``sigmas``^2)), (P,)
    each; it keeps weakly identified parameters near nominal."""
    sigmas = np.asarray(sigmas, dtype=float)
    mean = np.zeros(sigmas.shape) if mean is None else np.asarray(mean, dtype=float)
    return gtsam.PriorFactorVector(key_delta, mean, gtsam.noiseModel.Diagonal.Sigmas(sigmas))

"""A simulated 6-axis arm: a nominal DH table, the true one it deviates from, gravity sag
and encoder noise, and the inverse kinematics that puts the hand where the simulator
wants it.

A real controller reports the nominal kinematics at its joint readings; the hand is where
the true kinematics put it at the true (deflected) joint angles.  That gap is systematic
(a function of the configuration), which is what :mod:`rwhe_graph.sim.simulate`'s arm
datasets are for.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import gtsam
import numpy as np

from ..model.geometry import invert, make_pose
from ..model.kinematics import DHModel

PI = math.pi
#: The UR5e's published standard DH table: (d mm, a mm, alpha rad, offset rad) per link.
UR5E_LINKS = ((162.5, 0.0, PI / 2, 0.0), (0.0, -425.0, 0.0, 0.0), (0.0, -392.2, 0.0, 0.0),
              (133.3, 0.0, PI / 2, 0.0), (99.7, 0.0, -PI / 2, 0.0), (99.6, 0.0, 0.0, 0.0))
_DOWN = np.array([0.0, 0.0, -1.0])  # gravity in the base frame (the base stands upright)


@dataclass(frozen=True)
class ArmConfig:
    """A simulated serial arm (defaults: a UR5e on a table, the board in front of it).

    Attributes
    ----------
    name : str
        For messages and the ground truth.
    links : tuple of (d, a, alpha, offset)
        The nominal DH table, per link: d and a in mm, alpha and the zero offset in rad.
    convention : str
        ``"standard"`` or ``"modified"`` DH.
    offset_error_deg, length_error_mm, twist_error_deg, d_error_mm : (float, float)
        Ranges of the magnitudes of the true table's deviations from the nominal one, per
        joint zero offset (deg), link length a (mm), link twist alpha (deg) and link
        offset d (mm); each drawn uniformly in its range with a random sign, per seed.
        d is exact by default: on a UR its deviations are mostly absorbed by X and Z (d1,
        d6) or redundant along the parallel axes (d2 + d3 + d4).
    error_scale : float
        Multiplies every deviation and the sag (0: the nominal model is exact).
    encoder_noise_deg : float
        Standard deviation of each joint reading about the true joint angle, deg.
    sag_deg : float
        Gravity sag of the joints in ``sag_joints`` with the arm stretched out
        horizontally, deg; at other configurations proportional to the gravity torque of a
        load at the flange about the joint's axis (the cosine of the arm's elevation).
        The controller does not measure it.
    sag_joints : tuple of int
        Which joints sag (1-based: the shoulder and the elbow).
    home_deg : tuple of float
        The configuration inverse kinematics starts from (turned towards the target), deg:
        elbow up, the flange pointing down.
    joint_limit_deg : float
        Every joint moves within +-this, deg.
    board_centre_mm : (3,) floats
        Eye-in-hand: where the board's centre lies, in the base frame, mm.
    camera_stand_mm : (3,) floats
        Eye-to-hand: where the fixed cameras hang, looking down, in the base frame, mm.
    """

    name: str = "ur5e"
    links: tuple[tuple[float, float, float, float], ...] = UR5E_LINKS
    convention: str = "standard"
    offset_error_deg: tuple[float, float] = (0.02, 0.1)
    length_error_mm: tuple[float, float] = (0.2, 1.0)
    twist_error_deg: tuple[float, float] = (0.02, 0.1)
    d_error_mm: tuple[float, float] = (0.0, 0.0)
    error_scale: float = 1.0
    encoder_noise_deg: float = 0.005
    sag_deg: float = 0.03
    sag_joints: tuple[int, ...] = (2, 3)
    home_deg: tuple[float, ...] = (0.0, -90.0, 90.0, -90.0, -90.0, 0.0)
    joint_limit_deg: float = 360.0
    board_centre_mm: tuple[float, float, float] = (-400.0, -130.0, 0.0)
    camera_stand_mm: tuple[float, float, float] = (-450.0, -130.0, 1000.0)

    def to_dict(self) -> dict:
        """The settings as plain JSON values (for ground_truth.json's ``render``)."""
        return {k: (list(map(list, v)) if k == "links" else list(v) if isinstance(v, tuple)
                    else v) for k, v in dataclasses.asdict(self).items()}

    def robot_document(self) -> dict:
        """The nominal table as dataset.json's ``robot`` entry (mm, rad)."""
        return {"model": "dh", "convention": self.convention, "units": "mm",
                "links": [{"d": d, "a": a, "alpha": alpha, "offset": offset}
                          for d, a, alpha, offset in self.links]}


#: Arms by the name ``rwhe simulate --arm`` takes.
ARMS = {"ur5e": ArmConfig()}


@dataclass(frozen=True)
class ArmStop:
    """The arm at one stop.

    Attributes
    ----------
    joints : (J,) array - the true joint angles (motor side, what a perfect encoder reads), rad
    sag : (J,) array - the unmeasured gravity deflection added to them at the links, rad
    readings : (J,) array - what the controller reports: ``joints`` + encoder noise, rad
    base_T_hand : (4, 4) array - the true hand pose: true kinematics at ``joints + sag``, mm
    reported_base_T_hand : (4, 4) array - the nominal kinematics at ``readings``, mm
    """

    joints: np.ndarray
    sag: np.ndarray
    readings: np.ndarray
    base_T_hand: np.ndarray
    reported_base_T_hand: np.ndarray


class SimulatedArm:
    """An :class:`ArmConfig` with its true kinematic deviations drawn for one seed.

    Parameters
    ----------
    config : ArmConfig
    seed : int
        Draws the deviations (and, through :meth:`noise_rng`, the encoder noise) from
        streams of their own, so that the simulator's other draws stay as they are.

    Attributes
    ----------
    nominal : DHModel
        The model the controller uses (mm).
    delta : (P,) array
        The true deviations from it, in the order of ``nominal.names`` (rad, mm).
    """

    def __init__(self, config: ArmConfig, seed: int = 0):
        self.config = config
        self.nominal = DHModel.from_dict(config.robot_document(), "mm", f"arm {config.name}")
        self.delta = self._deviations(np.random.default_rng([seed, 0x4152]))
        self.noise_rng = np.random.default_rng([seed, 0x4E4F])
        n = self.nominal.n_joints
        if len(config.home_deg) != n:
            raise ValueError(f"home_deg has {len(config.home_deg)} angles for {n} joints")
        # d base_T_hand / d q_j is the column of joint j's zero offset (q_j + offset_j
        # turn the same screw), so the IK needs no Jacobian of its own.
        self._joint_columns = self.nominal.index([f"{j}.offset" for j in
                                                  self.nominal.joint_names])
        links = [{"d": d, "a": a, "alpha": alpha, "offset": offset}
                 for d, a, alpha, offset in config.links]
        # The frames up to each joint's axis (standard DH: frame j-1; modified: frame j).
        ends = range(n) if config.convention == "standard" else range(1, n + 1)
        self._axis_models = [DHModel(links[:k], config.convention, "mm") if k else None
                             for k in ends]
        self._reach = np.array([sum(math.hypot(d, a) for d, a, _, _ in config.links[j:])
                                for j in range(n)])

    def _deviations(self, rng: np.random.Generator) -> np.ndarray:
        """(P,) true deviations: each magnitude uniform in its range, each sign random."""
        c = self.config
        ranges = {"offset": np.radians(c.offset_error_deg), "d": c.d_error_mm,
                  "a": c.length_error_mm, "theta": np.radians(c.offset_error_deg),
                  "alpha": np.radians(c.twist_error_deg)}
        lo, hi = np.array([ranges[name.rpartition(".")[2]] for name in self.nominal.names]).T
        magnitude = rng.uniform(lo, hi)
        sign = rng.choice([-1.0, 1.0], size=magnitude.size)
        return c.error_scale * sign * magnitude

    # -- the true arm -------------------------------------------------------------------

    def true_base_T_hand(self, joints, sag=None) -> np.ndarray:
        """(4, 4) the true hand pose at true joint angles ``joints`` (J,) deflected by
        ``sag`` (J,), rad; mm."""
        link_angles = np.asarray(joints, float) + (0.0 if sag is None else np.asarray(sag))
        return self.nominal.base_T_hand(link_angles, self.delta)

    def sag(self, link_angles) -> np.ndarray:
        """(J,) gravity deflection (rad) of the sagging joints at link angles (J,), rad:
        ``sag_deg`` times the torque of a load at the flange about the joint's axis over
        its largest value (the arm stretched out level)."""
        out = np.zeros(self.nominal.n_joints)
        c = self.config
        scale = np.radians(c.sag_deg) * c.error_scale
        if scale == 0.0:
            return out
        q = np.asarray(link_angles, float)
        base_t_flange = self.nominal.base_T_hand(q, self.delta)[:3, 3]
        for joint in c.sag_joints:
            j = joint - 1
            axis_model = self._axis_models[j]
            base_T_axis = np.eye(4) if axis_model is None else axis_model.base_T_hand(
                q[:axis_model.n_joints], self.delta[:4 * axis_model.n_joints])
            axis, origin = base_T_axis[:3, 2], base_T_axis[:3, 3]
            # A unit load's torque about the axis: positive turns the joint's angle up.
            torque = axis @ np.cross(base_t_flange - origin, _DOWN)
            out[j] = scale * torque / self._reach[j]
        return out

    # -- inverse kinematics -------------------------------------------------------------

    def inverse(self, base_T_hand, max_iterations: int = 200) -> np.ndarray | None:
        """(J,) link angles (rad) at which the TRUE kinematics put the hand at
        ``base_T_hand`` (4, 4, mm), or None where the arm cannot reach it (within its
        joint limits, above the table) from the home configuration turned towards it.

        Damped least squares: ``dq = J^T (J J^T + lambda^2 I)^-1 e`` with e the pose error
        in the hand's tangent, rotation rows scaled to mm by the arm's reach.
        """
        target = np.asarray(base_T_hand, float)
        q = self._seed(target)
        length = float(self._reach[0])
        rows = np.r_[[length] * 3, [1.0] * 3]
        for _ in range(max_iterations):
            pose, jacobian = self.nominal.forward(q, self.delta)
            error = gtsam.Pose3.Logmap(gtsam.Pose3(invert(pose) @ target))
            if np.linalg.norm(error[:3]) < 1e-12 and np.linalg.norm(error[3:]) < 1e-9:
                return self._accepted(q)
            weighted = rows[:, None] * jacobian[:, self._joint_columns]
            residual = rows * error
            # Damping fades as the error does: robust far away, quadratic near the solution.
            damping = min(0.01 * length, float(np.linalg.norm(residual)))
            step = weighted.T @ np.linalg.solve(weighted @ weighted.T
                                                + damping ** 2 * np.eye(6), residual)
            q = q + step * min(1.0, 0.3 / max(float(np.abs(step).max()), 1e-300))
        return None

    def _seed(self, target: np.ndarray) -> np.ndarray:
        """The home configuration, joint 1 turned to the target's azimuth and the last
        joint to its heading (the flange turns about its own axis)."""
        q = np.radians(self.config.home_deg)
        home = self.nominal.base_T_hand(q)
        turn = math.atan2(target[1, 3], target[0, 3]) - math.atan2(home[1, 3], home[0, 3])
        q[0] += turn
        home_R_target = self.nominal.base_T_hand(q)[:3, :3].T @ target[:3, :3]
        q[-1] += math.atan2(home_R_target[1, 0], home_R_target[0, 0])
        return q

    def _accepted(self, q: np.ndarray) -> np.ndarray | None:
        """``q`` wrapped to (-pi, pi], or None past a joint limit or below the table."""
        q = (q + PI) % (2 * PI) - PI
        if np.any(np.abs(q) > np.radians(self.config.joint_limit_deg)):
            return None
        for model in self._axis_models[1:]:
            if model.base_T_hand(q[:model.n_joints], self.delta[:4 * model.n_joints])[2, 3] < 0:
                return None
        return q

    # -- one stop -----------------------------------------------------------------------

    def stop(self, base_T_hand) -> ArmStop | None:
        """The arm holding its hand at ``base_T_hand`` (4, 4, mm), or None if out of reach:
        the true angles, the sag, the controller's readings and both hand poses."""
        link_angles = self.inverse(base_T_hand)
        if link_angles is None:
            return None
        sag = self.sag(link_angles)
        joints = link_angles - sag
        noise = np.radians(self.config.encoder_noise_deg)
        readings = joints + self.noise_rng.normal(scale=noise, size=joints.shape) \
            if noise > 0 else joints.copy()
        return ArmStop(joints, sag, readings, self.true_base_T_hand(joints, sag),
                       self.nominal.base_T_hand(readings))

    def ground_truth(self, stops: list[ArmStop]) -> dict:
        """ground_truth.json's arm entries: the true model and deviations, the true joint
        angles and sag per stop (rad)."""
        return {"robot": self.nominal.to_dict(self.delta),
                "robot_parameters": list(self.nominal.names),
                "robot_delta": self.delta.tolist(),
                "joints": [s.joints.tolist() for s in stops],
                "joint_sag": [s.sag.tolist() for s in stops]}


def stand_T_base(position_mm) -> np.ndarray:
    """(4, 4) rig_T_base of cameras hanging at ``position_mm`` (base frame) looking down."""
    return invert(make_pose(np.diag([1.0, -1.0, -1.0]), np.asarray(position_mm, float)))

"""The chain: fixed transforms and joint motions, base -> hand, and the model over it.

:class:`Chain` evaluates the hand's pose and its derivative by the parameter deviations
for many stops at once; :class:`KinematicModel` is what every robot model (DH, URDF)
offers on top of its chain.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import gtsam
import numpy as np

from factors.lie import invert, skew

from ...errors import CalibrationError
from .. import checks
from .identify import identifiable

#: Millimetres per length unit, for the units a robot model or a dataset may be given in
#: (the one list, model/checks.py's).
MM_PER = checks.MM_PER
CONVENTIONS = ("standard", "modified")
JOINT_TYPES = ("revolute", "prismatic")
#: URDF joint types a calibration chain can hold (``continuous`` is a revolute joint).
URDF_JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed")
#: The six components of an se(3) perturbation, in gtsam's order (rotation first).
TANGENT = ("rx", "ry", "rz", "tx", "ty", "tz")

_X, _, _Z = np.eye(3)  # the chain's axes (shared with the DH model)


def _adjoint(a_T_b: np.ndarray) -> np.ndarray:
    """(6, 6) adjoint of a (4, 4) rigid transform in gtsam's [rotation, translation] order:
    ``a_T_b Exp(xi) = Exp(Ad xi) a_T_b``."""
    rotation, translation = a_T_b[:3, :3], a_T_b[:3, 3]
    result = np.zeros((6, 6))
    result[:3, :3] = result[3:, 3:] = rotation
    result[3:, :3] = skew(translation) @ rotation
    return result


# -- the chain -------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Fixed:
    """A constant transform ``before_T_after`` ((4, 4), dataset units) in the chain."""

    before_T_after: np.ndarray


@dataclass(frozen=True, eq=False)
class Screw:
    """``Exp(s * twist)``: a rotation by ``s`` rad about the unit ``axis`` (3,) through the
    frame's origin (``rotation``), or a translation by ``s`` dataset units along it.

    ``s = nominal + q[joint] + delta[parameter]``; -1 leaves that term out.
    """

    rotation: bool
    axis: np.ndarray
    nominal: float = 0.0
    joint: int = -1
    parameter: int = -1

    @property
    def twist(self) -> np.ndarray:
        """(6,) unit twist ``[w, v]`` in the frame before the screw."""
        return np.r_[self.axis, np.zeros(3)] if self.rotation else np.r_[np.zeros(3), self.axis]

    def matrix(self, s: float) -> np.ndarray:
        """(4, 4) before_T_after for the value ``s``."""
        before_T_after = np.eye(4)
        if self.rotation:
            k = skew(self.axis)
            before_T_after[:3, :3] += math.sin(s) * k + (1.0 - math.cos(s)) * (k @ k)
        else:
            before_T_after[:3, 3] = s * self.axis
        return before_T_after


@dataclass(frozen=True, eq=False)
class Perturbation:
    """``Exp(delta[parameter:parameter + 6])``: a right perturbation in se(3) of the
    transform before it, ``[rx, ry, rz, tx, ty, tz]`` in rad and dataset units."""

    parameter: int


Element = Fixed | Screw | Perturbation


@dataclass(frozen=True)
class _Compiled:
    """The chain at one ``delta``: ``base_T_hand = C_0 M_1(q_1) C_1 ... M_J(q_J) C_J`` with
    constant blocks C and pure joint motions M, and each parameter's twist expressed at the
    end of its block, so that a Jacobian column is ``Ad(hand_T_blockend) twist``."""

    blocks: np.ndarray           # (J + 1, 4, 4)
    joint_rotation: np.ndarray   # (J,) bool
    joint_axes: np.ndarray       # (J, 3)
    param_block: np.ndarray      # (P,) int
    param_twist: np.ndarray      # (P, 6)


class Chain:
    """base -> hand as a product of :class:`Fixed`, :class:`Screw` and :class:`Perturbation`
    elements: the one implementation of the chain math (DH and URDF models build one).

    Parameters
    ----------
    elements : sequence of Element
        base_T_hand is their product, left to right.  Joints ``0..n_joints-1`` each drive
        exactly one Screw, in order; parameters ``0..n_parameters-1`` each enter exactly
        once (a Perturbation takes six).
    n_joints, n_parameters : int
    """

    def __init__(self, elements: Sequence[Element], n_joints: int, n_parameters: int):
        self.elements = tuple(elements)
        self.n_joints = n_joints
        self.n_parameters = n_parameters
        joints = [e.joint for e in self.elements if isinstance(e, Screw) and e.joint >= 0]
        params = []
        for e in self.elements:
            if isinstance(e, Perturbation):
                params += range(e.parameter, e.parameter + 6)
            elif isinstance(e, Screw) and e.parameter >= 0:
                params.append(e.parameter)
        if joints != list(range(n_joints)) or sorted(params) != list(range(n_parameters)):
            raise ValueError("a chain drives each joint once in order and uses each parameter"
                             " once")
        self._cache: tuple[bytes, _Compiled] | None = None

    def compile(self, delta: np.ndarray) -> _Compiled:
        """The chain at ``delta`` ((P,)); the last one is cached (LM asks for every stop at
        the same delta)."""
        key, cache = delta.tobytes(), self._cache
        if cache is not None and cache[0] == key:
            return cache[1]
        blocks, rotation, axes = [], [], []
        block_of = np.zeros(self.n_parameters, dtype=int)
        twist_at_end = np.zeros((self.n_parameters, 6))
        start_T_here = np.eye(4)
        pending: list[tuple[int, np.ndarray, np.ndarray]] = []  # (parameter, twist, start_T_point)

        def close_block():
            for parameter, twist, start_T_point in pending:
                end_T_point = invert(start_T_here) @ start_T_point
                block_of[parameter] = len(blocks)
                twist_at_end[parameter] = _adjoint(end_T_point) @ twist
            blocks.append(start_T_here)
            pending.clear()

        for element in self.elements:
            if isinstance(element, Fixed):
                start_T_here = start_T_here @ element.before_T_after
            elif isinstance(element, Perturbation):
                xi = delta[element.parameter:element.parameter + 6]
                start_T_here = start_T_here @ gtsam.Pose3.Expmap(xi).matrix()
                # Exp(xi + e) = Exp(xi) Exp(J_r(xi) e): gtsam's ExpmapDerivative is J_r.
                right_jacobian = gtsam.Pose3.ExpmapDerivative(xi)
                pending += [(element.parameter + k, right_jacobian[:, k], start_T_here)
                            for k in range(6)]
            else:
                s = element.nominal + (delta[element.parameter] if element.parameter >= 0 else 0.0)
                # Only the constant part sits in the block; the joint's motion about the same
                # axis commutes with it, so the block may end right here.
                start_T_here = start_T_here @ element.matrix(s)
                if element.parameter >= 0:
                    pending.append((element.parameter, element.twist, start_T_here))
                if element.joint >= 0:
                    close_block()
                    start_T_here = np.eye(4)
                    rotation.append(element.rotation)
                    axes.append(element.axis)
        close_block()
        compiled = _Compiled(np.array(blocks), np.array(rotation, dtype=bool),
                             np.array(axes, dtype=float).reshape(-1, 3), block_of, twist_at_end)
        self._cache = (key, compiled)
        return compiled

    @staticmethod
    def _motions(compiled: _Compiled, joints: np.ndarray) -> np.ndarray:
        """(n, J, 4, 4) joint motions M_j(q) for joint readings (n, J)."""
        n, count = joints.shape
        motions = np.zeros((n, count, 4, 4))
        motions[:, :, [0, 1, 2, 3], [0, 1, 2, 3]] = 1.0
        rot = compiled.joint_rotation
        if rot.any():
            k = np.stack([skew(a) for a in compiled.joint_axes[rot]])    # (Jr, 3, 3)
            s = joints[:, rot][:, :, None, None]
            motions[:, rot, :3, :3] += np.sin(s) * k + (1.0 - np.cos(s)) * (k @ k)
        if (~rot).any():
            motions[:, ~rot, :3, 3] = joints[:, ~rot, None] * compiled.joint_axes[~rot]
        return motions

    def base_T_hands(self, joints: np.ndarray, delta: np.ndarray) -> np.ndarray:
        """(n, 4, 4) base_T_hand for joint readings (n, J) at ``delta`` (P,)."""
        compiled = self.compile(delta)
        motions = self._motions(compiled, joints)
        base_T_here = np.broadcast_to(compiled.blocks[0], (len(joints), 4, 4))
        for j in range(self.n_joints):
            base_T_here = base_T_here @ motions[:, j] @ compiled.blocks[j + 1]
        return np.array(base_T_here)

    def forwards(self, joints: np.ndarray, delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """base_T_hand (n, 4, 4) and its Jacobian (n, 6, P) w.r.t. delta in the right tangent
        ``base_T_hand(delta + e) = base_T_hand(delta) Exp(J e)``, [rx, ry, rz, tx, ty, tz]."""
        compiled = self.compile(delta)
        motions = self._motions(compiled, joints)
        n = len(joints)
        # blockend_T_hand[b]: from the end of block b (just before joint b's motion) to the hand.
        blockend_T_hand = np.empty((self.n_joints + 1, n, 4, 4))
        blockend_T_hand[-1] = np.eye(4)
        for b in range(self.n_joints - 1, -1, -1):
            blockend_T_hand[b] = motions[:, b] @ compiled.blocks[b + 1] @ blockend_T_hand[b + 1]
        base_T_hand = compiled.blocks[0] @ blockend_T_hand[0]
        # Ad(hand_T_end) [w; v] = [R^T w; R^T (v - t x w)] with end_T_hand = (R, t), for every
        # parameter at once: (P, n, ...) gathered by the block each one sits at the end of.
        end_T_hand = blockend_T_hand[compiled.param_block]
        w, v = compiled.param_twist[:, None, :3], compiled.param_twist[:, None, 3:]
        moment = v - np.cross(end_T_hand[..., :3, 3], w)
        hand_R_end = np.swapaxes(end_T_hand[..., :3, :3], -1, -2)
        columns = np.concatenate([hand_R_end @ w[..., None], hand_R_end @ moment[..., None]],
                                 axis=2)                                    # (P, n, 6, 1)
        jacobian = np.ascontiguousarray(np.moveaxis(columns[..., 0], 0, -1))
        return base_T_hand, jacobian


# -- models ----------------------------------------------------------------------------

class KinematicModel:
    """A serial robot with named kinematic parameters; DH and URDF models derive from it.

    ``delta`` is always the (P,) vector of deviations from the nominal model, in the order
    of :attr:`names`: angles in rad, lengths in the model's :attr:`units` (the dataset's),
    URDF origin perturbations as se(3) right perturbations ``[rx, ry, rz, tx, ty, tz]``.
    Joint readings ``q`` are (J,) in rad (revolute) or :attr:`units` (prismatic), in the
    order of :attr:`joint_names`.  ``None`` for delta means the nominal model (zeros).

    Attributes
    ----------
    names : tuple of str, (P,)
        Parameter names, e.g. ``"joint2.offset"``, ``"link3.a"``.
    joint_names : tuple of str, (J,)
    angular : ndarray, (P,) bool
        True where the parameter is an angle (rad), False where it is a length (units).
    units : str
        The length unit of every translation the model takes and returns (a key of MM_PER).
    """

    def __init__(self, chain: Chain, names: Sequence[str], joint_names: Sequence[str],
                 angular: Sequence[bool], units: str):
        self.chain = chain
        self.names = tuple(names)
        self.joint_names = tuple(joint_names)
        self.angular = np.asarray(angular, dtype=bool)
        self.units = units

    @property
    def n_joints(self) -> int:
        return self.chain.n_joints

    @property
    def n_parameters(self) -> int:
        return self.chain.n_parameters

    def __repr__(self) -> str:
        return (f"{type(self).__name__}({self.n_joints} joints, {self.n_parameters} parameters,"
                f" units {self.units!r})")

    # -- checked inputs ----------------------------------------------------------------

    def _joints(self, q, where: str = "joint readings") -> np.ndarray:
        try:
            joints = np.asarray(q, dtype=float)
        except (TypeError, ValueError):
            raise CalibrationError(f"{where}: expected {self.n_joints} numbers") from None
        if joints.ndim != 1 or joints.shape[0] != self.n_joints:
            raise CalibrationError(
                f"{where}: got {joints.size if joints.ndim == 1 else joints.shape} values, the"
                f" robot model has {self.n_joints} joints ({', '.join(self.joint_names)})")
        if not np.all(np.isfinite(joints)):
            raise CalibrationError(f"{where}: NaN or infinite joint readings {joints.tolist()}")
        return joints

    def _stops(self, Q) -> np.ndarray:
        try:
            joints = np.asarray(Q, dtype=float)
        except (TypeError, ValueError):
            raise CalibrationError(f"joint readings: expected rows of {self.n_joints}"
                                   " numbers") from None
        if joints.ndim != 2 or joints.shape[1] != self.n_joints:
            raise CalibrationError(
                f"joint readings: expected shape (stops, {self.n_joints}) for a robot of"
                f" {self.n_joints} joints, got {joints.shape}")
        bad = np.flatnonzero(~np.all(np.isfinite(joints), axis=1))
        if bad.size:
            raise CalibrationError(f"joint readings of stop {bad[0]}: NaN or infinite values")
        return joints

    def _delta(self, delta) -> np.ndarray:
        if delta is None:
            return np.zeros(self.n_parameters)
        values = np.asarray(delta, dtype=float).ravel()
        if values.shape != (self.n_parameters,):
            raise CalibrationError(f"kinematic deviations: expected {self.n_parameters} values"
                                   f" ({self.names[0]} ...), got {values.size}")
        if not np.all(np.isfinite(values)):
            raise CalibrationError("kinematic deviations have NaN or infinite values")
        return values

    # -- forward kinematics --------------------------------------------------------------

    def base_T_hand(self, q, delta=None) -> np.ndarray:
        """(4, 4) hand pose in the base frame for joint readings ``q`` (J,), model units."""
        return self.chain.base_T_hands(self._joints(q)[None], self._delta(delta))[0]

    def hand_T_base(self, q, delta=None) -> np.ndarray:
        """(4, 4) the inverse of :meth:`base_T_hand`: the paper's B_i (eye-in-hand)."""
        return invert(self.base_T_hand(q, delta))

    def jacobian(self, q, delta=None) -> np.ndarray:
        """(6, P) d base_T_hand / d delta in gtsam's right tangent ``[rx, ry, rz, tx, ty, tz]``:
        ``base_T_hand(q, delta + e) ~ base_T_hand(q, delta) Exp(jacobian @ e)``; rows per
        rad and per unit, columns per unit of each parameter."""
        return self.forward(q, delta)[1]

    def forward(self, q, delta=None) -> tuple[np.ndarray, np.ndarray]:
        """``(base_T_hand (4, 4), jacobian (6, P))`` at one stop: the callable a
        :func:`factors.kinematics.make_kinematic_factor` takes."""
        base_T_hand, jacobian = self.chain.forwards(self._joints(q)[None], self._delta(delta))
        return base_T_hand[0], jacobian[0]

    def base_T_hands(self, Q, delta=None) -> np.ndarray:
        """(n, 4, 4) base_T_hand for the joint readings of n stops ``Q`` (n, J)."""
        return self.chain.base_T_hands(self._stops(Q), self._delta(delta))

    def hand_T_bases(self, Q, delta=None) -> np.ndarray:
        """(n, 4, 4) hand_T_base (the paper's B_i, eye-in-hand) of n stops ``Q`` (n, J)."""
        base_T_hand = self.base_T_hands(Q, delta)
        hand_T_base = np.zeros_like(base_T_hand)
        hand_T_base[:, :3, :3] = np.swapaxes(base_T_hand[:, :3, :3], 1, 2)
        hand_T_base[:, :3, 3] = -np.einsum("nji,nj->ni", base_T_hand[:, :3, :3],
                                           base_T_hand[:, :3, 3])
        hand_T_base[:, 3, 3] = 1.0
        return hand_T_base

    def jacobians(self, Q, delta=None) -> np.ndarray:
        """(n, 6, P) :meth:`jacobian` at n stops ``Q`` (n, J)."""
        return self.forwards(Q, delta)[1]

    def forwards(self, Q, delta=None) -> tuple[np.ndarray, np.ndarray]:
        """``(base_T_hand (n, 4, 4), jacobian (n, 6, P))`` at n stops ``Q`` (n, J)."""
        return self.chain.forwards(self._stops(Q), self._delta(delta))

    # -- parameters --------------------------------------------------------------------

    def index(self, names: Sequence[str]) -> np.ndarray:
        """(k,) positions in ``delta`` of the parameters ``names``."""
        where = {name: i for i, name in enumerate(self.names)}
        unknown = [name for name in names if name not in where]
        if unknown:
            raise CalibrationError(f"unknown kinematic parameter {unknown[0]!r}; the model's are"
                                   f" {', '.join(self.names)}")
        return np.array([where[name] for name in names], dtype=int)

    def expand(self, delta_free, free: Sequence[str], held_delta=None) -> np.ndarray:
        """(P,) full delta from the (k,) values of the parameters ``free``; the others keep
        ``held_delta`` (P,) (default zeros: held at nominal)."""
        delta = self._delta(held_delta).copy()
        delta[self.index(free)] = np.asarray(delta_free, dtype=float)
        return delta

    def forward_function(self, free: Sequence[str] | None = None, held_delta=None
                         ) -> Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
        """``forward(q, delta_free) -> (base_T_hand (4, 4), jacobian (6, k))`` over the
        parameters ``free`` alone (default: all), the others held at ``held_delta``: the
        callable for :func:`factors.kinematics.make_kinematic_factor` when the graph's
        delta variable holds only the identifiable parameters."""
        index = np.arange(self.n_parameters) if free is None else self.index(free)
        held = self._delta(held_delta)

        def forward(q, delta_free):
            delta = held.copy()
            delta[index] = delta_free
            base_T_hand, jacobian = self.forward(q, delta)
            return base_T_hand, jacobian[:, index]

        return forward

    def sigmas(self, angle: float, length: float) -> np.ndarray:
        """(P,) a prior's sigma per parameter: ``angle`` (rad) for angles, ``length``
        (model units) for lengths; URDF origin perturbations count by component."""
        return np.where(self.angular, float(angle), float(length))

    def identifiability(self, Q, delta=None, **options):
        """Which deviations the stops ``Q`` (n, J) identify (see :func:`identifiable`)."""

        base_T_hand, jacobian = self.forwards(Q, delta)
        return identifiable(jacobian, base_T_hand, self.names, **options)

    def to_dict(self, delta=None) -> dict:
        raise NotImplementedError


def units_of(units, where) -> str:
    if not isinstance(units, str) or units not in MM_PER:
        given = repr(checks.shown(units)) if isinstance(units, str) else checks.kind(units)
        raise CalibrationError(f"{where}: unknown length unit {given}; use one of"
                               f" {', '.join(MM_PER)}")
    return units


def where_of(where) -> checks.Where:
    return where if isinstance(where, checks.Where) else checks.Where(where)

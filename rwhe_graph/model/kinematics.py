"""Serial-chain robot models: forward kinematics, its derivative with respect to the
deviations ``delta`` of the kinematic parameters from their nominal values, and which
deviations hand-eye data can identify.

URDF files are read with yourdfpy (the optional extra ``robot``) rather than pinocchio
(``pin``): yourdfpy is pure Python over lxml, so it installs wherever this package does,
and it hands over each joint as the file writes it (type, parent, child, origin, axis,
mimic), which is all a chain needs; pin is a compiled stack (boost, urdfdom, coal wheels
per Python and platform) whose dynamics we would not use.  No mesh is loaded.  The DH
model needs neither library.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import gtsam
import numpy as np

from factors.lie import invert, skew

from ..errors import CalibrationError
from . import checks, limits

#: Millimetres per length unit, for the units a robot model or a dataset may be given in.
MM_PER = {"m": 1000.0, "cm": 10.0, "mm": 1.0, "in": 25.4}
CONVENTIONS = ("standard", "modified")
JOINT_TYPES = ("revolute", "prismatic")
#: URDF joint types a calibration chain can hold (``continuous`` is a revolute joint).
URDF_JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed")
#: The six components of an se(3) perturbation, in gtsam's order (rotation first).
TANGENT = ("rx", "ry", "rz", "tx", "ty", "tz")

_X, _, _Z = np.eye(3)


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

    def identifiability(self, Q, delta=None, **options) -> Identifiability:
        """Which deviations the stops ``Q`` (n, J) identify (see :func:`identifiable`)."""
        base_T_hand, jacobian = self.forwards(Q, delta)
        return identifiable(jacobian, base_T_hand, self.names, **options)

    def to_dict(self, delta=None) -> dict:
        raise NotImplementedError


def _units(units, where) -> str:
    if not isinstance(units, str) or units not in MM_PER:
        given = repr(checks.shown(units)) if isinstance(units, str) else checks.kind(units)
        raise CalibrationError(f"{where}: unknown length unit {given}; use one of"
                               f" {', '.join(MM_PER)}")
    return units


def _where(where) -> checks.Where:
    return where if isinstance(where, checks.Where) else checks.Where(where)


class DHModel(KinematicModel):
    """A serial robot given by a Denavit-Hartenberg table, standard or modified (Craig).

    Link i (1-based) of a standard table is ``Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``, of
    a modified table ``Rx(alpha_i) Tx(a_i) Rz(theta_i) Tz(d_i)`` (its alpha and a are
    Craig's alpha_{i-1}, a_{i-1}).  A revolute joint has ``theta_i = q_i + offset_i``; a
    prismatic one (``"joint": "prismatic"``) has a constant ``theta`` and
    ``d_i = q_i + offset_i``.  base is frame 0; hand is the last link's frame (the flange).

    Parameters per link, in this order: ``joint{i}.offset``, ``link{i}.d`` (prismatic:
    ``link{i}.theta``), ``link{i}.a``, ``link{i}.alpha``.
    """

    def __init__(self, links: Sequence[dict], convention: str, source_units: str,
                 units: str = "mm", extra: dict | None = None):
        self.links = [dict(link) for link in links]     # as read: source units
        self.convention = convention
        self.source_units = source_units
        self.extra = dict(extra or {})
        scale = MM_PER[source_units] / MM_PER[units]
        elements, names, angular = [], [], []
        for i, link in enumerate(self.links):
            n = i + 1
            p = len(names)
            prismatic = link.get("joint", "revolute") == "prismatic"
            names += [f"joint{n}.offset", f"link{n}.theta" if prismatic else f"link{n}.d",
                      f"link{n}.a", f"link{n}.alpha"]
            angular += [not prismatic, prismatic, False, True]
            if prismatic:
                theta = Screw(True, _Z, link["theta"], parameter=p + 1)
                d = Screw(False, _Z, link["offset"] * scale, joint=i, parameter=p)
            else:
                theta = Screw(True, _Z, link["offset"], joint=i, parameter=p)
                d = Screw(False, _Z, link["d"] * scale, parameter=p + 1)
            a = Screw(False, _X, link["a"] * scale, parameter=p + 2)
            alpha = Screw(True, _X, link["alpha"], parameter=p + 3)
            elements += [theta, d, a, alpha] if convention == "standard" else [alpha, a, theta, d]
        super().__init__(Chain(elements, len(self.links), len(names)), names,
                         [f"joint{i + 1}" for i in range(len(self.links))], angular, units)
        self._scale = scale

    @classmethod
    def from_dict(cls, doc, units: str = "mm", where="robot") -> DHModel:
        """A DH model from ``{"model": "dh", "convention": "standard" | "modified",
        "units": "mm", "links": [{"d", "a", "alpha", "offset"}, ...]}``.

        Parameters
        ----------
        doc : dict
            Lengths (d, a; a prismatic joint's offset) in ``doc["units"]``, angles (alpha,
            offset; a prismatic joint's theta) in rad.  A link may say ``"joint":
            "prismatic"`` (then ``theta`` replaces ``d``); other keys are kept as they are.
        units : str
            The dataset's length unit: the model converts to it once, here.
        where : str or checks.Where
            Where the document is, for messages (``"dataset.json: robot"``).

        Raises
        ------
        CalibrationError
            Naming the key: a missing or unknown model, convention, units or link value,
            no links, a non-finite number.
        """
        where = _where(where)
        doc = checks.obj(doc, where)
        checks.choice(checks.require(doc, "model", where), where / "model", ("dh",))
        convention = checks.choice(checks.require(doc, "convention", where),
                                   where / "convention", CONVENTIONS)
        source_units = _units(checks.require(doc, "units", where), where / "units")
        units = _units(units, "dataset")
        links = checks.items(checks.require(doc, "links", where), where / "links",
                             limits.MAX_JOINTS, 1, "links")
        parsed = []
        for i, value in enumerate(links):
            here = where / "links" / i
            link = checks.obj(value, here)
            joint = checks.choice(link.get("joint", "revolute"), here / "joint", JOINT_TYPES)
            angles = ("theta", "alpha") if joint == "prismatic" else ("alpha", "offset")
            entry = dict(link)
            for key in ("theta" if joint == "prismatic" else "d", "a", "alpha", "offset"):
                bound = limits.MAX_DH_ANGLE if key in angles else limits.MAX_TRANSLATION
                what = "an angle in rad" if key in angles else f"a length in {source_units}"
                entry[key] = checks.real(checks.require(link, key, here), here / key, -bound,
                                         bound, what=what)
            parsed.append(entry)
        extra = {k: v for k, v in doc.items() if k not in ("model", "convention", "units",
                                                            "links")}
        return cls(parsed, convention, source_units, units, extra)

    def to_dict(self, delta=None) -> dict:
        """The corrected table (deviations applied) in the form :meth:`from_dict` reads,
        in the units it was read in."""
        delta = self._delta(delta)
        links = []
        for i, link in enumerate(self.links):
            entry = dict(link)
            prismatic = link.get("joint", "revolute") == "prismatic"
            offset, second, a, alpha = delta[4 * i:4 * i + 4]
            entry["offset"] = link["offset"] + (offset / self._scale if prismatic else offset)
            if prismatic:
                entry["theta"] = link["theta"] + second
            else:
                entry["d"] = link["d"] + second / self._scale
            entry["a"] = link["a"] + a / self._scale
            entry["alpha"] = link["alpha"] + alpha
            links.append(entry)
        return {"model": "dh", "convention": self.convention, "units": self.source_units,
                **self.extra, "links": links}


class URDFModel(KinematicModel):
    """A serial robot from a URDF file: the joints from link ``base`` down to link ``hand``.

    Each movable joint (revolute, continuous, prismatic) is ``origin Exp(xi) M(q + offset)``:
    its origin (URDF's parent_T_joint), a right perturbation ``xi`` of that origin, and its
    motion about or along its axis.  Parameters per movable joint, in this order:
    ``{joint}.offset`` (rad, or units for prismatic) and ``{joint}.origin.rx`` ...
    ``{joint}.origin.tz``.  Fixed joints are constant (a fixed joint's error is the next
    movable joint's origin error, or a tool error Z absorbs).  Axes are normalised.
    Mimic, floating and planar joints are refused.  URDF lengths are metres; the model
    works in ``units``.
    """

    def __init__(self, joints: Sequence, base: str, hand: str, units: str = "mm",
                 file: str | None = None):
        self.base, self.hand, self.file = base, hand, file
        scale = 1000.0 / MM_PER[units]
        elements, names, angular, joint_names = [], [], [], []
        self._movable = []      # (name, origin (4, 4) model units, Screw)
        for joint in joints:
            origin = np.eye(4) if joint.origin is None else np.array(joint.origin, dtype=float)
            origin[:3, 3] *= scale
            if joint.type == "fixed":
                elements.append(Fixed(origin))
                continue
            p = len(names)
            rotation = joint.type != "prismatic"
            # Files written from CAD round their axes (0.70711 0 0.70711): as ROS does, a
            # joint moves along the axis's direction, whatever its length.
            axis = np.asarray(joint.axis, dtype=float)
            motion = Screw(rotation, axis / np.linalg.norm(axis), 0.0, joint=len(joint_names),
                           parameter=p)
            names += [f"{joint.name}.offset"] + [f"{joint.name}.origin.{c}" for c in TANGENT]
            angular += [rotation, True, True, True, False, False, False]
            joint_names.append(joint.name)
            elements += [Fixed(origin), Perturbation(p + 1), motion]
            self._movable.append((joint.name, origin, motion))
        super().__init__(Chain(elements, len(joint_names), len(names)), names, joint_names,
                         angular, units)
        self._scale = scale

    @classmethod
    def from_file(cls, path, base: str, hand: str, units: str = "mm") -> URDFModel:
        """The chain from link ``base`` to link ``hand`` of the URDF file ``path``, lengths
        converted from metres to ``units`` (the dataset's).

        Raises
        ------
        CalibrationError
            yourdfpy missing, the file unreadable, a link missing, hand not below base, a
            joint the chain cannot hold, a non-finite number.
        """
        yourdfpy = _yourdfpy()
        path = Path(path)
        if not path.is_file():
            raise CalibrationError(f"{checks.shown(path)}: no such URDF file")
        # yourdfpy logs a parse error before it retries; the CalibrationError says it once.
        log = logging.getLogger("yourdfpy")
        level = log.level
        log.setLevel(logging.CRITICAL)
        try:
            urdf = yourdfpy.URDF.load(str(path), build_scene_graph=False, load_meshes=False,
                                      build_collision_scene_graph=False,
                                      load_collision_meshes=False)
        except Exception as error:  # lxml's, yourdfpy's and float()'s: any is a bad file
            raise CalibrationError(f"{checks.shown(path)}: not a readable URDF file"
                                   f" ({type(error).__name__}: {error})") from None
        finally:
            log.setLevel(level)
        return cls.from_urdf(urdf, base, hand, units, file=str(path))

    @classmethod
    def from_urdf(cls, urdf, base: str, hand: str, units: str = "mm",
                  file: str | None = None) -> URDFModel:
        """The chain from link ``base`` to link ``hand`` of a loaded ``yourdfpy.URDF``."""
        where = checks.shown(file) if file else "URDF"
        units = _units(units, "dataset")
        links = [link.name for link in urdf.robot.links]
        for role, name in (("base", base), ("hand", hand)):
            if name not in links:
                raise CalibrationError(f"{where}: no link {name!r} (the {role}); its links are"
                                       f" {', '.join(links)}")
        parent_joint = {}
        for joint in urdf.robot.joints:
            if joint.child in parent_joint:
                raise CalibrationError(f"{where}: link {joint.child!r} is the child of two"
                                       " joints")
            parent_joint[joint.child] = joint
        chain, link = [], hand
        while link != base:
            joint = parent_joint.get(link)
            if joint is None or len(chain) > len(parent_joint):
                raise CalibrationError(f"{where}: link {hand!r} is not below link {base!r}; the"
                                       " hand must be a descendant of the base")
            chain.append(joint)
            link = joint.parent
        chain.reverse()
        for joint in chain:
            _check_urdf_joint(joint, where)
        if not any(joint.type != "fixed" for joint in chain):
            raise CalibrationError(f"{where}: no movable joint between {base!r} and {hand!r}")
        return cls(chain, base, hand, units, file)

    def to_dict(self, delta=None) -> dict:
        """``{"model": "urdf", "file", "base", "hand", "joint_origins": {joint: {"xyz": [m],
        "rpy": [rad]}}}``: the corrected origin of each movable joint, in the file's own
        terms (metres, URDF roll-pitch-yaw), the zero offset folded into it (a motion about
        the joint's own axis commutes with the joint)."""
        delta = self._delta(delta)
        origins = {}
        for k, (name, origin, motion) in enumerate(self._movable):
            p = 7 * k
            corrected = (origin @ gtsam.Pose3.Expmap(delta[p + 1:p + 7]).matrix()
                         @ motion.matrix(delta[p]))
            origins[name] = {"xyz": (corrected[:3, 3] / self._scale).tolist(),
                             "rpy": gtsam.Rot3(corrected[:3, :3]).rpy().tolist()}
        return {"model": "urdf", "file": self.file, "base": self.base, "hand": self.hand,
                "joint_origins": origins}


def _yourdfpy():
    try:
        import yourdfpy
    except ImportError:
        raise CalibrationError("URDF robot models need yourdfpy: pip install"
                               " 'rwhe-graph[robot]' (or use a DH table)") from None
    return yourdfpy


def _check_urdf_joint(joint, where) -> None:
    here = f"{where}: joint {joint.name!r}"
    if joint.type not in URDF_JOINT_TYPES:
        raise CalibrationError(f"{here} is {joint.type!r}; a calibration chain holds only"
                               f" {', '.join(URDF_JOINT_TYPES)} joints")
    if joint.mimic is not None and joint.type != "fixed":
        raise CalibrationError(f"{here} mimics {joint.mimic.joint!r}; mimic joints are not"
                               " supported: give every joint its own reading")
    if joint.origin is not None and not np.all(np.isfinite(joint.origin)):
        raise CalibrationError(f"{here}: origin has NaN or infinite values")
    if joint.type != "fixed":
        axis = np.asarray(joint.axis, dtype=float)
        norm = np.linalg.norm(axis) if np.all(np.isfinite(axis)) else math.nan
        if not norm > 1e-9:
            raise CalibrationError(f"{here}: axis {axis.tolist()} is not a direction")


def robot_model(doc, units: str = "mm", folder=None, where="robot") -> KinematicModel:
    """The model a dataset's ``"robot"`` entry describes: ``{"model": "dh", ...}`` (see
    :meth:`DHModel.from_dict`) or ``{"model": "urdf", "file", "base", "hand"}`` with
    ``file`` relative to ``folder``; lengths in ``units`` (the dataset's)."""
    where = _where(where)
    doc = checks.obj(doc, where)
    kind = checks.choice(checks.require(doc, "model", where), where / "model", ("dh", "urdf"))
    if kind == "dh":
        return DHModel.from_dict(doc, units, where)
    file, base, hand = (checks.text(checks.require(doc, key, where), where / key, max_len=4096)
                        for key in ("file", "base", "hand"))
    return URDFModel.from_file(Path(folder or ".") / file, base, hand, units)


# -- identifiability -------------------------------------------------------------------

@dataclass(frozen=True)
class Identifiability:
    """Which kinematic deviations a set of stops identifies, beside X and Z.

    Attributes
    ----------
    names : tuple of str, (P,)
        Every parameter, in the model's order.
    free : tuple of str, (k,)
        The identifiable ones (estimate these), in the model's order.
    held : dict of str to str
        The others, each with the reason it must be held (at nominal, or at a prior).
    singular_values : ndarray, (k,)
        Of the free parameters' columns with the base and tool frames projected out, each
        column scaled to its whole effect, largest first: near 0 means a combination of
        free parameters is nearly unidentifiable (nearly parallel joint axes in a DH
        table, stops that barely move a joint).
    weak : tuple of str
        The free parameters that take part in such a combination (singular value below
        ``weak``): identifiable in principle, poorly determined in practice; give them a
        prior.
    """

    names: tuple[str, ...]
    free: tuple[str, ...]
    held: dict[str, str]
    singular_values: np.ndarray
    weak: tuple[str, ...] = ()

    @property
    def free_index(self) -> np.ndarray:
        """(k,) positions of the free parameters in delta."""
        return np.array([self.names.index(name) for name in self.free], dtype=int)

    @property
    def condition(self) -> float:
        """Largest over smallest singular value (inf when nothing is free)."""
        s = self.singular_values
        return float(s[0] / s[-1]) if s.size and s[-1] > 0 else math.inf


def _orthonormal(matrix: np.ndarray) -> np.ndarray:
    u, s, _ = np.linalg.svd(matrix, full_matrices=False)
    return u[:, s > s[0] * 1e-10] if s.size and s[0] > 0 else u[:, :0]


def _unexplained(columns: np.ndarray, basis: np.ndarray) -> np.ndarray:
    """The part of ``columns`` outside the span of the orthonormal ``basis`` (twice, for
    the accuracy Gram-Schmidt loses once)."""
    for _ in range(2):
        columns = columns - basis @ (basis.T @ columns)
    return columns


def identifiable(jacobians, base_T_hands, names: Sequence[str], *, length_scale=None,
                 tolerance: float = 1e-6, weak: float = 1e-2) -> Identifiability:
    """Which parameter deviations hand-eye data at these stops can identify.

    X and Z absorb any constant change of the base frame (``Exp(beta) base_T_hand``) and
    of the hand (tool) frame (``base_T_hand Exp(tau)``), so those 12 directions are taken
    out first; then the parameters are taken in the model's order and one is kept when
    more than ``tolerance`` of its effect is outside the span of the frames and of the
    parameters kept before it (a QR of the stacked, column-scaled Jacobian that pivots in
    the model's order, so the first of a redundant group is kept).  Rotation rows are
    scaled by ``length_scale`` so that a radian weighs as much as that length.

    Parameters
    ----------
    jacobians : array_like, (n, 6, P)
        d base_T_hand / d delta at each stop, gtsam's right tangent (as
        :meth:`KinematicModel.jacobians`).
    base_T_hands : array_like, (n, 4, 4)
        The stops' hand poses in the base frame, dataset units.
    names : sequence of str, (P,)
    length_scale : float, optional
        Dataset units per radian in the rows (default: the median distance of the hand
        from the base, at least 1).
    tolerance : float
        Relative part of a parameter's effect below which it counts as explained.
    weak : float
        Singular value (of the scaled columns) below which the free parameters that make
        up its direction are reported as weak.

    Returns
    -------
    Identifiability
    """
    jacobians = np.asarray(jacobians, dtype=float)
    base_T_hands = np.asarray(base_T_hands, dtype=float)
    n, _, count = jacobians.shape
    names = tuple(names)
    if len(names) != count or base_T_hands.shape != (n, 4, 4):
        raise ValueError("jacobians (n, 6, P), base_T_hands (n, 4, 4) and P names")
    if length_scale is None:
        length_scale = max(float(np.median(np.linalg.norm(base_T_hands[:, :3, 3], axis=1))), 1.0)
    rows = np.r_[[length_scale] * 3, [1.0] * 3]
    effect = (jacobians * rows[None, :, None]).reshape(6 * n, count)
    # Exp(beta) base_T_hand = base_T_hand Exp(Ad(hand_T_base) beta).
    base_span = np.stack([_adjoint(invert(pose)) for pose in base_T_hands])
    base_span = (base_span * rows[None, :, None]).reshape(6 * n, 6)
    tool_span = np.tile(np.diag(rows), (n, 1))
    frames = _orthonormal(np.hstack([base_span, tool_span]))
    base_only, tool_only = _orthonormal(base_span), _orthonormal(tool_span)
    size = np.linalg.norm(effect, axis=0)
    outside = _unexplained(effect, frames)
    tiny = 1e-12 * max(float(size.max(initial=0.0)), 1.0)
    kept: list[int] = []
    basis = np.zeros((6 * n, 0))
    held: dict[str, str] = {}
    for j, name in enumerate(names):
        if size[j] <= tiny:
            held[name] = "has no effect on the hand pose at these stops"
            continue
        rest = _unexplained(outside[:, j], basis)
        if np.linalg.norm(rest) > tolerance * size[j]:
            kept.append(j)
            basis = np.hstack([basis, (rest / np.linalg.norm(rest))[:, None]])
            continue
        if np.linalg.norm(outside[:, j]) <= tolerance * size[j]:
            held[name] = _frame_reason(effect[:, j], size[j], tolerance, base_only, tool_only)
            continue
        others = np.hstack([effect[:, kept], frames])
        coefficients = np.linalg.lstsq(others, effect[:, j], rcond=None)[0][:len(kept)]
        parts = [names[k] for k, c in zip(kept, coefficients)
                 if abs(c) * size[k] > 1e-3 * size[j]]
        held[name] = (f"redundant with {', '.join(parts)}: the data see only their combined"
                      " effect (up to constant base and hand frame changes)")
    singular_values, weak_names = np.zeros(0), ()
    if kept:
        _, singular_values, directions = np.linalg.svd(outside[:, kept] / size[kept],
                                                       full_matrices=False)
        small = directions[singular_values < weak]
        # A parameter is weak when it carries a tenth of a poorly determined direction.
        weak_names = tuple(names[k] for k, share in zip(kept, np.abs(small).max(axis=0,
                                                                              initial=0.0))
                           if share >= 0.1)
    return Identifiability(names, tuple(names[j] for j in kept), held, singular_values,
                           weak_names)


def _frame_reason(column, size, tolerance, base_only, tool_only) -> str:
    if np.linalg.norm(_unexplained(column, base_only)) <= tolerance * size:
        return ("acts as a constant change of the base frame, which the unknown holding the"
                " base (world_T_base, or camera_T_base eye-to-hand) absorbs")
    if np.linalg.norm(_unexplained(column, tool_only)) <= tolerance * size:
        return ("acts as a constant change of the hand (tool) frame, which the unknown"
                " holding the hand (camera_T_hand, or hand_T_board eye-to-hand) absorbs")
    return "acts as constant changes of the base and hand frames, which X and Z absorb"


__all__ = ["MM_PER", "CONVENTIONS", "Fixed", "Screw", "Perturbation", "Chain",
           "KinematicModel", "DHModel", "URDFModel", "robot_model", "Identifiability",
           "identifiable"]

"""Which kinematic deviations hand-eye data can identify.

X and Z absorb any constant change of the base frame and of the hand (tool) frame, so
the parameters whose effect is one of those are held, with the reason.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import gtsam
import numpy as np

from factors.lie import invert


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
    base_span = np.stack([gtsam.Pose3(invert(pose)).AdjointMap() for pose in base_T_hands])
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

"""The whitened Gauss-Newton system of a graph at a solution, its covariance and the
redundancy of groups of residuals (for variance-component estimation).

The calibration's graphs have an arrow shape: a few *global* variables (X, every
Z_d, the intrinsics) and, in the joint method, one *local* Pose3 per stop that only
its own factors touch.  Eliminating the locals (a Schur complement, 6x6 blocks)
gives every covariance block a factor needs in time and memory linear in the stops.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np

from .errors import CalibrationError, UnobservableError


@dataclass
class FactorRows:
    """One linearised factor: its whitened rows ``b`` (= -whitened error) and, per key,
    the Jacobian block."""

    keys: list[int]
    blocks: list[np.ndarray]
    b: np.ndarray


@dataclass
class Covariances:
    """The covariance of a linear system, by blocks.

    global_ : (g, g) over the global variables in ``global_keys`` order
    local : {key: (6, 6)} per local variable; cross : {key: (6, g)} local x global
    column : {global key: (first column, dimension)}
    """

    global_keys: list[int]
    column: dict[int, tuple[int, int]]
    global_: np.ndarray
    local: dict[int, np.ndarray] = field(default_factory=dict)
    cross: dict[int, np.ndarray] = field(default_factory=dict)

    def block(self, key: int) -> np.ndarray:
        """The marginal covariance of one variable."""
        if key in self.local:
            return self.local[key]
        c, n = self.column[key]
        return self.global_[c:c + n, c:c + n]

    def joint(self, keys: list[int]) -> np.ndarray:
        """The joint covariance of ``keys`` (at most one local variable among them)."""
        parts = []
        for a in keys:
            row = []
            for b in keys:
                if a == b:
                    row.append(self.block(a))
                elif a in self.local and b in self.local:
                    raise ValueError("two local variables share no covariance block here")
                elif a in self.local:
                    c, n = self.column[b]
                    row.append(self.cross[a][:, c:c + n])
                elif b in self.local:
                    c, n = self.column[a]
                    row.append(self.cross[b][:, c:c + n].T)
                else:
                    ca, na = self.column[a]
                    cb, nb = self.column[b]
                    row.append(self.global_[ca:ca + na, cb:cb + nb])
            parts.append(row)
        return np.block(parts)


def linearise(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values,
              dims: dict[int, int]) -> list[FactorRows]:
    """Every factor's whitened Jacobian blocks and rows at ``values``; ``dims`` gives each
    key's tangent dimension (6 for Pose3, 9 for Cal3DS2...)."""
    out = []
    linear = graph.linearize(values)
    for f in range(linear.size()):
        factor = linear.at(f)
        A, b = factor.jacobian()
        keys = list(factor.keys())
        blocks, c = [], 0
        for key in keys:
            blocks.append(A[:, c:c + dims[key]])
            c += dims[key]
        out.append(FactorRows(keys, blocks, b))
    return out


def covariances(rows: list[FactorRows], global_keys: list[int], dims: dict[int, int],
                local_keys: set[int] = frozenset()) -> Covariances:
    """The covariance (inverse information) of the system, local variables eliminated.

    ``dims``: the tangent dimension of every global key; local keys are 6-dimensional
    Pose3.  Raises CalibrationError when the information is singular (a direction the
    data leave free).
    """
    column, g = {}, 0
    for key in global_keys:
        column[key] = (g, dims[key])
        g += dims[key]
    A = np.zeros((g, g))
    C: dict[int, np.ndarray] = {}
    D: dict[int, np.ndarray] = {}
    for f in rows:
        glob = [(column[k], blk) for k, blk in zip(f.keys, f.blocks) if k in column]
        loc = [(k, blk) for k, blk in zip(f.keys, f.blocks) if k in local_keys]
        if len(loc) > 1:
            raise ValueError("a factor on two local variables breaks the arrow structure")
        for (ca, na), Ja in glob:
            for (cb, nb), Jb in glob:
                A[ca:ca + na, cb:cb + nb] += Ja.T @ Jb
        for key, Jl in loc:
            D[key] = D.get(key, np.zeros((6, 6))) + Jl.T @ Jl
            Ck = C.setdefault(key, np.zeros((6, g)))
            for (cb, nb), Jb in glob:
                Ck[:, cb:cb + nb] += Jl.T @ Jb
    # Jacobi scaling of the globals, so that a singularity test does not depend on units.
    scale = 1.0 / np.sqrt(np.maximum(np.diag(A), 1e-300))
    S = A.copy()
    D_inv = {}
    for key, Dk in D.items():
        D_inv[key] = _inverse(Dk, "a stop's robot pose")
        S -= C[key].T @ D_inv[key] @ C[key]
    S_scaled = S * np.outer(scale, scale)
    eigvals, eigvecs = np.linalg.eigh((S_scaled + S_scaled.T) / 2)
    if not np.all(np.isfinite(eigvals)) or eigvals[0] <= 1e-10 * max(eigvals[-1], 1e-300):
        raise UnobservableError(
            "the data leave the calibration unobservable (the information matrix is singular,"
            f" condition {eigvals[-1] / max(eigvals[0], 1e-300):.1e}); use stops with rotations"
            " about at least two different axes")
    global_cov = (eigvecs / eigvals) @ eigvecs.T * np.outer(scale, scale)
    local, cross = {}, {}
    for key in D:
        G = D_inv[key] @ C[key]
        cross[key] = -G @ global_cov
        local[key] = D_inv[key] + G @ global_cov @ G.T
    return Covariances(list(global_keys), column, global_cov, local, cross)


def _inverse(block: np.ndarray, what: str) -> np.ndarray:
    scale = 1.0 / np.sqrt(np.maximum(np.diag(block), 1e-300))
    scaled = block * np.outer(scale, scale)
    try:
        return np.linalg.inv(scaled) * np.outer(scale, scale)
    except np.linalg.LinAlgError:
        raise CalibrationError(f"{what} is unobservable: no image constrains it") from None


def redundancy(rows: list[FactorRows], cov: Covariances, groups) -> dict:
    """Per group: whitened e^T e, row count n and redundancy n - tr(Sigma A^T A).

    ``groups``: per factor, a list of (group name, row slice) - e.g. a robot prior's
    rotation rows and translation rows as two groups; factors with an empty list are
    left out.  The redundancies of all groups sum to (rows - parameters).
    """
    stats: dict = {}
    for f, parts in zip(rows, groups):
        if not parts:
            continue
        sigma = cov.joint(f.keys)
        J = np.hstack(f.blocks)
        for name, sl in parts:
            Jg = J[sl]
            s = stats.setdefault(name, [0.0, 0, 0.0])
            s[0] += float(f.b[sl] @ f.b[sl])
            s[1] += Jg.shape[0]
            s[2] += float(np.sum((Jg @ sigma) * Jg))
    return {name: {"ee": ee, "n": n, "redundancy": n - tr} for name, (ee, n, tr) in stats.items()}

"""The whitened Gauss-Newton system of a graph at a solution, its covariance and the
redundancy of groups of residuals (for variance-component estimation).

The calibration's graphs have an arrow shape: a few *global* variables (X, every
Z_d, the intrinsics) and, in the joint method, one *local* Pose3 per stop that only
its own factors touch.  Eliminating the locals (a Schur complement, 6x6 blocks)
gives every covariance block a factor needs in time and memory linear in the stops.

Factors that touch the same global variables and have the same shape (e.g. every image
of one camera, every robot prior) are handled together as one stack, their rows padded
with zeros to the longest (zero rows change no product), so that the work per factor is
vectorised rather than a Python loop.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np

from ..errors import CalibrationError, UnobservableError

#: Factors handled per stacked product (bounds the memory of the (F, rows, rows) stacks).
CHUNK = 256


@dataclass
class FactorRows:
    """One linearised factor: its whitened rows ``b`` (= -whitened error) and, per key,
    the Jacobian block (``A``: all blocks side by side)."""

    keys: list[int]
    blocks: list[np.ndarray]
    b: np.ndarray
    A: np.ndarray | None = None

    @property
    def matrix(self) -> np.ndarray:
        return self.A if self.A is not None else np.hstack(self.blocks)

    @property
    def widths(self) -> list[int]:
        return [block.shape[1] for block in self.blocks]


@dataclass
class FactorNormal:
    """One linearised factor in information form, for factors whose rows are never
    formed (the joint method's images, :meth:`ImageBlocks.normal_form`): per key its
    tangent width, N = A^T A (p, p), Atb = A^T b (p,) with b = -whitened error, b^T b and
    the factor's row count - all that covariances, redundancies and Baarda's test need."""

    keys: list[int]
    widths: list[int]
    N: np.ndarray
    Atb: np.ndarray
    ee: float
    rows: int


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
    #: the same local and cross blocks stacked (L, 6, 6), (L, 6, g), and each local key's
    #: place in them (filled from ``local`` / ``cross`` when not given)
    local_all: np.ndarray | None = None
    cross_all: np.ndarray | None = None
    local_index: dict[int, int] | None = None

    def __post_init__(self):
        if self.local_index is None:
            keys = list(self.local)
            self.local_index = {k: i for i, k in enumerate(keys)}
            self.local_all = np.array([self.local[k] for k in keys]).reshape(-1, 6, 6)
            self.cross_all = np.array([self.cross[k] for k in keys]).reshape(
                len(keys), 6, len(self.global_))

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
        out.append(FactorRows(keys, blocks, b, A))
    return out


class _Stack:
    """Factors of one shape: the same global keys in the same places, at most one local
    variable (in the same place), equal key dimensions; rows zero-padded to the longest.

    index : (F,) positions in the factor list; A : (F, R, p); b : (F, R); rows : (F,)
    global_parts : [(global columns, factor columns)]; local_part : factor columns or
    None; local : (F,) index of each factor's local variable (into the local key list).
    """

    def __init__(self, index, factors, column, local_index):
        first = factors[0]
        self.index = np.asarray(index)
        self.p = p = sum(first.widths)
        if isinstance(first, FactorNormal):  # information form: no rows
            self.A = self.b = None
            self.rows = np.array([f.rows for f in factors])
            self.N = np.array([f.N for f in factors])
            self.Atb = np.array([f.Atb for f in factors])
            self.ee = np.array([f.ee for f in factors])
        else:
            self.N = None
            self.rows = np.array([len(f.b) for f in factors])
            R = int(self.rows.max())
            self.A = np.zeros((len(factors), R, p))
            self.b = np.zeros((len(factors), R))
            for k, f in enumerate(factors):
                self.A[k, :len(f.b)] = f.matrix
                self.b[k, :len(f.b)] = f.b
        self.global_parts, self.local_part, c = [], None, 0
        position = None
        for k, (key, width) in enumerate(zip(first.keys, first.widths)):
            if key in column:
                g0, _ = column[key]
                self.global_parts.append((slice(g0, g0 + width), slice(c, c + width)))
            else:
                self.local_part, position = slice(c, c + width), k
            c += width
        self.local = None if position is None else \
            np.array([local_index[f.keys[position]] for f in factors])

    def normal(self, rows: slice = slice(None)) -> np.ndarray:
        """(F, p, p) A^T A of each factor (over ``rows`` of it)."""
        return self.group(slice(None), rows)[0]

    def group(self, chunk, rows: slice):
        """(A^T A (F, p, p), b^T b (F,), row counts (F,)) of the factors in ``chunk`` over
        ``rows`` of each; a factor in information form only as a whole."""
        if self.N is not None:
            if rows != slice(None):
                raise ValueError("a factor in information form has no rows to split")
            return self.N[chunk], self.ee[chunk], self.rows[chunk]
        A, b = self.A[chunk][:, rows], self.b[chunk][:, rows]
        n = self.rows[chunk] if rows == slice(None) else \
            np.array([len(range(*rows.indices(r))) for r in self.rows[chunk]])
        return np.matmul(A.transpose(0, 2, 1), A), np.einsum("fr,fr->f", b, b), n

    def sigma(self, cov: Covariances, chunk: slice = slice(None)) -> np.ndarray:
        """(F, p, p) the joint covariance of each factor's variables, in its key order."""
        F = len(self.index[chunk])
        p = self.p
        out = np.empty((F, p, p))
        for ga, fa in self.global_parts:
            for gb, fb in self.global_parts:
                out[:, fa, fb] = cov.global_[ga, gb]
        if self.local_part is not None:
            loc = self.local[chunk]
            lp = self.local_part
            out[:, lp, lp] = cov.local_all[loc]
            for ga, fa in self.global_parts:
                cross = cov.cross_all[loc][:, :, ga]  # (F, 6, width)
                out[:, lp, fa] = cross
                out[:, fa, lp] = cross.transpose(0, 2, 1)
        return out


def _stacks(rows: list[FactorRows], column: dict, local_keys) -> tuple[list[_Stack], list]:
    """The factors grouped into stacks, and the local keys they touch (first-seen order)."""
    local_index: dict[int, int] = {}
    shapes: dict = {}
    for k, f in enumerate(rows):
        locals_ = [key for key in f.keys if key in local_keys]
        if len(locals_) > 1:
            raise ValueError("a factor on two local variables breaks the arrow structure")
        for key in locals_:
            local_index.setdefault(key, len(local_index))
        shape = tuple((key if key in column else None, width)
                      for key, width in zip(f.keys, f.widths)
                      if key in column or key in local_keys)
        if len(shape) != len(f.keys):
            raise KeyError(f"factor {k} touches a variable that is neither global nor local")
        shapes.setdefault((isinstance(f, FactorNormal),) + shape, []).append(k)
    stacks = [_Stack(index, [rows[k] for k in index], column, local_index)
              for index in shapes.values()]
    return stacks, list(local_index)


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
    stacks, locals_ = _stacks(rows, column, local_keys)
    A = np.zeros((g, g))
    D = np.zeros((len(locals_), 6, 6))
    C = np.zeros((len(locals_), 6, g))
    for st in stacks:
        add_information(A, D, C, st.normal(), st.global_parts, st.local_part, st.local)
    # Jacobi scaling of the globals, so that a singularity test does not depend on units.
    scale = 1.0 / np.sqrt(np.maximum(np.diag(A), 1e-300))
    D_inv = _inverse(D, "a stop's robot pose")
    G = D_inv @ C
    S = A - np.tensordot(C, G, axes=([0, 1], [0, 1]))
    S_scaled = S * np.outer(scale, scale)
    eigvals, eigvecs = np.linalg.eigh((S_scaled + S_scaled.T) / 2)
    if not np.all(np.isfinite(eigvals)) or eigvals[0] <= 1e-10 * max(eigvals[-1], 1e-300):
        raise UnobservableError(
            "the data leave the calibration unobservable (the information matrix is singular,"
            f" condition {eigvals[-1] / max(eigvals[0], 1e-300):.1e}); use stops with rotations"
            " about at least two different axes")
    global_cov = (eigvecs / eigvals) @ eigvecs.T * np.outer(scale, scale)
    cross_all = -G @ global_cov
    local_all = D_inv + np.matmul(G @ global_cov, G.transpose(0, 2, 1))
    return Covariances(list(global_keys), column, global_cov, dict(zip(locals_, local_all)),
                       dict(zip(locals_, cross_all)), local_all, cross_all,
                       {key: i for i, key in enumerate(locals_)})


def add_information(A, D, C, N, global_parts, local_part=None, where=None,
                    unique: bool = False) -> None:
    """Add F factors' information N (F, p, p) to an arrow system's blocks: A (g, g) over
    the globals, D (L, 6, 6) per local, C (L, 6, g) local x global.

    global_parts : [(global columns, factor columns)]; local_part : the factor columns of
    each factor's local variable, or None; where : (F,) each factor's local (its index
    into D); unique : no local twice in ``where`` (a plain indexed add, 4x faster than
    np.add.at's).
    """
    total = N.sum(axis=0)
    for ga, fa in global_parts:
        for gb, fb in global_parts:
            A[ga, gb] += total[fa, fb]
    if local_part is None:
        return
    lp = local_part
    if unique:
        D[where] += N[:, lp, lp]
        for gb, fb in global_parts:
            C[where, :, gb] += N[:, lp, fb]
        return
    np.add.at(D, where, N[:, lp, lp])
    for gb, fb in global_parts:
        np.add.at(C[:, :, gb], where, N[:, lp, fb])


def _inverse(blocks: np.ndarray, what: str) -> np.ndarray:
    """Inverses of (L, 6, 6) blocks, each Jacobi-scaled first."""
    scale = 1.0 / np.sqrt(np.maximum(np.diagonal(blocks, axis1=1, axis2=2), 1e-300))
    outer = scale[:, :, None] * scale[:, None, :]
    try:
        return np.linalg.inv(blocks * outer) * outer
    except np.linalg.LinAlgError:
        raise CalibrationError(f"{what} is unobservable: no image constrains it") from None


def _system(rows: list[FactorRows], cov: Covariances):
    """The stacks of ``rows`` against the variables of ``cov``."""
    local_keys = set(cov.local)
    stacks, locals_ = _stacks(rows, cov.column, local_keys)
    remap = np.array([cov.local_index[k] for k in locals_], int)
    for st in stacks:
        if st.local is not None:
            st.local = remap[st.local]
    return stacks


def redundancy(rows: list[FactorRows], cov: Covariances, groups) -> dict:
    """Per group: whitened e^T e, row count n and redundancy n - tr(Sigma A^T A).

    ``groups``: per factor, a list of (group name, row slice) - e.g. a robot prior's
    rotation rows and translation rows as two groups; factors with an empty list are
    left out.  The redundancies of all groups sum to (rows - parameters).
    """
    used = [k for k, parts in enumerate(groups) if parts]
    stacks = _system([rows[k] for k in used], cov)
    stats: dict = {}
    for st in stacks:
        members = [used[k] for k in st.index]
        # The factors of one stack share their group layout when their slices agree.
        layouts: dict = {}
        for position, k in enumerate(members):
            key = tuple((sl.start, sl.stop, sl.step) for _, sl in groups[k])
            layouts.setdefault(key, []).append(position)
        for layout in layouts.values():
            positions = np.array(layout)
            parts = groups[members[positions[0]]]
            for start in range(0, len(positions), CHUNK):
                chunk = positions[start:start + CHUNK]
                sigma = st.sigma(cov, chunk)
                for j, (_, sl) in enumerate(parts):
                    N, ee, n = st.group(chunk, sl)
                    trace = np.einsum("fij,fji->f", sigma, N)
                    for position, e, count, tr in zip(chunk, ee, n, trace):
                        name = groups[members[position]][j][0]
                        s = stats.setdefault(name, [0.0, 0, 0.0])
                        s[0] += float(e)
                        s[1] += int(count)
                        s[2] += float(tr)
    return {name: {"ee": ee, "n": n, "redundancy": n - tr} for name, (ee, n, tr) in stats.items()}


#: A residual is tested only where the data can see it: its factor's redundancy
#: (tr Q / rows) must reach this; below, the factor is all but determined by itself.
MIN_TESTABLE_REDUNDANCY = 0.1


def standardised(rows: list[FactorRows], cov: Covariances, used) -> list[float | None]:
    """Baarda's statistic of each linearised factor: e^T Q^-1 e with Q = I - A Sigma A^T
    for a factor in the solution (``used``), I + A Sigma A^T for one left out (its
    predicted residual); None for a factor in the solution with too little redundancy
    to test (tr Q / rows below MIN_TESTABLE_REDUNDANCY) or a singular Q."""
    out: list[float | None] = [None] * len(rows)
    used = np.asarray(used, bool)
    for st in _system(rows, cov):
        if st.N is not None:
            _standardised_normal(st, cov, used, out)
            continue
        R = st.A.shape[1]
        for start in range(0, len(st.index), CHUNK):
            chunk = np.arange(start, min(start + CHUNK, len(st.index)))
            A, b = st.A[chunk], st.b[chunk]
            spread = np.matmul(A @ st.sigma(cov, chunk), A.transpose(0, 2, 1))
            sign = np.where(used[st.index[chunk]], -1.0, 1.0)
            Q = np.eye(R) + sign[:, None, None] * spread
            rows_ = st.rows[chunk]
            testable = (np.trace(Q, axis1=1, axis2=2) - (R - rows_)) / rows_ \
                >= MIN_TESTABLE_REDUNDANCY
            testable |= ~used[st.index[chunk]]
            try:
                T = np.einsum("fr,fr->f", b, np.linalg.solve(Q, b[..., None])[..., 0])
            except np.linalg.LinAlgError:
                T = np.array([_solve_one(q, v) for q, v in zip(Q, b)])
            for k, t, ok in zip(st.index[chunk], T, testable):
                if ok and t is not None:
                    out[k] = float(t)
    return out


def _standardised_normal(st: _Stack, cov: Covariances, used, out) -> None:
    """:func:`standardised` for factors in information form, by Woodbury: with
    v = A^T b, e^T (I -+ A Sigma A^T)^-1 e = b^T b +- v^T (I -+ Sigma N)^-1 Sigma v (a
    solve in the factor's variables, not its rows)."""
    p = st.p
    for start in range(0, len(st.index), CHUNK):
        chunk = np.arange(start, min(start + CHUNK, len(st.index)))
        sigma, N, v = st.sigma(cov, chunk), st.N[chunk], st.Atb[chunk]
        inside = used[st.index[chunk]]
        sign = np.where(inside, -1.0, 1.0)
        trace = np.einsum("fij,fji->f", sigma, N)
        testable = ((st.rows[chunk] - trace) / st.rows[chunk] >= MIN_TESTABLE_REDUNDANCY) \
            | ~inside
        system = np.eye(p) + sign[:, None, None] * (sigma @ N)
        sigma_v = (sigma @ v[..., None])[..., 0]
        try:  # all at once; one by one only when one of them is singular
            ys = np.linalg.solve(system, sigma_v[..., None])[..., 0]
        except np.linalg.LinAlgError:
            ys = [_solve_or_none(a, b) for a, b in zip(system, sigma_v)]
        ee = st.ee[chunk]
        for j, k in enumerate(st.index[chunk]):
            if testable[j] and ys[j] is not None:
                out[k] = float(ee[j] - sign[j] * (v[j] @ ys[j]))


def _solve_or_none(a, b):
    try:
        return np.linalg.solve(a, b)
    except np.linalg.LinAlgError:
        return None


def _solve_one(Q, b):
    try:
        return float(b @ np.linalg.solve(Q, b))
    except np.linalg.LinAlgError:
        return None

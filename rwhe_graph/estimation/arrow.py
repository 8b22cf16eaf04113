"""The joint graph's Gauss-Newton system in blocks, solved by a Schur complement over the
stops: the linear step of :func:`.solvers.levenberg_marquardt` without a Python callback
per image.

The joint graph is arrow-shaped: a few *global* variables (X, every Z_d and, refined,
every camera's calibration) and one *local* Pose3 B_i per stop that only the stop's
images and robot prior touch.  Each camera's images come as whitened blocks from one
vectorised pass (:class:`factors.reprojection_batch.SharedImages`); gtsam's own factors
(robot priors, robust or not, skew priors) are linearised by gtsam.  The damped system
(H + lambda I) d = -g is then solved by eliminating every stop's 6x6 block (batched),
a dense solve in the global variables, and back-substitution: time and memory linear in
the stops.  The step is gtsam's elimination's to rounding (``tests/estimation/test_solvers.py``).
"""

from __future__ import annotations

import gtsam
import numpy as np

from .information import add_information


class ArrowSystem:
    """Assembles the blocks at given values (:meth:`linearize`).

    Parameters
    ----------
    images : one ``SharedImages`` per camera, each with ``blocks``
    rest : gtsam's factors of the graph (each on global keys and at most one local)
    global_keys, dims : the global variables in order and every key's tangent dimension
    local_keys : the stops' robot pose keys (tangent dimension 6)
    """

    def __init__(self, images, rest: gtsam.NonlinearFactorGraph, global_keys: list[int],
                 dims: dict[int, int], local_keys: list[int]):
        self.images = images
        self.rest = rest
        self.column, n = {}, 0
        for key in global_keys:
            self.column[key] = (n, dims[key])
            n += dims[key]
        self.n_global = n
        self.local_keys = list(local_keys)
        self.local = {key: i for i, key in enumerate(self.local_keys)}
        self.dims = dims
        # Each camera's images' places among the locals, in their stack's order.
        self.image_locals = [np.array([self.local[k] for k in im.keys_b]) for im in images]
        # gtsam's factors' places in the system, fixed by their keys: the factors on one
        # stop's pose alone (the robot priors), whose blocks are added in one batch, and
        # the others with their global spans and local part.
        self.priors, self.others = [], []
        for f in range(rest.size()):
            keys = list(rest.at(f).keys())
            if len(keys) == 1 and keys[0] in self.local and dims[keys[0]] == 6:
                self.priors.append((f, self.local[keys[0]]))
                continue
            spans, c, local = [], 0, None
            for key in keys:
                d = dims[key]
                if key in self.local:
                    local = (self.local[key], slice(c, c + d))
                else:
                    spans.append((self._span(key), slice(c, c + d)))
                c += d
            self.others.append((f, spans, local))

    def _span(self, key) -> slice:
        c, d = self.column[key]
        return slice(c, c + d)

    def linearize(self, values: gtsam.Values) -> Linearized:
        n, L = self.n_global, len(self.local_keys)
        error0 = 0.0
        H_gg, g_g = np.zeros((n, n)), np.zeros(n)
        H_ll, g_l = np.zeros((L, 6, 6)), np.zeros((L, 6))
        H_lg = np.zeros((L, 6, n))
        local = slice(12, 18)
        for im, where in zip(self.images, self.image_locals):
            blocks = im.blocks(values)
            error0 += 0.5 * blocks.total
            N, Je = blocks.normal_form()  # per image over [X, Z, B (, K)]
            spans = [(self._span(im.key_x), slice(0, 6)), (self._span(im.key_z), slice(6, 12))]
            if im.key_k is not None and N.shape[1] > 18:
                spans.append((self._span(im.key_k), slice(18, N.shape[1])))
            # A camera's images are at distinct stops.
            add_information(H_gg, H_ll, H_lg, N, spans, local, where, unique=True)
            Je_total = Je.sum(0)
            for gs, fs in spans:
                g_g[gs] += Je_total[fs]
            g_l[where] += Je[:, local]
        linear = self.rest.linearize(values)
        for f, spans, at in self.others:
            A, rhs = linear.at(f).jacobian()  # rows A d - rhs, rhs = -whitened error
            error0 += 0.5 * float(rhs @ rhs)
            Atb = A.T @ rhs
            add_information(H_gg, H_ll, H_lg, (A.T @ A)[None], spans,
                            None if at is None else at[1],
                            None if at is None else np.array([at[0]]))
            for gs, fs in spans:
                g_g[gs] -= Atb[fs]
            if at is not None:
                g_l[at[0]] -= Atb[at[1]]
        if self.priors:
            where = np.array([i for _, i in self.priors])
            pairs = [linear.at(f).jacobian() for f, _ in self.priors]
            A = np.array([a for a, _ in pairs])
            rhs = np.array([b for _, b in pairs])
            error0 += 0.5 * float(np.sum(rhs * rhs))
            AT = A.transpose(0, 2, 1)
            add_information(H_gg, H_ll, H_lg, AT @ A, [], slice(0, 6), where)
            np.add.at(g_l, where, -(AT @ rhs[..., None])[..., 0])
        return Linearized(self, H_gg, g_g, H_ll, g_l, H_lg.transpose(0, 2, 1), error0)


class Linearized:
    """The system at one linearisation point: ``error0`` (its cost at a zero step) and
    :meth:`solve` for a damping lambda."""

    def __init__(self, system: ArrowSystem, H_gg, g_g, H_ll, g_l, H_gl, error0: float):
        self.system = system
        self.error0 = error0
        self.H_gg, self.g_g, self.H_ll, self.g_l, self.H_gl = H_gg, g_g, H_ll, g_l, H_gl

    def solve(self, lam: float) -> tuple[gtsam.VectorValues, float]:
        """The step of (H + lam I) d = -g and the decrease of the linearised cost,
        0.5 |e|^2 - 0.5 |J d + e|^2 = -(g^T d + 0.5 d^T H d).  Raises
        ``np.linalg.LinAlgError`` when the damped system is singular."""
        H_gl = self.H_gl
        W = self.H_ll + lam * np.eye(6)
        W_inv = np.linalg.inv(W)
        C_Winv = H_gl @ W_inv  # (L, n, 6)
        S = self.H_gg + lam * np.eye(len(self.g_g)) - (C_Winv @ H_gl.transpose(0, 2, 1)).sum(0)
        rhs = -self.g_g + (C_Winv @ self.g_l[..., None])[..., 0].sum(0)
        d_g = np.linalg.solve(S, rhs)
        d_l = (W_inv @ (-self.g_l - (H_gl.transpose(0, 2, 1) @ d_g))[..., None])[..., 0]
        H_d_g = self.H_gg @ d_g + (H_gl @ d_l[..., None])[..., 0].sum(0)
        H_d_l = (self.H_ll @ d_l[..., None])[..., 0] + \
            (H_gl.transpose(0, 2, 1) @ d_g)
        quadratic = float(d_g @ H_d_g + np.sum(d_l * H_d_l))
        change = -(float(self.g_g @ d_g + np.sum(self.g_l * d_l)) + 0.5 * quadratic)
        delta = gtsam.VectorValues()
        system = self.system
        for key, (c, d) in system.column.items():
            delta.insert(key, d_g[c:c + d])
        for key, i in system.local.items():
            delta.insert(key, d_l[i])
        return delta, change

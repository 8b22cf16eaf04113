"""The loop residual the convention checks share: the closed-form X and Z of a
problem's loops ``A_i X = Z_d B_i`` (Shah's, as OpenCV's) and every loop's error,
with the robot poses as given or all inverted.

Within one :func:`~.conventions.check_detected` the solves are remembered (:data:`MEMO`):
the checks ask for the same ones again.
"""

from __future__ import annotations

from contextvars import ContextVar

import numpy as np

from ..estimation.starts import ClosedForm, shah_closed_form
from ..model.geometry import invert
from ..model.problem import Problem
from . import metrics

#: Robot poses are called inverted when inverting them shrinks the median loop rotation
#: error this many times (warned from LIKELY_RATIO) and it was at least this large.
#: Real sets fit 15-500x better in their right direction.
DEFINITE_RATIO, LIKELY_RATIO, MIN_WRONG_DEG = 5.0, 2.0, 0.5

def problem_loops(problem: Problem, inverted: bool = False, order: dict | None = None):
    """[(camera, stop, A_i, B_i)] where a camera has a board pose; ``inverted`` inverts
    every robot pose; ``order`` {camera: {stop: stop whose A to use}} re-pairs them."""
    mount = problem.mount
    out = []
    for d, name in enumerate(problem.camera_names):
        stops = problem.pose_stops(name)
        seen = set(stops)  # membership in O(1): a list search made this O(N^2)
        remap = (order or {}).get(name, {})
        for i in stops:
            j = remap.get(i, i)
            if j not in seen:
                continue
            hand_T_base = problem.stops[i].hand_T_base
            B = mount.robot_pose(invert(hand_T_base) if inverted else hand_T_base)
            out.append((d, i, problem.stops[j].observations[name].camera_T_world, B))
    return out


def solve_loops(loops, n_cameras: int, closed: ClosedForm | None = None):
    """Closed-form X and every Z_d (None for a camera with fewer than 3 loops);
    ``closed``: the solve of these loops' busiest camera, when calibrate() made it."""
    per_camera = [[(a, b) for d, _, a, b in loops if d == c] for c in range(n_cameras)]
    best = int(np.argmax([len(p) for p in per_camera]))
    if len(per_camera[best]) < 3:
        return None
    X, Z_best = closed.solve() if closed is not None else \
        shah_closed_form(*zip(*per_camera[best]))
    Zs = []
    for d, pairs in enumerate(per_camera):
        if len(pairs) < 3 or d == best:
            Zs.append(Z_best if d == best else None)
            continue
        # Z from the shared X: the mean of A X B^-1, projected onto SO(3).
        ms = np.array([a @ X @ invert(b) for a, b in pairs])
        R = ms[:, :3, :3].mean(axis=0)
        u, _, vt = np.linalg.svd(R)
        Z = np.eye(4)
        Z[:3, :3] = u @ np.diag([1, 1, np.linalg.det(u @ vt)]) @ vt
        Z[:3, 3] = ms[:, :3, 3].mean(axis=0)
        Zs.append(Z)
    return X, Zs


#: Within one :func:`check_detected`: {(inverted, loops' (camera, stop)s): closed form}
#: and {inverted: loop errors} of its problem - the checks ask for the same ones again -
#: and under "closed" the ClosedForm calibrate() handed in.
MEMO: ContextVar[dict | None] = ContextVar("conventions_memo", default=None)


def solve_remembered(loops, n_cameras: int, inverted: bool, every_loop: bool = False):
    """:func:`solve_loops` of loops as :func:`problem_loops` gives them (no re-pairing),
    remembered within one check_detected; ``every_loop``: all of the problem's (with the
    poses as given, the handed closed form's)."""
    memo = MEMO.get()
    if memo is None:
        return solve_loops(loops, n_cameras)
    key = ("solve", inverted, tuple((d, i) for d, i, _, _ in loops))
    if key not in memo:
        closed = memo.get("closed") if every_loop and not inverted else None
        memo[key] = solve_loops(loops, n_cameras, closed)
    return memo[key]


def loop_errors(problem: Problem, inverted: bool = False, order: dict | None = None):
    """Per loop (camera, stop, rotation error deg, translation error dataset units) of
    the closed-form solution, or None when no camera has 3 loops."""
    memo = MEMO.get()
    if memo is not None and order is None:
        if ("errors", inverted) not in memo:
            memo["errors", inverted] = _loop_errors(problem, inverted, None)
        return memo["errors", inverted]
    return _loop_errors(problem, inverted, order)


def _loop_errors(problem: Problem, inverted: bool, order: dict | None):
    loops = problem_loops(problem, inverted, order)
    solved = (solve_loops(loops, len(problem.cameras)) if order else
              solve_remembered(loops, len(problem.cameras), inverted, every_loop=True))
    if solved is None:
        return None
    X, Zs = solved
    kept = [(d, i, a, b) for d, i, a, b in loops if Zs[d] is not None]
    if not kept:
        return []
    errors = metrics.loop_errors(np.array([a for _, _, a, _ in kept]),
                                 np.array([b for _, _, _, b in kept]), X,
                                 np.array([Zs[d] for d, _, _, _ in kept]))
    return [(d, i, r, t) for (d, i, _, _), (r, t) in zip(kept, errors)]


def median_deg(errors) -> float:
    return float(np.median([e[2] for e in errors]))

"""The paper's seven comparison methods (closed forms in :mod:`..baselines`), per camera."""

from __future__ import annotations

import time

from ..estimation.baselines import BASELINES
from ..graph.measurements import busiest_camera, loops_per_camera
from .base import Method, MethodInput, Solution

HELP = {
    "zhuang": "Zhuang, Roth & Sudhakar 1994: linear in the quaternions",
    "dornaika-horaud": "Dornaika & Horaud 1998, closed form (quaternions)",
    "dornaika-horaud-iterative": "Dornaika & Horaud 1998, rotation and translation together,"
                                 " Levenberg-Marquardt",
    "hirsh": "Hirsh, DeSouza & Kak 2001: alternate X and Z averages",
    "li-dual-quaternion": "Li, Wang & Wu 2010, dual quaternions",
    "li-kronecker": "Li, Wang & Wu 2010, Kronecker product (OpenCV's LI)",
    "shah": "Shah 2013, Kronecker product and SVD (OpenCV's SHAH)",
}


def _per_camera(name: str):
    def solve(inp: MethodInput) -> Solution:
        t0 = time.perf_counter()
        per_camera = loops_per_camera(inp.loops, inp.n_cameras)
        solved = [BASELINES[name](As, Bs) for As, Bs in per_camera]
        elapsed = time.perf_counter() - t0
        return Solution(solved[busiest_camera(per_camera)][0], [z for _, z in solved],
                        stages={name: elapsed})
    return solve


METHODS = [Method(name, HELP[name] + "; per camera, X from the camera with the most stops",
                  "comparison", "comparison", _per_camera(name), uses_start=False,
                  reference="Sect. 1.1")
           for name in BASELINES]

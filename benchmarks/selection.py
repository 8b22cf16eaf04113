"""What the default's choice by held-out stops costs: calibrate() with ``auto`` (the
cross-validation of its candidates) against the joint method alone, per set.

    OPENBLAS_NUM_THREADS=1 python benchmarks/selection.py [--repeat 3] [--kuka PATH]

Prints per set: the seconds of the whole call (detection excluded: each set is detected
once first), of its selection stage, the ratio to joint alone, and what auto chose.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rwhe_graph import calibrate, load_dataset
from rwhe_graph.sim.arm import ArmConfig
from rwhe_graph.sim.simulate import corner_problem
from rwhe_graph.vision.detect import detect

KUKA = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "rwhe_kuka_2"


def _best(fn, repeat):
    best, result = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        seconds = time.perf_counter() - t0
        if seconds < best:  # the fastest run's own stages
            best, result = seconds, out
    return best, result


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--kuka", default=str(KUKA))
    args = ap.parse_args()
    sets = {}
    if Path(args.kuka).exists():
        sets["rwhe_kuka_2 (real, 28 stops)"] = detect(load_dataset(args.kuka))[0]
    sets["simulated, 100 stops, 0.05 deg / 0.5 mm"] = corner_problem(
        1, seed=3, n_stops=100, robot_rotation_noise_deg=0.05, robot_translation_noise_mm=0.5)
    sets["simulated arm, 20 stops, joints"] = corner_problem(1, seed=101, n_stops=20,
                                                              arm=ArmConfig())
    print(f"{'set':42s} {'auto s':>8s} {'selection':>9s} {'joint s':>8s} {'ratio':>6s}  chose")
    for name, problem in sets.items():
        auto_s, auto = _best(lambda p=problem: calibrate(p), args.repeat)
        joint_s, _ = _best(lambda p=problem: calibrate(p, "joint"), args.repeat)
        print(f"{name:42s} {auto_s:8.2f} {auto.timing.stages.get('selection', 0.0):9.2f}"
              f" {joint_s:8.2f} {auto_s / joint_s:6.2f}  {auto.method}")


if __name__ == "__main__":
    main()

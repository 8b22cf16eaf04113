"""The online mode: time per stop as stops are added (to 300), and the final estimate
against the batch joint method with the same noise levels; prints two tables.

Corner-level simulation (rwhe_graph.sim.simulate.corner_problem: 0.3 px corners, robot noise
0.05 deg / 0.5 mm, intrinsics by calibrateCamera and board poses by PnP beforehand, so
that detection is excluded).  Each stop goes through ``OnlineCalibrator.add_stop`` with
its corners; the table gives, per window of stops, the wall time of the whole call and
of its solve part (the ISAM2 update with the covariance and the stop's residuals), and
how often ISAM2 relinearised everything (X, a Z_d or the intrinsics crossed a
threshold).  Then ``finish()`` (one batch LM from the ISAM2 estimate) against
``calibrate(online.problem, "joint", **online.batch_options())``, and the ISAM2 estimate
itself against it, in its sigmas.

    OPENBLAS_NUM_THREADS=1 python benchmarks/online.py [--stops 300] [--cameras 1]
"""

import argparse
import itertools
import sys
import time
from pathlib import Path

import gtsam
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rwhe_graph import calibrate
from rwhe_graph.online.calibrator import OnlineCalibrator
from rwhe_graph.sim.simulate import corner_problem


def tangent_difference(a, b) -> np.ndarray:
    """Log(a^-1 b): [rot rad x3, trans x3] (dataset units)."""
    return gtsam.Pose3.Logmap(gtsam.Pose3(np.linalg.inv(a) @ b))


def windows(n_stops: int, started: int):
    edges = [started + 1, 50, 100, 150, 200, 250, 300, 400, 600, 1000]
    edges = [e for e in edges if e <= n_stops] + [n_stops]
    return [(a, b) for a, b in itertools.pairwise(edges) if b > a]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stops", type=int, default=300)
    parser.add_argument("--cameras", type=int, default=1)
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--robust", default="cauchy")
    args = parser.parse_args()
    problem = corner_problem(args.cameras, seed=args.seed, n_stops=args.stops,
                             robot_rotation_noise_deg=0.05, robot_translation_noise_mm=0.5,
                             miss_fraction=0.2 if args.cameras > 1 else 0.0)
    online = OnlineCalibrator.from_problem(problem, robust=args.robust)
    t0 = time.perf_counter()
    for stop in problem.stops:
        online.add_stop(stop.hand_T_base,
                        corners={n: (o.corners, o.point_ids) for n, o in stop.observations.items()
                                 if o.corners is not None})
    total = time.perf_counter() - t0
    started = online.started_at
    print(f"{args.stops} stops, {args.cameras} camera(s), robust {args.robust}: started at stop"
          f" {started} ({online.updates[started].seconds * 1000:.0f} ms: the batch joint on the"
          f" stops so far); replay {total:.2f} s")
    print(f"noise held: {online.noise.to_dict()}")
    print()
    print("| stops | add_stop ms, median | mean | p90 | max | solve ms, median | full"
          " relinearisations |")
    print("|---|---|---|---|---|---|---|")
    for a, b in windows(args.stops, started):
        ups = online.updates[a:b]
        whole = np.array([u.seconds for u in ups]) * 1000
        solve = np.array([u.solve_seconds for u in ups]) * 1000
        full = sum(u.relinearized > 0.5 * u.stop for u in ups)
        print(f"| {a + 1}-{b} | {np.median(whole):.1f} | {whole.mean():.1f} |"
              f" {np.percentile(whole, 90):.1f} | {whole.max():.1f} | {np.median(solve):.1f} |"
              f" {full} |")
    print()
    t0 = time.perf_counter()
    final = online.finish()
    t_finish = time.perf_counter() - t0
    options = online.batch_options()
    t0 = time.perf_counter()
    batch = calibrate(online.problem, "joint", **options)
    t_batch = time.perf_counter() - t0
    print(f"finish: {t_finish:.2f} s ({online.final_iterations} LM iterations from the ISAM2"
          f" estimate); the batch joint with the same noise levels: {t_batch:.2f} s")
    print()
    print("| unknown | finish - batch, rad | units | ISAM2 - batch, in sigmas (rot, trans) |")
    print("|---|---|---|---|")
    isam = online.estimate
    names = ["X"] + [f"Z{d}" for d in range(len(final.Zs))]
    for name, mine, live, theirs in zip(names, [final.X] + final.Zs, [isam.X] + isam.Zs,
                                        [batch.X] + batch.Z):
        diff = tangent_difference(mine, theirs)
        sigma = batch.covariance.sigma(name)
        live_diff = np.abs(tangent_difference(live, theirs)) / sigma
        print(f"| {name} | {np.abs(diff[:3]).max():.1e} | {np.abs(diff[3:]).max():.1e} |"
              f" {live_diff[:3].max():.3f}, {live_diff[3:].max():.3f} |")


if __name__ == "__main__":
    main()

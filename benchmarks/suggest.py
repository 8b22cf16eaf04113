"""Next best stop: 10 stops chosen by ``rank`` against 10 random ones; prints tables.

Per seed (corner-level simulation, rwhe_graph.sim.simulate): 5 stops as the simulator draws
them (0.3 px corners, robot noise 0.05 deg about a random axis and 0.5 mm per axis),
and a pool of 60 candidate robot poses across the workspace in front of the board
(camera 0 aimed near the board's centre from up to ``--max-tilt`` degrees off its
normal, ``--distance`` mm away, rolled up to 45 degrees: some of them do not see the
board).  The candidates are the poses the robot will report; the robot really goes to
them with its noise, and each camera sees the corners through the true X, Z_d and lens
(:func:`rwhe_graph.sim.simulate.corners_at`), or nothing.

- suggested: ``rank(state_of(first 5 stops), pool, 10)``;
- random: 10 of the 60 at random; random-visible: 10 of those from which camera 0
  truly sees the board (a user who only keeps stops that show the board).

Each set of 15 stops is calibrated from scratch as a user would (detection's
calibrateCamera on its views, then the joint method) and compared with the truth.

    OPENBLAS_NUM_THREADS=1 python benchmarks/suggest.py [--seeds 12] [--cameras 1]
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rwhe_graph import calibrate
from rwhe_graph.model.geometry import invert, make_pose, rotation_angle_deg
from rwhe_graph.model.problem import Camera, Observation, Stop
from rwhe_graph.online.suggest import rank, state_of
from rwhe_graph.sim.simulate import RenderConfig, corners_at, rendered, workspace_poses
from rwhe_graph.vision.detect import detect

ROBOT_ROTATION_DEG = 0.05
ROBOT_TRANSLATION_MM = 0.5
PIXEL_NOISE = 0.3


def robot_noise(rng):
    """hand_T_base measured = noise @ true (the simulator's model)."""
    import cv2

    axis = rng.normal(size=3)
    axis *= np.radians(rng.normal(scale=ROBOT_ROTATION_DEG)) / np.linalg.norm(axis)
    return make_pose(cv2.Rodrigues(axis)[0], rng.normal(scale=ROBOT_TRANSLATION_MM, size=3))


def ground_truth_errors(result, X, Zs):
    """[(angle deg, translation mm)] of X and each Z_d against the truth."""
    out = []
    for est, true in zip([result.X] + list(result.Z), [X] + list(Zs)):
        E = invert(true) @ est
        out.append((rotation_angle_deg(E[:3, :3]), float(np.linalg.norm(E[:3, 3]))))
    return out


def one_seed(seed, args):
    rng = np.random.default_rng(1000 + seed)
    cfg = RenderConfig(n_stops=5, n_cameras=args.cameras, render_images=False,
                       corner_noise_px=PIXEL_NOISE, robot_rotation_noise_deg=ROBOT_ROTATION_DEG,
                       robot_translation_noise_mm=ROBOT_TRANSLATION_MM, seed=seed)
    first, _ = rendered(cfg)
    gt = first.ground_truth
    mount = first.mount
    X, Zs = mount.truth(gt)
    cams = [Camera(c.name, c.image_size, np.asarray(i["K"]), np.asarray(i["dist"]))
            for c, i in zip(first.cameras, gt["intrinsics"])]
    candidates = [(true, robot_noise(rng) @ true) for true in
                  workspace_poses(rng, first.board, X, Zs, mount, 60, args.max_tilt,
                                  args.distance)]
    stops = []
    for true, reported in candidates:
        seen = corners_at(first.board, cams, X, Zs, true, mount, PIXEL_NOISE, rng)
        stops.append(Stop(reported, {name: Observation(corners=px, point_ids=ids)
                                     for name, (ids, px) in seen.items()}))
    visible = [k for k, s in enumerate(stops) if cams[0].name in s.observations]
    truth = {k: v for k, v in gt.items() if k != "hand_T_base"}

    def problem_with(picks):
        return first.replace(stops=list(first.stops) + [stops[k] for k in picks],
                             ground_truth=truth)

    t0 = time.perf_counter()
    state = state_of(detect(first)[0])
    ranking = rank(state, [reported for _, reported in candidates], 10, args.criterion)
    seconds = time.perf_counter() - t0
    picks = {"suggested": ranking.order,
             "random": [int(k) for k in rng.choice(60, 10, replace=False)],
             "random-visible": [int(k) for k in rng.choice(visible, min(10, len(visible)),
                                                          replace=False)]}
    out = {"seconds": seconds, "visible": len(visible),
           "suggested_visible": sum(k in visible for k in ranking.order)}
    for name, chosen in picks.items():
        result = calibrate(problem_with(chosen), "joint")
        errors = ground_truth_errors(result, X, Zs)
        sigma = [result.covariance.sigma(n) for n in ["X"] + [f"Z{d}" for d in
                                                            range(args.cameras)]]
        out[name] = {"errors": errors,
                     "sigma": [(float(np.degrees(s[:3]).max()), float(s[3:].max()))
                               for s in sigma],
                     "expected": ranking.expected_sigma[-1] if name == "suggested" else None}
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=12)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--cameras", type=int, default=1)
    parser.add_argument("--max-tilt", type=float, default=65.0)
    parser.add_argument("--criterion", default="d-optimal")
    parser.add_argument("--distance", type=float, nargs=2, default=(300.0, 1000.0))
    args = parser.parse_args()
    rows = []
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        row = one_seed(seed, args)
        rows.append(row)
        s, r = row["suggested"]["errors"], row["random"]["errors"]
        print(f"seed {seed:2d}: {row['visible']:2d}/60 candidates see the board, the 10 picks"
              f" {row['suggested_visible']}/10 ({row['seconds']:.2f} s); Z0 error suggested"
              f" {s[1][0]:.3f} deg {s[1][1]:.2f} mm, random {r[1][0]:.3f} deg {r[1][1]:.2f} mm",
              flush=True)
    names = ["X"] + [f"Z{d}" for d in range(args.cameras)]
    sets = ("suggested", "random", "random-visible")
    print()
    print("Median over seeds, 5 stops + 10 (ground-truth error; the joint method's reported"
          " 1-sigma, largest axis):")
    print()
    print("| unknown | set | rotation error deg | translation error mm | sigma deg | sigma mm |")
    print("|---|---|---|---|---|---|")
    medians = {}
    for u, name in enumerate(names):
        for which in sets:
            err = np.median([row[which]["errors"][u] for row in rows], axis=0)
            sig = np.median([row[which]["sigma"][u] for row in rows], axis=0)
            medians[name, which] = (err, sig)
            print(f"| {name} | {which} | {err[0]:.4f} | {err[1]:.3f} | {sig[0]:.4f} |"
                  f" {sig[1]:.3f} |")
    print()
    print("| unknown | against | error ratio rot | trans | sigma ratio rot | trans |")
    print("|---|---|---|---|---|---|")
    for name in names:
        for base in sets[1:]:
            (es, ss), (eb, sb) = medians[name, "suggested"], medians[name, base]
            print(f"| {name} | {base} | {es[0] / eb[0]:.2f} | {es[1] / eb[1]:.2f} |"
                  f" {ss[0] / sb[0]:.2f} | {ss[1] / sb[1]:.2f} |")


if __name__ == "__main__":
    main()

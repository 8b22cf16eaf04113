"""Time every method on paper-sized problems, detection excluded; prints a table.

Problems (corner-level simulation, OpenCV intrinsics and PnP done beforehand):
  dataset1: 88 stops, 8x6 corners, 640x480, one camera (the paper's Dataset 1);
  dataset8: 42 stops, three cameras (the paper's Dataset 8).
Side by side: what a Python user would write instead of the graph's rp1 -
scipy.optimize.least_squares(method="lm", numerical Jacobian) over X and Z_d as
rotation vectors + translations, OpenCV's projectPoints, fixed intrinsics, from
the same c2 start on the same detections.

    python benchmarks/speed.py [--repeat 3]
"""

import argparse
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rwhe_graph.calibrate import calibrate
from rwhe_graph.detect import detect
from rwhe_graph.geometry import invert, make_pose, rotation_error_deg
from rwhe_graph.init import closed_form_start
from rwhe_graph.measurements import loops_of, loops_per_camera
from rwhe_graph.methods import METHODS, MethodInput
from rwhe_graph.methods.loops import solve_loops
from rwhe_graph.simulate import RenderConfig, rendered

PROBLEMS = {"dataset1": {"n_stops": 88, "n_cameras": 1},
            "dataset8": {"n_stops": 42, "n_cameras": 3}}


def scipy_rp1(problem, world_T_base0, camera_T_hand0):
    from scipy.optimize import least_squares

    corners3d = problem.board.world_t_corners()
    obs = [(d, s.hand_T_base, s.observations[c.name].corners)
           for d, c in enumerate(problem.cameras) for s in problem.stops
           if c.name in s.observations and s.observations[c.name].corners is not None]

    def pack(x, zs):
        out = [cv2.Rodrigues(x[:3, :3])[0].ravel(), x[:3, 3]]
        for z in zs:
            out += [cv2.Rodrigues(z[:3, :3])[0].ravel(), z[:3, 3]]
        return np.concatenate(out)

    def unpack(p):
        poses = [make_pose(cv2.Rodrigues(p[6 * k:6 * k + 3])[0], p[6 * k + 3:6 * k + 6])
                 for k in range(len(p) // 6)]
        return poses[0], poses[1:]

    def residuals(p):
        x, zs = unpack(p)
        base_T_world = invert(x)
        out = []
        for d, hand_T_base, corners in obs:
            cam = problem.cameras[d]
            chain = zs[d] @ hand_T_base @ base_T_world
            rvec, _ = cv2.Rodrigues(chain[:3, :3])
            px, _ = cv2.projectPoints(corners3d, rvec, chain[:3, 3], cam.K, cam.dist)
            out.append((corners - px.reshape(-1, 2)).ravel())
        return np.concatenate(out)

    t0 = time.perf_counter()
    sol = least_squares(residuals, pack(world_T_base0, camera_T_hand0), method="lm")
    elapsed = time.perf_counter() - t0
    x, zs = unpack(sol.x)
    # rrmse (Eq. 29) averages squared point distances, i.e. two coordinates per corner.
    return elapsed, x, zs, float(np.sqrt(2 * np.mean(sol.fun ** 2)))


def gt_error(problem, x, zs):
    gt = problem.ground_truth
    pairs = [(x, np.asarray(gt["world_T_base"]))] + list(zip(zs, map(np.asarray,
                                                                      gt["camera_T_hand"])))
    return (max(rotation_error_deg(a[:3, :3], b[:3, :3]) for a, b in pairs),
            max(np.linalg.norm(a[:3, 3] - b[:3, 3]) for a, b in pairs))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="best of N runs")
    args = ap.parse_args()
    print(f"{'problem':9s} {'method':14s} {'solve ms':>9s} {'stages ms':>28s} {'rmse px':>8s}"
          f" {'rot deg':>8s} {'trans mm':>9s}")
    for name, size in PROBLEMS.items():
        cfg = RenderConfig(render_images=False, corner_noise_px=0.3, robot_rotation_noise_deg=0.03,
                           robot_translation_noise_mm=0.2, seed=1, **size)
        problem, _ = rendered(cfg)
        problem, _ = detect(problem)
        for method in METHODS:
            best = None
            for _ in range(args.repeat):
                r = calibrate(problem, method)
                if best is None or r.timing.solve < best.timing.solve:
                    best = r
            stages = " ".join(f"{k}={v * 1e3:.1f}" for k, v in best.timing.solve_stages.items())
            rot, trans = gt_error(best.problem, best.X, best.Z)
            print(f"{name:9s} {method:14s} {best.timing.solve * 1e3:9.1f} {stages:>28s}"
                  f" {max(best.metrics.rrmse_px):8.4f} {rot:8.4f} {trans:9.3f}")
        # The same c2 start for scipy as the graph's rp1 gets.
        loops = loops_of(problem)
        n = len(problem.cameras)
        start = closed_form_start(loops_per_camera(loops, n))
        c2 = solve_loops("c2", MethodInput(problem, loops, start, covariance=False))
        elapsed, x, zs, rms = min((scipy_rp1(problem, c2.X, c2.Zs)
                                   for _ in range(max(1, args.repeat - 2))), key=lambda t: t[0])
        rot, trans = gt_error(problem, x, zs)
        print(f"{name:9s} {'scipy-rp1':14s} {elapsed * 1e3:9.1f} {'(LM, numerical J)':>28s}"
              f" {rms:8.4f} {rot:8.4f} {trans:9.3f}")


if __name__ == "__main__":
    main()

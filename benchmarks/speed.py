"""Time every method on paper-sized problems, detection excluded; prints a table.

Problems (corner-level simulation, OpenCV intrinsics and PnP done beforehand):
  dataset1: 88 stops, 8x6 corners, 640x480, one camera (the paper's Dataset 1);
  dataset8: 42 stops, three cameras (the paper's Dataset 8).
Side by side: what a Python user would write instead of the graph's rp1 -
scipy.optimize.least_squares(method="lm", numerical Jacobian) over X and Z_d as
rotation vectors + translations, OpenCV's projectPoints, fixed intrinsics, from
the same c2 start on the same detections.

Then the floor of rp1 (``--floor``, corner-level problems at N = 30, 100, 300 stops and
100 x 3 cameras, 1 thread): the graph's rp1 LM stage against, on the same problem, start
(c2) and weights, with the same vectorised residual and analytic Jacobians
(``factors.reprojection_batch.stack_residual``):

- a plain numpy Levenberg-Marquardt on SE(3) (normal equations, gtsam's lambda schedule,
  the same stop rule: relative cost decrease below 1e-12);
- scipy ``least_squares(method="lm")`` with that analytic Jacobian (X = X0 Exp(xi), the
  Jacobian times gtsam's ExpmapDerivative), ftol = xtol = 1e-12;

and ``joint``'s solve beside rp1's (and "lean joint": one LM solve and one outlier test,
noise levels given, no robust stage, intrinsics held), and ``calibrate()``'s wall time
(detection excluded: the problem is detected beforehand) over its solve for rp1 and
joint.  rp1, numpy and scipy take turns for 3 x --repeat rounds, best of the rounds
each; joint best of --repeat - 1, lean joint of --repeat.

Then (``--stages-only`` for it alone) calibrate()'s wall time by stage (``Timing.stages``:
checks, start, solve, intrinsics_uncertainty, metrics, outliers, covariance) for rp1 and
joint at N = 100 and 300, and its wall over solve with ``covariance=False``.

    OPENBLAS_NUM_THREADS=1 python benchmarks/speed.py [--repeat 3] [--floor-only | --stages-only]
"""

import argparse
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rwhe_graph.estimation.starts import closed_form_start
from rwhe_graph.graph.measurements import loops_of, loops_per_camera
from rwhe_graph.methods import METHODS, MethodInput
from rwhe_graph.methods.loops import solve_loops
from rwhe_graph.model.geometry import invert, make_pose, rotation_error_deg
from rwhe_graph.pipeline import calibrate
from rwhe_graph.sim.simulate import RenderConfig, rendered
from rwhe_graph.vision.detect import detect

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


class Rp1System:
    """rp1's whitened residual and Jacobian over (X, Z_d), numpy only."""

    def __init__(self, problem, start):
        from factors.reprojection import intrinsics_vector
        from factors.reprojection_batch import ImageStack
        from rwhe_graph.graph.builders import calibration_of
        from rwhe_graph.methods.reprojection import PIXEL_SIGMA

        inp = MethodInput(problem, loops_of(problem), start, covariance=False)
        self.n = inp.n_cameras
        self.cameras = []
        for d, w in enumerate(inp.image_weights()):
            mine = [im for im in inp.images if im.camera == d]
            cal, k3 = calibration_of(problem.cameras[d].K, problem.cameras[d].dist)
            stack = ImageStack([im.points for im in mine], [im.corners for im in mine])
            robot = np.array([im.B for im in mine])[stack.order]
            self.cameras.append((stack, robot, intrinsics_vector(cal), k3,
                                 np.sqrt(w) / PIXEL_SIGMA))

    def evaluate(self, X, Zs, jacobians=True):
        from factors.reprojection_batch import stack_residual

        parts, blocks = [], []
        for d, (stack, robot, k, k3, scale) in enumerate(self.cameras):
            out = stack_residual(X, Zs[d], k, robot, stack, k3, jacobians=jacobians)
            parts.append(out[0] * scale)
            if jacobians:
                J = np.zeros((len(out[0]), 6 + 6 * self.n))
                J[:, :6], J[:, 6 + 6 * d:12 + 6 * d] = out[1] * scale, out[2] * scale
                blocks.append(J)
        r = np.concatenate(parts)
        return (r, np.vstack(blocks)) if jacobians else r


def _retract(poses, delta):
    import gtsam

    return [gtsam.Pose3(P).retract(delta[6 * k:6 * k + 6]).matrix() for k, P in enumerate(poses)]


def numpy_lm(system, X, Zs, max_iterations=100):
    """Levenberg-Marquardt on the normal equations, right perturbations, lambda x/ 10."""
    poses = [X] + list(Zs)
    r, J = system.evaluate(poses[0], poses[1:])
    cost, lam = 0.5 * r @ r, 1e-5
    for _ in range(max_iterations):
        H, g = J.T @ J, J.T @ r
        while True:
            delta = np.linalg.solve(H + lam * np.eye(len(g)), -g)
            trial = _retract(poses, delta)
            r_new = system.evaluate(trial[0], trial[1:], jacobians=False)
            new = 0.5 * r_new @ r_new
            if new < cost or lam > 1e5:
                break
            lam *= 10
        if new >= cost:
            break
        done = (cost - new) / cost < 1e-12
        poses, cost, lam = trial, new, lam / 10
        if done:
            break
        r, J = system.evaluate(poses[0], poses[1:])
    return poses, cost


def scipy_analytic(system, X, Zs):
    import gtsam
    from scipy.optimize import least_squares

    anchor = [X] + list(Zs)

    def poses_of(p):
        return _retract(anchor, p)

    def fun(p):
        poses = poses_of(p)
        return system.evaluate(poses[0], poses[1:], jacobians=False)

    def jac(p):
        poses = poses_of(p)
        _, J = system.evaluate(poses[0], poses[1:])
        for k in range(len(anchor)):
            J[:, 6 * k:6 * k + 6] = J[:, 6 * k:6 * k + 6] @ gtsam.Pose3.ExpmapDerivative(
                p[6 * k:6 * k + 6])
        return J

    sol = least_squares(fun, np.zeros(6 * len(anchor)), jac=jac, method="lm", ftol=1e-12,
                        xtol=1e-12)
    return poses_of(sol.x), 0.5 * sol.fun @ sol.fun


def _best(fn, repeat):
    best = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        elapsed = time.perf_counter() - t0
        if best is None or elapsed < best[0]:
            best = (elapsed, out)
    return best


FLOOR_PROBLEMS = [(30, 1), (100, 1), (300, 1), (100, 3)]


def floor(repeat: int):
    """The rp1 floor table (module docstring)."""
    from rwhe_graph.sim.simulate import corner_problem

    print()
    print("rp1's LM stage against the same residual and Jacobians in other solvers (ms);"
          " joint's solve; calibrate() wall over its solve")
    print("| N | rp1 LM | numpy LM | scipy analytic | rp1 / numpy | scipy / rp1 | joint solve"
          " | joint / rp1 | lean joint / rp1 | rp1 wall / solve | joint wall / solve"
          " | d cost numpy, scipy |")
    print("|---" * 12 + "|")
    for stops, cameras in FLOOR_PROBLEMS:
        problem = corner_problem(cameras, seed=1, n_stops=stops, robot_rotation_noise_deg=0.03,
                                 robot_translation_noise_mm=0.2)
        loops = loops_of(problem)
        start = closed_form_start(loops_per_camera(loops, cameras))
        c2 = solve_loops("c2", MethodInput(problem, loops, start, covariance=False))
        system = Rp1System(problem, start)
        # The three solvers take turns, round by round (best of the rounds each): on a
        # shared machine the load drifts, and blocks of one solver's runs would each see
        # a different load.
        rp1, t_np, t_sp = None, np.inf, np.inf
        for _ in range(3 * repeat):
            run = calibrate(problem, "rp1")
            if rp1 is None or run.timing.solve_stages["rp1"] < rp1.timing.solve_stages["rp1"]:
                rp1 = run
            t, (_, cost_np) = _best(lambda s=system, c=c2: numpy_lm(s, c.X, c.Zs), 1)
            t_np = min(t_np, t)
            t, (_, cost_sp) = _best(lambda s=system, c=c2: scipy_analytic(s, c.X, c.Zs), 1)
            t_sp = min(t_sp, t)
        joint = min((calibrate(problem, "joint") for _ in range(max(1, repeat - 1))),
                    key=lambda r: r.timing.solve)
        # joint at its leanest: one LM solve and one outlier test (noise levels given, no
        # robust stage, intrinsics held as rp1 holds them) - its floor against rp1.
        lean = min((calibrate(problem, "joint", robot_noise=(0.03, 0.2), pixel_noise=0.3,
                              robust="none", drop_outliers=False, refine_intrinsics=False)
                    for _ in range(repeat)), key=lambda r: r.timing.solve)
        t_rp1 = rp1.timing.solve_stages["rp1"]
        r_graph = system.evaluate(rp1.X, rp1.Z, jacobians=False)
        cost_graph = 0.5 * r_graph @ r_graph
        label = f"{stops}" + (f" x {cameras} cams" if cameras > 1 else "")
        print(f"| {label} | {t_rp1 * 1e3:.1f} | {t_np * 1e3:.1f} | {t_sp * 1e3:.1f} |"
              f" {t_rp1 / t_np:.2f} | {t_sp / t_rp1:.2f} | {joint.timing.solve * 1e3:.0f} |"
              f" {joint.timing.solve / t_rp1:.1f} | {lean.timing.solve / t_rp1:.1f} |"
              f" {rp1.timing.total / rp1.timing.solve:.2f} |"
              f" {joint.timing.total / joint.timing.solve:.2f} |"
              f" {(cost_np - cost_graph) / cost_graph:.1e},"
              f" {(cost_sp - cost_graph) / cost_graph:.1e} |", flush=True)


STAGE_PROBLEMS = [(100, 1), (300, 1)]
STAGE_METHODS = ("rp1", "joint")


def stage_table(repeat: int):
    """calibrate()'s wall time by stage (Timing.stages) against its solve, and the same
    call with ``covariance=False`` (no covariance, so no intrinsics carry)."""
    from rwhe_graph.sim.simulate import corner_problem

    names = ("checks", "start", "solve", "intrinsics_uncertainty", "metrics", "outliers",
             "covariance")
    print()
    print("calibrate() by stage, ms (best of --repeat by total; 'solve' is the method's whole"
          " call, Timing.solve its graph building and optimiser stages)")
    print("| N | method | total | Timing.solve | total / solve | " + " | ".join(names)
          + " | total / solve, covariance=False |")
    print("|---" * (len(names) + 6) + "|")
    for stops, cameras in STAGE_PROBLEMS:
        problem = corner_problem(cameras, seed=1, n_stops=stops, robot_rotation_noise_deg=0.03,
                                 robot_translation_noise_mm=0.2)
        for method in STAGE_METHODS:
            runs = max(1, repeat - 1) if method == "joint" else repeat
            best = min((calibrate(problem, method) for _ in range(runs)),
                       key=lambda r: r.timing.total)
            bare = min((calibrate(problem, method, covariance=False) for _ in range(runs)),
                       key=lambda r: r.timing.total)
            t = best.timing
            label = f"{stops}" + (f" x {cameras} cams" if cameras > 1 else "")
            cells = " | ".join(f"{t.stages.get(n, 0.0) * 1e3:.1f}" for n in names)
            print(f"| {label} | {method} | {t.total * 1e3:.1f} | {t.solve * 1e3:.1f} |"
                  f" {t.total / t.solve:.2f} | {cells} |"
                  f" {bare.timing.total / bare.timing.solve:.2f} |", flush=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="best of N runs")
    ap.add_argument("--floor-only", action="store_true", help="only the rp1 floor table")
    ap.add_argument("--stages-only", action="store_true",
                    help="only calibrate()'s breakdown by stage")
    args = ap.parse_args()
    if args.floor_only:
        floor(args.repeat)
        return
    if args.stages_only:
        stage_table(args.repeat)
        return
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
    floor(args.repeat)
    stage_table(args.repeat)


if __name__ == "__main__":
    main()

"""Accuracy of every method against ground truth over seeds (issue 3's table).

Corner-level simulation (no image rendering): stops sampled like the rendered
simulator, corners projected through a distorted lens plus Gaussian pixel
noise, robot poses with noise; intrinsics calibrated by OpenCV from the noisy
corners, A_i by PnP.  Prints median rotation error (deg) / translation error
(mm) over X and every Z_d, and the reprojection RMSE, per method.

    python benchmarks/accuracy.py --seeds 10 --cameras 1 2 3
"""

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rwhe_graph.diagnostics.metrics import rrmse
from rwhe_graph.estimation.starts import opencv_robot_world_hand_eye
from rwhe_graph.graph.measurements import loops_of, loops_per_camera
from rwhe_graph.methods import METHODS as REGISTRY
from rwhe_graph.model.geometry import rotation_error_deg
from rwhe_graph.pipeline import calibrate
from rwhe_graph.sim.simulate import RenderConfig, rendered
from rwhe_graph.vision.detect import detect

#: Every method but the seven comparison methods (OpenCV's SHAH and LI stand in for them).
METHODS = [name for name, m in REGISTRY.items() if m.family != "comparison" and not m.needs_joints]


def opencv_method(problem, flag):
    """OpenCV's closed form per camera (X from camera 0), as a user would call it."""
    per = loops_per_camera(loops_of(problem), len(problem.cameras))
    world_T_base, _ = opencv_robot_world_hand_eye(*per[0], method=flag)
    zs = [opencv_robot_world_hand_eye(a, b, method=flag)[1] for a, b in per]
    return world_T_base, zs


def errors(problem, world_T_base, camera_T_hands):
    gt = problem.ground_truth
    pairs = [(world_T_base, np.asarray(gt["world_T_base"]))] + [
        (z, np.asarray(t)) for z, t in zip(camera_T_hands, gt["camera_T_hand"])]
    rot = max(rotation_error_deg(a[:3, :3], b[:3, :3]) for a, b in pairs)
    trans = max(np.linalg.norm(a[:3, 3] - b[:3, 3]) for a, b in pairs)
    rms = []
    for d, cam in enumerate(problem.cameras):
        idx = problem.corner_stops(cam.name)
        rms.append(rrmse(cam.K, cam.dist, world_T_base, camera_T_hands[d],
                         [problem.stops[i].hand_T_base for i in idx],
                         [problem.stops[i].observations[cam.name].corners for i in idx],
                         problem.board.world_t_corners()))
    return rot, trans, max(rms)


def make_problem(n_cameras, seed, n_stops, pixel, robot_deg, robot_mm, miss, render):
    """Corner-level (``pixel`` = corner noise, px) or rendered images (``pixel`` = grey-level
    noise; detection then decides the corner noise)."""
    cfg = RenderConfig(n_stops=n_stops, n_cameras=n_cameras, render_images=render,
                       corner_noise_px=pixel, pixel_noise=pixel, blur_px=1.0,
                       robot_rotation_noise_deg=robot_deg, robot_translation_noise_mm=robot_mm,
                       miss_fraction=miss, seed=seed)
    if not render:
        return detect(rendered(cfg)[0])[0]
    import tempfile

    from rwhe_graph.io.readers import load_dataset
    from rwhe_graph.sim.simulate import write_rendered

    with tempfile.TemporaryDirectory() as tmp:
        write_rendered(cfg, tmp)
        return detect(load_dataset(tmp))[0]


def run(n_cameras, seeds, n_stops, pixel, robot_deg, robot_mm, miss, render=False):
    table = {m: [] for m in METHODS + ["opencv-shah", "opencv-li"]}
    for seed in seeds:
        problem = make_problem(n_cameras, seed, n_stops, pixel, robot_deg, robot_mm, miss, render)
        for m in METHODS:
            r = calibrate(problem, m)
            table[m].append(errors(r.problem, r.X, r.Z))
        for name, flag in (("opencv-shah", cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH),
                           ("opencv-li", cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI)):
            table[name].append(errors(problem, *opencv_method(problem, flag)))
    return {m: np.array(v) for m, v in table.items()}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--cameras", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--stops", type=int, default=20)
    ap.add_argument("--pixel", type=float, default=0.3)
    ap.add_argument("--robot-deg", type=float, default=0.03)
    ap.add_argument("--robot-mm", type=float, default=0.2)
    ap.add_argument("--miss", type=float, default=0.0)
    ap.add_argument("--render", action="store_true",
                    help="render images and detect corners (then --pixel is grey-level noise)")
    args = ap.parse_args()
    for n in args.cameras:
        t = run(n, range(args.seeds), args.stops, args.pixel, args.robot_deg, args.robot_mm,
                args.miss, args.render)
        rp1 = t["rp1"]
        kind = "rendered, grey noise" if args.render else "corners,"
        print(f"\n{n} camera(s), {args.seeds} seeds, {args.stops} stops, {kind} {args.pixel} px,"
              f" robot {args.robot_deg} deg / {args.robot_mm} mm, miss {args.miss}")
        print(f"{'method':14s} {'rot deg':>9s} {'trans mm':>9s} {'rmse px':>8s}"
              f" {'rp1 better rot/trans/rmse (seeds)':>34s}")
        for m, v in t.items():
            better = (np.sum(rp1[:, 0] < v[:, 0]), np.sum(rp1[:, 1] < v[:, 1]),
                      np.sum(rp1[:, 2] <= v[:, 2] + 1e-9))
            print(f"{m:14s} {np.median(v[:, 0]):9.4f} {np.median(v[:, 1]):9.3f}"
                  f" {np.median(v[:, 2]):8.4f} {'{} / {} / {}'.format(*better):>34s}")


if __name__ == "__main__":
    main()

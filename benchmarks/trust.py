"""Can a user trust the answer?  Accuracy under robot noise, coverage of the reported
sigmas, outliers, weak motions.  Prints tables (issue 9); not a timed test.

Corner-level simulation (rwhe_graph.sim.simulate.corner_problem): 20 stops, corners with
Gaussian pixel noise, robot poses with noise (rotation: std of the angle about a
random axis; translation: std per axis), intrinsics from calibrateCamera, A_i by PnP.

    python benchmarks/trust.py accuracy  [--seeds 20] [--cameras 1 2] [--pixels 0.3 1.0]
    python benchmarks/trust.py coverage  [--trials 200]
    python benchmarks/trust.py outliers  [--seeds 20]
    python benchmarks/trust.py degenerate [--seeds 10]
    python benchmarks/trust.py arm [--seeds 20] [--stops 20 40]   (a 6-axis arm, DH errors)

Every subcommand takes --workers (processes, default 2) and --out FILE.jsonl (raw rows).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import gtsam
import numpy as np

from rwhe_graph import calibrate
from rwhe_graph.errors import CalibrationError
from rwhe_graph.estimation.stats import chi2_quantile
from rwhe_graph.sim.arm import ArmConfig
from rwhe_graph.sim.faults import false_detections, wrong_robot_poses
from rwhe_graph.sim.simulate import corner_problem

METHODS = ["c1", "c2", "c2-separable", "rp1", "rp2", "shah", "joint"]
ROBOT_NOISE = [(0.0, 0.0), (0.02, 0.2), (0.05, 0.5), (0.1, 1.0), (0.2, 2.0)]


def pose_error(estimate, true):
    """Log(true^-1 estimate): the right-perturbation tangent [rot rad, trans]."""
    return gtsam.Pose3.Logmap(gtsam.Pose3(np.asarray(true)).inverse()
                              * gtsam.Pose3(np.asarray(estimate)))


def angle_trans(estimate, true):
    e = pose_error(estimate, true)
    return float(np.degrees(np.linalg.norm(e[:3]))), float(np.linalg.norm(
        np.asarray(estimate)[:3, 3] - np.asarray(true)[:3, 3]))


def truth(problem):
    gt = problem.ground_truth
    return np.asarray(gt["world_T_base"]), [np.asarray(z) for z in gt["camera_T_hand"]]


def evaluate(result, problem):
    """Errors of X and each Z (deg, mm), their normalised errors e^T S^-1 e (None
    without covariance) and the error along its own direction in sigmas."""
    X, Zs = truth(problem)
    row = {"X": angle_trans(result.X, X), "Z": [angle_trans(z, t) for z, t in zip(result.Z, Zs)],
           "warned": bool(result.warnings), "outliers": result.outliers.to_dict()}
    if result.covariance is not None:
        nees, along = [], []
        for name, est, true in [("X", result.X, X)] + [(f"Z{d}", z, t) for d, (z, t) in
                                                      enumerate(zip(result.Z, Zs))]:
            e = pose_error(est, true)
            S = result.covariance.blocks[name]
            nees.append(float(e @ np.linalg.solve(S, e)))
            # Rotation and translation apart: the error's size over the sigma along it.
            parts = []
            for sl in (slice(0, 3), slice(3, 6)):
                u = e[sl] / max(np.linalg.norm(e[sl]), 1e-300)
                parts.append(float(np.linalg.norm(e[sl]) / np.sqrt(u @ S[sl, sl] @ u)))
            along.append(parts)
        row["nees"], row["sigmas_along"] = nees, along
    return row


def _run(job):
    kind, args = job
    try:
        return {"kind": kind, **args, **JOBS[kind](**args)}
    except Exception as exc:  # a failed trial is counted, not fatal
        return {"kind": kind, **args, "error": f"{type(exc).__name__}: {exc}"}


def _each_method(problem, methods):
    out = {}
    for m in methods:
        try:
            out[m] = evaluate(calibrate(problem, m), problem)
        except CalibrationError as exc:
            out[m] = {"error": str(exc)}
    return {"results": out}


def accuracy_job(seed, cameras, pixel, robot, methods):
    problem = corner_problem(cameras, seed=seed, pixel_noise=pixel,
                             robot_rotation_noise_deg=robot[0], robot_translation_noise_mm=robot[1])
    return _each_method(problem, methods)


def outlier_job(seed, cameras, fault, fraction, robot):
    rng = np.random.default_rng(1000 + seed)
    clean = corner_problem(cameras, seed=seed, robot_rotation_noise_deg=robot[0],
                           robot_translation_noise_mm=robot[1])
    if fault == "false-detection":
        raw = corner_problem(cameras, seed=seed, robot_rotation_noise_deg=robot[0],
                             robot_translation_noise_mm=robot[1], detected=False)
        count = max(1, round(fraction * sum(len(s.observations) for s in raw.stops)))
        faulty, bad = false_detections(raw, count, rng, "flipped")
        from rwhe_graph.vision.detect import detect
        faulty = detect(faulty)[0]
        bad_images = [[i, c] for i, c in bad]
        bad_stops = []
    else:
        faulty, bad_stops = wrong_robot_poses(clean, fraction, fault, rng)
        bad_images = []
    results = {"joint-clean": evaluate(calibrate(clean, "joint"), clean),
               "joint": evaluate(calibrate(faulty, "joint"), faulty),
               "joint-no-kernel": evaluate(calibrate(faulty, "joint", robust="none",
                                                     drop_outliers=False), faulty),
               "shah": evaluate(calibrate(faulty, "shah"), faulty),
               "rp1": evaluate(calibrate(faulty, "rp1"), faulty)}
    return {"results": results, "bad_stops": bad_stops, "bad_images": bad_images}


def degenerate_job(seed, case):
    config = {"spread": {"max_tilt_deg": 3.0, "max_roll_deg": 3.0},
              "one-axis": {"max_tilt_deg": 1.0, "max_roll_deg": 45.0},
              "few-stops": {"n_stops": 4}}[case]
    n_stops = config.pop("n_stops", 20)
    problem = corner_problem(1, seed=seed, n_stops=n_stops, robot_rotation_noise_deg=0.05,
                             robot_translation_noise_mm=0.5, **config)
    return _each_method(problem, METHODS)


def arm_job(seed, stops):
    """A simulated UR5e whose DH table is off (sim.arm): the default with the joint
    readings and the nominal model, and without them (pose-only); the other methods."""
    problem = corner_problem(1, seed=seed, n_stops=stops, arm=ArmConfig())
    pose_only = problem.replace(robot=None, stops=[dataclasses.replace(s, joints=None)
                                                   for s in problem.stops])
    out = {}
    for name, data, method in (("default", problem, None), ("pose-only default", pose_only,
                                                              None),
                               ("kinematic", problem, "kinematic"), ("joint", pose_only,
                                                                      "joint"),
                               ("rp2", pose_only, "rp2"), ("c2-separable", pose_only,
                                                           "c2-separable")):
        try:
            result = calibrate(data, method)
        except CalibrationError as exc:
            out[name] = {"error": str(exc)}
            continue
        row = evaluate(result, problem)
        row["method"] = result.method
        row["systematic_warning"] = any("systematic" in w for w in result.warnings)
        if result.selection is not None:
            row["held_out_px"] = result.selection.scores[result.method].total_rms_px
        out[name] = row
    return {"results": out}


JOBS = {"accuracy": accuracy_job, "outliers": outlier_job, "degenerate": degenerate_job,
        "arm": arm_job}


def run(jobs, workers, out_path):
    rows = []
    with ProcessPoolExecutor(max_workers=workers) as pool:
        for k, row in enumerate(pool.map(_run, jobs)):
            rows.append(row)
            if (k + 1) % max(1, len(jobs) // 10) == 0:
                print(f"  {k + 1}/{len(jobs)}", file=sys.stderr)
    if out_path:
        with open(out_path, "w") as fh:
            for row in rows:
                fh.write(json.dumps(row) + "\n")
    return rows


def _median(rows, method, part, index):
    values = []
    for r in rows:
        res = r.get("results", {}).get(method, {})
        if "error" in res or not res:
            continue
        values += [res[part][index]] if part == "X" else [z[index] for z in res[part]]
    return float(np.median(values)) if values else float("nan")


def print_accuracy(rows):
    keys = sorted({(r["cameras"], r["pixel"], tuple(r["robot"])) for r in rows})
    for cameras, pixel, robot in keys:
        sel = [r for r in rows if (r["cameras"], r["pixel"], tuple(r["robot"])) ==
               (cameras, pixel, robot) and "results" in r]
        methods = list(sel[0]["results"]) if sel else []
        print(f"\n{cameras} camera(s), {pixel} px, robot {robot[0]} deg / {robot[1]} mm,"
              f" {len(sel)} seeds: median error X deg, X mm, Z deg, Z mm (every Z_d)")
        table = {m: [_median(sel, m, "X", 0), _median(sel, m, "X", 1), _median(sel, m, "Z", 0),
                     _median(sel, m, "Z", 1)] for m in methods}
        others = [m for m in methods if m != "joint"]
        best = [min(table[m][k] for m in others) for k in range(4)]
        for m, v in table.items():
            print(f"  {m:14s} " + " ".join(f"{x:8.4f}" for x in v))
        if "joint" in table:
            print(f"  {'joint / best':14s} " + " ".join(f"{j / b:8.2f}" for j, b in
                                                         zip(table["joint"], best)))


def coverage(trials, workers, out_path, robot_levels, cameras):
    jobs = [("accuracy", {"seed": 5000 + s, "cameras": c, "pixel": 0.3, "robot": list(rn),
                          "methods": [m for m in METHODS if m != "shah"] + ["geodesic",
                                                                           "c1-separable"]})
            for rn in robot_levels for c in cameras for s in range(trials)]
    rows = run(jobs, workers, out_path)
    q68, q95 = chi2_quantile(0.68, 6), chi2_quantile(0.95, 6)
    for rn in robot_levels:
        for c in cameras:
            sel = [r for r in rows if tuple(r["robot"]) == tuple(rn) and r["cameras"] == c
                   and "results" in r]
            print(f"\n{c} camera(s), robot {rn[0]} deg / {rn[1]} mm, {len(sel)} trials: share of"
                  f" e^T S^-1 e within chi2(6) 68% / 95% (want 0.60-0.76 / 0.90-0.98), median")
            for m in sel[0]["results"] if sel else []:
                vals = np.array([r["results"][m]["nees"] for r in sel
                                 if "nees" in r["results"].get(m, {})])
                if not len(vals):
                    continue
                names = ["X"] + [f"Z{d}" for d in range(vals.shape[1] - 1)]
                print(f"  {m:14s} " + "   ".join(
                    f"{n} {np.mean(vals[:, k] <= q68):.2f}/{np.mean(vals[:, k] <= q95):.2f}"
                    f" ({np.median(vals[:, k]):.3g})" for k, n in enumerate(names)))


def print_outliers(rows):
    for key in sorted({(r["cameras"], r["fault"], r["fraction"]) for r in rows}):
        sel = [r for r in rows if (r["cameras"], r["fault"], r["fraction"]) == key
               and "results" in r]
        print(f"\n{key[0]} camera(s), {key[1]} {int(key[2] * 100)}%, {len(sel)} seeds: median"
              " X deg, X mm, Z deg, Z mm; ratio to clean joint")
        clean = [_median(sel, "joint-clean", p, i) for p in ("X", "Z") for i in (0, 1)]
        for m in sel[0]["results"] if sel else []:
            v = [_median(sel, m, p, i) for p in ("X", "Z") for i in (0, 1)]
            print(f"  {m:16s} " + " ".join(f"{x:8.4f}" for x in v) + "   ratio "
                  + " ".join(f"{a / b:5.2f}" for a, b in zip(v, clean)))
        tp = fp = fn = 0
        for r in sel:
            out = r["results"]["joint"]["outliers"]
            if key[1] == "false-detection":
                # A false image is caught when it, or its whole stop, is flagged.
                truth_set = {tuple(x) for x in r["bad_images"]}
                caught = {x for x in truth_set if list(x) in out["images"]
                          or x[0] in out["stops"]}
                tp, fn = tp + len(caught), fn + len(truth_set - caught)
                fp += len({tuple(x) for x in out["images"]} - truth_set) + len(
                    set(out["stops"]) - {s for s, _ in truth_set})
            else:
                truth_set, flagged = set(r["bad_stops"]), set(out["stops"])
                tp, fp, fn = tp + len(truth_set & flagged), fp + len(flagged - truth_set), \
                    fn + len(truth_set - flagged)
        precision = tp / max(tp + fp, 1)
        recall = tp / max(tp + fn, 1)
        print(f"  flags (joint): precision {precision:.3f} recall {recall:.3f} (tp {tp} fp {fp}"
              f" fn {fn})")


def print_degenerate(rows):
    for case in sorted({r["case"] for r in rows}):
        sel = [r for r in rows if r["case"] == case and "results" in r]
        print(f"\n{case}, {len(sel)} seeds: per method, refused / warned / silent within 3"
              " sigma / silent beyond 3 sigma (along the error; rotation or translation) /"
              " silent without a sigma")
        for m in METHODS:
            counts = dict.fromkeys(("refused", "warned", "within", "beyond", "no sigma"), 0)
            for r in sel:
                res = r["results"].get(m, {})
                if "error" in res:
                    counts["refused"] += 1
                elif res.get("warned"):
                    counts["warned"] += 1
                elif "sigmas_along" not in res:
                    counts["no sigma"] += 1
                elif max(max(p) for p in res["sigmas_along"]) > 3:
                    counts["beyond"] += 1
                else:
                    counts["within"] += 1
            print(f"  {m:14s} " + " / ".join(f"{v:3d}" for v in counts.values()))


def print_arm(rows):
    q95 = chi2_quantile(0.95, 6)
    for stops in sorted({r["stops"] for r in rows}):
        sel = [r for r in rows if r["stops"] == stops and "results" in r]
        print(f"\nsimulated UR5e with DH errors, {stops} stops, {len(sel)} seeds: median X deg,"
              " X mm, Z deg, Z mm; share of X and Z inside their 95% ellipsoid; share warned"
              " 'systematic'; median held-out RMS px")
        for m in sel[0]["results"] if sel else []:
            ok = [r["results"][m] for r in sel if "error" not in r["results"].get(m, {})]
            v = [_median(sel, m, p, i) for p in ("X", "Z") for i in (0, 1)]
            # a result without a covariance (shah) claims no sigma: not inside
            inside = np.mean(["nees" in res and max(res["nees"]) <= q95 for res in ok]) \
                if ok else float("nan")
            warned = np.mean([res["systematic_warning"] for res in ok]) if ok else float("nan")
            held = [res["held_out_px"] for res in ok if "held_out_px" in res]
            print(f"  {m:18s} " + " ".join(f"{x:8.4f}" for x in v)
                  + f"   inside {inside:.2f}  warned {warned:.2f}"
                  + (f"  held-out {np.median(held):.3f} px" if held else ""))
        ratio = [r["results"]["default"]["held_out_px"] / r["results"]["pose-only default"]
                 ["held_out_px"] for r in sel
                 if "held_out_px" in r["results"].get("default", {})
                 and "held_out_px" in r["results"].get("pose-only default", {})]
        if ratio:
            print(f"  default / pose-only default, held-out RMS: median {np.median(ratio):.2f},"
                  f" range {min(ratio):.2f}-{max(ratio):.2f}")
        pose_only = [r["results"]["pose-only default"] for r in sel
                     if "error" not in r["results"].get("pose-only default", {"error": 1})]
        covered = [("nees" in res and max(res["nees"]) <= q95) or res["systematic_warning"]
                   for res in pose_only]
        if covered:
            print(f"  pose-only default: truth inside or warned 'systematic' in"
                  f" {np.mean(covered):.2f} of trials")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", choices=("accuracy", "coverage", "outliers", "degenerate", "arm"))
    ap.add_argument("--stops", type=int, nargs="+", default=[20, 40])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--cameras", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--pixels", type=float, nargs="+", default=[0.3, 1.0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", help="write the raw rows here (JSON lines)")
    args = ap.parse_args()
    if args.what == "accuracy":
        jobs = [("accuracy", {"seed": s, "cameras": c, "pixel": px, "robot": list(rn),
                              "methods": METHODS})
                for c in args.cameras for px in args.pixels for rn in ROBOT_NOISE
                for s in range(args.seeds)]
        print_accuracy(run(jobs, args.workers, args.out))
    elif args.what == "coverage":
        coverage(args.trials, args.workers, args.out, [(0.0, 0.0), (0.1, 1.0)], args.cameras)
    elif args.what == "outliers":
        jobs = [("outliers", {"seed": s, "cameras": c, "fault": f, "fraction": fr,
                              "robot": [0.05, 0.5]})
                for c in args.cameras for f in ("swap", "offset", "false-detection")
                for fr in ((0.1, 0.2) if f != "false-detection" else (0.05,))
                for s in range(args.seeds)]
        print_outliers(run(jobs, args.workers, args.out))
    elif args.what == "arm":
        jobs = [("arm", {"seed": 100 + s, "stops": n}) for n in args.stops
                for s in range(args.seeds)]
        print_arm(run(jobs, args.workers, args.out))
    else:
        jobs = [("degenerate", {"seed": s, "case": case})
                for case in ("spread", "one-axis", "few-stops") for s in range(args.seeds)]
        print_degenerate(run(jobs, args.workers, args.out))


if __name__ == "__main__":
    main()

"""Time and peak memory of ``calibrate()`` per method as the stops grow; prints a table.

Corner-level simulated problems (OpenCV intrinsics and PnP done beforehand, so detection
is excluded), written once in the native layout: 1 camera at each of ``--sizes`` stops,
and ``--multi`` (stops x cameras).  Each (problem, method) runs in a fresh Python process
that loads the folder (``load s``) and calibrates it, as ``rwhe calibrate`` does, so that
its peak resident memory (``ru_maxrss``, imports included: about 110 MB of it is numpy,
gtsam and OpenCV) is its own.  ``growth`` is the CPU time of calibrate() at the largest
size over the smallest, divided by the ratio of the sizes: 1.0 is linear, the issue's
bound is 1.2 (CPU time, as the machine may be shared; the wall time is in the table).

    OPENBLAS_NUM_THREADS=1 python benchmarks/scale.py [--sizes 100,300,1000,3000]
        [--multi 1000x4] [--methods rp1,joint,...] [--repeat 3]
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CHILD = """
import json, resource, sys, time, warnings
warnings.simplefilter("ignore")
sys.path.insert(0, {root!r})
from rwhe_graph import load_dataset
from rwhe_graph.pipeline import calibrate
t0 = time.perf_counter()
problem = load_dataset({path!r})
load = time.perf_counter() - t0
t0, c0 = time.perf_counter(), time.process_time()
result = calibrate(problem, {method!r})
wall, cpu = time.perf_counter() - t0, time.process_time() - c0
print(json.dumps({{"load": load, "wall": wall, "cpu": cpu, "solve": result.timing.solve,
                  "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}}))
"""


def build(stops: int, cameras: int, path: Path) -> float:
    """Simulate and detect one problem into the folder ``path``; returns the seconds."""
    from rwhe_graph.io.readers import native
    from rwhe_graph.sim.simulate import corner_problem

    t0 = time.perf_counter()
    problem = corner_problem(cameras, seed=1, n_stops=stops, robot_rotation_noise_deg=0.03,
                             robot_translation_noise_mm=0.2)
    native.write(problem, path)
    return time.perf_counter() - t0


def run(path: Path, method: str, timeout: float) -> dict:
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    try:
        out = subprocess.run([sys.executable, "-c", CHILD.format(root=str(ROOT), path=str(path),
                                                                 method=method)],
                             check=False, capture_output=True, text=True, env=env,
                             timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"error": f"> {timeout:g} s"}
    if out.returncode:
        return {"error": (out.stderr.strip().splitlines() or ["failed"])[-1][:60]}
    return json.loads(out.stdout.strip().splitlines()[-1])


def main():
    from rwhe_graph.methods import method_names

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="100,300,1000,3000", help="stops, 1 camera")
    ap.add_argument("--multi", default="1000x4", help="STOPSxCAMERAS, or '' for none")
    ap.add_argument("--methods", default=",".join(method_names()))
    ap.add_argument("--timeout", type=float, default=900.0, help="per run, seconds")
    ap.add_argument("--json", help="also write the figures here")
    ap.add_argument("--repeat", type=int, default=3,
                    help="runs of each problem up to 300 stops, the least CPU kept: the growth"
                         " divides by the smallest problem's 50-100 ms, which machine load"
                         " moves by +-40%%")
    args = ap.parse_args()
    problems = [(int(s), 1) for s in args.sizes.split(",") if s]
    if args.multi:
        stops, cameras = args.multi.lower().split("x")
        problems.append((int(stops), int(cameras)))
    methods = [m for m in args.methods.split(",") if m]
    figures: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        for stops, cameras in problems:
            name = f"{stops}x{cameras}"
            path = Path(tmp) / name
            print(f"# {name}: problem built in {build(stops, cameras, path):.1f} s", flush=True)
            for method in methods:
                runs = [run(path, method, args.timeout)
                        for _ in range(args.repeat if stops <= 300 else 1)]
                r = min(runs, key=lambda x: x.get("cpu", float("inf")))
                figures.setdefault(method, {})[name] = r
                print(f"#   {method:26s} {json.dumps(r)}", flush=True)
    names = [f"{s}x{c}" for s, c in problems]
    single = [n for n in names if n.endswith("x1")]
    print()
    print("load s / calibrate() wall s / its CPU s / solve s / peak MB (detection excluded)")
    print(f"| method | {' | '.join(names)} | growth {single[0]}->{single[-1]} |")
    print("|---" * (len(names) + 2) + "|")
    for method in methods:
        cells = []
        for n in names:
            r = figures[method][n]
            cells.append(r["error"] if "error" in r else
                         f"{r['load']:.2f} / {r['wall']:.2f} / {r['cpu']:.2f} /"
                         f" {r['solve']:.2f} / {r['rss_mb']:.0f}")
        first, last = figures[method][single[0]], figures[method][single[-1]]
        growth = "-"
        if "cpu" in first and "cpu" in last and len(single) > 1:
            ratio = int(single[-1][:-2]) / int(single[0][:-2])
            growth = f"{last['cpu'] / first['cpu'] / ratio:.2f}"
        print(f"| {method} | {' | '.join(cells)} | {growth} |")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=1))


if __name__ == "__main__":
    main()

"""What --rerun adds to `rwhe calibrate --method rp1` on the sample dataset; prints a table.

Whole commands, as a user runs them (best of N wall-clock runs each), plus the
in-process split (calibrate vs logging, after imports).

    python benchmarks/rerun_overhead.py [--repeat 5]
"""

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "datasets" / "sample"


def best_of(cmd, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        times.append(time.perf_counter() - t0)
    return min(times)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        base = [sys.executable, "-m", "rwhe_graph.app.cli", "calibrate", str(SAMPLE), "--method",
                "rp1", "-q"]
        plain = best_of(base, args.repeat)
        logged = best_of(base + ["--rerun", str(Path(tmp) / "s.rrd")], args.repeat)
        sys.path.insert(0, str(ROOT))
        from rwhe_graph.app.viz import log_calibration
        from rwhe_graph.io.readers import load_dataset
        from rwhe_graph.pipeline import calibrate

        problem = load_dataset(SAMPLE)
        log_calibration(calibrate(problem, "rp1", record_history=True), Path(tmp) / "w.rrd")
        cal, log = [], []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            result = calibrate(problem, "rp1", record_history=True)
            t1 = time.perf_counter()
            log_calibration(result, Path(tmp) / "x.rrd")
            cal.append(t1 - t0)
            log.append(time.perf_counter() - t1)
        size = (Path(tmp) / "x.rrd").stat().st_size / 1e6
    print(f"{'measure':44s} {'seconds':>8s}")
    print(f"{'rwhe calibrate --method rp1 (whole command)':44s} {plain:8.3f}")
    print(f"{'  ... with --rerun out.rrd':44s} {logged:8.3f}"
          f"   (+{100 * (logged / plain - 1):.0f}%)")
    print(f"{'in process: calibrate (detection + rp1)':44s} {min(cal):8.3f}")
    print(f"{'in process: log_calibration':44s} {min(log):8.3f}"
          f"   (+{100 * min(log) / min(cal):.0f}%)")
    print(f"recording size {size:.1f} MB")


if __name__ == "__main__":
    main()

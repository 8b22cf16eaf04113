"""Detection speed: serial against a process pool, on an 88-image set (the paper's
Dataset 1 size: 8x6 chessboard, 640x480, one camera), and the cost of an image that
holds no board.  Prints a table and the machine's load (the pool can only win on idle
cores).

    python benchmarks/detection.py [--jobs 1 2] [--repeat 3] [--folder DIR]
"""

import argparse
import os
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rwhe_graph.io.readers import load_dataset
from rwhe_graph.sim.simulate import RenderConfig, write_rendered
from rwhe_graph.vision.find import default_jobs, find_in_images


def dataset(folder: Path):
    if not (folder / "robot_cali.txt").exists():
        print(f"rendering 88 stops into {folder} (once) ...", flush=True)
        write_rendered(RenderConfig(n_stops=88, image_size=(640, 480), seed=1), folder)
    return load_dataset(folder)


def old_detect(board, gray):
    """The detector before issue 10: no FAST_CHECK, SB with EXHAUSTIVE as the fallback."""
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, _ = cv2.findChessboardCorners(gray, board.pattern_size, flags=flags)
    if not found:
        found, _ = cv2.findChessboardCornersSB(gray, board.pattern_size,
                                               flags=cv2.CALIB_CB_EXHAUSTIVE)
    return found


def no_board_images(n=10, seed=0):
    """Smooth clutter with edges: what a camera sees when the board is out of view."""
    rng = np.random.default_rng(seed)
    images = []
    for _ in range(n):
        img = cv2.resize(rng.uniform(30, 220, size=(12, 16)), (640, 480),
                         interpolation=cv2.INTER_CUBIC)
        for _ in range(8):
            x, y = rng.integers(0, 600), rng.integers(0, 440)
            cv2.rectangle(img, (int(x), int(y)), (int(x + rng.integers(20, 120)),
                                                  int(y + rng.integers(20, 120))),
                          float(rng.uniform(0, 255)), -1)
        images.append(np.clip(img + rng.normal(scale=2, size=img.shape), 0, 255)
                      .astype(np.uint8))
    return images


def _cpu() -> float:
    import resource

    own, children = (resource.getrusage(who) for who in (resource.RUSAGE_SELF,
                                                         resource.RUSAGE_CHILDREN))
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, nargs="+", default=[2])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--folder", default="/tmp/rwhe-bench-detection")
    args = parser.parse_args()
    problem = dataset(Path(args.folder))
    paths = [s.observations["camera0"].image for s in problem.stops]
    board = problem.board
    print(f"{len(paths)} images, {board.describe()}, cores {os.cpu_count()},"
          f" default jobs {default_jobs()}, load average {os.getloadavg()[0]:.2f}")
    # Serially OpenCV may use its own threads (its default) or one (as each worker does).
    runs = [(f"serial, OpenCV {cv2.getNumThreads()} threads", 1, cv2.getNumThreads()),
            ("serial, OpenCV 1 thread", 1, 1)] + \
        [(f"{jobs} processes", jobs, cv2.getNumThreads()) for jobs in args.jobs if jobs > 1]
    threads = cv2.getNumThreads()
    times, cpu = {}, {}
    for _ in range(args.repeat):
        for label, jobs, n in runs:
            cv2.setNumThreads(n)
            c0 = _cpu()
            t0 = time.perf_counter()
            found = find_in_images(board, paths, jobs=jobs)
            times.setdefault(label, []).append(time.perf_counter() - t0)
            cpu.setdefault(label, []).append(_cpu() - c0)
            cv2.setNumThreads(threads)
            assert sum(f.detection is not None for f in found) >= 0.9 * len(paths)
    # CPU seconds (this process and its workers): what the images cost, whatever the
    # machine's load; wall seconds show what other processes left of the cores.
    print(f"{'':28s} {'best s':>7s} {'median s':>9s} {'CPU s':>7s}  speed-up vs serial"
          " (default threads, 1 thread)")
    best = {label: min(v) for label, v in times.items()}
    base = [best[runs[0][0]], best[runs[1][0]]]
    for label, _, _ in runs:
        print(f"{label:28s} {best[label]:7.2f} {np.median(times[label]):9.2f}"
              f" {np.median(cpu[label]):7.2f}  {base[0] / best[label]:.2f}x,"
              f" {base[1] / best[label]:.2f}x")
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    empty = no_board_images()
    for label, fn in (("before (SB EXHAUSTIVE fallback)", lambda g: old_detect(board, g)),
                      ("now (FAST_CHECK, plain SB)", board.detect)):
        t0 = time.process_time()
        hits = sum(fn(g) not in (None, False) for g in empty)
        print(f"no-board image, {label}: {1e3 * (time.process_time() - t0) / len(empty):.0f}"
              f" ms CPU each, {hits} false boards in {len(empty)}")


if __name__ == "__main__":
    main()

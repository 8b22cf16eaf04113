"""``rwhe experiment shah`` serially, on a local process pool and on a Dask LocalCluster.

Prints a table of wall seconds (the cluster's start-up apart from the trials) and
checks that every parallel run gives the serial rows (timings aside).  Needs
``pip install -e '.[dask]'``.

    OPENBLAS_NUM_THREADS=1 python benchmarks/dask_jobs.py [--n-eta 19] [--trials 10]
"""

from __future__ import annotations

import argparse
import logging
import os
import time

from rwhe_graph.app import experiment
from rwhe_graph.app.jobs import Runner


def _rows(rows):
    return [{k: v for k, v in r.items() if k != "time_s"} for r in rows]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--datasets", nargs="+", default=["I", "II"])
    parser.add_argument("--n-eta", type=int, default=19)
    parser.add_argument("--trials", type=int, default=10)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = parser.parse_args()
    size = {"datasets": args.datasets, "n_eta": args.n_eta, "trials": args.trials}
    n_jobs = len(experiment.trial_jobs(**size))
    table = []

    t0 = time.perf_counter()
    serial = experiment.run(**size, workers=1)
    table.append(("serial (this process)", 0.0, time.perf_counter() - t0))

    from concurrent.futures import ProcessPoolExecutor
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        up = time.perf_counter() - t0
        t1 = time.perf_counter()
        rows = experiment.run(**size, jobs_runner=Runner("processes", args.workers, pool=pool))
        table.append((f"process pool, {args.workers} processes", up, time.perf_counter() - t1))
    assert _rows(rows) == _rows(serial)

    from distributed import Client, LocalCluster
    t0 = time.perf_counter()
    cluster = LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True,
                           host="127.0.0.1", dashboard_address=None, silence_logs=logging.ERROR)
    client = Client(cluster, set_as_default=False)
    up = time.perf_counter() - t0
    try:
        for label in ("first run", "second run"):  # the first imports gtsam in each worker
            t1 = time.perf_counter()
            rows = experiment.run(**size, jobs_runner=Runner("dask", args.workers, client=client))
            table.append((f"LocalCluster, {args.workers} workers, {label}", up,
                          time.perf_counter() - t1))
            up = 0.0
            assert _rows(rows) == _rows(serial)
    finally:
        client.close()
        cluster.close()

    print(f"rwhe experiment shah: {n_jobs} trials x {len(experiment.METHODS)} methods,"
          f" {os.cpu_count()} cores, OPENBLAS_NUM_THREADS="
          f"{os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}")
    print(f"| {'backend':40s} | start-up s | trials s | speed-up |")
    print(f"|{'-' * 42}|-----------:|---------:|---------:|")
    base = table[0][2]
    for label, up, wall in table:
        print(f"| {label:40s} | {up:10.2f} | {wall:8.2f} | {base / wall:7.2f}x |")
    print("every parallel run gave the serial rows (timings aside)")


if __name__ == "__main__":
    main()

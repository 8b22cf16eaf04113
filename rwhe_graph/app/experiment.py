"""``rwhe experiment shah``: the paper's simulated experiments (Sect. 4, Figs. 4-7).

Simulated Dataset I (translations in (0, 1)) and II (in (0, 1000)); 25 stops;
eta over 19 evenly spaced values in (0, 0.25]; 10 trials each; every
comparison method and the c1/c2 methods.  Trials are independent jobs, run on Dask
(a local cluster, or one at ``scheduler``) or a process pool (:mod:`rwhe_graph.app.jobs`);
rows come in trial order whatever the order the trials finish in.
"""

from __future__ import annotations

import os

import numpy as np

from ..errors import CalibrationError
from ..methods import METHODS as REGISTRY
from ..pipeline import calibrate
from ..sim.simulate import shah_protocol
from .jobs import Failed, runner

DATASETS = {"I": 1.0, "II": 1000.0}
#: The paper's Sect. 4 line-up: the comparison methods, then its own pose methods.
METHODS = tuple(sorted((name for name, m in REGISTRY.items()
                        if m.origin in ("comparison", "paper") and not m.needs_corners),
                       key=lambda name: REGISTRY[name].origin != "comparison"))
FIELDS = ("dataset", "eta", "trial", "method", "e_RX", "e_RZ", "e_tX", "e_tZ", "angle_X_deg",
          "angle_Z_deg", "time_s", "error")


def etas(count: int = 19, largest: float = 0.25) -> np.ndarray:
    return largest * np.arange(1, count + 1) / count


def run_trial(args) -> list[dict]:
    dataset, eta, trial, n_stops, methods = args
    # One seed per (dataset, eta, trial) so that every method sees the same data.
    seed = (list(DATASETS).index(dataset) * 1_000_003 + round(eta * 1e6)) * 101 + trial
    problem = shah_protocol(n_stops, eta=eta, translation_scale=DATASETS[dataset], seed=seed)
    rows = []
    for method in methods:
        row = {"dataset": dataset, "eta": eta, "trial": trial, "method": method}
        try:
            result = calibrate(problem, method)
        except CalibrationError as exc:
            row["error"] = str(exc)
            rows.append(row)
            continue
        gt = result.metrics.ground_truth
        row.update(e_RX=gt.X.e_R_frobenius, e_RZ=gt.Z[0].e_R_frobenius, e_tX=gt.X.e_t,
                   e_tZ=gt.Z[0].e_t, angle_X_deg=gt.X.angle_deg, angle_Z_deg=gt.Z[0].angle_deg,
                   time_s=result.timing.solve)
        rows.append(row)
    return rows


def trial_jobs(datasets=("I", "II"), n_eta: int = 19, trials: int = 10, n_stops: int = 25,
               methods=METHODS) -> list[tuple]:
    """The experiment's independent jobs (arguments of :func:`run_trial`), in row order."""
    return [(d, float(e), t, n_stops, tuple(methods)) for d in datasets for e in etas(n_eta)
            for t in range(trials)]


def failed_rows(job, error: str) -> list[dict]:
    """The rows of a trial whose job raised: one per method, with the error."""
    dataset, eta, trial, _n_stops, methods = job
    return [{"dataset": dataset, "eta": eta, "trial": trial, "method": m,
             "error": f"trial failed: {error}"} for m in methods]


def run(datasets=("I", "II"), n_eta: int = 19, trials: int = 10, n_stops: int = 25,
        methods=METHODS, workers: int | None = None, progress=None, scheduler: str | None = None,
        backend: str | None = None, jobs_runner=None, on_failure=None) -> list[dict]:
    """Every trial's rows, in trial order (the same rows serially and in parallel).

    ``workers`` / ``scheduler`` / ``backend`` choose where the trials run (see
    :func:`rwhe_graph.app.jobs.runner`), or ``jobs_runner`` is an open :class:`~.jobs.Runner`.
    A trial that raises gives rows with ``error`` "trial failed: ..." for each method
    and calls ``on_failure(job, error)``; the other trials are kept.
    """
    jobs = trial_jobs(datasets, n_eta, trials, n_stops, methods)
    if jobs_runner is None:
        with runner(workers, scheduler, backend) as jobs_runner:
            outcomes = jobs_runner.map(run_trial, jobs, progress)
    else:
        outcomes = jobs_runner.map(run_trial, jobs, progress)
    rows: list[dict] = []
    for job, outcome in zip(jobs, outcomes):
        if isinstance(outcome, Failed):
            rows += failed_rows(job, outcome.error)
            if on_failure:
                on_failure(job, outcome.error)
        else:
            rows += outcome
    return rows


def summary(rows: list[dict]) -> dict:
    """Mean of each error over trials: {(dataset, method): {metric: [per eta]}}."""
    out: dict = {}
    for (d, m) in sorted({(r["dataset"], r["method"]) for r in rows}):
        sel = [r for r in rows if r["dataset"] == d and r["method"] == m and "error" not in r]
        eta_values = sorted({r["eta"] for r in sel})
        out[(d, m)] = {"eta": eta_values}
        for key in ("e_RX", "e_RZ", "e_tX", "e_tZ"):
            out[(d, m)][key] = [float(np.mean([r[key] for r in sel if r["eta"] == e]))
                                for e in eta_values]
    return out


#: The errors each dataset's figures show.
PLOT_KEYS = ("e_RX", "e_RZ", "e_tX", "e_tZ")


def plot_name(dataset: str, key: str) -> str:
    """The file name of one figure."""
    return f"dataset_{dataset}_{key}.png"


def plot(rows: list[dict], folder, path_for=None) -> list[str]:
    """The paper's four figures per dataset (rotation / translation error vs eta, X and Z).

    Needs matplotlib (``pip install 'rwhe-graph[plots]'``); returns the files written.
    ``path_for(name)``, when given, says where each figure goes instead of
    ``folder/name`` (the CLI's planned temporaries); figures are PNG either way.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    stats = summary(rows)
    written = []
    for dataset in sorted({d for d, _ in stats}):
        for key, label in (("e_RX", "rotation error X (Frobenius)"),
                           ("e_RZ", "rotation error Z (Frobenius)"),
                           ("e_tX", "translation error X"), ("e_tZ", "translation error Z")):
            fig, ax = plt.subplots(figsize=(7, 4.5))
            colours = plt.get_cmap("tab20").colors
            for k, ((_d, method), s) in enumerate(x for x in stats.items() if x[0][0] == dataset):
                style = "-" if method in ("c1", "c2", "c1-separable", "c2-separable") else "--"
                ax.plot(s["eta"], s[key], style, marker=".", label=method,
                        color=colours[(2 * k) % 20 + (k >= 10)])
            ax.set_xlabel("eta (quaternion noise on B)")
            ax.set_ylabel(label)
            ax.set_yscale("log")
            ax.set_title(f"Simulated Dataset {dataset}: {label}")
            ax.legend(fontsize=7, ncol=2)
            fig.tight_layout()
            name = plot_name(dataset, key)
            path = path_for(name) if path_for else os.path.join(str(folder), name)
            fig.savefig(path, dpi=110, format="png")
            plt.close(fig)
            written.append(path)
    return written

"""``rwhe experiment``: the paper's simulated experiments."""

from __future__ import annotations

import sys

from ...errors import CalibrationError
from . import common
from .progress import ProgressBar

NAME = "experiment"
#: The line ``rwhe --help`` lists it with.
HELP = "the paper's simulated experiments"
#: Takes rerun's own recording flags when it is the command being run.
RECORDING = True


def add_parser(sub, recording_flags: bool) -> None:
    """Add ``experiment`` to the ``rwhe`` parser's subcommands."""
    from ...model.problem import MIN_STOPS

    whole = "a whole number"
    exp = sub.add_parser(NAME, help=HELP,
                         description="shah: Simulated Datasets I and II (paper Sect. 4): 25"
                         " stops, 19 eta values in (0, 0.25], 10 trials; a summary, and with"
                         " --output-dir the per-trial CSV and (--plots) the four figures per"
                         " dataset.")
    exp.add_argument("kind", choices=("shah",), help="which experiment (shah: Sect. 4)")
    exp.add_argument("--output-dir", metavar="DIR",
                     help="write shah_trials.csv (and --plots' PNGs) here; made if missing")
    exp.add_argument("--datasets", nargs="+", choices=("I", "II"), default=["I", "II"],
                     help="Simulated Dataset I (translations in (0, 1)), II (in (0, 1000))")
    exp.add_argument("--n-eta", type=common.bounded(int, 1, 1000, whole), default=19,
                     help="noise levels in (0, 0.25]")
    exp.add_argument("--trials", type=common.bounded(int, 1, 10_000, whole), default=10,
                     help="trials per noise level")
    exp.add_argument("--stops", type=common.bounded(int, MIN_STOPS, 10_000, whole),
                     default=25, help="robot stops per trial")
    exp.add_argument("--workers", type=common.bounded(int, 1, 256, whole), default=None,
                     help="worker processes of the local cluster (default: all cores; 1 runs"
                     " the trials in this process)")
    common.add_scheduler(exp, "trials")
    exp.add_argument("--plots", action="store_true", help="draw PNG figures (needs matplotlib)")
    exp.add_argument("-q", "--quiet", action="store_true", help="no progress lines")
    common.add_recording(exp, recording_flags, "the error curves")
    exp.set_defaults(func=run)


def run(args) -> int:
    """Run the trials, write the CSV, figures and recording; 1 if any trial failed."""
    from ...io.outputs import OutputPlan
    from ..experiment import PLOT_KEYS, plot_name
    from ..jobs import runner

    if args.plots and args.output_dir is None:
        raise CalibrationError("--plots writes PNG figures: give --output-dir DIR")
    if args.plots:
        try:
            import matplotlib  # noqa: F401 (before minutes of trials, not after)
        except ImportError:
            raise CalibrationError("--plots needs matplotlib: pip install 'rwhe-graph[plots]'"
                                   ) from None
    sink = common.recording_sink(args)  # before minutes of trials, not after
    with runner(args.workers, args.scheduler) as jobs, OutputPlan() as plan:
        out = plan.folder("--output-dir", args.output_dir, create=True) \
            if args.output_dir else None
        trials = plan.file("--output-dir", out / "shah_trials.csv") if out else None
        figures = {plot_name(d, k): None for d in args.datasets
                   for k in PLOT_KEYS} if args.plots else {}
        for name in figures:
            figures[name] = plan.file("--plots", out / name)
        sink = common.planned_sink(plan, sink)
        failed = _run_trials(args, sink, trials, figures, jobs)
        plan.publish()
    if trials is not None:
        common.say(args, sink, f"wrote {trials.path}")
    if figures:
        common.say(args, sink, "wrote " + ", ".join(figures))
    common.wrote(args, sink)
    if failed:
        print(f"rwhe: {failed} trial(s) failed; their rows hold the error", file=sys.stderr)
    return 1 if failed else 0


def _run_trials(args, sink, trials, figures, jobs) -> int:
    """Run the trials on ``jobs`` (a Runner) and write the outputs; returns the failed trials."""
    from ...io.writers import csv_text
    from .. import experiment

    failed = []

    def on_failure(job, error):
        dataset, eta, trial = job[:3]
        failed.append(job)
        print(f"rwhe: trial failed: dataset {dataset}, eta {eta:g}, trial {trial}: {error}",
              file=sys.stderr)

    rows = experiment.run(datasets=args.datasets, n_eta=args.n_eta, trials=args.trials,
                          n_stops=args.stops, jobs_runner=jobs, on_failure=on_failure,
                          progress=None if args.quiet else ProgressBar("trials"))
    if trials is not None:
        trials.write_text(csv_text(rows, list(experiment.FIELDS)))
    print(_summary(args, experiment.summary(rows)),
          file=sys.stderr if sink and sink.kind == "stdout" else sys.stdout)
    if figures:
        experiment.plot(rows, None, path_for=lambda name: figures[name].temporary)
    if sink:
        from ..viz import log_experiment
        log_experiment(rows, sink)
    return len(failed)


def _summary(args, stats: dict) -> str:
    """The printed table: each method's errors, mean over trials and eta, per dataset."""
    import numpy as np

    lines = []
    for d in args.datasets:
        lines.append(f"Simulated Dataset {d}: mean over trials and eta")
        lines.append(f"  {'method':26s} {'e_RX':>10s} {'e_RZ':>10s} {'e_tX':>10s} {'e_tZ':>10s}")
        for (dd, m), st in stats.items():
            if dd == d:
                lines.append(f"  {m:26s} " + " ".join(f"{np.mean(st[k]):10.4g}"
                                                      for k in ("e_RX", "e_RZ", "e_tX", "e_tZ")))
    return "\n".join(lines)

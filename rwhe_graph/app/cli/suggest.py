"""``rwhe suggest``: rank candidate robot poses by what they would add."""

from __future__ import annotations

from pathlib import Path

from ...errors import CalibrationError
from . import common

NAME = "suggest"
#: The line ``rwhe --help`` lists it with.
HELP = "rank candidate robot stops by what they would add"
#: Takes rerun's own recording flags when it is the command being run.
RECORDING = True


def add_parser(sub, recording_flags: bool) -> None:
    """Add ``suggest`` to the ``rwhe`` parser's subcommands."""

    sug = sub.add_parser(NAME, help=HELP,
                         description="Calibrate the stops so far (the joint method), then rank"
                         " candidate robot poses by the expected information gain on X and"
                         " every Z: each candidate's board views are predicted through the"
                         " estimate (a camera that would not see the whole board adds"
                         " nothing) and the picks are made greedily by log det of the"
                         " posterior covariance. Prints the picks with the 1-sigma expected"
                         " after each.")
    sug.add_argument("dataset", help="dataset folder: the stops so far")
    sug.add_argument("--candidates", metavar="POSES",
                     help="JSON file {\"hand_T_base\": [4x4, ...]} or {\"base_T_hand\": [...]}"
                     " (dataset units); default: sampled around the stops so far")
    sug.add_argument("--count", type=int, default=5, metavar="K", help="picks (default 5)")
    sug.add_argument("-o", "--output", metavar="FILE",
                     help="write {\"order\": [candidate indices, best first],"
                     " \"expected_sigma\": [...], ...} here (atomically)")
    sug.add_argument("--criterion", default="d-optimal", choices=("d-optimal", "groups"),
                     help="d-optimal: log det of the joint covariance of X and the Z_d"
                     " (default); groups: the sum of log dets of every rotation and"
                     " translation block")
    sug.add_argument("--samples", type=int, default=None, metavar="N",
                     help="candidates to sample without --candidates (default max(60, 6 K))")
    sug.add_argument("--seed", type=int, default=0, help="seed of the sampled candidates")
    sug.add_argument("--robot-noise", type=float, nargs=2, default=None,
                     metavar=("DEG", "UNITS"), help="the robot's noise per axis (default:"
                     " estimated, as the joint method does)")
    sug.add_argument("--pixel-noise", type=float, default=None, metavar="PX",
                     help="the corners' noise (default: estimated)")
    common.add_reader_flags(sug)
    common.add_allow_outside(sug)
    common.add_detection(sug)
    sug.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    common.add_recording(sug, recording_flags, "the candidates")
    sug.set_defaults(func=run)


def run(args) -> int:
    """Rank the candidates, write the order and the recording, print the picks."""
    import numpy as np

    from ...io.writers import json_text
    from ...online.suggest import rank, read_candidates, sample_candidates, state_of
    from ...vision.detect import detect

    sink = common.recording_sink(args)
    if args.count < 1:
        raise CalibrationError(f"--count: give a positive number of picks, not {args.count}")
    with common.output_plan(args) as plan:
        if args.candidates:  # an input: no output may overwrite it
            plan.add_inputs([args.candidates])
        order_file = plan.file("--output", args.output) if args.output else None
        sink = common.planned_sink(plan, sink)
        candidates = None
        if args.candidates:  # read before the dataset's detection: a bad file fails fast
            from ...io.readers.validate import load_json

            path = Path(args.candidates)
            candidates = read_candidates(load_json(path), str(path))
        problem = common.load_planned(args, plan)
        problem, _ = detect(problem, distortion=args.distortion, jobs=args.jobs)
        state = state_of(problem, robot_noise=args.robot_noise, pixel_noise=args.pixel_noise)
        sampled = candidates is None
        if sampled:
            n = args.samples or max(60, 6 * args.count)
            candidates = sample_candidates(state, problem, n, np.random.default_rng(args.seed))
        ranking = rank(state, candidates, args.count, args.criterion)
        doc = ranking.to_dict(problem.camera_names)
        doc["criterion"] = args.criterion
        if sampled:
            doc["candidates"] = {"hand_T_base": [c.tolist() for c in candidates],
                                 "sampled": f"around the stops so far, seed {args.seed}"}
        if order_file is not None:
            order_file.write_text(json_text(doc))
        if sink:
            from ..viz import log_suggestion
            log_suggestion(state, candidates, ranking, sink)
        plan.publish()
    common.say(args, sink, _picks(args, problem, candidates, sampled, ranking))
    if args.output:
        common.say(args, sink, f"wrote {args.output}")
    common.wrote(args, sink)
    return 0


def _picks(args, problem, candidates, sampled: bool, ranking) -> str:
    """The printed ranking: the candidates, the largest 1-sigma now and after each pick."""
    import numpy as np

    lines = [f"{len(candidates)} candidate stops ({'sampled' if sampled else args.candidates}),"
             f" {sum(bool(v) for v in ranking.visible)} from which a camera sees the board"]
    names = ["X"] + [f"Z{d}" for d in range(len(problem.cameras))]

    def largest(sigma):
        return ", ".join(f"{n} {np.degrees(max(sigma[n][:3])):.4f} deg"
                         f" {max(sigma[n][3:]):.4g} {problem.units}" for n in names)

    lines.append(f"now: largest 1-sigma {largest(ranking.current_sigma)}")
    for r, (k, gain, sigma) in enumerate(zip(ranking.order, ranking.gain,
                                             ranking.expected_sigma)):
        lines.append(f"pick {r + 1}: candidate {k} (gain {gain:.2f} nats) -> {largest(sigma)}")
    if len(ranking.order) < args.count:
        lines.append(f"only {len(ranking.order)} candidates add anything")
    return "\n".join(lines)

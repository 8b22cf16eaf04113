"""Stop-consistency checks (rwhe_graph/diagnostics/consistency.py) against wrong stops:
for the sample, the shared real sets and simulated ones, which stops each mistake makes
wrong, which the check names, and the cause it gives; clean sets must name none.

    python benchmarks/consistency.py [--shared ../shared/datasets]

Mistakes: the robot poses reversed, shifted by two, permuted; one stop's translation
12 board squares off; 20% / 30% of the stops' poses inverted, transposed, or shuffled
among themselves.  A set refused as a whole
(every stop named) counts as right for the whole-set mistakes.
"""

import argparse
import time
from pathlib import Path

import numpy as np

from rwhe_graph import load_dataset
from rwhe_graph.diagnostics.consistency import MENDINGS, diagnose
from rwhe_graph.model.geometry import invert
from rwhe_graph.model.problem import Stop
from rwhe_graph.sim.faults import configuration_error
from rwhe_graph.sim.simulate import corner_problem, shah_protocol
from rwhe_graph.vision.detect import detect

ROOT = Path(__file__).resolve().parents[1]


def _with_robot(problem, hand_T_base):
    return problem.replace(stops=[Stop(h, dict(s.observations), s.joints)
                                  for s, h in zip(problem.stops, hand_T_base)])


def mistakes(problem, rng):
    """(name, wrong problem, the stops made wrong) of every mistake."""
    poses = [s.hand_T_base for s in problem.stops]
    n, everyone = len(poses), list(range(len(poses)))
    yield "reversed", _with_robot(problem, poses[::-1]), everyone
    yield "off by two", _with_robot(problem, poses[2:] + poses[:2]), everyone
    order = rng.permutation(n)
    yield "permuted", _with_robot(problem, [poses[k] for k in order]), everyone
    k = int(rng.integers(n))  # one number mistyped: the hand 12 squares off along x
    moved = invert(poses[k])
    moved[0, 3] -= 12 * problem.board.scale
    yield "one translation", _with_robot(problem, [invert(moved) if i == k else h
                                                   for i, h in enumerate(poses)]), [k]
    for share in (0.2, 0.3):
        bad = sorted(rng.choice(n, max(1, round(share * n)), replace=False).tolist())
        for name, mend in MENDINGS.items():
            yield f"{name} {share:.0%}", _with_robot(problem, [
                mend(h) if i in bad else h for i, h in enumerate(poses)]), bad
        shuffled = list(poses)
        for a, b in zip(bad, bad[1:] + bad[:1]):
            shuffled[a] = poses[b]
        yield f"shuffled {share:.0%}", _with_robot(problem, shuffled), bad


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shared", type=Path, default=ROOT.parent / "shared" / "datasets")
    args = parser.parse_args()
    sets = {"sample": detect(load_dataset(ROOT / "datasets" / "sample"))[0]}
    for folder in sorted(p for p in args.shared.glob("*") if p.is_dir()):
        sets[folder.name] = detect(load_dataset(folder))[0]
    sets["arm error 0.5 deg / 5 mm"] = configuration_error(
        corner_problem(1, seed=0, n_stops=24), 0.5, 5.0, np.random.default_rng(0))
    sets["robot noise 0.3 deg / 3 mm"] = corner_problem(
        1, seed=1, n_stops=20, robot_rotation_noise_deg=0.3, robot_translation_noise_mm=3)
    clean_named, tally = [], {"exact": 0, "refused": 0, "some named": 0, "none named": 0}
    print(f"{'set':28s} {'mistake':16s} {'wrong':>5s} {'named':>5s} {'right':>5s}  cause")
    t0 = time.perf_counter()
    for seed in range(12):
        if diagnose(shah_protocol(25, eta=0.1, seed=seed)).inconsistent:
            clean_named.append(f"Shah eta 0.1 seed {seed}")
    for label, problem in sets.items():
        if diagnose(problem).inconsistent:
            clean_named.append(label)
        rng = np.random.default_rng(5)
        for name, wrong, bad in mistakes(problem, rng):
            verdict = diagnose(wrong)
            named = set(verdict.inconsistent)
            n = len(wrong.stops)
            kind = ("exact" if named == set(bad) else
                    "refused" if len(named) > max(2, 0.2 * n) else
                    "some named" if named & set(bad) else "none named")
            tally[kind] += 1
            print(f"{label[:28]:28s} {name:16s} {len(bad):5d} {len(named):5d}"
                  f" {len(named & set(bad)):5d}  {verdict.cause} ({kind})")
    print(f"\nclean sets with a stop named: {clean_named or 'none'}")
    print("mistakes: " + ", ".join(f"{k} {v}" for k, v in tally.items())
          + f"  ({time.perf_counter() - t0:.1f} s)")


if __name__ == "__main__":
    main()

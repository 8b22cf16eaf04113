"""Seeded fuzzing of the readers and the CLI (issue 11); prints counts, not timings.

Mutations (bytes, tokens, JSON values, the files themselves, and issue 20's families:
image headers that declare more than they hold in every format OpenCV decodes,
duplicate keys, booleans for numbers, lone surrogates, NUL characters, YAML 1.1 number
forms, names in two Unicode forms) of three seed datasets: a
paper-layout copy of the sample's first stops, a pose-only native set and a native set
with images, corners and K.  The contract: the loader raises nothing but
CalibrationError; the CLI exits 0, or 2 with one error line that is not an internal
error, within a timeout, writing its outputs only on success and leaving no temporary.

    python benchmarks/fuzz.py [--loader 3000] [--cli 1000] [--subprocess 500] [--seed 0]
                              [--layouts native|foreign|all]

--layouts foreign fuzzes the samples of other tools' layouts instead (ViSP, RWHE-Calib,
easy_handeye, CSV, ROS 1 and ROS 2 bags, each written by its writer), with mutations
of numbers wherever they stand and of YAML structure besides.

--cli runs ``rwhe_graph.app.cli.main`` in this process (each with a timeout);
--subprocess runs ``python -m rwhe_graph.app.cli`` (segfaults, C-level stderr, hangs show).
The report ends with the cases and failures of each mutation family.
"""

import argparse
import collections
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import fuzzing  # noqa: E402 (the engine the test suite uses)
import hostile  # noqa: E402 (issue 20's families)


def run(kind: str, count: int, seeds: dict, work: Path, seed0: int, recording: float,
        tally: collections.Counter):
    """The cases of one kind; ``tally`` counts (family, "cases" or "failures")."""
    codes, failures = collections.Counter(), []
    t0 = time.perf_counter()
    for seed, name, what, folder, out, rng in fuzzing.cases(seeds, work, count, seed0):
        if kind == "loader":
            why = fuzzing.load_case(folder)
            code = "CalibrationError or loaded" if why is None else "other exception"
        else:
            args = fuzzing.cli_args(folder, out, rng, recording)
            case = fuzzing.cli_case if kind == "cli" else fuzzing.subprocess_case
            code, why = case(args, out, what=what)
        codes[code] += 1
        for family in set(hostile.families(what)):
            tally[family, "cases"] += 1
            tally[family, "failures"] += bool(why)
        if why:
            failures.append((seed, name, what, why))
            print(f"  FAIL seed {seed} {name} {what}: {why[:300]}", flush=True)
    return codes, failures, time.perf_counter() - t0


def report_families(tally: collections.Counter) -> None:
    """Cases and failures per mutation family (issue 20's among them: bomb:<format>,
    strict:duplicate-key, strict:boolean, strict:surrogate, strict:nul, strict:yaml11,
    strict:nfd-name, stops:<mistake>: refused or the wrong stops named)."""
    names = sorted({family for family, _ in tally})
    print(f"\n{'family':26s} {'cases':>7s} {'failures':>8s}")
    for family in names:
        print(f"{family:26s} {tally[family, 'cases']:7d} {tally[family, 'failures']:8d}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--loader", type=int, default=3000, help="loader mutations")
    ap.add_argument("--cli", type=int, default=1000, help="CLI mutations in this process")
    ap.add_argument("--subprocess", type=int, default=500, help="CLI mutations as processes")
    ap.add_argument("--seed", type=int, default=0, help="first seed")
    ap.add_argument("--layouts", choices=("native", "foreign", "all"), default="native",
                    help="the native and paper seeds, other tools' layouts, or both")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="rwhe-fuzz-") as name:
        tmp = Path(name)
        seeds = {}
        if args.layouts != "foreign":
            seeds.update(fuzzing.seeds(tmp / "seeds", with_native_images=True))
        if args.layouts != "native":
            seeds.update(fuzzing.foreign_seeds(tmp / "foreign"))
        total_failures, tally = 0, collections.Counter()
        print(f"{'run':12s} {'mutations':>9s} {'failures':>8s} {'seconds':>8s}  outcomes")
        for kind, count, offset, recording in (("loader", args.loader, 0, 0.0),
                                               ("cli", args.cli, 1_000_000, 0.1),
                                               ("subprocess", args.subprocess, 2_000_000, 0.1)):
            if not count:
                continue
            codes, failures, seconds = run(kind, count, seeds, tmp / "work",
                                           args.seed + offset, recording, tally)
            total_failures += len(failures)
            outcomes = ", ".join(f"{'exit ' if isinstance(c, int) else ''}{c}: {n}"
                                 for c, n in sorted(codes.items(), key=str))
            print(f"{kind:12s} {count:9d} {len(failures):8d} {seconds:8.1f}  {outcomes}",
                  flush=True)
        report_families(tally)
    sys.exit(1 if total_failures else 0)


if __name__ == "__main__":
    main()

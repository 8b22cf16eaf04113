"""Seeded mutations of the sample's files and of a pose-only set (bytes, tokens, JSON
values, the files themselves) through the loader and the CLI: only exit 0, or exit 2
with one error line that is not an internal error; no traceback, no signal, no hang,
and no output unless the run succeeded.  The larger run: benchmarks/fuzz.py."""

import collections
import random
from pathlib import Path

import fuzzing
import pytest

LOADER_MUTATIONS = 400
CLI_MUTATIONS = 300       # in this process (rwhe_graph.app.cli.main), with a timeout each
SUBPROCESS_MUTATIONS = 12  # real processes: segfaults, C-level stderr, hangs


@pytest.fixture(scope="module")
def seeds(tmp_path_factory):
    return fuzzing.seeds(tmp_path_factory.mktemp("fuzz-seeds"))


def _cases(seeds, tmp_path, count, seed0):
    return fuzzing.cases(seeds, tmp_path / "work", count, seed0)


def test_loader_mutations(seeds, tmp_path):
    failures = []
    for seed, name, what, folder, _, _ in _cases(seeds, tmp_path, LOADER_MUTATIONS, 0):
        why = fuzzing.load_case(folder)
        if why:
            failures.append((seed, name, what, why))
    assert not failures, failures[:5]


def test_cli_mutations_in_process(seeds, tmp_path):
    failures, codes = [], collections.Counter()
    for seed, name, what, folder, out, rng in _cases(seeds, tmp_path, CLI_MUTATIONS, 10_000):
        args = fuzzing.cli_args(folder, out, rng, recording=0.05)
        code, why = fuzzing.cli_case(args, out, what=what)
        codes[code] += 1
        if why:
            failures.append((seed, name, what, args[0], why))
    assert not failures, failures[:5]
    assert set(codes) <= {0, 2} and codes[0] and codes[2], codes


def test_cli_mutations_in_subprocesses(seeds, tmp_path):
    failures, codes = [], collections.Counter()
    for seed, name, what, folder, out, rng in _cases(seeds, tmp_path, SUBPROCESS_MUTATIONS,
                                                     20_000):
        args = fuzzing.cli_args(folder, out, rng)
        code, why = fuzzing.subprocess_case(args, out, what=what)
        codes[code] += 1
        if why:
            failures.append((seed, name, what, args[0], why))
    assert not failures, failures[:5]
    assert set(codes) <= {0, 2}, codes


def test_mutations_are_seeded(tmp_path):
    """The same seed gives the same mutation (failures can be replayed)."""
    seed_folder = fuzzing.pose_only(tmp_path / "seed")
    made = []
    for run in ("a", "b"):
        folder, what = fuzzing.mutated_copy(seed_folder, tmp_path / run, random.Random(5))
        made.append((what, (Path(folder) / "dataset.json").read_bytes()
                     if (Path(folder) / "dataset.json").is_file() else None))
    assert made[0] == made[1]

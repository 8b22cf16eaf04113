"""Seeded fuzzing of each reader of another tool's layout (ViSP, RWHE-Calib,
easy_handeye, CSV, ROS 1 and ROS 2 bags): mutations of the samples' bytes, numbers,
tokens, JSON and YAML values and of the files themselves (tests/fuzzing.py), through
the loader and through the CLI.  The contract: loading raises nothing but one
CalibrationError of one line that names where it is; the CLI exits 0, or 2 with one
``rwhe: error:`` line, writes nothing on failure, never hangs or dies of a signal."""

import collections

import fuzzing
import pytest

LAYOUTS = list(fuzzing.FOREIGN)
LOADER_CASES = 50      # a layout, through load_dataset and the images' decoding
CLI_CASES = 12         # a layout, rwhe_graph.app.cli.main in this process
SUBPROCESS_CASES = 2   # in all (layouts in turn), real processes: signals, C-level stderr


@pytest.fixture(scope="module")
def seeds(tmp_path_factory):
    pytest.importorskip("rosbags")
    return fuzzing.foreign_seeds(tmp_path_factory.mktemp("foreign-fuzz"))


def _cases(seeds, layout, tmp_path, count, seed0):
    for seed, _, what, folder, out, rng in fuzzing.cases(seeds, tmp_path / "work", count,
                                                         seed0, names=[layout]):
        yield seed, what, folder, out, rng


@pytest.mark.parametrize("layout", LAYOUTS)
def test_loader_mutations(seeds, tmp_path, layout):
    from rwhe_graph.errors import CalibrationError
    from rwhe_graph.io.readers import load_dataset

    seed0 = 1000 * (LAYOUTS.index(layout) + 1)
    failures, outcomes = [], collections.Counter()
    for seed, what, folder, _, _ in _cases(seeds, layout, tmp_path, LOADER_CASES, seed0):
        why = fuzzing.load_case(folder)
        if why:
            failures.append((seed, what, why))
            continue
        try:
            with fuzzing.time_limit(20):
                load_dataset(folder)
            outcomes["loaded"] += 1
        except CalibrationError as exc:
            outcomes["refused"] += 1
            if str(tmp_path / "work") not in str(exc):  # the message says where
                failures.append((seed, what, f"message names no file: {exc}"))
    assert not failures, failures[:5]
    # The mutations reach the reader: most are refused, some still load.
    assert outcomes["refused"] >= LOADER_CASES // 2 and outcomes["loaded"], outcomes


@pytest.mark.parametrize("layout", LAYOUTS)
def test_cli_mutations_in_process(seeds, tmp_path, layout):
    seed0 = 50_000 + 1000 * LAYOUTS.index(layout)
    failures, codes = [], collections.Counter()
    for seed, what, folder, out, rng in _cases(seeds, layout, tmp_path, CLI_CASES, seed0):
        args = fuzzing.cli_args(folder, out, rng, recording=0.1)
        code, why = fuzzing.cli_case(args, out)
        codes[code] += 1
        if why:
            failures.append((seed, what, args[0], why))
    assert not failures, failures[:5]
    assert set(codes) <= {0, 2}, codes


def test_cli_mutations_in_subprocesses(seeds, tmp_path):
    failures, codes = [], collections.Counter()
    for k in range(SUBPROCESS_CASES):
        layout = LAYOUTS[k % len(LAYOUTS)]
        for seed, what, folder, out, rng in _cases(seeds, layout, tmp_path, 1, 90_000 + k):
            args = fuzzing.cli_args(folder, out, rng)
            code, why = fuzzing.subprocess_case(args, out)
            codes[code] += 1
            if why:
                failures.append((layout, seed, what, args[0], why))
    assert not failures, failures[:5]
    assert set(codes) <= {0, 2}, codes

"""Detection over a process pool: the same answer as serially; a progress bar only on a
terminal; rwhe check on a clean dataset."""

import io
import subprocess
import sys

import numpy as np
from conftest import ROOT, SAMPLE

from rwhe_graph.app.cli.progress import ProgressBar
from rwhe_graph.io.readers import load_dataset
from rwhe_graph.vision.find import find_in_images


def test_pool_finds_what_a_serial_search_finds():
    problem = load_dataset(SAMPLE)
    paths = [s.observations["camera1"].image for s in problem.stops]
    done = []
    serial = find_in_images(problem.board, paths, jobs=1)
    pooled = find_in_images(problem.board, paths, jobs=2, progress=lambda d, t: done.append(d))
    assert sorted(done) == list(range(1, len(paths) + 1))
    assert [f.size for f in serial] == [f.size for f in pooled]
    for a, b in zip(serial, pooled):
        assert (a.detection is None) == (b.detection is None)
        if a.detection is not None:
            assert np.array_equal(a.detection.ids, b.detection.ids)
            assert np.allclose(a.detection.pixels, b.detection.pixels)
    assert sum(f.detection is None for f in serial) == 1  # camera1 misses one stop


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_progress_bar_draws_on_a_terminal_only():
    quiet, tty = io.StringIO(), _Terminal()
    for stream in (quiet, tty):
        bar = ProgressBar("detecting", stream=stream, width=10)
        for k in range(1, 5):
            bar(k, 4)
    assert quiet.getvalue() == ""
    assert "detecting [#####.....] 2/4" in tty.getvalue() and tty.getvalue().endswith("\r")


def test_check_cli_on_a_clean_dataset_exits_0():
    proc = subprocess.run([sys.executable, "-m", "rwhe_graph.app.cli", "check", str(SAMPLE),
                           "--jobs", "2"], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "found nothing wrong" in proc.stdout and "ok      robot pose direction" in proc.stdout
    assert proc.stderr == ""  # no progress bar when not on a terminal

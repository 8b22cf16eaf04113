"""Issue 11's output defects: nothing written onto an input, a directory, a link, a FIFO, a
device or a read-only file, nor the same path twice; every output of a run published
together; no temporary left once the next run has started, even after kill -9."""

import json
import os
import random
import shutil
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import SAMPLE
from fuzzing import paper_subset, pose_only
from test_hostile_inputs import cli, error_line

from rwhe_graph.errors import CalibrationError
from rwhe_graph.io import outputs
from rwhe_graph.io.outputs import OutputPlan, sweep


def _popen(*args):
    return subprocess.Popen([sys.executable, "-m", "rwhe_graph.app.cli", *map(str, args)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            env=dict(os.environ, OPENBLAS_NUM_THREADS="1"))


def _temporaries(*folders):
    """Hidden files: our temporaries and journals, or any other writer's."""
    return [p for f in folders for p in Path(f).iterdir() if p.name.startswith(".")]


@pytest.fixture
def poses(tmp_path):
    return pose_only(tmp_path / "poses")


# -- refused before any work ---------------------------------------------------------

@pytest.mark.parametrize("target", ["robot_cali.txt", "calibration_object.txt",
                                    "ground_truth.json", "dataset.json",
                                    "images/camera0/000.png", "images/camera1/new.png"])
def test_output_onto_the_dataset_is_refused(tmp_path, target):
    """--output overwrote robot_cali.txt, dataset.json (the folder then loaded as another
    layout), an image, ground_truth.json."""
    folder = tmp_path / "sample"
    shutil.copytree(SAMPLE, folder)
    before = {p: p.read_bytes() for p in folder.rglob("*") if p.is_file()}
    error_line(*cli("calibrate", folder, "--output", folder / target)[::2], "--output")
    assert {p: p.read_bytes() for p in folder.rglob("*") if p.is_file()} == before


def test_output_onto_the_native_dataset_json_is_refused(poses):
    before = (poses / "dataset.json").read_bytes()
    error_line(*cli("calibrate", poses, "-o", poses / "dataset.json")[::2], "would change")
    error_line(*cli("calibrate", poses, "-o", poses / "ground_truth.json")[::2], "would change")
    assert (poses / "dataset.json").read_bytes() == before


def test_output_through_a_hard_link_to_an_input_is_refused(poses, tmp_path):
    os.link(poses / "dataset.json", tmp_path / "alias.json")
    error_line(*cli("calibrate", poses, "-o", tmp_path / "alias.json")[::2], "input")


@pytest.mark.parametrize("kind", ["directory", "symlink", "fifo", "read-only", "device",
                                  "missing-folder", "unwritable"])
def test_output_onto_what_is_not_a_writable_regular_file(poses, tmp_path, kind):
    """--output replaced symlinks and FIFOs, changed a read-only file's mode, wrote onto
    /dev/null as root, and gave tracebacks for directories and unwritable paths."""
    target = tmp_path / "out.json"
    keep = tmp_path / "keep.json"
    keep.write_text("keep")
    if kind == "directory":
        target.mkdir()
    elif kind == "symlink":
        target.symlink_to(keep)
    elif kind == "fifo":
        os.mkfifo(target)
    elif kind == "read-only":
        target.write_text("old")
        target.chmod(0o444)
    elif kind == "device":
        target = Path("/dev/null")
        if not stat.S_ISCHR(os.stat(target).st_mode):  # never write onto a broken one
            pytest.skip("/dev/null is not a character device on this machine")
    elif kind == "missing-folder":
        target = tmp_path / "no" / "such" / "out.json"
    else:
        target = Path("/proc/rwhe-cannot-write-here.json")
    mode = os.lstat(target).st_mode if os.path.lexists(target) else None
    line = error_line(*cli("calibrate", poses, "--output", target)[::2], "--output")
    assert "Traceback" not in line
    if mode is not None:
        assert os.lstat(target).st_mode == mode
    assert keep.read_text() == "keep"
    if kind == "read-only":
        assert target.read_text() == "old"
    if kind == "symlink":
        assert target.is_symlink()
    assert not _temporaries(tmp_path)


def test_same_path_twice_is_refused(poses, tmp_path):
    """--output X --rerun X exited 0 with the recording replacing the result."""
    out = tmp_path / "x"
    error_line(*cli("calibrate", poses, "--output", out, "--rerun", out)[::2], "same file")
    error_line(*cli("calibrate", poses, "--output", out, "--rerun",
                    tmp_path / "." / "x")[::2], "same file")
    assert not out.exists()


def test_bad_recording_path_fails_before_the_result_is_written(poses, tmp_path):
    """With --rerun into a bad path the result was written, then a traceback."""
    result = tmp_path / "r.json"
    for bad in (tmp_path / "nope" / "x.rrd", tmp_path):
        error_line(*cli("calibrate", poses, "-o", result, "--rerun", bad)[::2], "--rerun")
        assert not result.exists() and not _temporaries(tmp_path)


def test_failed_run_writes_nothing_and_leaves_no_temporary(tmp_path):
    """A run that fails after planning (detection) removes its temporaries."""
    folder = tmp_path / "sample"
    shutil.copytree(SAMPLE, folder)
    (folder / "images" / "camera0" / "005.png").write_text("not an image")
    out = tmp_path / "out"
    out.mkdir()
    error_line(*cli("calibrate", folder, "-o", out / "r.json", "--rerun", out / "r.rrd")[::2],
               "005.png")
    error_line(*cli("compare", folder, "--output-dir", out, "--methods", "c2")[::2], "005.png")
    assert list(out.iterdir()) == []


def test_experiment_removes_the_folder_it_made_when_it_fails(tmp_path):
    out = tmp_path / "new" / "deeper"
    error_line(*cli("experiment", "shah", "--output-dir", out, "--rerun", out)[::2],
               "--rerun")
    assert not (tmp_path / "new").exists()


def test_simulate_publishes_the_whole_folder(tmp_path):
    code, _, err = cli("simulate", "shah", tmp_path / "a" / "b", "--stops", "4")
    assert code == 0, err
    assert sorted(p.name for p in (tmp_path / "a" / "b").iterdir()) == ["dataset.json",
                                                                        "ground_truth.json"]
    assert not _temporaries(tmp_path / "a")


# -- temporaries and publishing ------------------------------------------------------

def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_stale_temporaries_of_dead_runs_are_swept(poses, tmp_path):
    """Killed runs left hidden temporaries."""
    pid = _dead_pid()
    stale = [tmp_path / f".{name}{outputs.TMP_MARK}{pid}" for name in ("r.json", "x.rrd")]
    for p in stale:
        p.write_text("half")
    alive = tmp_path / f".r.json{outputs.TMP_MARK}{os.getppid()}"  # a live process's
    alive.write_text("busy")
    code, _, err = cli("calibrate", poses, "-o", tmp_path / "r.json", "-q")
    assert code == 0, err
    assert not any(p.exists() for p in stale) and alive.exists()


def _plan_two(folder: Path, a: str, b: str, crash_at=None) -> int:
    """In a child process: plan a.json and b.json, write them and publish; with
    ``crash_at`` ("journal", "rename0", "rename1") die there as kill -9 would."""
    pid = os.fork()
    if pid:
        return os.waitpid(pid, 0)[1]
    try:
        plan = OutputPlan()
        files = [plan.file("a", folder / "a.json"), plan.file("b", folder / "b.json")]
        files[0].write_text(a)
        files[1].write_text(b)
        real_replace, real_write = os.replace, outputs.Output.write_bytes
        renames = []

        def replace(src, dst):
            if crash_at == f"rename{len(renames)}":
                os._exit(9)
            renames.append(dst)
            real_replace(src, dst)

        def write_bytes(self, data):
            if crash_at == "journal" and self.flag == "journal":
                with open(self.temporary, "wb") as fh:
                    fh.write(data[:len(data) // 2])  # torn
                os._exit(9)
            real_write(self, data)

        outputs.os.replace = replace
        outputs.Output.write_bytes = write_bytes
        plan.publish()
    finally:
        os._exit(0)


@pytest.mark.parametrize("crash_at, expect", [("journal", "old"), ("rename0", "new"),
                                              ("rename1", "new"), (None, "new")])
def test_a_crash_while_publishing_never_leaves_a_mixed_pair(tmp_path, crash_at, expect):
    """compare replaced its CSV and its JSON one after the other (5 of 5 kills in between
    left a mismatched pair): the journal lets the next run finish or undo the publish."""
    (tmp_path / "a.json").write_text("old")
    (tmp_path / "b.json").write_text("old")
    _plan_two(tmp_path, "new", "new", crash_at)
    sweep(tmp_path)  # what the next run does first
    assert {(tmp_path / n).read_text() for n in ("a.json", "b.json")} == {expect}
    assert not _temporaries(tmp_path)


def test_journal_spans_folders(tmp_path):
    """A pair in two folders: the sweep of either folder finishes the publish."""
    one, two = tmp_path / "one", tmp_path / "two"
    one.mkdir()
    two.mkdir()
    pid = os.fork()
    if pid == 0:
        try:
            plan = OutputPlan()
            a, b = plan.file("a", one / "a.json"), plan.file("b", two / "b.json")
            a.write_text("new")
            b.write_text("new")
            real = os.replace
            outputs.os.replace = lambda s, d: os._exit(9) if d.name == "b.json" else real(s, d)
            plan.publish()
        finally:
            os._exit(0)
    os.waitpid(pid, 0)
    assert (one / "a.json").read_text() == "new" and not (two / "b.json").exists()
    sweep(two)
    assert (two / "b.json").read_text() == "new"
    assert not _temporaries(one, two)


def test_sigterm_removes_the_temporaries(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    proc = _popen("calibrate", SAMPLE, "-o", out / "r.json", "--rerun", out / "r.rrd")
    deadline = time.time() + 60
    while not _temporaries(out) and time.time() < deadline:
        time.sleep(0.02)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert err.decode().strip().startswith("rwhe: error: terminated")
    assert list(out.iterdir()) == []


def _snapshot(paths):
    return tuple(p.read_bytes() if p.exists() else None for p in paths)


def _kill_setup(tmp_path, command):
    out = tmp_path / "out"
    out.mkdir()
    data = paper_subset(tmp_path / "data", n_stops=8, cameras=("camera0", "camera1"))
    if command == "calibrate":
        return out, ["calibrate", data, "--method", "c2", "-o", out / "result.json", "--rerun",
                     out / "rec.rrd", "-q"], [out / "result.json", out / "rec.rrd"]
    return out, ["compare", data, "--methods", "c1", "c2", "--output-dir", out, "--rerun",
                 out / "all.rrd", "-q"], [out / "compare.csv", out / "compare.json",
                                          out / "all.rrd"]


def _after_kill(out, files, before):
    """The next run's first step (the sweep), then: all outputs old or all new, nothing
    hidden left."""
    sweep(out)
    now = _snapshot(files)
    changed = [a != b for a, b in zip(now, before)]
    assert all(changed) or not any(changed), changed
    assert all(now) and not _temporaries(out), _temporaries(out)
    return now


@pytest.mark.parametrize("command", ["calibrate", "compare"])
def test_kill_9_at_random_moments_never_leaves_a_mixed_set(tmp_path, command):
    """kill -9 at seeded random moments of `calibrate --output --rerun` and `compare
    --output-dir`: after the next run's sweep the outputs are all old or all new, and no
    temporary is left."""
    out, args, files = _kill_setup(tmp_path, command)
    t0 = time.perf_counter()
    first = _popen(*args)
    assert first.wait(timeout=120) == 0, first.stderr.read()
    first.stderr.close()
    duration = time.perf_counter() - t0
    before = _snapshot(files)
    assert all(before)
    rng = random.Random(11)
    for _ in range(4):
        proc = _popen(*args)
        time.sleep(rng.uniform(0.4, 1.05) * duration)
        proc.kill()
        proc.wait(timeout=60)
        proc.stderr.close()
        before = _after_kill(out, files, before)
    last = _popen(*args)
    assert last.wait(timeout=120) == 0
    last.stderr.close()
    assert all(a != b for a, b in zip(_snapshot(files), before)) and not _temporaries(out)


@pytest.mark.parametrize("command", ["calibrate", "compare"])
def test_kill_9_as_the_first_output_appears_never_leaves_a_mixed_set(tmp_path, command):
    """The worst moment: kill -9 as soon as any output changes (before, the result was
    complete while the recording, or the JSON after the CSV, was still to come)."""
    out, args, files = _kill_setup(tmp_path, command)
    first = _popen(*args)
    assert first.wait(timeout=120) == 0
    first.stderr.close()
    before = _snapshot(files)
    stamps = [os.stat(f).st_mtime_ns for f in files]
    proc = _popen(*args)
    deadline = time.time() + 120
    while proc.poll() is None and time.time() < deadline:
        if [os.stat(f).st_mtime_ns for f in files] != stamps:
            break
        time.sleep(0.0005)
    proc.kill()
    proc.wait(timeout=60)
    proc.stderr.close()
    _after_kill(out, files, before)


def test_plan_refuses_outputs_that_become_inputs(tmp_path):
    plan = OutputPlan()
    with plan:
        plan.file("--output", tmp_path / "r.json")
        with pytest.raises(CalibrationError, match="input"):
            plan.add_inputs([tmp_path / "r.json"])
    assert not _temporaries(tmp_path)


def test_output_files_get_the_mode_of_a_plain_open(poses, tmp_path):
    code, _, err = cli("calibrate", poses, "-o", tmp_path / "r.json", "-q")
    assert code == 0, err
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(os.stat(tmp_path / "r.json").st_mode) == 0o666 & ~umask
    # Pose-only data: the default method is c2-separable (calibrate.DEFAULT_POSE_ONLY).
    assert json.loads((tmp_path / "r.json").read_text())["method"] == "c2-separable"


def test_a_signal_inside_deferred_signals_is_raised_after_it(tmp_path):
    """A SIGTERM that lands where a raise would be lost or leave a broken state (a fork's
    at-fork hooks, a process pool starting) is raised when the block ends, and the plan's
    temporaries still go."""
    from rwhe_graph.io.outputs import OutputPlan
    from rwhe_graph.io.signals import Terminated, deferred_signals

    reached = []
    with pytest.raises(Terminated):
        with OutputPlan() as plan:
            plan.file("r", tmp_path / "r.json").write_text("x")
            with deferred_signals():
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(0.05)  # the handler runs here, and only records it
                reached.append("end of block")
            reached.append("after the block")
    assert reached == ["end of block"]
    assert list(tmp_path.iterdir()) == []


def _files(folder: Path) -> dict:
    return {p: (p.read_bytes() if p.is_file() else None) for p in sorted(folder.rglob("*"))}


@pytest.mark.parametrize("where", ["result.json", "images/camera0/x.json", "sub/r.json"])
def test_no_output_goes_into_a_dataset_folder_or_below_it(tmp_path, where):
    """`calibrate -o DS/result.json` added a file to the dataset, `-o DS/images/...` one to
    its camera folder (another dataset's too): nothing is written at or below a folder
    that holds a dataset, and no folder is made there."""
    data = paper_subset(tmp_path / "data" / "paper")
    other = pose_only(tmp_path / "data" / "poses", seed=2)
    (data / "sub").mkdir()
    before = _files(data)
    for dataset in (data, other):
        code, _, err = cli("calibrate", dataset, "--method", "c2", "-o", data / where, "-q")
        error_line(code, err, "would change the dataset")
        assert _files(data) == before
    code, _, err = cli("calibrate", other, "--method", "c2", "-o", tmp_path / "data" / "r.json")
    assert code == 0, err  # beside the datasets, in a folder that holds none: allowed


def test_a_refused_output_folder_inside_a_fleet_dataset_leaves_nothing(tmp_path):
    """calibrate-many FLEET --output-dir FLEET/a/out refused, but left an empty a/out."""
    fleet = tmp_path / "fleet"
    for name in ("a", "b"):
        pose_only(fleet / name, seed=3)
    before = _files(fleet)
    code, _, err = cli("calibrate-many", fleet, "--output-dir", fleet / "a" / "out", "-q")
    error_line(code, err, "inside the dataset folder", "would change the dataset")
    assert _files(fleet) == before


def test_force_writes_over_an_earlier_conversion_not_over_a_dataset(tmp_path):
    """`simulate shah DS --force` replaced a paper-layout dataset's files with a native
    one beside them, and over another simulation mixed its files with the old ones
    (a 2-camera set's images with a 1-camera ground truth); `convert --force` over an
    earlier conversion (written whole) is what --force is for."""
    data = paper_subset(tmp_path / "paper")
    before = _files(data)
    code, _, err = cli("simulate", "shah", data, "--force")
    error_line(code, err, "holds a dataset", "remove it first")
    assert _files(data) == before
    assert cli("simulate", "shah", tmp_path / "sim")[0] == 0
    before = _files(tmp_path / "sim")
    code, _, err = cli("simulate", "shah", tmp_path / "sim", "--force", "--seed", "3")
    error_line(code, err, "holds a dataset", "would mix")
    assert _files(tmp_path / "sim") == before
    assert cli("convert", data, tmp_path / "conv")[0] == 0
    assert cli("convert", data, tmp_path / "conv", "--force")[0] == 0

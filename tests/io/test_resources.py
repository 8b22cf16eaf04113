"""Issue 20's defects of resources (items 2 to 5): a process pool that cannot start or
loses a worker, decompression bombs past the size check, a full disk, a file-size
limit, a closed pipe, a stdout that cannot be written, too little address space, Ctrl-C
at any moment.  Each runs ``rwhe`` as a user does, in a process of its own under the
limit, and must end with one ``rwhe: error:`` line that names what to fix (or exit 0),
never a hang, a traceback or an internal error."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import hostile
import pytest
from conftest import SAMPLE, error_line
from fuzzing import paper_subset, pose_only

from rwhe_graph.model import limits

GiB = 2**30


def one_line(proc, *needles) -> str:
    return error_line(proc.returncode, proc.stderr, *needles)


# -- item 2: worker processes ------------------------------------------------------------

@pytest.mark.parametrize("files, jobs", [(16, 2), (20, 8), (16, 8)])
def test_too_few_open_files_for_the_workers_is_one_line_not_a_hang(files, jobs):
    """``ulimit -n 20; rwhe calibrate DIR --jobs 2`` printed an internal error, then
    blocked on a pipe for ever (and survived SIGTERM).  Two workers now fit in 16 files
    (calibrate no longer loads rerun unless it records); eight do not."""
    proc = hostile.rwhe("calibrate", SAMPLE, "--jobs", jobs, "-q", rlimits={"NOFILE": files},
                        timeout=90)
    if jobs == 2:
        assert proc.returncode == 0 and not proc.stderr.strip(), proc.stderr[-1000:]
    else:
        one_line(proc, "worker processes", f"ulimit -n is {files}", "--jobs 1")


@pytest.mark.parametrize("files, jobs", [(21, 4), (23, 2), (25, 4)])
def test_too_few_open_files_for_workers_beside_a_recording_is_one_line(tmp_path, files, jobs):
    """With a recording (rerun's threads: the workers come from a fork server) the fork
    server and the workers printed tracebacks of their own (EOFError in recvfds, an
    OSError importing) before the pool's one line: the pool now counts its files first."""
    proc = hostile.rwhe("calibrate", SAMPLE, "--jobs", jobs, "-q", "-o", tmp_path / "r.json",
                        "--rerun", tmp_path / "r.rrd", rlimits={"NOFILE": files}, timeout=90)
    one_line(proc, "worker processes", f"ulimit -n is {files}", "--jobs 1")
    assert not list(tmp_path.iterdir())


def test_too_few_open_files_to_start_is_one_line():
    """Below 9 open files rerun's runtime aborted (a Rust panic, exit 134)."""
    proc = hostile.rwhe("calibrate", SAMPLE, "-q", rlimits={"NOFILE": 8}, timeout=60)
    one_line(proc, "ulimit -n", str(limits.MIN_OPEN_FILES))


def test_calibrate_many_with_few_open_files_runs_its_jobs(tmp_path):
    """A local Dask cluster under ulimit -n 40 hung; with fewer open files than it needs the
    jobs run in a process pool, with the same rows."""
    fleet = tmp_path / "fleet"
    for name in ("a", "b"):
        pose_only(fleet / name, seed=3)
    proc = hostile.rwhe("calibrate-many", fleet, "--output-dir", tmp_path / "out", "--jobs", 2,
                        "-q", rlimits={"NOFILE": 40}, timeout=150)
    assert proc.returncode == 0 and not proc.stderr.strip(), proc.stderr[-1000:]
    assert all((tmp_path / "out" / name / "result.json").is_file() for name in ("a", "b"))


def test_a_worker_that_dies_ends_the_run_with_one_line(tmp_path):
    """A detection worker killed (as the OOM killer does) raised BrokenProcessPool as an
    internal error; now one line that names the signal, the workers stopped."""
    proc = subprocess.Popen([sys.executable, "-m", "rwhe_graph.app.cli", "calibrate", SAMPLE,
                             "--jobs", "2", "-q", "-o", tmp_path / "r.json"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            env=hostile.environment())
    deadline, killed = time.time() + 60, None
    while killed is None and proc.poll() is None and time.time() < deadline:
        try:
            with open(f"/proc/{proc.pid}/task/{proc.pid}/children") as fh:
                children = fh.read().split()
        except OSError:
            children = []
        if len(children) >= 2:
            time.sleep(0.1)  # both busy with images
            os.kill(int(children[0]), signal.SIGKILL)
            killed = children[0]
        time.sleep(0.01)
    _, err = proc.communicate(timeout=90)
    assert killed is not None, "no worker seen"
    error_line(proc.returncode, err, "worker process", "signal 9", "--jobs 1")
    assert not (tmp_path / "r.json").exists()


# -- item 3: decompression bombs ----------------------------------------------------------

def _with_image(base: Path, name: str, data: bytes) -> Path:
    folder = paper_subset(base / name)
    (folder / "images" / "camera0" / "002.png").write_bytes(data)
    return folder


@pytest.fixture(scope="module")
def bombs(tmp_path_factory):
    """A dataset per bomb (hostile.BOMBS, hostile.UNREAD), each calibrated once, in one
    process under a 1.5 GB address-space cap: {name: (exit code, stderr)}."""
    base = tmp_path_factory.mktemp("bombs")
    made = {**{name: make() for name, make in hostile.BOMBS.items()}, **hostile.UNREAD}
    cases = {name: ["calibrate", _with_image(base, name, data), "-q", "--jobs", 1]
             for name, data in made.items()}
    return hostile.rwhe_batch(cases, rlimits={"AS": 3 * GiB // 2})


@pytest.mark.parametrize("name", sorted(hostile.BOMBS) + sorted(hostile.UNREAD))
def test_a_bomb_of_every_format_is_refused_by_its_header(bombs, name):
    """TIFF, WebP, HDR and PAM headers were not read before decoding; images within the
    pixel bound (16-bit RGBA 10000^2 PNG, HDR 9000^2) still took about 2 GB.  Each format
    OpenCV decodes, under a 1.5 GB address-space cap: one line, before any decoding."""
    code, err, _ = bombs[name]
    line = error_line(code, err, "002.png")
    assert any(w in line for w in ("decodes to", "pixels", "are not read")), line


@pytest.mark.parametrize("name", ["tiff", "webp", "hdr"])
def test_convert_refuses_a_bomb_it_would_copy(tmp_path, name):
    """`rwhe convert` copied images unread (exit 0), handing the bomb on to the converted
    dataset: each image is now checked as a calibration would, and nothing is written."""
    folder = _with_image(tmp_path, name, hostile.BOMBS[name]())
    proc = hostile.rwhe("convert", folder, tmp_path / "out", rlimits={"AS": 3 * GiB // 2})
    line = one_line(proc, "002.png")
    assert any(w in line for w in ("decodes to", "pixels")), line
    assert not (tmp_path / "out").exists()


def test_a_1_mb_tiff_of_a_billion_pixels_takes_no_memory(tmp_path):
    """A 1 MB TIFF declaring 32000 x 32000 reached 2.1 GB before its refusal: under a 1.5
    GB address-space cap it is refused with one line, and the run's peak memory is what
    starting takes."""
    data = hostile.tiff(32_000, 32_000, body=hostile.deflated_zeros(32_000 * 32_000))
    assert len(data) < 2 * 2**20
    folder = _with_image(tmp_path, "tiff", data)
    proc, peak = hostile.rwhe_measured(tmp_path, "calibrate", folder, "-q", "--jobs", 1,
                                       rlimits={"AS": 3 * GiB // 2})
    one_line(proc, "002.png", "32000x32000")
    assert peak < 600 * 2**20, peak


#: Makes an image of ``kind`` whose header declares just under MAX_DECODED_BYTES (the
#: largest one accepted), in a process of its own (it takes ~1 GB to make).
_MAKE = """
import sys
import cv2, numpy as np
from rwhe_graph.io.image_headers import read_header
from rwhe_graph.model import limits
kind, path = sys.argv[1:]
ext, channels, dtype = {"hdr": (".hdr", 3, np.float32), "webp": (".webp", 3, np.uint8),
                        "gif": (".gif", 3, np.uint8), "png16": (".png", 4, np.uint16)}[kind]
small = np.zeros((64, 64, channels), dtype)
header = read_header(cv2.imencode(ext, small)[1].tobytes(), path)
side = int((0.97 * limits.MAX_DECODED_BYTES / header.channels / header.sample_bytes) ** 0.5)
width, height = min(side * 4 // 3, 16383), min(side * 3 // 4, 16383)
image = np.zeros((height, width, channels), dtype)
image[::7] = 1
open(path, "wb").write(cv2.imencode(ext, image)[1].tobytes())
"""
#: Decodes the image as calibrate does and prints the memory that took, bytes.
_DECODE = """
import resource, sys
from rwhe_graph.io.images import read_gray
from rwhe_graph.io.inputs import read_bytes
from rwhe_graph.model import limits
path = sys.argv[1]
rss = int(open("/proc/self/statm").read().split()[1]) * 4096
read_gray(path)
size = len(read_bytes(path, limits.MAX_IMAGE_BYTES))  # the file's own bytes are apart
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 - rss - size)
"""


@pytest.mark.parametrize("kind", ["hdr", "webp", "gif", "png16"])
def test_decoding_the_largest_accepted_image_takes_the_memory_documented(tmp_path, kind):
    """limits.py: decoding one image takes at most DECODE_MEMORY beyond the file's bytes
    (peak resident memory, getrusage, of a process that decodes it)."""
    path = tmp_path / f"large.{kind}"
    made = subprocess.run([sys.executable, "-c", _MAKE, kind, str(path)], capture_output=True,
                          text=True, timeout=300, env=hostile.environment())
    assert made.returncode == 0, made.stderr[-1000:]
    measured = subprocess.run(["sh", "-c", '"$0" "$@"; exit $?', sys.executable, "-c", _DECODE,
                               str(path)], capture_output=True, text=True, timeout=300,
                              env=hostile.environment())
    assert measured.returncode == 0, measured.stderr[-1000:]
    took = int(measured.stdout)
    assert took <= limits.DECODE_MEMORY, (kind, took / 2**20)


# -- item 4: a full disk, a file-size limit, stdout --------------------------------------

def _on_a_full_disk(tmp_path, *args):
    """``rwhe ARGS`` with FULL (a folder named in ARGS) a small tmpfs filled up, in a
    mount namespace of its own (nothing is mounted for anyone else); (CompletedProcess,
    what FULL holds after)."""
    if shutil.which("unshare") is None:
        pytest.skip("no unshare to mount a small file system")
    full, listing = tmp_path / "full", tmp_path / "listing"
    full.mkdir(exist_ok=True)
    script = ('mount -t tmpfs -o size=256k tmpfs "$FULL" || exit 77;'
              ' dd if=/dev/zero of="$FULL/filler" bs=4k 2>/dev/null;'
              ' "$@"; rc=$?; ls -A "$FULL" > "$LISTING"; exit $rc')
    proc = subprocess.run(["unshare", "--mount", "--map-root-user", "sh", "-c", script, "sh",
                           sys.executable, "-m", "rwhe_graph.app.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=180,
                          env=dict(hostile.environment(), FULL=str(full), LISTING=str(listing)))
    if proc.returncode == 77 or "unshare: " in proc.stderr or not listing.exists():
        pytest.skip(f"cannot mount a tmpfs here: {proc.stderr.strip()[:200]}")
    return proc, listing.read_text().split()


@pytest.mark.parametrize("flag, name", [("-o", "r.json"), ("--rerun", "r.rrd")])
def test_a_full_disk_is_one_line_naming_the_output(tmp_path, flag, name):
    """ENOSPC for -o was an internal error; for the recording rerun's writer printed four
    lines and then waited for ever."""
    proc, left = _on_a_full_disk(tmp_path, "calibrate", SAMPLE, "--method", "c2", "-q",
                                 flag, tmp_path / "full" / name)
    one_line(proc, flag if flag != "-o" else "--output", name, "No space left", "free space")
    assert left == ["filler"], left


@pytest.mark.parametrize("flag, name, size", [("-o", "r.json", 4096),
                                              ("--rerun", "r.rrd", 100 * 1024)])
def test_a_file_size_limit_is_one_line_naming_the_output(tmp_path, flag, name, size):
    """EFBIG (ulimit -f) was an internal error."""
    proc = hostile.rwhe("calibrate", SAMPLE, "--method", "c2", "-q", flag, tmp_path / name,
                        rlimits={"FSIZE": size})
    one_line(proc, name, "File too large", "ulimit -f")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("command", [["convert", SAMPLE], ["simulate", "shah"]])
def test_a_file_size_limit_names_the_folder_convert_and_simulate_write(tmp_path, command):
    """convert named the image it copied from (the source), simulate no path at all."""
    proc = hostile.rwhe(*command, tmp_path / "out", rlimits={"FSIZE": 1024})
    one_line(proc, "OUT", f"{tmp_path / 'out'}: cannot write", "File too large", "ulimit -f")
    assert list(tmp_path.iterdir()) == []


def test_stdout_that_cannot_be_written_is_one_line():
    """``rwhe calibrate DIR > /dev/full`` was an internal error, then Python's own lines."""
    with open("/dev/full", "w") as full:
        proc = hostile.rwhe("calibrate", SAMPLE, "--method", "c2", stdout=full,
                            stderr=subprocess.PIPE)
    one_line(proc, "stdout", "No space left")


def test_a_closed_stdout_is_one_line_and_quiet_runs_need_none(tmp_path):
    """``rwhe calibrate DIR >&-`` (Python's stdout is then None) was an internal error."""
    def closed(*args):
        return subprocess.run(["bash", "-c", 'exec "$@" >&-', "rwhe", sys.executable, "-m",
                               "rwhe_graph.app.cli", *map(str, args)], text=True,
                              capture_output=True, timeout=180, env=hostile.environment())

    one_line(closed("calibrate", SAMPLE, "--method", "c2"), "stdout", "closed (>&-)")
    proc = closed("calibrate", SAMPLE, "--method", "c2", "-q", "-o", tmp_path / "r.json")
    assert proc.returncode == 0 and (tmp_path / "r.json").is_file(), proc.stderr


def test_a_recording_into_a_pipe_closed_early_is_one_line():
    """``rwhe calibrate DIR --stdout | head -c 10`` gave five lines of a broken pipe (and,
    as a pipe takes part of a large write, could lose the rest without a word)."""
    proc = subprocess.Popen([sys.executable, "-m", "rwhe_graph.app.cli", "calibrate", SAMPLE,
                             "--method", "c2", "--stdout"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=hostile.environment())
    os.read(proc.stdout.fileno(), 10)
    proc.stdout.close()
    try:
        _, err = proc.communicate(timeout=180)
    except subprocess.TimeoutExpired:  # rerun's stdout sink waited for ever
        proc.kill()
        proc.communicate()
        pytest.fail("no answer after 180 s")
    error_line(proc.returncode, err.decode(), "--stdout", "Broken pipe")


# -- item 5: start-up ---------------------------------------------------------------------

def test_too_little_address_space_to_start_is_one_line():
    """``ulimit -v 600000``: an ImportError traceback (pyarrow, OpenBLAS), exit 1; a little
    more ended in a segmentation fault."""
    for kib in (600_000, 900_000):
        proc = hostile.rwhe("calibrate", SAMPLE, "-q", rlimits={"AS": kib * 1024}, timeout=60)
        one_line(proc, "ulimit -v", f"{kib} KiB")


def _loaded(pid: int) -> bool:
    """The process has begun its own work (numpy is loaded once the guard is in place)."""
    try:
        with open(f"/proc/{pid}/maps") as fh:
            return "numpy" in fh.read()
    except OSError:
        return True


def _finished(code, lines, output: Path) -> bool:
    """The run ended with its output complete and no line: exit 0, or killed by the
    SIGINT itself once the interpreter tore its handlers down after the run (a window of
    milliseconds after the last output is published, seen under load; the last at-exit
    hook blocks SIGINT, but what Python does after it is beyond rwhe)."""
    if lines or code not in (0, -signal.SIGINT) or not output.is_file():
        return False
    json.loads(output.read_text())  # whole: published by one rename
    return True


def test_ctrl_c_at_any_moment_is_one_line_and_130(tmp_path):
    """A SIGINT 0.6-0.7 s after the start (2 of 50 tries) gave a KeyboardInterrupt traceback
    of 6 to 40 lines: from the moment rwhe's code runs, every moment of a run."""
    failures = []
    for k in range(10):  # 0 to 2.6 s after rwhe's code starts: the whole run
        out = tmp_path / f"run{k}"
        out.mkdir()
        proc = subprocess.Popen([sys.executable, "-m", "rwhe_graph.app.cli", "calibrate",
                                 SAMPLE, "-q", "-o", out / "r.json"], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, env=hostile.environment())
        deadline = time.time() + 30
        while not _loaded(proc.pid) and time.time() < deadline:
            time.sleep(0.005)
        time.sleep(0.29 * k)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
        lines = [line for line in err.splitlines() if line.strip()]
        # Done (a signal during the interpreter's own teardown ends it by SIGINT: the
        # outputs are complete and published by then; see _finished).
        finished = _finished(proc.returncode, lines, out / "r.json")
        if not finished and (proc.returncode != 130 or lines != ["rwhe: error: interrupted"]
                             or list(out.iterdir())):
            failures.append((k, proc.returncode, err[-500:]))
    assert not failures, failures


def test_ctrl_c_while_the_jobs_of_calibrate_many_start_is_one_line(tmp_path):
    """Ctrl-C while a local Dask cluster started or stopped printed 30-120 lines of its
    nannies' tracebacks around the one line: local jobs now run on the process pool."""
    fleet = tmp_path / "fleet"
    for name in "abc":
        pose_only(fleet / name, seed=3)
    failures = []
    for k, delay in enumerate((0.0, 0.3, 0.8)):
        proc = subprocess.Popen([sys.executable, "-m", "rwhe_graph.app.cli", "calibrate-many",
                                 fleet, "--output-dir", tmp_path / f"out{k}", "--jobs", "2",
                                 "-q"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                text=True, env=hostile.environment())
        deadline = time.time() + 30
        while not _loaded(proc.pid) and time.time() < deadline:
            time.sleep(0.005)
        time.sleep(delay)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
        lines = [line for line in err.splitlines() if line.strip()]
        done = _finished(proc.returncode, lines, tmp_path / f"out{k}" / "summary.json")
        if not done and (proc.returncode != 130 or lines != ["rwhe: error: interrupted"]):
            failures.append((delay, proc.returncode, err[-500:]))
    assert not failures, failures


@pytest.mark.parametrize("code, needle", [
    (28, "free space"), (27, "ulimit -f"), (32, "reads everything"), (24, "ulimit -n"),
    (13, "permissions"), (30, "read-only"), (12, "free memory")])
def test_every_os_error_names_its_fix(code, needle):
    """The messages the CLI gives for what the system refuses (EACCES cannot be made as
    root, where these tests may run, so each is checked here too)."""
    import errno

    from rwhe_graph.io import oserrors

    message = oserrors.describe(OSError(code, os.strerror(code)), "out.json")
    assert message.startswith(f"out.json: cannot write ({os.strerror(code)}); "), message
    assert needle in message and errno.errorcode[code]

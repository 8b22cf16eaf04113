"""Independent jobs on Dask: rwhe experiment and rwhe calibrate-many (rwhe_graph/app/jobs.py).

One 2-worker LocalCluster (127.0.0.1, no dashboard) serves the module; runs through it
use --scheduler, and one subprocess run per command starts its own default cluster.
"""

import csv
import io
import json
import socket
import subprocess
import sys

import pytest
from conftest import run_cli

from rwhe_graph.app import experiment
from rwhe_graph.app.jobs import Failed, runner
from rwhe_graph.io.readers import native
from rwhe_graph.sim.simulate import shah_protocol

distributed = pytest.importorskip("distributed")

TINY = ("--datasets", "I", "--n-eta", "2", "--trials", "2", "--stops", "10")


@pytest.fixture(scope="module")
def scheduler():
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       host="127.0.0.1", dashboard_address=None,
                                       silence_logs=50)
    try:
        yield cluster.scheduler_address
    finally:
        cluster.close()


call = run_cli


def run(*args):
    return subprocess.run([sys.executable, "-m", "rwhe_graph.app.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=300)


def without_timing(text: str) -> str:
    """A CSV with its time_s column (a measurement, not a result) blanked."""
    rows = list(csv.reader(io.StringIO(text)))
    k = rows[0].index("time_s")
    return "\n".join(",".join(r[:k] + r[k + 1:]) for r in rows)


def strip_timing(doc):
    if isinstance(doc, dict):
        return {k: strip_timing(v) for k, v in doc.items() if k not in ("timing_s", "time_s")}
    if isinstance(doc, list):
        return [strip_timing(v) for v in doc]
    return doc


# -- rwhe experiment -------------------------------------------------------------------

def test_experiment_on_a_cluster_writes_the_serial_csv(tmp_path, scheduler):
    serial, cluster, local = tmp_path / "serial", tmp_path / "cluster", tmp_path / "local"
    code, _, err = call("experiment", "shah", *TINY, "--workers", "1", "--output-dir", serial,
                        "-q")
    assert code == 0, err
    code, _, err = call("experiment", "shah", *TINY, "--scheduler", scheduler,
                        "--output-dir", cluster, "-q")
    assert code == 0, err
    # The default: a LocalCluster of its own, 2 workers, in a fresh process.
    proc = run("experiment", "shah", *TINY, "--workers", "2", "--output-dir", local, "-q")
    assert proc.returncode == 0, proc.stderr
    want = (serial / "shah_trials.csv").read_text()
    assert len(want.splitlines()) == 1 + 2 * 2 * len(experiment.METHODS)
    for folder in (cluster, local):
        got = (folder / "shah_trials.csv").read_text()
        assert without_timing(got) == without_timing(want)  # byte for byte but the timings


def test_a_job_that_raises_does_not_lose_the_others(scheduler):
    good = experiment.trial_jobs(("I",), n_eta=1, trials=2, n_stops=8, methods=("shah",))
    bad = ("no such dataset", 0.1, 0, 8, ("shah",))  # run_trial raises ValueError
    jobs = [good[0], bad, good[1]]
    with runner(1) as serial:
        want = serial.map(experiment.run_trial, jobs)
    assert isinstance(want[1], Failed) and "ValueError" in want[1].error
    assert not isinstance(want[0], Failed) and not isinstance(want[2], Failed)
    with runner(2, backend="processes") as pool:
        assert strip_timing(pool.map(experiment.run_trial, jobs)) == strip_timing(want)
    done = []
    with runner(scheduler=scheduler) as cluster:
        assert cluster.kind == "dask"
        got = cluster.map(experiment.run_trial, jobs, progress=lambda k, n: done.append(k))
    assert strip_timing(got) == strip_timing(want) and done == [1, 2, 3]
    rows = experiment.failed_rows(bad, want[1].error)
    assert rows[0]["error"].startswith("trial failed: ValueError")


# -- rwhe calibrate-many -----------------------------------------------------------------

@pytest.fixture
def fleet(tmp_path):
    """Two small simulated cells and a broken one."""
    root = tmp_path / "fleet"
    root.mkdir()
    native.write(shah_protocol(12, eta=0.01, translation_scale=1000, seed=1), root / "cell_a")
    native.write(shah_protocol(15, eta=0.02, translation_scale=1, seed=2), root / "cell_c")
    (root / "cell_b").mkdir()
    (root / "cell_b" / "dataset.json").write_text('{"stops": [')
    return root


def test_calibrate_many_survives_a_broken_dataset(tmp_path, fleet, scheduler):
    out = tmp_path / "out"
    proc = run("calibrate-many", fleet, "--output-dir", out, "--jobs", "2")  # own LocalCluster
    assert proc.returncode == 1, proc.stderr
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*")) == [
        "cell_a", "cell_a/result.json", "cell_c", "cell_c/result.json", "summary.csv",
        "summary.json"]
    rows = list(csv.DictReader((out / "summary.csv").open()))
    assert [(r["dataset"], r["status"]) for r in rows] == [
        ("cell_a", "ok"), ("cell_b", "error"), ("cell_c", "ok")]
    assert "dataset.json" in rows[1]["error"] and "JSON" in rows[1]["error"]
    assert rows[1]["error"] in proc.stderr and "1 of 3 dataset(s) failed" in proc.stderr
    assert rows[0]["method"] == "c2-separable" and float(rows[0]["e_R2_deg"]) > 0
    doc = json.loads((out / "summary.json").read_text())
    assert [d["result"] for d in doc["datasets"]] == ["cell_a/result.json", None,
                                                      "cell_c/result.json"]
    result = json.loads((out / "cell_a" / "result.json").read_text())
    assert result["method"] == "c2-separable" and len(result["camera_T_hand"]) == 1

    # Serially, and on an existing cluster: the same results and summary.
    for how in (("--jobs", "1"), ("--scheduler", scheduler)):
        again = tmp_path / how[0].strip("-")
        code, stdout, err = call("calibrate-many", fleet, "--output-dir", again, *how)
        assert code == 1 and "cell_b" in err and "cell_a" in stdout
        for name in ("cell_a", "cell_c"):
            assert strip_timing(json.loads((again / name / "result.json").read_text())) == \
                strip_timing(json.loads((out / name / "result.json").read_text()))
        assert strip_timing(json.loads((again / "summary.json").read_text())["datasets"]) == \
            strip_timing(doc["datasets"])


def test_calibrate_many_all_ok_and_method(tmp_path, fleet):
    import shutil

    shutil.rmtree(fleet / "cell_b")
    out = tmp_path / "out"
    code, stdout, err = call("calibrate-many", fleet, "--output-dir", out, "--method", "c2",
                             "--jobs", "1", "-q")
    assert code == 0 and stdout == "" and err == ""
    rows = list(csv.DictReader((out / "summary.csv").open()))
    assert [r["method"] for r in rows] == ["c2", "c2"] and {r["status"] for r in rows} == {"ok"}


@pytest.mark.parametrize("args, message, into_fleet", [
    (("--method", "c2", "--geodesic-sigmas", "1", "1"), "--geodesic-sigmas applies to", False),
    (("--jobs", "0"), "--jobs", False),
    ((), "holds a dataset", True),  # OUT/cell_a/result.json would be in a dataset
])
def test_calibrate_many_bad_arguments_write_nothing(tmp_path, fleet, args, message, into_fleet):
    out = fleet if into_fleet else tmp_path / "out"
    before = sorted(fleet.rglob("*"))
    code, _, err = call("calibrate-many", fleet, "--output-dir", out, "--jobs", "1", *args)
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
    assert sorted(fleet.rglob("*")) == before and (into_fleet or not out.exists())


# -- --scheduler: no Dask, no scheduler --------------------------------------------------

def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("command", ["experiment", "calibrate-many"])
def test_scheduler_without_dask_is_one_clear_line(tmp_path, fleet, monkeypatch, command):
    for name in ("distributed", "distributed.comm", "distributed.comm.addressing"):
        monkeypatch.setitem(sys.modules, name, None)  # import distributed -> ImportError
    out = tmp_path / "out"
    head = ("experiment", "shah", *TINY) if command == "experiment" else (command, fleet)
    code, stdout, err = call(*head, "--output-dir", out, "--scheduler", "tcp://127.0.0.1:8786")
    assert code == 2 and stdout == ""
    assert err.count("\n") == 1 and "--scheduler needs dask.distributed" in err
    assert "pip install 'rwhe-graph[dask]'" in err and not out.exists()
    with runner(2) as local:  # without --scheduler: the process pool
        assert local.kind == "processes"


@pytest.mark.parametrize("address, message", [
    (None, "cannot connect"), ("tcp://127.0.0.1:notaport", "not a scheduler address"),
    ("udp://127.0.0.1:1", "not a scheduler address")])
def test_scheduler_unreachable_is_one_clear_line(tmp_path, fleet, address, message):
    import dask

    address = address or f"tcp://127.0.0.1:{_free_port()}"
    out = tmp_path / "out"
    for head in (("experiment", "shah", *TINY), ("calibrate-many", fleet)):
        with dask.config.set({"distributed.comm.timeouts.connect": "2s"}):
            code, stdout, err = call(*head, "--output-dir", out, "--scheduler", address)
        assert code == 2 and stdout == "" and not out.exists()
        assert err.count("\n") == 1 and err.startswith(f"rwhe: error: --scheduler {address}: ")
        assert message in err


def test_an_interrupted_process_pool_drops_the_jobs_not_started():
    """A Ctrl-C inside the runner (as the one deferred while the workers fork is raised
    right after submit): the pool stops its workers and the queued jobs are dropped, not
    run to the end."""
    import time

    start = time.perf_counter()
    with pytest.raises(KeyboardInterrupt):
        with runner(workers=2, backend="processes") as run:
            futures = list(run.pool.submit_all(time.sleep, [(0.3,)] * 20))
            raise KeyboardInterrupt
    assert all(f.done() for f in futures)
    ran = sum(not f.cancelled() and f.exception() is None for f in futures)
    assert ran < 10 and time.perf_counter() - start < 2.5, ran

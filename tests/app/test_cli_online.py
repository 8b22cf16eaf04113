"""`rwhe calibrate --online` and `rwhe suggest` end to end, through subprocess."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import gtsam
import numpy as np
import pytest

from rwhe_graph import calibrate, load_dataset


def _run(*args):
    return subprocess.run([sys.executable, "-m", "rwhe_graph.app.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=300)


def _rrd_entities(path):
    rerun = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    proc = subprocess.run([rerun, "rrd", "print", str(path)], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


@pytest.fixture(scope="module")
def collected(tmp_path_factory):
    """14 rendered stops with a noisy robot (the joint method's case)."""
    from rwhe_graph.sim.simulate import RenderConfig, write_rendered

    folder = tmp_path_factory.mktemp("online")
    write_rendered(RenderConfig(n_stops=14, image_size=(480, 360), robot_rotation_noise_deg=0.05,
                                robot_translation_noise_mm=0.5, seed=3), folder)
    return folder


def test_online_replay_writes_each_stop_and_ends_at_the_batch_joint(collected, tmp_path):
    out, rrd = tmp_path / "result.json", tmp_path / "online.rrd"
    proc = _run("calibrate", collected, "--online", "-o", out, "--rerun", rrd)
    assert proc.returncode == 0, proc.stderr
    assert "stop 0: waiting" in proc.stderr and "started at stop 9" in proc.stderr
    doc = json.loads(out.read_text())
    assert doc["method"] == "joint" and len(doc["online"]) == 14
    assert doc["online_mode"]["started_at"] == 9
    assert all("sigma" not in u for u in doc["online"][:9])
    sigmas = [u["sigma"]["Z0"] for u in doc["online"][9:]]
    assert len(sigmas) == 5 and all(len(s) == 6 for s in sigmas)
    # More stops, less doubt (the noise levels are held from the start).
    assert np.all(np.diff([np.prod(s) for s in sigmas]) < 0)
    # The final estimate is the batch joint's under the levels the online mode held.
    options = doc["online_mode"]["batch_options"]
    options["robot_noise"] = tuple(options["robot_noise"])
    batch = calibrate(load_dataset(collected), "joint", **options)
    for mine, theirs in ((doc["world_T_base"], batch.X), (doc["camera_T_hand"][0], batch.Z[0])):
        diff = gtsam.Pose3.Logmap(gtsam.Pose3(np.linalg.inv(theirs) @ np.asarray(mine)))
        assert np.abs(diff).max() < 1e-6, diff
    entities = _rrd_entities(rrd)
    assert "/online/sigma/Z0/rotation_deg" in entities and "/online/log" in entities


def test_online_refuses_what_it_does_not_do(collected):
    proc = _run("calibrate", collected, "--online", "--method", "c2")
    assert proc.returncode == 2 and "--online runs the joint method" in proc.stderr
    proc = _run("calibrate", collected, "--window", "5")
    assert proc.returncode == 2 and "apply to --online only" in proc.stderr
    # Flags alone decide these: refused before the dataset is read (none here at all).
    for flags, needle in ((["--online", "--method", "rp1"], "--online runs the joint method"),
                          (["--online", "--start", "identity"], "starts from the closed form"),
                          (["--window", "5"], "apply to --online only")):
        proc = _run("calibrate", collected.parent / "no-such-dataset", *flags)
        assert proc.returncode == 2 and needle in proc.stderr, proc.stderr


def test_suggest_ranks_a_candidates_file_either_way(collected, tmp_path):
    problem = load_dataset(collected)
    stops = problem.stops
    # Candidates: the dataset's own poses (seen), and one turned away from the board.
    away = stops[0].hand_T_base.copy()
    away[:3, :3] = away[:3, :3] @ np.diag([1.0, -1.0, -1.0])
    hand = [s.hand_T_base for s in stops[:6]] + [away]
    (tmp_path / "hand.json").write_text(json.dumps({"hand_T_base": [h.tolist() for h in hand]}))
    (tmp_path / "base.json").write_text(json.dumps(
        {"base_T_hand": [np.linalg.inv(h).tolist() for h in hand]}))
    orders = []
    for name in ("hand", "base"):
        out = tmp_path / f"order_{name}.json"
        proc = _run("suggest", collected, "--candidates", tmp_path / f"{name}.json",
                    "--count", 3, "-o", out, *(["--rerun", tmp_path / "s.rrd"]
                                               if name == "hand" else []))
        assert proc.returncode == 0, proc.stderr
        doc = json.loads(out.read_text())
        assert len(doc["order"]) == 3 and len(doc["expected_sigma"]) == 3
        assert 6 not in doc["order"] and doc["first_gain"][6] == 0 and doc["visible"][6] == []
        # Each pick lowers the expected sigma of X.
        x = [np.prod(doc["current_sigma"]["X"])] + [np.prod(s["X"])
                                                     for s in doc["expected_sigma"]]
        assert np.all(np.diff(x) < 0)
        orders.append(doc["order"])
    assert orders[0] == orders[1] and "pick 1: candidate" in proc.stdout
    assert "/suggest/candidates" in _rrd_entities(tmp_path / "s.rrd")


def test_suggest_samples_candidates_and_refuses_bad_files(collected, tmp_path):
    out = tmp_path / "order.json"
    proc = _run("suggest", collected, "--count", 2, "--samples", 12, "-o", out)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(out.read_text())
    assert len(doc["candidates"]["hand_T_base"]) == 12 and len(doc["order"]) == 2
    (tmp_path / "bad.json").write_text('{"poses": []}')
    proc = _run("suggest", collected, "--candidates", tmp_path / "bad.json")
    assert proc.returncode == 2 and "hand_T_base" in proc.stderr
    # The candidates file is an input: -o onto it is refused before any work, untouched.
    proc = _run("suggest", collected, "--candidates", tmp_path / "bad.json", "-o",
                tmp_path / "bad.json")
    assert proc.returncode == 2 and "input" in proc.stderr
    assert (tmp_path / "bad.json").read_text() == '{"poses": []}'
    (tmp_path / "broken.json").write_text('{"hand_T_base": [')
    proc = _run("suggest", collected, "--candidates", tmp_path / "broken.json")
    assert proc.returncode == 2 and "broken.json" in proc.stderr and "JSON" in proc.stderr

"""The CLI end to end, through subprocess (like a user)."""

import json
import subprocess
import sys

import numpy as np

from conftest import SAMPLE


def _run(*args):
    return subprocess.run([sys.executable, "-m", "rwhe_graph.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=300)


def test_calibrate_sample_writes_result(tmp_path):
    out = tmp_path / "result.json"
    proc = _run("calibrate", SAMPLE, "--method", "c1", "--output", out)
    assert proc.returncode == 0, proc.stderr
    assert "world_T_base (X)" in proc.stdout and "camera_T_hand (Z) camera1" in proc.stdout
    doc = json.loads(out.read_text())
    gt = json.loads((SAMPLE / "ground_truth.json").read_text())
    assert np.abs(np.asarray(doc["world_T_base"])[:3, 3] - np.asarray(gt["world_T_base"])[:3, 3]
                  ).max() < 3.0


def test_simulate_then_calibrate(tmp_path):
    proc = _run("simulate", "shah", tmp_path / "shah", "--eta", "0.02", "--translation-scale",
                "1000", "--seed", "4")
    assert proc.returncode == 0, proc.stderr
    out = tmp_path / "r.json"
    proc = _run("calibrate", tmp_path / "shah", "--method", "c2", "-o", out, "-q")
    assert proc.returncode == 0 and proc.stdout == ""
    assert json.loads(out.read_text())["metrics"]["ground_truth"]["X"]["angle_deg"] < 2


def test_simulate_refuses_non_empty_folder(tmp_path):
    (tmp_path / "x").write_text("keep me")
    proc = _run("simulate", "shah", tmp_path)
    assert proc.returncode == 2 and "not empty" in proc.stderr
    assert (tmp_path / "x").read_text() == "keep me"

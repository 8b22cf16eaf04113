"""The CLI end to end, through subprocess (like a user)."""

import json
import subprocess
import sys

import numpy as np
from conftest import SAMPLE


def _run(*args):
    return subprocess.run([sys.executable, "-m", "rwhe_graph.app.cli", *map(str, args)],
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


def test_version():
    from rwhe_graph import __version__

    proc = _run("--version")
    assert proc.returncode == 0 and proc.stdout.strip() == f"rwhe {__version__}"


def test_help_lists_every_method_and_metric_units():
    from rwhe_graph.diagnostics.metrics import UNITS
    from rwhe_graph.methods import METHODS

    text = _run("calibrate", "--help").stdout
    for name in METHODS:
        assert f"  {name}" in text
    for name in UNITS:
        assert name in text
    assert "--save" in text and "--connect" in text and "--stdout" in text  # rerun's own flags
    assert "pixels" in text and "dataset units" in text


def test_method_option_for_another_method_is_refused(tmp_path):
    proc = _run("calibrate", SAMPLE, "--method", "c2", "--geodesic-sigmas", "1", "2")
    assert proc.returncode == 2 and "--geodesic-sigmas applies to geodesic, not c2" in proc.stderr


def test_two_recording_targets_are_refused(tmp_path):
    proc = _run("calibrate", SAMPLE, "--rerun", tmp_path / "a.rrd", "--stdout")
    assert proc.returncode == 2 and "one place for the recording" in proc.stderr
    assert not (tmp_path / "a.rrd").exists()


def test_recording_to_stdout_is_a_valid_rrd(tmp_path):
    """--stdout streams the recording; the summary moves to stderr so stdout stays an rrd."""
    import shutil
    from pathlib import Path

    proc = subprocess.run([sys.executable, "-m", "rwhe_graph.app.cli", "calibrate", str(SAMPLE),
                           "--method", "c2", "--stdout"], capture_output=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert b"world_T_base (X)" in proc.stderr and b"world_T_base" not in proc.stdout[:4]
    (tmp_path / "out.rrd").write_bytes(proc.stdout)
    rerun = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    check = subprocess.run([rerun, "rrd", "verify", str(tmp_path / "out.rrd")],
                           capture_output=True, text=True, timeout=120)
    assert check.returncode == 0, check.stderr


def test_save_flag_writes_the_recording(tmp_path):
    out = tmp_path / "s.rrd"
    proc = _run("calibrate", SAMPLE, "--method", "c2", "--save", out, "-q")
    assert proc.returncode == 0, proc.stderr
    assert out.stat().st_size > 100_000 and proc.stdout == ""


def test_compare_writes_nothing_without_output_dir(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "rwhe_graph.app.cli", "compare", str(SAMPLE),
                           "--methods", "c2", "-q"], capture_output=True, text=True,
                          timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "c2" in proc.stdout and list(tmp_path.iterdir()) == []

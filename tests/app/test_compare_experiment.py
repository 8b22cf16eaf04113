import csv
import json
import subprocess
import sys

from conftest import SAMPLE

from rwhe_graph.app import experiment
from rwhe_graph.app.compare import compare, format_table
from rwhe_graph.sim.simulate import shah_protocol


def _run(*args):
    return subprocess.run([sys.executable, "-m", "rwhe_graph.app.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=600)


def test_compare_sample_writes_table_csv_json(tmp_path):
    proc = _run("compare", SAMPLE, "--output-dir", tmp_path, "-q")
    assert proc.returncode == 0, proc.stderr
    for col in ("time_s", "e_R1", "e_R2_deg", "e_t", "e_C", "rae", "rmse_px_camera1", "gt_X_deg"):
        assert col in proc.stdout
    rows = list(csv.DictReader((tmp_path / "compare.csv").open()))
    # Two cameras: the paper's own methods only (it runs the baselines on one camera).
    assert [r["method"] for r in rows] == ["c1", "c2", "geodesic", "c1-separable",
                                           "c2-separable", "rp1", "rp2", "joint"]
    doc = json.loads((tmp_path / "compare.json").read_text())
    assert len(doc["results"]) == 8 and doc["results"][5]["method"] == "rp1"


def test_compare_single_camera_pose_only_runs_baselines():
    rows, _ = compare(shah_protocol(12, eta=0.01, translation_scale=1000, seed=1))
    methods = [r["method"] for r in rows]
    assert "shah" in methods and "zhuang" in methods and "rp1" not in methods
    assert all("error" not in r for r in rows)
    assert "li-kronecker" in format_table(rows)


def test_experiment_small_run_and_plots(tmp_path):
    rows = experiment.run(datasets=("I",), n_eta=2, trials=2, workers=2)
    assert len(rows) == 2 * 2 * len(experiment.METHODS)
    assert all("error" not in r for r in rows)
    files = experiment.plot(rows, tmp_path)
    assert len(files) == 4 and all((tmp_path / f.split("/")[-1]).stat().st_size > 1000
                                   for f in files)


def test_experiment_cli(tmp_path):
    proc = _run("experiment", "shah", "--output-dir", tmp_path, "--n-eta", "1", "--trials", "1",
                "--workers", "1", "-q")
    assert proc.returncode == 0, proc.stderr
    assert "Simulated Dataset II" in proc.stdout
    assert len(list(csv.DictReader((tmp_path / "shah_trials.csv").open()))) == 2 * len(
        experiment.METHODS)


def test_etas_match_the_paper():
    values = experiment.etas()
    assert len(values) == 19 and values[0] > 0 and abs(values[-1] - 0.25) < 1e-12

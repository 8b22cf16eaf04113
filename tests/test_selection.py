"""The default's choice by held-out stops (rwhe_graph.selection)."""

import json

import numpy as np
import pytest
from conftest import SHARED_DATASETS, run_cli

from rwhe_graph import calibrate
from rwhe_graph.diagnostics.heldout import HeldOut, Score
from rwhe_graph.selection import MIN_T, choose, paired_statistic
from rwhe_graph.sim.simulate import corner_problem


def _score(method, observed):
    held = tuple(HeldOut(i, "camera0", float(v), None, 10) for i, v in enumerate(observed))
    return Score(method, [float(np.sqrt(np.mean(np.square(observed))))], [None], held)


def test_a_clear_win_switches_and_noise_does_not():
    rng = np.random.default_rng(0)
    joint = rng.uniform(1.0, 1.4, 30)
    clearly = _score("rp2", 0.7 * joint)
    noisy = _score("rp2", joint * rng.uniform(0.8, 1.2, 30))
    assert choose({"joint": _score("joint", joint), "rp2": clearly}, "joint", 5).method == "rp2"
    kept = choose({"joint": _score("joint", joint), "rp2": noisy}, "joint", 5)
    assert kept.method == "joint" and not kept.switched
    assert paired_statistic(_score("joint", joint), clearly) > MIN_T


def test_a_failed_default_gives_way_to_the_best_that_did_not_fail():
    failed = Score("joint", [None], [None], failed="too few stops")
    chosen = choose({"joint": failed, "rp1": _score("rp1", [1.0, 1.1, 0.9]),
                     "shah": _score("shah", [2.0, 2.1, 1.9])}, "joint", 5)
    assert chosen.method == "rp1" and "could not be cross-validated" in chosen.reason


@pytest.mark.parametrize("seed", [0, 1])
def test_random_robot_noise_keeps_the_joint_method(seed):
    """Where the robot's error is random per stop the joint method is the most accurate,
    and the default keeps it (benchmarks/README.md: 20 of 20 seeds)."""
    problem = corner_problem(1, seed=seed, n_stops=16, robot_rotation_noise_deg=0.1,
                             robot_translation_noise_mm=1.0)
    result = calibrate(problem)
    assert result.method == "joint" and not result.selection.switched
    # No evidence of a systematic error; only the caveat that poses alone cannot exclude it.
    assert not any("looks systematic" in w for w in result.warnings)
    assert any("taken as random" in w for w in result.warnings)
    doc = result.to_json()
    assert doc["selection"]["method"] == "joint" and set(doc["selection"]["candidates"]) == {
        "joint", "rp2", "rp1", "c2-separable", "shah"}


def test_a_named_method_skips_the_choice():
    problem = corner_problem(1, seed=2, n_stops=12)
    assert calibrate(problem, "joint").selection is None
    assert calibrate(problem, select=False).selection is None


def test_too_few_stops_to_hold_out_keep_the_joint_method():
    result = calibrate(corner_problem(1, seed=2, n_stops=5))
    assert result.selection is None and result.method == "joint"


@pytest.mark.skipif(not (SHARED_DATASETS / "rwhe_kuka_2").exists(), reason="no shared sets")
def test_the_summary_and_the_file_say_what_auto_chose(tmp_path):
    out = tmp_path / "r.json"
    code, text, _ = run_cli("calibrate", SHARED_DATASETS / "rwhe_kuka_2", "-o", out)
    assert code == 0 and "auto chose rp2" in text and "systematic" in text
    doc = json.loads(out.read_text())
    assert doc["method"] == "rp2" and doc["selection"]["switched"]
    assert doc["systematic"]["systematic"] and "widened" in doc["covariance"]["basis"]

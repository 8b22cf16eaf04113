"""The test of the robot's error against its configuration, without joint readings."""

import numpy as np
import pytest
from conftest import SHARED_DATASETS

from rwhe_graph import calibrate
from rwhe_graph.diagnostics.systematic import corrections, structure_of, warning
from rwhe_graph.sim.faults import configuration_error
from rwhe_graph.sim.simulate import corner_problem


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_robot_noise_is_not_called_systematic(seed):
    problem = corner_problem(1, seed=seed, n_stops=20, robot_rotation_noise_deg=0.05,
                             robot_translation_noise_mm=0.5)
    for method in ("joint", "rp2"):
        result = calibrate(problem, method, covariance=False)
        found = structure_of(result.problem, result.X, result.Z)
        assert not found.systematic, (method, found)
        assert warning(found, None, "mm") is None


@pytest.mark.parametrize("seed", [0, 3])
def test_an_error_that_follows_the_hand_is_found(seed):
    problem = configuration_error(corner_problem(1, seed=seed, n_stops=24), 1.0, 10.0,
                                  np.random.default_rng(seed))
    result = calibrate(problem, "rp1", covariance=False)
    found = structure_of(result.problem, result.X, result.Z)
    assert found.systematic and max(found.r2) > 0.8, found
    assert "systematic" in warning(found, None, "mm") and "joints" in warning(found, None, "mm")


def test_corrections_are_zero_through_the_truth_without_noise():
    problem = corner_problem(1, seed=2, n_stops=8, pixel_noise=0.0)
    X, Zs = problem.mount.truth(problem.ground_truth)
    assert max(np.abs(xi).max() for _, xi in corrections(problem, X, Zs)) < 1e-3


def test_too_few_stops_are_not_tested():
    problem = corner_problem(1, seed=2, n_stops=8)
    X, Zs = problem.mount.truth(problem.ground_truth)
    assert not structure_of(problem, X, Zs).systematic


@pytest.mark.skipif(not (SHARED_DATASETS / "rwhe_kuka_2").exists(), reason="no shared sets")
def test_the_real_kuka_arm_errs_systematically():
    result = calibrate(SHARED_DATASETS / "rwhe_kuka_2", "rp1", covariance=False)
    found = structure_of(result.problem, result.X, result.Z)
    assert found.systematic and max(found.r2) > 0.9, found

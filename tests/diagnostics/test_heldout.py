"""Held-out stops: folds, training problems, and predictions through the reported poses."""

import numpy as np
import pytest

from rwhe_graph.diagnostics.heldout import (
    MIN_TRAINING,
    Fit,
    cross_validate,
    folds_of,
    predict,
    training_problem,
)
from rwhe_graph.errors import CalibrationError
from rwhe_graph.selection import fold_fit
from rwhe_graph.sim.simulate import corner_problem


@pytest.mark.parametrize("n", [7, 8, 12, 20, 28, 100])
def test_every_stop_is_held_out_once_and_training_sets_keep_enough(n):
    folds = folds_of(n)
    held = sorted(i for fold in folds for i in fold)
    assert held == list(range(n))
    assert all(n - len(fold) >= MIN_TRAINING for fold in folds)
    assert folds_of(n, seed=1) != folds or n <= 7  # a seeded shuffle, not a stretch
    assert folds_of(n) == folds  # and repeatable


def test_too_few_stops_to_hold_any_out_are_refused():
    with pytest.raises(CalibrationError, match="too few to hold any out"):
        folds_of(MIN_TRAINING)


def test_the_truth_predicts_held_out_corners_to_the_pixel_noise():
    """Through the true X, Z and intrinsics the held-out corners miss by the corners' own
    noise (0.3 px per coordinate: 0.42 px per corner), and the prediction says so."""
    problem = corner_problem(1, seed=3, n_stops=12)
    X, Zs = problem.mount.truth(problem.ground_truth)
    gt = problem.ground_truth["intrinsics"][0]
    fit = Fit(X, Zs, [(np.asarray(gt["K"]), np.asarray(gt["dist"]))], [0.3 * np.sqrt(2)])
    held = predict(problem, fit, list(range(12)))
    observed = np.sqrt(np.mean([h.observed_px ** 2 for h in held]))
    assert len(held) == 12 and abs(observed / (0.3 * np.sqrt(2)) - 1) < 0.1
    assert all(h.predicted_px == pytest.approx(0.3 * np.sqrt(2)) for h in held)


def test_training_problems_estimate_the_intrinsics_from_their_own_stops():
    problem = corner_problem(1, seed=4, n_stops=12)
    train = training_problem(problem, list(range(8)))
    assert len(train.stops) == 8 and train.ground_truth is None
    K_all, K_train = problem.cameras[0].K, train.cameras[0].K
    assert not np.allclose(K_all, K_train) and np.allclose(K_all, K_train, rtol=0.02)
    assert train.cameras[0].intrinsics_from == "calibrateCamera"


def test_cross_validation_scores_each_method_on_the_same_folds():
    problem = corner_problem(1, seed=5, n_stops=14, robot_rotation_noise_deg=0.05,
                             robot_translation_noise_mm=0.5)
    scores = cross_validate(problem, ["rp1", "c2-separable"],
                            lambda train, m: fold_fit(train, m, covariance=True))
    stops = {m: sorted(h.stop for h in s.held_out) for m, s in scores.items()}
    assert stops["rp1"] == stops["c2-separable"] == list(range(14))
    for s in scores.values():
        assert s.failed is None and len(s.fits) == 5
        ratio = np.median(s.ratios())
        assert 0.5 < ratio < 2.0, (s.method, ratio)  # the predicted error is about right

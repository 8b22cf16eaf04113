"""A sigma is a claim: small seeded Monte Carlo checks of the paper methods' covariances.

Each trial draws a simulated problem with pixel and robot-pose noise, calibrates it and
tests the error of X and Z against its reported covariance: e^T S^-1 e within the
chi-square(6) 95% bound. benchmarks/trust.py coverage runs the long version (200 trials
per setting); these keep a few so that a covariance that ignores an error source (the
robot's noise for rp1, one variance for rotations and translations for c2) fails.
"""

import gtsam
import numpy as np
import pytest

from rwhe_graph import calibrate
from rwhe_graph.estimation.stats import chi2_quantile
from rwhe_graph.sim.simulate import corner_problem


def _nees(method, seeds):
    values = []
    for seed in seeds:
        problem = corner_problem(1, seed=seed, n_stops=12, robot_rotation_noise_deg=0.1,
                                 robot_translation_noise_mm=1.0)
        result = calibrate(problem, method)
        truths = [problem.ground_truth["world_T_base"], problem.ground_truth["camera_T_hand"][0]]
        for name, estimate, true in zip(("X", "Z0"), (result.X, result.Z[0]), truths):
            e = gtsam.Pose3.Logmap(gtsam.Pose3(np.asarray(true)).inverse()
                                   * gtsam.Pose3(estimate))
            values.append(float(e @ np.linalg.solve(result.covariance.blocks[name], e)))
    return np.array(values)


# 95% shares of X and Z over these seeds: c2 0.95, c2-separable 0.95, rp1 0.83, rp2 0.79;
# model-based pixel-only sigmas of rp1 / rp2 cover almost none of them (rp2: 0 of 20,
# median 170), c2-separable's two stages without the per-stop sandwich 0.75 (median 8.4).
@pytest.mark.parametrize("method,least", [("c2", 0.75), ("c2-separable", 0.8), ("rp1", 0.6),
                                          ("rp2", 0.6)])
def test_sigmas_cover_the_truth_under_robot_noise(method, least):
    nees = _nees(method, range(7000, 7010))
    inside = np.mean(nees <= chi2_quantile(0.95, 6))
    assert inside >= least, (method, inside, nees)
    # Sigmas inflated to be safe would pass the share: the median must stay near chi2(6)'s 5.3.
    assert 1.0 < np.median(nees) < 30.0, (method, np.median(nees))

"""The joint method's noise levels, estimated by variance components (Foerstner).

At the optimum with sigmas s_k, each group's whitened residuals e_k and redundancy
r_k = n_k - tr(Sigma A_k^T A_k) give s_k^2 <- s_k^2 e_k^T e_k / r_k; the graph is solved
again until they settle.  The robot's two groups can take the median of the per-stop
ratios (the robust stage), so that a few wrong stops cannot inflate them.
"""

from __future__ import annotations

import gtsam
import numpy as np

from ..estimation.estimates import NoiseLevels
from ..estimation.stats import chi2_quantile

VCE_MAX_ROUNDS = 20
VCE_TOLERANCE = 0.02
#: Variance components have also settled when a round moves X and every Z_d by less than
#: this share of their sigma and changes those sigmas by less than 1%: along the weakly
#: identified robot rotation / translation ridge the levels can creep for many rounds
#: without effect on the answer.
VCE_SETTLED_SIGMA = 0.02
VCE_SETTLED_CHANGE = 0.01
#: A group whose redundancy is below this share of its rows cannot resolve a smaller
#: sigma (the data do not see that noise): it is held where it is.
MIN_REDUNDANCY_SHARE = 0.05


def update_noise(noise: NoiseLevels, stats: dict, floors,
                 robust: bool = False) -> tuple[NoiseLevels, float]:
    """One variance-component step; returns the new levels and the largest relative change.

    ``stats``: :func:`~rwhe_graph.estimation.information.redundancy` of groups ("pixel", d) and
    ("rotation", i) / ("translation", i) per stop.  ``robust``: the robot's levels from
    the median of the per-stop ratios (a few bad stops cannot inflate them; the plain
    Foerstner step, the sums, after the outliers are out).
    """
    pixel, change = [], 0.0
    for d, old in enumerate(noise.pixel):
        s = stats.get(("pixel", d))
        if s is None or s["redundancy"] <= 0 or not noise.pixel_estimated:
            pixel.append(old)
            continue
        factor = np.sqrt(s["ee"] / s["redundancy"])
        pixel.append(old * factor)
        change = max(change, abs(factor - 1))
    robot = {"rotation": noise.robot_rotation, "translation": noise.robot_translation}
    if noise.robot_estimated:
        for part, floor in zip(("rotation", "translation"), floors):
            per_stop = [s for key, s in stats.items() if key[0] == part and s["redundancy"] > 0]
            if not per_stop:
                continue
            red = sum(s["redundancy"] for s in per_stop)
            share = red / sum(s["n"] for s in per_stop)
            if robust:
                # Scaled so that chi-square(3)-distributed ratios give 1.
                factor = float(np.median([s["ee"] / s["redundancy"] for s in per_stop])) \
                    * 3.0 / chi2_quantile(0.5, 3)
            else:
                factor = sum(s["ee"] for s in per_stop) / red
            if factor < 1 and share < MIN_REDUNDANCY_SHARE:
                continue
            new = max(robot[part] * np.sqrt(factor), floor)
            change = max(change, abs(new / robot[part] - 1))
            robot[part] = new
    return noise.replace(pixel=tuple(pixel), robot_rotation=robot["rotation"],
                         robot_translation=robot["translation"]), change


def state_of(pose_keys, values, cov):
    """X and each Z_d as one tangent vector, and their marginal sigmas."""
    vector = np.concatenate([gtsam.Pose3.Logmap(values.atPose3(k)) for k in pose_keys])
    sigma = np.concatenate([np.sqrt(np.diag(cov.block(k))) for k in pose_keys])
    return vector, sigma


def settled(before, after) -> bool:
    """Whether a round moved X and the Z_d by less than :data:`VCE_SETTLED_SIGMA` of their
    sigma and changed those sigmas by less than :data:`VCE_SETTLED_CHANGE`."""
    moved = np.max(np.abs(after[0] - before[0]) / after[1])
    return moved < VCE_SETTLED_SIGMA and \
        np.max(np.abs(after[1] / before[1] - 1)) < VCE_SETTLED_CHANGE

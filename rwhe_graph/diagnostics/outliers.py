"""Screening any method's result for stops and images that do not fit the rest.

The joint method tests its own residuals (Baarda's test,
:mod:`rwhe_graph.methods.joint_outliers`); for the others each stop's reprojection RMSE
(where there are corners) or loop error is compared with the rest: above median + 5 MAD
(scaled to a sigma) it is flagged (benchmarks/README.md: how often it is right).
"""

from __future__ import annotations

import numpy as np

from ..estimation.estimates import Evidence, Outliers

#: How many robust sigmas (1.4826 MAD) above the median flag a stop.
MAD_FACTOR = 5.0


def _robust_outliers(values: dict) -> dict:
    """{key: (value, bound)} of the keys whose value exceeds median + MAD_FACTOR x MAD."""
    if len(values) < 4:
        return {}
    v = np.array(list(values.values()), dtype=float)
    median = np.median(v)
    mad = 1.4826 * np.median(np.abs(v - median))
    bound = median + MAD_FACTOR * max(mad, 1e-12 * max(abs(median), 1.0))
    return {k: (float(x), float(bound)) for k, x in values.items() if x > bound}


def screen(problem, metrics) -> Outliers:
    """The stops and images that stand out in the per-stop reprojection RMSE (images) and
    loop errors (stops) of ``metrics``; nothing is dropped."""
    images, stops, evidence = [], set(), []
    for cam, per_stop in zip(problem.camera_names, metrics.rrmse_per_stop_px):
        for i, (value, bound) in sorted(_robust_outliers(per_stop).items()):
            images.append((int(i), cam))
            evidence.append(Evidence(int(i), "reprojection RMSE vs the other images", value,
                                     bound, "pixels; median + 5 MAD of this camera's images",
                                     cam))
    for cam, per_stop in zip(problem.camera_names, metrics.loop_error_per_stop):
        for part, index, unit in (("rotation", 0, "deg"), ("translation", 1, problem.units)):
            values = {i: e[index] for i, e in per_stop.items()}
            for i, (value, bound) in sorted(_robust_outliers(values).items()):
                stops.add(int(i))
                evidence.append(Evidence(int(i), f"loop {part} error vs the other stops", value,
                                         bound, f"{unit}; median + 5 MAD of this camera's"
                                         " stops", cam))
    return Outliers(tuple(sorted(stops)), tuple(images), False, tuple(evidence))

"""The joint method's outlier tests: Baarda's test on every stop's prior and every image.

Each stop's standardised prior residual T_i = e_i^T (I - A_i Sigma A_i^T)^-1 e_i of the
plain model is chi-square(6) for a good stop (for a prior already left out: its
predicted residual with I + A Sigma A^T); each image's likewise, chi-square(2n).  What
is flagged above :data:`PRIOR_BOUND` (images: the quantile of their own dimension with
the same tail) does not fit; flags in bulk mean the noise model does not fit the data.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..estimation.estimates import Evidence, NoiseLevels
from ..estimation.information import standardised
from ..estimation.stats import chi2_isf, chi2_sf
from .joint_graph import Flags, JointGraph

#: A stop's prior is flagged above this chi-square(6) statistic; an image above the
#: quantile of its own dimension with the same tail probability (benchmarks/README.md:
#: how well it separates good and bad stops).
PRIOR_BOUND = 50.0
#: A residual is tested only where the data can see it (MIN_TESTABLE_REDUNDANCY, in
#: :mod:`..information`: its factor's redundancy tr Q / rows must reach it).
#: Flags on more than this share of the stops (or images) mean the noise model does not
#: fit the data, not that they are outliers: nothing is dropped, and the result warns.
MAX_FLAGGED_SHARE = 0.3
#: An image is flagged only when its standardised residual is also this large in pixels
#: (RMS per coordinate).
MIN_OUTLIER_RMS_PX = 0.25


@dataclass
class Tested:
    """An outlier test: the new flags, and the covariance of the graph it tested (the
    graph without the flags it was given, at the values it was given)."""

    flags: Flags
    covariance: object


def flag_outliers(joint: JointGraph, noise: NoiseLevels, values, flags: Flags,
                  refine: bool | None = None) -> Tested:
    """Every stop's prior and every image tested (plain Gaussian model at ``values``, the
    covariance of the graph without ``flags``): the new flags, with the evidence.
    ``refine=False``: the intrinsics as held constants (values solved with them held)."""
    built = joint.build(noise, flags=flags, refine=refine)
    rows, cov = joint.system(built.linearise, values, refine=refine)
    kept, priors = built.kept, built.priors
    if flags.stops or flags.images:
        everything = joint.build(noise, refine=refine)
        rows, kept, priors = everything.linearise(values), everything.kept, everything.priors
    # else: the graph without flags is the one just linearised
    names = joint.inp.problem.camera_names
    out = Flags()
    tail = chi2_sf(PRIOR_BOUND, 6)
    tested = rows[:len(kept) + len(priors)]
    statistics = standardised(tested, cov, [(im.stop, im.camera) not in flags.images
                                            for im in kept]
                              + [i not in flags.stops for i in priors])
    for k, i in enumerate(priors):
        T = statistics[len(kept) + k]
        if T is None:
            continue
        test = Evidence(i, "the robot's pose against the images", T, PRIOR_BOUND,
                        "standardised prior residual, chi-square(6) for a good stop")
        out.tests.append(test)
        if T > PRIOR_BOUND:
            out.stops.add(i)
            out.evidence.append(test)
    for k, im in enumerate(kept):
        dof = 2 * len(im.corners)
        bound = chi2_isf(tail, dof)
        T = statistics[k]
        if T is None:
            continue
        # Significant is not enough: at an estimated 0.03 px, rendering and detection bias
        # make clean images "fail" at 0.05-0.1 px (datasets/sample); a wrong board misses
        # by pixels.
        # (T can come out slightly negative where the data barely see the image.)
        rms_px = noise.pixel[im.camera] * np.sqrt(max(T, 0.0) / dof)
        test = Evidence(im.stop, "the image against the rest", T, bound,
                        f"standardised reprojection residual, chi-square({dof}) for a good"
                        " image", names[im.camera])
        out.tests.append(test)
        if T > bound and rms_px > MIN_OUTLIER_RMS_PX and im.stop not in out.stops:
            out.images.add((im.stop, im.camera))
            out.evidence.append(test)
    too_many = [what for what, flagged, total in (("stops", len(out.stops), len(priors)),
                                                  ("images", len(out.images), len(kept)))
                if flagged > MAX_FLAGGED_SHARE * max(total, 1)]
    if too_many:
        out.stops, out.images = set(), set()
        out.warning = (f"{' and '.join(too_many)} fail the outlier tests in bulk: the noise model"
                       " does not fit this data (nothing was dropped); check the robot pose"
                       " direction, the board size and the intrinsics")
    return Tested(out, cov)

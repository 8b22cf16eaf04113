"""The default's choice: of its candidate methods, the one that predicts unseen stops.

``auto`` solves the joint method, then cross-validates the candidates by held-out stops
(:mod:`rwhe_graph.diagnostics.heldout`: each fold calibrated from scratch, the held-out
stops' corners predicted through the robot's reported poses).  On a robot whose error is
random per stop the joint method is the most accurate and predicts about as well as any
other; on a real arm, whose error follows its configuration, a method that takes the
robot's poses as exact can predict new stops far better.  So the default switches from
joint only where another candidate predicts the held-out images better both by more
than :data:`MARGIN` and beyond the folds' own noise (a paired t statistic over the
held-out images above :data:`MIN_T`); benchmarks/README.md has the study.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .diagnostics.heldout import FOLDS, Fit, Score, cross_validate, folds_of, in_sample_rms
from .errors import CalibrationError
from .estimation.starts import starting_point
from .graph.measurements import loops_of
from .methods import METHODS, MethodInput
from .model.problem import Problem

#: What ``auto`` chooses among (the joint method first: it is kept unless beaten).
CANDIDATES = ("joint", "rp2", "rp1", "c2-separable", "shah")
#: Another candidate must predict the held-out corners this much better (RMS) ...
MARGIN = 0.03
#: ... and its paired advantage over the held-out images must be this many standard
#: errors: the folds' own noise (8 stops, a seed's luck) does not switch the method.
MIN_T = 2.0


@dataclass(frozen=True)
class Selection:
    """What ``auto`` chose, and the held-out scores it chose by.

    Attributes
    ----------
    method : the method it chose
    default : the method it keeps unless beaten ("joint")
    scores : {method: Score} over the same folds
    statistic : the paired t statistic of the best other candidate against the default
        (positive: the other predicts better)
    reason : the choice in a sentence
    folds : how many folds; seconds : the whole selection's wall time
    """

    method: str
    default: str
    scores: dict[str, Score] = field(repr=False)
    statistic: float | None
    reason: str
    folds: int
    seconds: float

    @property
    def switched(self) -> bool:
        return self.method != self.default

    def to_dict(self) -> dict:
        return {"method": self.method, "default": self.default, "switched": self.switched,
                "by": f"held-out prediction of the board's corners, {self.folds} folds of the"
                      " stops, through the robot's reported poses",
                "rule": f"another candidate replaces {self.default} when its held-out RMS is"
                        f" more than {MARGIN:.0%} lower and its paired advantage over the"
                        f" held-out images is above {MIN_T:g} standard errors",
                "statistic": self.statistic, "reason": self.reason,
                "candidates": {m: s.to_dict() for m, s in self.scores.items()},
                "seconds": self.seconds}


def fold_fit(train: Problem, method: str, weights: bool = True,
             covariance: bool = False) -> Fit:
    """``method`` on a training problem (after detection), from the closed-form start,
    its options at their defaults: what a held-out prediction needs."""
    entry = METHODS[method]
    loops = loops_of(train)
    start = starting_point(loops, len(train.cameras), "closed-form") \
        if entry.uses_start else None
    solution = entry.solve(MethodInput(train, loops, start, weights, entry.checked_options({}),
                                       False, covariance))
    if solution.calibrations is not None:
        intrinsics = [(cal.K(), np.r_[cal.k(), c.dist[4:] if c.dist is not None else []])
                      for c, cal in zip(train.cameras, solution.calibrations)]
    else:
        intrinsics = [(c.K, c.dist) for c in train.cameras]
    return Fit(solution.X, list(solution.Zs), intrinsics,
               in_sample_rms(train, solution.X, solution.Zs, intrinsics, solution.robot),
               solution.covariance, solution.robot)


def paired_statistic(a: Score, b: Score) -> float | None:
    """t of b's advantage over a: the mean over the images both held out of a's mean
    squared corner error minus b's, over its standard error (None: too few images)."""
    mine = {(h.stop, h.camera): h.observed_px ** 2 for h in b.held_out}
    diffs = np.array([h.observed_px ** 2 - mine[(h.stop, h.camera)] for h in a.held_out
                      if (h.stop, h.camera) in mine])
    if len(diffs) < 3:
        return None
    spread = float(np.std(diffs, ddof=1))
    if spread == 0:
        return float("inf") if diffs.mean() > 0 else 0.0
    return float(diffs.mean() / (spread / np.sqrt(len(diffs))))


def select(problem: Problem, default: str = "joint", candidates=CANDIDATES,
           weights: bool = True, extra_views: dict | None = None,
           distortion: str = "k1k2p1p2", folds: int = FOLDS, seed: int = 0,
           covariance: bool = False) -> Selection:
    """Cross-validate ``candidates`` on a problem after detection and choose (module
    docstring); ``covariance``: every fold's too (for predicted errors; the default's
    always)."""
    t0 = time.perf_counter()
    scores = cross_validate(problem, list(candidates),
                            lambda train, m: fold_fit(train, m, weights,
                                                      covariance or m == default),
                            folds, seed, extra_views, distortion)
    return choose(scores, default, len(folds_of(len(problem.stops), folds, seed)),
                  time.perf_counter() - t0, problem.source)


def choose(scores: dict[str, Score], default: str, folds: int, seconds: float = 0.0,
           source: str = "") -> Selection:
    """The rule of the module docstring on held-out scores.  Candidates that failed on a
    fold are left out; if the default failed, the best that did not is chosen."""
    usable = {m: s for m, s in scores.items() if s.total_rms_px is not None}
    if not usable:
        raise CalibrationError(f"{source}: no candidate method could be calibrated on the"
                               " training stops of every fold: "
                               + "; ".join(f"{m}: {s.failed}" for m, s in scores.items()))
    if default not in usable:
        best = min(usable, key=lambda m: usable[m].total_rms_px)
        why = scores[default].failed if default in scores else "not a candidate"
        return Selection(best, default, scores, None,
                         f"{default} could not be cross-validated ({why}); {best} predicts"
                         " the held-out stops best", folds, seconds)
    others = {m: s for m, s in usable.items() if m != default}
    mine = usable[default].total_rms_px
    if not others:
        return Selection(default, default, scores, None, f"{default}: no other candidate",
                         folds, seconds)
    best = min(others, key=lambda m: others[m].total_rms_px)
    theirs = others[best].total_rms_px
    t = paired_statistic(usable[default], others[best])
    if theirs < mine / (1 + MARGIN) and t is not None and t > MIN_T:
        reason = (f"{best} predicts the held-out stops' corners better than {default}"
                  f" ({theirs:.3g} px against {mine:.3g} px RMS, {t:.1f} standard errors)")
        return Selection(best, default, scores, t, reason, folds, seconds)
    reason = (f"{default} predicts the held-out stops as well as any candidate (best other:"
              f" {best}, {theirs:.3g} px against {mine:.3g} px RMS"
              + (f", {t:.1f} standard errors" if t is not None else "") + ")")
    return Selection(default, default, scores, t, reason, folds, seconds)


__all__ = ["CANDIDATES", "MARGIN", "MIN_T", "Selection", "choose", "fold_fit",
           "paired_statistic", "select"]

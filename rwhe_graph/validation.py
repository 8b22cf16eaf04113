"""Cross-validation by stops: how well a calibration predicts stops it has not seen.

:func:`validate` (``rwhe validate``) holds each fold of the stops out once, calibrates
the rest from scratch with every method asked for, and predicts the held-out stops'
board corners through the robot's reported poses
(:mod:`rwhe_graph.diagnostics.heldout`).  Per method and camera: the RMS over the
held-out corners, and the RMS the folds' own fit and covariance predicted; per held-out
image both.  The method it reports is the one ``auto`` would choose from them
(:mod:`rwhe_graph.selection`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from .diagnostics.heldout import FOLDS, folds_of
from .errors import CalibrationError
from .io.readers import load_dataset
from .methods import METHODS
from .model.problem import Problem
from .selection import CANDIDATES, Selection, select
from .vision.detect import DISTORTION_MODELS, detect, needs_detection


@dataclass(frozen=True)
class Validation:
    """One cross-validation.

    Attributes
    ----------
    problem : the dataset after detection
    selection : every method's held-out scores and the one reported (``method``)
    """

    problem: Problem
    selection: Selection

    @property
    def method(self) -> str:
        return self.selection.method

    @property
    def folds(self) -> int:
        return self.selection.folds

    def to_dict(self) -> dict:
        """The file ``rwhe validate -o`` writes: ``folds``; per method ``rms_px`` and
        ``predicted_rms_px`` per camera; ``method``, the one reported; its ``stops``:
        every held-out image's observed and predicted RMS (px per corner)."""
        scores = self.selection.scores
        return {"folds": self.folds, "cameras": self.problem.camera_names,
                "units": "px: RMS of the corner's distance to its prediction",
                "methods": {m: s.to_dict() for m, s in scores.items()},
                "method": self.method,
                "stops": [h.to_dict() for h in scores[self.method].held_out],
                "selection": {k: v for k, v in self.selection.to_dict().items()
                              if k != "candidates"}}

    def table(self) -> str:
        """The text ``rwhe validate`` prints."""
        names = self.problem.camera_names
        lines = [f"held-out prediction: {self.folds} folds of {len(self.problem.stops)} stops,"
                 " each predicted through the robot's reported poses (RMS px per corner)",
                 f"  {'method':16s}" + "".join(f" {n[:12]:>12s} {'predicted':>10s}"
                                               for n in names) + f" {'obs/pred':>9s}"]
        for m, s in self.selection.scores.items():
            if s.failed:
                lines.append(f"  {m:16s} failed: {s.failed}")
                continue
            cells = "".join(f" {_cell(a, 12)} {_cell(b, 10)}"
                            for a, b in zip(s.rms_px, s.predicted_rms_px))
            ratios = s.ratios()
            lines.append(f"  {m:16s}{cells} {_cell(np.median(ratios) if ratios else None, 9)}")
        lines.append(f"reported: {self.method} ({self.selection.reason})")
        return "\n".join(lines)


def _cell(value, width: int) -> str:
    return f"{value:{width}.4g}" if value is not None else f"{'-':>{width}s}"


def validate(dataset: Problem | str | os.PathLike, methods=None, *, folds: int = FOLDS,
             seed: int = 0, weights: bool = True, distortion: str = "k1k2p1p2",
             jobs: int | None = None, progress=None) -> Validation:
    """K-fold cross-validation of methods by held-out stops.

    Parameters
    ----------
    dataset : a Problem or a dataset folder, with images or corners
    methods : names of :data:`rwhe_graph.METHODS` (default: ``auto``'s candidates); the
        reported one is chosen among them by ``auto``'s rule (its default: joint when
        listed, else the first)
    folds, seed : folds of the stops (each held out once), and the shuffle's seed
    weights, distortion, jobs, progress : as :func:`rwhe_graph.calibrate`

    Returns
    -------
    Validation - raises CalibrationError with too few stops or no corners
    """
    methods = list(CANDIDATES if methods is None else methods)
    unknown = [m for m in methods if m not in METHODS]
    if unknown or not methods:
        raise CalibrationError(f"unknown method {', '.join(unknown) or '(none)'}; use any of"
                               f" {', '.join(METHODS)}")
    if distortion not in DISTORTION_MODELS:
        raise CalibrationError(f"unknown distortion model {distortion!r};"
                               f" use one of {sorted(DISTORTION_MODELS)}")
    problem = dataset if isinstance(dataset, Problem) else load_dataset(dataset)
    report = None
    if needs_detection(problem):
        problem, report = detect(problem, distortion=distortion, jobs=jobs, progress=progress)
    if not any(problem.corner_stops(name) for name in problem.camera_names):
        raise CalibrationError(f"{problem.source}: cross-validation predicts the board's"
                               " corners in held-out images; this dataset has board poses"
                               " only")
    folds_of(len(problem.stops), folds, seed)  # too few stops: say so before any work
    extra = {c.name: c.internal_views for c in report.cameras} if report else None
    default = "joint" if "joint" in methods else methods[0]
    return Validation(problem, select(problem, default, methods, weights, extra, distortion,
                                      folds, seed, covariance=True))


__all__ = ["Validation", "validate"]

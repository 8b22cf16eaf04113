"""Calibration while collecting: ISAM2 stop by stop (:class:`OnlineCalibrator`), and the
next best stops (:func:`rank_candidates`)."""

from .calibrator import OnlineCalibrator
from .suggest import rank as rank_candidates

__all__ = ["OnlineCalibrator", "rank_candidates"]

"""What the online calibrator reports: the estimate at one moment, and each update."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..model.frames import Mount


@dataclass(frozen=True)
class Estimate:
    """The calibration at one moment, in the paper's symbols.

    Attributes
    ----------
    X : (4, 4) array - the paper's X (eye-in-hand world_T_base), dataset units
    Zs : list of (4, 4) arrays - each Z_d (eye-in-hand camera_T_hand), dataset units
    intrinsics : [(K (3, 3), dist (5,))] per camera, pixels
    covariance : {"X": (6, 6), "Z0": (6, 6), ...} - marginals in the right-perturbation
        tangent ``[rx, ry, rz (rad), tx, ty, tz (dataset units)]``
    mount : which frames X and Z are
    """

    X: np.ndarray
    Zs: list[np.ndarray]
    intrinsics: list[tuple[np.ndarray, np.ndarray]]
    covariance: dict[str, np.ndarray]
    mount: Mount

    def sigma(self, name: str) -> np.ndarray:
        """(6,) one-sigma per axis of "X", "Z0", ...: rad x3, then dataset units x3."""
        return np.sqrt(np.maximum(np.diag(self.covariance[name]), 0.0))

    def frames(self) -> dict:
        """The unknowns by name (``world_T_base`` and ``camera_T_hand`` eye-in-hand)."""
        return {self.mount.x_name: self.mount.named_x(self.X),
                self.mount.z_name: [self.mount.named_z(z) for z in self.Zs]}

    def to_dict(self) -> dict:
        doc = self.mount.unknowns_document(self.X, self.Zs)
        doc["sigma"] = {name: self.sigma(name).tolist() for name in self.covariance}
        doc["intrinsics"] = [{"K": K.tolist(), "dist": dist.tolist()}
                             for K, dist in self.intrinsics]
        return doc


@dataclass(frozen=True)
class StopUpdate:
    """What one :meth:`OnlineCalibrator.add_stop` did.

    Attributes
    ----------
    stop : the stop's index (order of arrival)
    initialised : whether an estimate exists after this stop
    message : what happened, or what the calibrator still waits for
    estimate : the current :class:`Estimate` (None while waiting)
    residuals : the stop's fit to the current estimate: per camera ``rmse_px`` through
        the stop's estimated robot pose and ``rmse_robot_px`` through the robot's own;
        ``robot``: the estimated pose against the robot's (``rotation_deg``,
        ``translation``, ``chi2`` of the prior, 6 degrees of freedom)
    seconds : wall time of the call (``solve_seconds``: the ISAM2 update with the
        covariance and residuals; detection and PnP excluded)
    relinearized : variables ISAM2 relinearised in this update (all of them when X, a
        Z_d or the intrinsics crossed a threshold of :data:`RELINEARIZE`)
    """

    stop: int
    initialised: bool
    message: str
    estimate: Estimate | None = None
    residuals: dict = field(default_factory=dict)
    seconds: float = 0.0
    solve_seconds: float = 0.0
    relinearized: int = 0

    def to_dict(self) -> dict:
        doc = {"stop": self.stop, "initialised": self.initialised, "message": self.message,
               "seconds": self.seconds, "solve_seconds": self.solve_seconds,
               "relinearized": self.relinearized}
        if self.estimate is not None:
            doc.update(self.estimate.to_dict())
        if self.residuals:
            doc["residuals"] = self.residuals
        return doc

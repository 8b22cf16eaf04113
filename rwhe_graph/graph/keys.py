"""gtsam keys of the calibration's variables (``gtsam.symbol_shorthand`` style).

The builders take a :class:`Keys`; pass your own to put the calibration into a
larger graph beside variables of yours.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from gtsam.symbol_shorthand import H, K, P, X, Z


@dataclass(frozen=True)
class Keys:
    """Where each variable lives in a graph.

    Attributes
    ----------
    x : int - the paper's X (``world_T_base`` eye-in-hand), a Pose3; default ``X(0)``
    z : camera index -> key of its Z_d (``camera_T_hand``), a Pose3; default ``Z(d)``
    k : camera index -> key of its intrinsics (Cal3DS2 / Cal3_S2); default ``K(d)``
    b : stop index -> key of its robot pose B_i (``hand_T_base``), a Pose3; default ``H(i)``
    p : int - the robot's kinematic parameter deviations, a Vector; default ``P(0)``
    """

    x: int = X(0)
    z: Callable[[int], int] = Z
    k: Callable[[int], int] = K
    b: Callable[[int], int] = H
    p: int = P(0)

    def names(self, n_cameras: int) -> dict[int, str]:
        """{key: "X", "Z0", ..., "K0", ..., "robot"}: the names covariances use."""
        return {self.x: "X"} | {self.z(d): f"Z{d}" for d in range(n_cameras)} \
            | {self.k(d): f"K{d}" for d in range(n_cameras)} | {self.p: "robot"}


KEYS = Keys()

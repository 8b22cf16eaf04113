"""gtsam keys of the calibration's variables.

The builders take a :class:`Keys`; pass your own to put the calibration into a larger
graph beside variables of yours.  The defaults are symbols with upper-case characters
(``X0`` for the paper's X, ``H3`` for stop 3's robot pose), which
``gtsam.symbol_shorthand`` never makes (its ``X(0)`` is the character ``x``): a SLAM
graph's ``X(i)`` poses and ``L(j)`` landmarks do not collide with them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

import gtsam


def upper(char: str) -> Callable[[int], int]:
    """``index -> key`` of an upper-case character (``symbol_shorthand`` style)."""
    return partial(gtsam.symbol, char.upper())


# Module constants: a dataclass default must not be a call.
_Z, _K, _H = upper("Z"), upper("K"), upper("H")


@dataclass(frozen=True)
class Keys:
    """Where each variable lives in a graph.

    Attributes
    ----------
    x : int - the paper's X (``world_T_base`` eye-in-hand), a Pose3; default ``X0``
    z : camera index -> key of its Z_d (``camera_T_hand``), a Pose3; default ``Z<d>``
    k : camera index -> key of its intrinsics (Cal3DS2 / Cal3_S2); default ``K<d>``
    b : stop index -> key of its robot pose B_i (``hand_T_base``), a Pose3; default ``H<i>``
    p : int - the robot's kinematic parameter deviations, a Vector; default ``P0``

    Examples
    --------
    >>> from gtsam.symbol_shorthand import W
    >>> keys = Keys(x=W(7))              # your own key for X; the others stay the defaults
    """

    x: int = gtsam.symbol("X", 0)
    z: Callable[[int], int] = _Z
    k: Callable[[int], int] = _K
    b: Callable[[int], int] = _H
    p: int = gtsam.symbol("P", 0)

    def names(self, n_cameras: int) -> dict[int, str]:
        """{key: "X", "Z0", ..., "K0", ..., "robot"}: the names covariances use."""
        return {self.x: "X"} | {self.z(d): f"Z{d}" for d in range(n_cameras)} \
            | {self.k(d): f"K{d}" for d in range(n_cameras)} | {self.p: "robot"}


KEYS = Keys()

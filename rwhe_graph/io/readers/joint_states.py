"""sensor_msgs/JointState in a bag: the controller's joint readings at each stop.

Read where rwhe.json gives the robot's model (``"robot"``, as in dataset.json): the
topic ``joint_topic`` (default ``/joint_states``), each message's ``position`` taken by
``name`` in the model's joint order, or by ``joint_names`` (the JointState names of the
model's joints, in its order) where the model's own names are not the controller's (a DH
table names its joints joint1..jointN; a URDF's are usually the controller's).  A stop
takes the reading nearest its image within the bag's tolerance.
"""

from __future__ import annotations

import numpy as np

from ...errors import CalibrationError
from ...model import limits
from ...model.checks import shown

TYPES = ("sensor_msgs/msg/JointState",)
DEFAULT_TOPIC = "/joint_states"


class JointSamples:
    """The readings of one JointState topic, in the model's joint order, by stamp."""

    def __init__(self, bag: str, topic: str, wanted: tuple[str, ...]):
        self.bag, self.topic, self.wanted = bag, topic, tuple(wanted)
        self._order: dict[tuple, np.ndarray | None] = {}  # names -> indices, per layout
        self.stamps: list[float] = []
        self.readings: list[np.ndarray] = []
        self.seen: tuple[str, ...] = ()

    def add(self, stamp: float, names, positions) -> None:
        """One message: kept where it names every wanted joint."""
        names = tuple(str(n) for n in names)
        if names not in self._order:
            where = {n: k for k, n in enumerate(names)}
            self._order[names] = (np.array([where[n] for n in self.wanted])
                                  if all(n in where for n in self.wanted) else None)
            self.seen = names
        order = self._order[names]
        positions = np.asarray(positions, float)
        if order is None or positions.size != len(names):
            return  # another controller's joints (a gripper), or a message without positions
        reading = positions[order]
        if not np.all(np.isfinite(reading)):
            raise CalibrationError(f"{self.bag}: topic {shown(self.topic)}: a joint reading"
                                   " that is not a finite number")
        if len(self.stamps) >= limits.MAX_TF_SAMPLES:
            raise CalibrationError(f"{self.bag}: more than {limits.MAX_TF_SAMPLES} joint"
                                   f" states on {shown(self.topic)}; cut the bag to the"
                                   " calibration")
        self.stamps.append(stamp)
        self.readings.append(reading)

    def finish(self) -> None:
        if not self.stamps:
            names = ", ".join(self.seen) or "none"
            raise CalibrationError(
                f"{self.bag}: no message on {shown(self.topic)} names the robot model's joints"
                f" ({', '.join(self.wanted)}); its messages name {names}: give joint_names in"
                " rwhe.json (the JointState names of the model's joints, in its order)")
        order = np.argsort(self.stamps, kind="stable")
        self.stamps = list(np.asarray(self.stamps)[order])
        self.readings = [self.readings[k] for k in order]

    def at(self, t: float, tolerance: float) -> np.ndarray | None:
        """The reading nearest ``t`` within ``tolerance`` seconds, or None."""
        k = int(np.searchsorted(self.stamps, t))
        near = [j for j in (k - 1, k) if 0 <= j < len(self.stamps)]
        best = min(near, key=lambda j: abs(self.stamps[j] - t))
        return self.readings[best] if abs(self.stamps[best] - t) <= tolerance else None

    def at_stops(self, times, tolerance: float) -> list[np.ndarray]:
        """The reading at each stop's time; CalibrationError naming a stop without one."""
        out = []
        for n, t in enumerate(times):
            reading = self.at(t, tolerance)
            if reading is None:
                raise CalibrationError(f"{self.bag}: stop {n} (image at {t:.3f} s): no joint"
                                       f" state on {shown(self.topic)} within {tolerance} s;"
                                       " raise --tolerance")
            out.append(reading)
        return out

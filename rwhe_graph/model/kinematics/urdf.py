"""URDF robot models, read with yourdfpy (module docstring of the package: why)."""

from __future__ import annotations

import io
import logging
import math
from collections.abc import Sequence
from pathlib import Path

import gtsam
import numpy as np

from ...errors import CalibrationError
from .. import checks
from .chain import (
    MM_PER,
    TANGENT,
    URDF_JOINT_TYPES,
    Chain,
    Fixed,
    KinematicModel,
    Perturbation,
    Screw,
    units_of,
)


class URDFModel(KinematicModel):
    """A serial robot from a URDF file: the joints from link ``base`` down to link ``hand``.

    Each movable joint (revolute, continuous, prismatic) is ``origin Exp(xi) M(q + offset)``:
    its origin (URDF's parent_T_joint), a right perturbation ``xi`` of that origin, and its
    motion about or along its axis.  Parameters per movable joint, in this order:
    ``{joint}.offset`` (rad, or units for prismatic) and ``{joint}.origin.rx`` ...
    ``{joint}.origin.tz``.  Fixed joints are constant (a fixed joint's error is the next
    movable joint's origin error, or a tool error Z absorbs).  Axes are normalised.
    Mimic, floating and planar joints are refused.  URDF lengths are metres; the model
    works in ``units``.
    """

    def __init__(self, joints: Sequence, base: str, hand: str, units: str = "mm",
                 file: str | None = None):
        self.base, self.hand, self.file = base, hand, file
        scale = 1000.0 / MM_PER[units]
        elements, names, angular, joint_names = [], [], [], []
        self._movable = []      # (name, origin (4, 4) model units, Screw)
        for joint in joints:
            origin = np.eye(4) if joint.origin is None else np.array(joint.origin, dtype=float)
            origin[:3, 3] *= scale
            if joint.type == "fixed":
                elements.append(Fixed(origin))
                continue
            p = len(names)
            rotation = joint.type != "prismatic"
            # Files written from CAD round their axes (0.70711 0 0.70711): as ROS does, a
            # joint moves along the axis's direction, whatever its length.
            axis = np.asarray(joint.axis, dtype=float)
            motion = Screw(rotation, axis / np.linalg.norm(axis), 0.0, joint=len(joint_names),
                           parameter=p)
            names += [f"{joint.name}.offset"] + [f"{joint.name}.origin.{c}" for c in TANGENT]
            angular += [rotation, True, True, True, False, False, False]
            joint_names.append(joint.name)
            elements += [Fixed(origin), Perturbation(p + 1), motion]
            self._movable.append((joint.name, origin, motion))
        super().__init__(Chain(elements, len(joint_names), len(names)), names, joint_names,
                         angular, units)
        self._scale = scale

    @classmethod
    def from_file(cls, path, base: str, hand: str, units: str = "mm") -> URDFModel:
        """The chain from link ``base`` to link ``hand`` of the URDF file ``path``, lengths
        converted from metres to ``units`` (the dataset's).

        Raises
        ------
        CalibrationError
            yourdfpy missing, the file unreadable, a link missing, hand not below base, a
            joint the chain cannot hold, a non-finite number.
        """
        path = Path(path)
        if not path.is_file():
            raise CalibrationError(f"{checks.shown(path)}: no such URDF file")
        return cls.from_urdf(_load(str(path), checks.shown(path)), base, hand, units,
                             file=str(path))

    @classmethod
    def from_bytes(cls, data: bytes, base: str, hand: str, units: str = "mm",
                   file: str | None = None) -> URDFModel:
        """:meth:`from_file` of a URDF document already read (by the dataset readers'
        bounded, checked file access); ``file`` names it in messages and in
        :meth:`to_dict`."""
        where = checks.shown(file) if file else "URDF"
        return cls.from_urdf(_load(io.BytesIO(data), where), base, hand, units, file=file)

    @classmethod
    def from_urdf(cls, urdf, base: str, hand: str, units: str = "mm",
                  file: str | None = None) -> URDFModel:
        """The chain from link ``base`` to link ``hand`` of a loaded ``yourdfpy.URDF``."""
        where = checks.shown(file) if file else "URDF"
        units = units_of(units, "dataset")
        links = [link.name for link in urdf.robot.links]
        for role, name in (("base", base), ("hand", hand)):
            if name not in links:
                raise CalibrationError(f"{where}: no link {name!r} (the {role}); its links are"
                                       f" {', '.join(links)}")
        parent_joint = {}
        for joint in urdf.robot.joints:
            if joint.child in parent_joint:
                raise CalibrationError(f"{where}: link {joint.child!r} is the child of two"
                                       " joints")
            parent_joint[joint.child] = joint
        chain, link = [], hand
        while link != base:
            joint = parent_joint.get(link)
            if joint is None or len(chain) > len(parent_joint):
                raise CalibrationError(f"{where}: link {hand!r} is not below link {base!r}; the"
                                       " hand must be a descendant of the base")
            chain.append(joint)
            link = joint.parent
        chain.reverse()
        for joint in chain:
            _check_urdf_joint(joint, where)
        if not any(joint.type != "fixed" for joint in chain):
            raise CalibrationError(f"{where}: no movable joint between {base!r} and {hand!r}")
        return cls(chain, base, hand, units, file)

    def to_dict(self, delta=None) -> dict:
        """``{"model": "urdf", "file", "base", "hand", "joint_origins": {joint: {"xyz": [m],
        "rpy": [rad]}}}``: the corrected origin of each movable joint, in the file's own
        terms (metres, URDF roll-pitch-yaw), the zero offset folded into it (a motion about
        the joint's own axis commutes with the joint)."""
        delta = self._delta(delta)
        origins = {}
        for k, (name, origin, motion) in enumerate(self._movable):
            p = 7 * k
            corrected = (origin @ gtsam.Pose3.Expmap(delta[p + 1:p + 7]).matrix()
                         @ motion.matrix(delta[p]))
            origins[name] = {"xyz": (corrected[:3, 3] / self._scale).tolist(),
                             "rpy": gtsam.Rot3(corrected[:3, :3]).rpy().tolist()}
        return {"model": "urdf", "file": self.file, "base": self.base, "hand": self.hand,
                "joint_origins": origins}


def _load(source, where: str):
    """The yourdfpy.URDF of a file name or a binary stream, without meshes."""
    yourdfpy = _yourdfpy()
    # yourdfpy logs a parse error before it retries; the CalibrationError says it once.
    log = logging.getLogger("yourdfpy")
    level = log.level
    log.setLevel(logging.CRITICAL)
    try:
        return yourdfpy.URDF.load(source, build_scene_graph=False, load_meshes=False,
                                  build_collision_scene_graph=False,
                                  load_collision_meshes=False)
    except Exception as error:  # lxml's, yourdfpy's and float()'s: any is a bad file
        raise CalibrationError(f"{where}: not a readable URDF file"
                               f" ({type(error).__name__}: {error})") from None
    finally:
        log.setLevel(level)


def _yourdfpy():
    try:
        import yourdfpy
    except ImportError:
        raise CalibrationError("URDF robot models need yourdfpy: pip install"
                               " 'rwhe-graph[robot]' (or use a DH table)") from None
    return yourdfpy


def _check_urdf_joint(joint, where) -> None:
    here = f"{where}: joint {joint.name!r}"
    if joint.type not in URDF_JOINT_TYPES:
        raise CalibrationError(f"{here} is {joint.type!r}; a calibration chain holds only"
                               f" {', '.join(URDF_JOINT_TYPES)} joints")
    if joint.mimic is not None and joint.type != "fixed":
        raise CalibrationError(f"{here} mimics {joint.mimic.joint!r}; mimic joints are not"
                               " supported: give every joint its own reading")
    if joint.origin is not None and not np.all(np.isfinite(joint.origin)):
        raise CalibrationError(f"{here}: origin has NaN or infinite values")
    if joint.type != "fixed":
        axis = np.asarray(joint.axis, dtype=float)
        norm = np.linalg.norm(axis) if np.all(np.isfinite(axis)) else math.nan
        if not norm > 1e-9:
            raise CalibrationError(f"{here}: axis {axis.tolist()} is not a direction")



"""Serial-chain robot models: forward kinematics, its derivative with respect to the
deviations ``delta`` of the kinematic parameters from their nominal values, and which
deviations hand-eye data can identify.

URDF files are read with yourdfpy (the optional extra ``robot``) rather than pinocchio
(``pin``): yourdfpy is pure Python over lxml, so it installs wherever this package does,
and it hands over each joint as the file writes it (type, parent, child, origin, axis,
mimic), which is all a chain needs; pin is a compiled stack (boost, urdfdom, coal wheels
per Python and platform) whose dynamics we would not use.  No mesh is loaded.  The DH
model needs neither library.
"""


from __future__ import annotations

from pathlib import Path

from .. import checks
from .chain import (
    CONVENTIONS,
    JOINT_TYPES,
    MM_PER,
    TANGENT,
    URDF_JOINT_TYPES,
    Chain,
    Fixed,
    KinematicModel,
    Perturbation,
    Screw,
    where_of,
)
from .dh import DHModel
from .identify import Identifiability, identifiable
from .urdf import URDFModel


def robot_model(doc, units: str = "mm", folder=None, where="robot") -> KinematicModel:
    """The model a dataset's ``"robot"`` entry describes: ``{"model": "dh", ...}`` (see
    :meth:`DHModel.from_dict`) or ``{"model": "urdf", "file", "base", "hand"}`` with
    ``file`` relative to ``folder``; lengths in ``units`` (the dataset's)."""
    where = where_of(where)
    doc = checks.obj(doc, where)
    kind = checks.choice(checks.require(doc, "model", where), where / "model", ("dh", "urdf"))
    if kind == "dh":
        return DHModel.from_dict(doc, units, where)
    file, base, hand = (checks.text(checks.require(doc, key, where), where / key, max_len=4096)
                        for key in ("file", "base", "hand"))
    return URDFModel.from_file(Path(folder or ".") / file, base, hand, units)


__all__ = ["MM_PER", "CONVENTIONS", "JOINT_TYPES", "URDF_JOINT_TYPES", "TANGENT", "Fixed",
           "Screw", "Perturbation", "Chain", "KinematicModel", "DHModel", "URDFModel",
           "robot_model", "Identifiability", "identifiable"]

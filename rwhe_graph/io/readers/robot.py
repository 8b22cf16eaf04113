"""A dataset's robot: its kinematic model (a DH table, or a URDF file inside the dataset
folder) and each stop's joint readings, checked against the poses the stops give.

Where a stop gives joint readings and no pose, its ``hand_T_base`` is the model's nominal
kinematics at them (what a controller would report); where it gives both, they must
agree to about :data:`AGREE_DEG` and :data:`AGREE_REACH` of the robot's reach, or the
file is refused: joints in degrees, in another order or a model in other units give far
more.  The native and CSV layouts share these checks.
"""

from __future__ import annotations

import copy
import math
import shutil
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from ...errors import CalibrationError
from ...model import checks, limits
from ...model.checks import Where, shown
from ...model.geometry import invert, rotation_angle_deg
from ...model.kinematics import MM_PER, DHModel, Fixed, KinematicModel, Screw, URDFModel
from .. import inputs
from . import validate

#: The largest disagreement of a stop's given pose with the kinematics at its joints:
#: degrees, and a share of the robot's reach (the sum of its link lengths).
AGREE_DEG = 1.0
AGREE_REACH = 0.01
URDF_KEYS = ("model", "file", "base", "hand")
#: The name a URDF file gets when a dataset is copied (rwhe convert).
URDF_COPY = "robot.urdf"


def read_robot(value, folder: Path, units: str, where, units_where) -> KinematicModel:
    """The model of a ``"robot"`` entry: ``{"model": "dh", "convention", "units",
    "links"}`` (:meth:`DHModel.from_dict`) or ``{"model": "urdf", "file", "base",
    "hand"}``, the file relative to ``folder`` and inside it.

    Parameters
    ----------
    value : the entry as read
    folder : Path - the dataset folder
    units : str - the dataset's length unit (the model works in it)
    where, units_where : where the entry and the dataset's units are, for messages

    Raises
    ------
    CalibrationError
        Naming the key and the fix.
    """
    where = where if isinstance(where, Where) else Where(where)
    entry = checks.obj(value, where)
    if units not in MM_PER:
        checks.fail(units_where, f"a robot model needs the dataset's length unit, one of"
                    f" {', '.join(MM_PER)}; got {shown(units)!r}")
    kind = checks.choice(checks.require(entry, "model", where), where / "model", ("dh", "urdf"))
    if kind == "dh":
        return DHModel.from_dict(entry, units, where)
    for key in entry:
        if key not in URDF_KEYS:
            checks.fail(where / key, f"unknown key {shown(key)!r}; a URDF robot entry has"
                        f" {', '.join(URDF_KEYS)} (a calibration's corrected joint origins"
                        " belong in the URDF file itself)")
    path = validate.relative_file(checks.require(entry, "file", where), folder, where / "file")
    base, hand = (checks.text(checks.require(entry, key, where), where / key, max_len=4096)
                  for key in ("base", "hand"))
    data = inputs.read_bytes(path, limits.MAX_URDF_BYTES, "URDF file")
    if b"<!DOCTYPE" in data or b"<!ENTITY" in data:
        checks.fail(where / "file", f"{shown(path)} has a DTD or an entity declaration; a URDF"
                    " file needs neither (they are refused): remove it")
    return URDFModel.from_bytes(data, base, hand, units, file=str(path))


def joint_readings(value, robot: KinematicModel | None, where) -> np.ndarray:
    """(J,) a stop's ``joints``: one finite reading per joint of ``robot`` (rad; prismatic
    joints in the dataset's units), in the model's joint order."""
    if robot is None:
        checks.fail(where, "joint readings but no robot model; give the dataset's \"robot\""
                    " (a DH table or a URDF file), or leave joints out")
    n = robot.n_joints
    readings = checks.items(value, where, limits.MAX_JOINTS, 0, "joint readings")
    if len(readings) != n:
        checks.fail(where, f"{len(readings)} joint readings but the robot model has {n}"
                    f" joints ({', '.join(robot.joint_names)}); give one reading (rad) per"
                    " joint, in that order")
    where = where if isinstance(where, Where) else Where(where)
    return np.array([checks.real(v, where / k, -limits.MAX_TRANSLATION, limits.MAX_TRANSLATION,
                                 what="a joint reading (rad)") for k, v in enumerate(readings)])


def reach(robot: KinematicModel) -> float:
    """The robot's reach, model units: the sum of its constant link lengths."""
    total = 0.0
    for element in robot.chain.elements:
        if isinstance(element, Fixed):
            total += float(np.linalg.norm(element.before_T_after[:3, 3]))
        elif isinstance(element, Screw) and not element.rotation and element.joint < 0:
            total += abs(element.nominal)
    return total


def stop_poses(hand_T_bases: Sequence[np.ndarray | None], joints: Sequence[np.ndarray | None],
               robot: KinematicModel | None, where_of: Callable[[int], object],
               given_by: str = "hand_T_base") -> list[np.ndarray]:
    """Every stop's hand_T_base (4, 4): as given, or the nominal kinematics at its joints.

    Parameters
    ----------
    hand_T_bases : per stop, the (4, 4) pose the file gives (dataset units) or None
    joints : per stop, (J,) readings or None; a stop gives at least one of the two
    robot : the model (None: no stop has joints)
    where_of : stop index -> where the stop is, for messages
    given_by : what the file calls the pose, for messages

    Raises
    ------
    CalibrationError
        A stop whose pose and kinematics disagree (:data:`AGREE_DEG`, :data:`AGREE_REACH`),
        or whose revolute readings cannot be radians when nothing checks them.
    """
    with_joints = [i for i, q in enumerate(joints) if q is not None]
    out = list(hand_T_bases)
    if not with_joints:
        return out
    base_T_hands = robot.base_T_hands(np.array([joints[i] for i in with_joints]))
    checked = [(k, i) for k, i in enumerate(with_joints) if hand_T_bases[i] is not None]
    if checked:
        _check_agreement(checked, hand_T_bases, base_T_hands, robot, where_of, given_by)
    else:
        _check_radians(np.array([joints[i] for i in with_joints]), robot,
                       lambda k: where_of(with_joints[k]))
    for k, i in enumerate(with_joints):
        if out[i] is None:
            out[i] = invert(base_T_hands[k])
    return out


def _check_agreement(checked, hand_T_bases, base_T_hands, robot, where_of, given_by) -> None:
    """Refuses the first stop whose given pose the kinematics miss."""
    limit = AGREE_REACH * reach(robot)
    bad = []
    for k, i in checked:
        given = invert(hand_T_bases[i])
        angle = rotation_angle_deg(given[:3, :3].T @ base_T_hands[k][:3, :3])
        distance = float(np.linalg.norm(given[:3, 3] - base_T_hands[k][:3, 3]))
        if not (angle <= AGREE_DEG and distance <= limit):
            bad.append((i, angle, distance))
    if bad:
        i, angle, distance = bad[0]
        others = f" (and {len(bad) - 1} other stops)" if len(bad) > 1 else ""
        raise CalibrationError(
            f"{where_of(i)}: {given_by} and the robot model's kinematics at its joints disagree"
            f" by {angle:.3g} deg and {distance:.4g} {robot.units}{others}; at most"
            f" {AGREE_DEG:g} deg and {limit:.3g} {robot.units} ({AGREE_REACH:.0%} of the"
            " robot's reach) are accepted: check that joints are in rad and in the model's"
            " joint order, and that the robot's units are right")


def _check_radians(joints: np.ndarray, robot: KinematicModel, where_of) -> None:
    """Readings that nothing checks must at least look like radians: a revolute joint
    turned past 2 pi at a stop is far likelier a reading in degrees."""
    revolute = robot.chain.compile(np.zeros(robot.n_parameters)).joint_rotation
    size = np.where(revolute, np.abs(joints), 0.0)
    k, j = np.unravel_index(np.argmax(size), size.shape)
    if size[k, j] > 2 * math.pi + 1e-9:
        checks.fail(where_of(k), f"joint {robot.joint_names[j]} reads {joints[k, j]:.4g}, more"
                    " than 2 pi: joint readings are radians (give the pose beside them to"
                    " have them checked)")


def robot_document(robot: KinematicModel, folder: Path) -> dict:
    """The ``"robot"`` entry that reads back as ``robot`` from a dataset in ``folder``: the
    DH table as read, or the URDF entry with its file relative to ``folder`` (absolute
    when outside it: reading it back then needs ``--allow-outside``)."""
    if isinstance(robot, DHModel):
        return robot.to_dict()
    if not isinstance(robot, URDFModel) or robot.file is None:
        raise CalibrationError(f"cannot write a {type(robot).__name__} robot model into a"
                               " dataset; give it as a DH table or a URDF file")
    file = Path(robot.file)
    try:
        name = str(file.resolve().relative_to(Path(folder).resolve()))
    except ValueError:
        name = str(file.resolve())
    return {"model": "urdf", "file": name, "base": robot.base, "hand": robot.hand}


def robot_files(robot: KinematicModel | None) -> list[Path]:
    """The files a robot model was read from (its URDF file)."""
    file = getattr(robot, "file", None) if isinstance(robot, URDFModel) else None
    return [Path(file)] if file else []


def copy_robot(robot: KinematicModel | None, folder: Path) -> KinematicModel | None:
    """The model with its URDF file copied to ``folder`` / :data:`URDF_COPY` (a DH model,
    or none, as it is)."""
    files = robot_files(robot)
    if not files:
        return robot
    target = Path(folder) / URDF_COPY
    Path(folder).mkdir(parents=True, exist_ok=True)
    shutil.copyfile(files[0], target)
    moved = copy.copy(robot)
    moved.file = str(target)
    return moved

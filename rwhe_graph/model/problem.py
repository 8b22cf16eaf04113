"""The data model: target, cameras, robot stops and what each camera saw at each stop.

Frames (README "Frames"): the board's frame (the paper's ``world`` when the board
stands still), ``base`` the robot base, ``hand`` the end-effector, ``camera`` one
camera.  A stop always holds the robot's ``hand_T_base``; what the paper's A, B, X
and Z are for the problem's mount is :mod:`.frames`' business.

Validation builds new objects: the caller's stops and observations are never
changed, and validating an already valid problem again (``replace``) changes no
number.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

import numpy as np

from ..errors import CalibrationError
from . import checks, limits
from .checks import shown
from .frames import EYE_IN_HAND, Mount
from .frames import mount as mount_named
from .geometry import ROTATION_TOLERANCE, invert, orthonormalize, rotation_problem
from .kinematics import KinematicModel
from .targets import Chessboard, Target

MIN_STOPS = 3


@dataclass(frozen=True)
class Camera:
    """One camera.

    Attributes
    ----------
    name : str - folder / key name, e.g. ``"camera0"``
    image_size : (width, height) pixels, optional
    K : (3, 3) array, optional - intrinsic matrix, pixels
    dist : (5,) array, optional - OpenCV distortion k1 k2 p1 p2 [k3]
    intrinsics_from : "dataset" (given, taken as exact), "calibrateCamera" (estimated from
        this problem's images, with an uncertainty of their own) or "refined" (solved with
        the hand-eye unknowns)
    """

    name: str
    image_size: tuple[int, int] | None = None
    K: np.ndarray | None = None
    dist: np.ndarray | None = None
    intrinsics_from: str = "dataset"

    def __post_init__(self):
        where = f"camera {shown(self.name)}"
        checks.text(self.name, f"{where}: name", name_like=True)
        if self.image_size is not None:
            object.__setattr__(self, "image_size",
                               checks.image_size(_listed(self.image_size), f"{where}: image_size"))
        if self.K is not None:
            object.__setattr__(self, "K", checks.intrinsic_matrix(self.K, f"{where}: K"))
        if self.dist is not None:
            object.__setattr__(self, "dist", checks.distortion(self.dist, f"{where}: dist"))


def _listed(value):
    return value.tolist() if isinstance(value, np.ndarray) else value


@dataclass(frozen=True)
class Observation:
    """What one camera saw at one stop.

    Attributes
    ----------
    image : Path, optional - the image file (None for pose-only data)
    corners : (k, 2) array, optional - detected target points, pixels
    camera_T_world : (4, 4) array, optional - the board's pose in the camera (PnP or
        the file), dataset units; the paper's A_i
    searched : bool - detection has looked at ``image``; an image without the board
        keeps its observation (the viewer shows it) with no corners and no pose
    point_ids : (k,) int array, optional - which target points ``corners`` are (rows
        of ``Target.points``); None means all of them, in order
    """

    image: Path | None = None
    corners: np.ndarray | None = None
    camera_T_world: np.ndarray | None = None
    searched: bool = False
    point_ids: np.ndarray | None = None

    def __repr__(self) -> str:
        parts = [] if self.image is None else [Path(self.image).name]
        if self.corners is not None:
            parts.append(f"{len(self.corners)} corners")
        if self.camera_T_world is not None:
            parts.append("board pose")
        return f"<Observation {', '.join(parts) or 'empty'}>"


@dataclass(frozen=True, eq=False)
class Stop:
    """One robot stop: ``hand_T_base`` (4, 4), per-camera observations by camera name and,
    where the robot's model is known, the joint readings.

    A problem's stops are validated copies whose observations are read-only.

    Attributes
    ----------
    hand_T_base : (4, 4) array - robot base -> hand, as the robot reported it (or its
        model's nominal kinematics at ``joints``), dataset units
    observations : {camera name: Observation}
    joints : (J,) array, optional - the controller's joint readings (rad; prismatic
        joints in dataset units), in the order of the problem's robot model
    base_T_hand : (4, 4) array, optional - instead of ``hand_T_base``: the hand's pose in
        the base frame, as controllers report it (``Stop(base_T_hand=pose)``)

    Examples
    --------
    >>> Stop(base_T_hand=np.eye(4)).hand_T_base.shape
    (4, 4)
    """

    hand_T_base: np.ndarray | None = None
    observations: dict[str, Observation] = field(default_factory=dict)
    joints: np.ndarray | None = None
    base_T_hand: dataclasses.InitVar[np.ndarray | None] = None

    def __post_init__(self, base_T_hand):
        if base_T_hand is not None:
            if self.hand_T_base is not None:
                raise CalibrationError("a stop takes hand_T_base or base_T_hand, not both")
            object.__setattr__(self, "hand_T_base",
                               invert(_checked_pose(base_T_hand, "stop: base_T_hand")))
        elif self.hand_T_base is None:
            raise CalibrationError("a stop needs its robot pose: hand_T_base, or base_T_hand"
                                   " (what robot controllers report)")

    def __repr__(self) -> str:
        seen = ", ".join(f"{name}: {obs!r}" for name, obs in self.observations.items())
        joints = "" if self.joints is None else f", {len(self.joints)} joint readings"
        t = np.asarray(self.hand_T_base, float)[:3, 3] if self.hand_T_base is not None else None
        return f"<Stop hand_T_base t={np.round(t, 3).tolist()}{joints}; {seen or 'no views'}>"


@dataclass(frozen=True)
class Problem:
    """Everything one calibration needs, validated on construction.

    Attributes
    ----------
    board : Target - the calibration target (a :class:`~.targets.Chessboard`, ...)
    cameras : list of Camera
    stops : list of Stop - at least 3
    mount : Mount or its name - ``"eye-in-hand"`` (default) or ``"eye-to-hand"``
    units : str - the unit of every translation (``"mm"``)
    source : str - where it came from, for messages
    internal_images : {camera name: [Path]} - extra images for intrinsics only
    ground_truth : dict, optional - ``ground_truth.json``
    robot : KinematicModel, optional - the robot's kinematic model (nominal), when the
        stops carry joint readings (:mod:`.kinematics`)
    mount_from : str or None - where the mount was said (a file, a key, ``--mount``);
        None when the layout did not say it and ``mount`` is its default: calibrate
        then tests both mounts against the data (:mod:`rwhe_graph.diagnostics.mounts`)
    poses_follow_mount : the layout's robot poses turn with the mount (easy_handeye's
        ``robot`` is base->effector eye-in-hand, effector->base eye-on-base), so reading
        it as the other mount inverts every ``hand_T_base`` (:meth:`with_mount`)
    board_given : False when the layout named no board (pose-only samples): the target
        is a stand-in whose size only scales messages, and messages do not name it
    reading : str, optional - what the reader took from the input, where it chose (a
        bag's frames, topics and stops), for the summary
    """

    board: Target
    cameras: list[Camera]
    stops: list[Stop]
    mount: Mount = EYE_IN_HAND
    units: str = "mm"
    source: str = "<memory>"
    internal_images: dict[str, list[Path]] = field(default_factory=dict)
    ground_truth: dict | None = None
    robot: KinematicModel | None = None
    mount_from: str | None = "given"
    poses_follow_mount: bool = False
    board_given: bool = True
    reading: str | None = None

    def __post_init__(self):
        where = self.source
        try:
            object.__setattr__(self, "mount", mount_named(self.mount))
        except CalibrationError as exc:
            raise CalibrationError(f"{where}: {exc}") from None
        checks.length_unit(self.units, f"{where}: units")
        if not isinstance(self.board, Target):
            raise CalibrationError(f"{where}: board must be a calibration target, got"
                                   f" {type(self.board).__name__}")
        names = self._checked_cameras()
        if len(self.stops) < MIN_STOPS:
            raise CalibrationError(
                f"{where}: {len(self.stops)} robot stops; at least {MIN_STOPS} are needed"
                " (more, with varied rotations, for a good calibration)")
        if len(self.stops) > limits.MAX_STOPS:
            raise CalibrationError(f"{where}: {len(self.stops)} robot stops; at most"
                                   f" {limits.MAX_STOPS} are accepted")
        object.__setattr__(self, "stops", [self._checked_stop(i, s, names)
                                           for i, s in enumerate(self.stops)])
        self._check_ground_truth()

    def _checked_cameras(self) -> list[str]:
        """Checks the cameras (and keeps a list of them); returns their names."""
        where = self.source
        if not self.cameras:
            raise CalibrationError(f"{where}: no cameras")
        if len(self.cameras) > limits.MAX_CAMERAS:
            raise CalibrationError(f"{where}: {len(self.cameras)} cameras; at most"
                                   f" {limits.MAX_CAMERAS} are accepted")
        for c in self.cameras:
            if not isinstance(c, Camera):
                raise CalibrationError(f"{where}: cameras must be Camera objects, got"
                                       f" {type(c).__name__}")
        names = [c.name for c in self.cameras]
        if len(set(names)) != len(names):
            raise CalibrationError(f"{where}: camera names repeat: {names}")
        object.__setattr__(self, "cameras", list(self.cameras))
        return names

    def _check_ground_truth(self) -> None:
        """Counts of ``ground_truth`` against the cameras and stops (the reader checked the
        file's shapes); an entry that cannot be used is an error now, not after the solve."""
        gt = self.ground_truth
        if gt is None:
            return
        where = f"{self.source}: ground truth"
        if not isinstance(gt, dict):
            raise CalibrationError(f"{where}: expected an object, got {checks.kind(gt)}")
        n_cameras = len(self.cameras)
        for key in ("world_T_base", "hand_T_board"):
            if key in gt:
                _checked_pose(gt[key], f"{where}: {key}")
        for key, count, what in (("camera_T_hand", n_cameras, "cameras"),
                                 ("camera_T_base", n_cameras, "cameras"),
                                 ("intrinsics", n_cameras, "cameras"),
                                 ("hand_T_base", len(self.stops), "robot stops")):
            if key not in gt:
                continue
            entries = gt[key]
            if not isinstance(entries, (list, tuple)) or len(entries) != count:
                got = len(entries) if isinstance(entries, (list, tuple)) else checks.kind(entries)
                raise CalibrationError(f"{where}: {key} has {got} entries but the dataset has"
                                       f" {count} {what}; give one per {what[:-1]}")
            if key != "intrinsics":
                for k, pose in enumerate(entries):
                    if pose is not None or key == "hand_T_base":  # a camera's may be unknown
                        _checked_pose(pose, f"{where}: {key}[{k}]")

    def _checked_stop(self, i: int, stop: Stop, names: list[str]) -> Stop:
        where = f"{self.source}: stop {i}"
        if not isinstance(stop, Stop):
            raise CalibrationError(f"{where}: expected a Stop, got {type(stop).__name__}")
        for cam, obs in stop.observations.items():
            if not isinstance(obs, Observation):
                raise CalibrationError(f"{where}, camera {cam}: expected an Observation, got"
                                       f" {type(obs).__name__}")
        for cam in stop.observations:
            if cam not in names:
                raise CalibrationError(f"{where} has an observation for unknown camera {cam!r}"
                                       f" (cameras: {names})")
        observations = {cam: self._checked_observation(f"{where}, camera {cam}", obs)
                        for cam, obs in stop.observations.items()}
        return Stop(_checked_pose(stop.hand_T_base, f"{where}: hand_T_base"),
                    MappingProxyType(observations), self._checked_joints(where, stop.joints))

    def _checked_joints(self, where: str, joints) -> np.ndarray | None:
        if joints is None:
            return None
        if self.robot is None:
            raise CalibrationError(f"{where}: joint readings but no robot model; give the"
                                   " dataset's \"robot\" (a DH table or a URDF file)")
        n = self.robot.n_joints
        joints = np.array(checks.array(joints, f"{where}: joints", (n,),
                                       f"{n} joint readings (rad), one per joint of the robot"
                                       " model", bound=limits.MAX_TRANSLATION), dtype=float)
        joints.setflags(write=False)  # a copy: the caller's array is left as it was
        return joints

    @property
    def has_joints(self) -> bool:
        """Whether every stop carries joint readings for the problem's robot model."""
        return self.robot is not None and all(s.joints is not None for s in self.stops)

    def _checked_observation(self, where: str, obs: Observation) -> Observation:
        pose, corners, ids = obs.camera_T_world, obs.corners, obs.point_ids
        if pose is not None:
            pose = _checked_pose(pose, f"{where}: camera_T_world")
        if corners is not None:
            if isinstance(corners, np.ndarray) and corners.dtype.kind in "iuf" \
                    and corners.size % 2 == 0:
                corners = corners.astype(float).reshape(-1, 2)
            corners = checks.array(corners, f"{where}: corners", (None, 2),
                                   "a list of [x, y] pixel positions", bound=limits.MAX_PIXEL)
            n = self.board.n_points
            if ids is None:
                if corners.shape[0] != n:
                    raise CalibrationError(
                        f"{where}: expected {n} corners (or point ids beside them), got"
                        f" {corners.shape[0]}")
                ids = np.arange(n)
            else:
                ids = np.asarray(ids).ravel()
                if ids.shape != (len(corners),) or not np.issubdtype(ids.dtype, np.integer) \
                        or (ids.size and (ids.min() < 0 or ids.max() >= n)) \
                        or len(np.unique(ids)) != ids.size:
                    raise CalibrationError(
                        f"{where}: point_ids must be {len(corners)} distinct whole numbers in"
                        f" 0..{n - 1}, one per corner")
            if not np.all(np.isfinite(corners)):
                raise CalibrationError(f"{where}: corners have NaN or inf")
        elif ids is not None:
            raise CalibrationError(f"{where}: point_ids without corners")
        return dataclasses.replace(obs, camera_T_world=pose, corners=corners, point_ids=ids)

    # -- convenience views -------------------------------------------------

    def __repr__(self) -> str:
        views = sum(len(s.observations) for s in self.stops)
        return (f"<Problem {self.source}: {self.mount.name}, {len(self.cameras)} camera(s)"
                f" {self.camera_names}, {len(self.stops)} stops, {views} views,"
                f" {self.board_shown}, units {self.units}"
                + (", robot model and joints" if self.has_joints else "") + ">")

    @property
    def board_shown(self) -> str:
        """The target as messages name it (never a stand-in the user did not give)."""
        return self.board.describe() if self.board_given else "board poses given (no board)"

    def with_mount(self, mount: Mount | str, source: str = "given") -> Problem:
        """The problem read as ``mount`` (said by ``source``): where the layout's poses
        turn with the mount (``poses_follow_mount``), every ``hand_T_base`` inverted,
        else the same poses.  Use this, not ``replace(mount=...)``, to change the mount
        of a problem a reader made."""
        new = mount_named(mount)
        stops = self.stops
        if new != self.mount and self.poses_follow_mount:
            stops = [Stop(invert(s.hand_T_base), s.observations, s.joints) for s in stops]
        return self.replace(mount=new, stops=stops, mount_from=source)

    @property
    def camera_names(self) -> list[str]:
        return [c.name for c in self.cameras]

    def camera(self, name: str) -> Camera:
        return self.cameras[self.camera_names.index(name)]

    def replace(self, **changes) -> Problem:
        if set(changes) == {"cameras"} and self.camera_names == [
                getattr(c, "name", None) for c in changes["cameras"]]:
            # New intrinsics for the same cameras: the stops were validated against these
            # names and this board, and validating them again would change no number
            # (module docstring); only the cameras are checked.
            new = copy.copy(self)
            object.__setattr__(new, "cameras", changes["cameras"])
            new._checked_cameras()
            return new
        return dataclasses.replace(self, **changes)

    def with_board_poses(self, cameras: list[Camera], camera: str,
                         poses: dict[int, np.ndarray]) -> Problem:
        """The problem with new intrinsics for the same cameras and new board poses
        (camera_T_world, (4, 4), dataset units) for ``camera`` at the stops in ``poses``.

        Equal to ``replace(cameras=..., stops=...)`` with those poses changed, without
        validating the unchanged stops again: only the cameras and the new poses are
        checked (and snapped, as on construction).
        """
        if self.camera_names != [getattr(c, "name", None) for c in cameras]:
            raise CalibrationError(f"{self.source}: with_board_poses keeps the cameras' names")
        if camera not in self.camera_names:
            raise CalibrationError(f"{self.source}: no camera {camera!r}")
        stops = list(self.stops)
        checked = _checked_poses(list(poses.values()), [
            f"{self.source}: stop {i}, camera {camera}: camera_T_world" for i in poses])
        for i, pose in zip(poses, checked):
            stop = stops[i]
            obs = stop.observations[camera]
            seen = dict(stop.observations)
            seen[camera] = dataclasses.replace(obs, camera_T_world=pose)
            stops[i] = Stop(stop.hand_T_base, MappingProxyType(seen), stop.joints)
        new = copy.copy(self)
        object.__setattr__(new, "cameras", list(cameras))
        new._checked_cameras()
        object.__setattr__(new, "stops", stops)
        return new

    def pose_stops(self, camera: str) -> list[int]:
        """Indices of stops where ``camera`` has a board pose (its set S_d)."""
        return [i for i, s in enumerate(self.stops)
                if camera in s.observations and s.observations[camera].camera_T_world is not None]

    def corner_stops(self, camera: str) -> list[int]:
        return [i for i, s in enumerate(self.stops)
                if camera in s.observations and s.observations[camera].corners is not None]


def _checked_poses(matrices: list[np.ndarray], whats: list[str]) -> list[np.ndarray]:
    """:func:`_checked_pose` of many new (n, 4, 4) float poses at once, snapped together;
    the first pose that fails is refused with its own message."""
    if not matrices:
        return []
    stack = np.asarray(matrices, dtype=float)
    rotation = stack[:, :3, :3]
    with np.errstate(invalid="ignore"):
        bad = ~np.isfinite(stack).all(axis=(1, 2))
        bad |= (np.abs(stack[:, 3] - [0.0, 0.0, 0.0, 1.0]) >
                ROTATION_TOLERANCE + 1e-5 * np.array([0.0, 0.0, 0.0, 1.0])).any(axis=1)
        bad |= np.abs(np.swapaxes(rotation, 1, 2) @ rotation - np.eye(3)).max(axis=(1, 2)) \
            > ROTATION_TOLERANCE
        bad |= np.abs(np.linalg.det(rotation) - 1.0) > ROTATION_TOLERANCE
        bad |= np.abs(stack[:, :3, 3]).max(axis=1) > limits.MAX_TRANSLATION
    if bad.any():
        # The loose test above may refuse a borderline pose the exact one accepts.
        for matrix, what in zip(matrices, whats):
            _checked_pose(matrix, what)
    u, _, vt = np.linalg.svd(rotation)
    d = np.sign(np.linalg.det(u @ vt))
    u[:, :, 2] *= d[:, None]
    stack[:, :3, :3] = u @ vt
    stack[:, 3] = [0.0, 0.0, 0.0, 1.0]
    stack.flags.writeable = False
    return list(stack)


def _checked_pose(matrix, what: str) -> np.ndarray:
    if isinstance(matrix, np.ndarray) and matrix.dtype.kind in "iuf":
        matrix = matrix.astype(float, copy=False)
    else:
        matrix = checks.array(matrix, what, (4, 4), "a numeric 4x4 matrix")
    problem = rotation_problem(matrix)
    if problem:
        raise CalibrationError(f"{what}: {problem}; fix the pose in the file")
    checks.check_translation(matrix, what)
    if not matrix.flags.writeable and rotation_problem(matrix, 1e-12) is None:
        return matrix  # snapped before (see below)
    # Snapped once and made read-only, so that validating again (replace, new stops
    # from detection) never re-projects it: an SVD of a rotation is not bit-exact, and
    # that drift once flipped a borderline rp2 run.
    snapped = orthonormalize(matrix)
    snapped.flags.writeable = False
    return snapped


__all__ = ["Camera", "Chessboard", "MIN_STOPS", "Observation", "Problem", "Stop"]

"""Where to move the robot next: candidate stops ranked by what they would teach.

A candidate is a robot pose (``hand_T_base``).  Through the current estimate each
camera's view of the board from there is predicted (:func:`predicted_view`): where the
board's points would fall in the image, checked for visibility - every point in front
of the camera and inside the image (a whole board for targets found whole or not at
all), the board seen at most :data:`MAX_VIEW_ANGLE_DEG` from face-on, and for targets
whose origin rests on the paper's ordering rule a clear first corner.  A camera that
would not see the board adds nothing.

The candidate's information is that of the joint method's factors at those predicted
corners - one reprojection factor per camera that sees the board, on X, Z_d, the
stop's pose and (refined) K_d, plus the robot prior on the stop's pose - with the
stop's pose eliminated (Schur complement), at the current noise levels.  The score is
the D-optimal one: log det of the posterior covariance of X and every Z_d (the
intrinsics marginalised) after adding it; candidates are picked greedily, each pick
added before the next is chosen, so that two candidates that teach the same thing are
not both picked.  Log det is indifferent to the units of rotation and translation.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from factors.reprojection import intrinsics_vector, reprojection_residual

from ..diagnostics.metrics import project
from ..errors import CalibrationError
from ..estimation.covariance import FREE_INTRINSICS
from ..graph.builders import calibration_of
from ..graph.measurements import corner_images, require_stops
from ..methods import METHODS
from ..methods.joint import solve_batch
from ..model import checks
from ..model.frames import Mount
from ..model.geometry import invert, make_pose, orthonormalize, rotation_problem
from ..model.problem import Camera, Problem
from ..model.targets import Target

#: A board seen more obliquely than this (normal against the line of sight) is not found.
MAX_VIEW_ANGLE_DEG = 60.0
#: Points must fall this far inside the image, pixels.
IMAGE_MARGIN_PX = 12.0
#: The paper's ordering rule needs corner 0 this much below the last corner, pixels.
ORDERING_MARGIN_PX = 15.0


@dataclass(frozen=True)
class CalibrationState:
    """What the ranking needs to know about the calibration so far (paper symbols).

    Attributes
    ----------
    board, mount : the target and the mount
    cameras : list of Camera - K, dist (pixels) and image size per camera
    X, Zs : (4, 4) arrays - the current estimate of X and each Z_d, dataset units
    pixel : per camera, the corners' noise, px per coordinate
    rotation, translation : the robot's noise per axis (rad, dataset units), hand frame
    refine : whether the intrinsics are unknowns (8 each: Cal3DS2 without skew)
    information : (g, g) - the information of [X, Z_0, ..., (K_0, ...)] with every stop's
        pose eliminated; right-perturbation tangents [rot rad, trans units] for poses
    """

    board: Target
    mount: Mount
    cameras: list[Camera]
    X: np.ndarray
    Zs: list[np.ndarray]
    pixel: list[float]
    rotation: float
    translation: float
    refine: bool
    information: np.ndarray

    @property
    def n_cameras(self) -> int:
        return len(self.cameras)

    @property
    def pose_dims(self) -> int:
        """Columns of X and the Z_d (the unknowns the score is about)."""
        return 6 * (1 + self.n_cameras)

    def covariance(self, information: np.ndarray | None = None) -> np.ndarray:
        """(6 (1 + n), 6 (1 + n)) covariance of X and the Z_d, intrinsics marginalised."""
        return inverse(self.information if information is None else information)[
            :self.pose_dims, :self.pose_dims]

    def sigma(self, information: np.ndarray | None = None) -> dict[str, list[float]]:
        """{"X": 6 sigmas, "Z0": ...}: rad x3, dataset units x3."""
        s = np.sqrt(np.maximum(np.diag(self.covariance(information)), 0.0))
        names = ["X"] + [f"Z{d}" for d in range(self.n_cameras)]
        return {name: s[6 * k:6 * k + 6].tolist() for k, name in enumerate(names)}


def inverse(information: np.ndarray) -> np.ndarray:
    scale = 1.0 / np.sqrt(np.maximum(np.diag(information), 1e-300))
    scaled = information * np.outer(scale, scale)
    try:
        return np.linalg.inv((scaled + scaled.T) / 2) * np.outer(scale, scale)
    except np.linalg.LinAlgError:
        raise CalibrationError("the calibration so far is unobservable (singular"
                               " information); add stops with varied rotations") from None


def _log_det(covariance: np.ndarray) -> float:
    sign, value = np.linalg.slogdet((covariance + covariance.T) / 2)
    return float(value) if sign > 0 else float("inf")


def image_size_of(camera: Camera) -> tuple[int, int]:
    """(width, height) px: the camera's own, or twice its principal point."""
    if camera.image_size is not None:
        return tuple(camera.image_size)
    return round(2 * camera.K[0, 2]), round(2 * camera.K[1, 2])


def predicted_view(board: Target, camera: Camera, camera_T_board: np.ndarray):
    """(point ids, (k, 2) pixels) the camera would see of the board from
    ``camera_T_board`` (the paper's A), or None when it would not find the board
    (module docstring)."""
    points = board.points
    in_camera = points @ camera_T_board[:3, :3].T + camera_T_board[:3, 3]
    centre = points.mean(axis=0) @ camera_T_board[:3, :3].T + camera_T_board[:3, 3]
    if centre[2] <= 0:
        return None
    normal = camera_T_board[:3, 2]
    if abs(normal @ centre) / np.linalg.norm(centre) < np.cos(np.radians(MAX_VIEW_ANGLE_DEG)):
        return None
    front = in_camera[:, 2] > 1e-6 * board.scale
    px = np.full((len(points), 2), -1.0)
    if front.any():
        px[front] = project(camera.K, camera.dist, camera_T_board, points[front])
    w, h = image_size_of(camera)
    m = IMAGE_MARGIN_PX
    inside = front & (px[:, 0] > m) & (px[:, 0] < w - m) & (px[:, 1] > m) & (px[:, 1] < h - m)
    if inside.all() and _inside(board.outline(), camera, camera_T_board):
        if board.ambiguity is not None and px[0, 1] - px[-1, 1] <= ORDERING_MARGIN_PX:
            return None  # detection might number the corners the other way round
        return np.arange(len(points)), px
    if not board.partial_views:
        return None
    ids = np.flatnonzero(inside)
    if len(ids) < max(board.min_points, int(0.25 * len(points))):
        return None
    return ids, px[ids]


def _inside(board_points: np.ndarray, camera: Camera, camera_T_board: np.ndarray) -> bool:
    """Whether every point (e.g. the board's outline: detectors need its edge) is in front
    of the camera and inside the image with the margin."""
    depth = board_points @ camera_T_board[2, :3] + camera_T_board[2, 3]
    if np.any(depth <= 0):
        return False
    px = project(camera.K, camera.dist, camera_T_board, board_points)
    w, h = image_size_of(camera)
    m = IMAGE_MARGIN_PX
    return bool(np.all((px[:, 0] > m) & (px[:, 0] < w - m) & (px[:, 1] > m) &
                       (px[:, 1] < h - m)))


def _stop_information(state: CalibrationState, B: np.ndarray, views) -> np.ndarray:
    """(g, g) information one stop adds: its views [(d, (k, 3) points, (k, 2) pixels)]
    and its robot prior at B (the paper's), the stop's pose eliminated."""
    n = state.n_cameras
    g = state.information.shape[0]
    A = np.zeros((g, g))
    C = np.zeros((6, g))
    D = np.zeros((6, 6))
    for d, points, pixels in views:
        cam = state.cameras[d]
        cal, k3 = calibration_of(cam.K, cam.dist)
        _, d_x, d_z, d_k = reprojection_residual(state.X, state.Zs[d], intrinsics_vector(cal),
                                                 B, points, pixels, k3, jacobians=True)
        w = 1.0 / state.pixel[d]
        blocks = [(0, d_x * w), (6 * (1 + d), d_z * w)]
        if state.refine:
            blocks.append((6 * (1 + n) + 8 * d, d_k[:, FREE_INTRINSICS] * w))
        J_b = -d_x * w  # B Exp(xi) moves the points as X Exp(-xi) does
        for ca, Ja in blocks:
            for cb, Jb in blocks:
                A[ca:ca + Ja.shape[1], cb:cb + Jb.shape[1]] += Ja.T @ Jb
            C[:, ca:ca + Ja.shape[1]] += J_b.T @ Ja
        D += J_b.T @ J_b
    if not views:
        return A
    W = state.mount.robot_noise_whitening(B, state.rotation, state.translation)
    D += W.T @ W
    return A - C.T @ np.linalg.solve(D, C)


def candidate_views(state: CalibrationState, hand_T_base: np.ndarray):
    """[(camera d, (k, 3) board points, (k, 2) predicted pixels)] from one candidate."""
    B = state.mount.robot_pose(hand_T_base)
    views = []
    for d, cam in enumerate(state.cameras):
        seen = predicted_view(state.board, cam, state.Zs[d] @ B @ invert(state.X))
        if seen is not None:
            ids, px = seen
            views.append((d, state.board.points[ids], px))
    return views


@dataclass(frozen=True)
class Ranking:
    """The greedy picks, best first.

    Attributes
    ----------
    order : candidate indices, best first (at most the count asked for; fewer when the
        rest would add nothing)
    gain : per pick, the drop in log det of the covariance of X and the Z_d (nats)
    expected_sigma : per pick, {"X": 6 sigmas, "Z0": ...} once it and the picks before it
        are added (rad x3, dataset units x3)
    current_sigma : the same before any pick
    first_gain : per candidate, its gain against the current state alone (0: it would
        add nothing, e.g. no camera sees the board from there)
    visible : per candidate, the cameras that would see the board
    """

    order: list[int]
    gain: list[float]
    expected_sigma: list[dict]
    current_sigma: dict
    first_gain: list[float]
    visible: list[list[int]]

    def to_dict(self, camera_names=None) -> dict:
        names = camera_names or []
        return {"order": list(self.order), "expected_sigma": list(self.expected_sigma),
                "gain": list(self.gain), "current_sigma": self.current_sigma,
                "first_gain": list(self.first_gain),
                "visible": [[names[d] if d < len(names) else d for d in v]
                            for v in self.visible],
                "meaning": "order: candidate indices, best first; expected_sigma: 1-sigma of"
                           " X and each Z_d after adding the picks up to each one (right"
                           " perturbation, rad x3 then dataset units x3); gain: drop of log"
                           " det of their covariance per pick (nats)"}


def _group_log_dets(covariance: np.ndarray) -> float:
    """Sum of log det of each 3x3 block: every unknown's rotation and translation."""
    return sum(_log_det(covariance[a:a + 3, a:a + 3]) for a in range(0, len(covariance), 3))


SCORES = {"d-optimal": _log_det, "groups": _group_log_dets}


def rank(state: CalibrationState, hand_T_bases, count: int,
         criterion: str = "d-optimal") -> Ranking:
    """Pick ``count`` of the candidate robot poses, greedily by expected information gain.

    Parameters
    ----------
    state : the calibration so far (:func:`state_of`, or an online calibrator's)
    hand_T_bases : sequence of (4, 4) arrays - candidate robot poses (robot base ->
        hand), dataset units
    count : how many to pick

    Returns
    -------
    Ranking
    """
    increments, visible = [], []
    for hand_T_base in hand_T_bases:
        views = candidate_views(state, np.asarray(hand_T_base, float))
        visible.append([d for d, _, _ in views])
        increments.append(_stop_information(state, state.mount.robot_pose(
            np.asarray(hand_T_base, float)), views) if views else None)
    information = state.information.copy()
    score = SCORES[criterion]
    current = score(state.covariance(information))
    first = [0.0 if inc is None else current - score(state.covariance(information + inc))
             for inc in increments]
    order, gains, sigmas = [], [], []
    left = {k for k, inc in enumerate(increments) if inc is not None}
    for _ in range(max(0, int(count))):
        if not left:
            break
        scores = {k: score(state.covariance(information + increments[k])) for k in left}
        best = min(scores, key=lambda k: (scores[k], k))
        if not current - scores[best] > 0:
            break
        information = information + increments[best]
        order.append(best)
        gains.append(current - scores[best])
        sigmas.append(state.sigma(information))
        current = scores[best]
        left.discard(best)
    return Ranking(order, gains, sigmas, state.sigma(), first, visible)


def state_of(problem: Problem, **options) -> CalibrationState:
    """The calibration so far of a problem (after detection): a batch joint solve with the
    camera weights off (``options``: the joint method's, e.g. ``robot_noise``), and its
    information with the stops' poses eliminated.  When too few stops leave the robot's
    noise unobservable the joint method solves as rp2 / rp1; the ranking then assumes the
    joint method's starting robot noise (0.05 / sqrt(3) deg, 0.02 board squares)."""
    require_stops(problem, corners=True)
    own = METHODS["joint"].checked_options(options)
    solution = solve_batch(problem, **own)
    cameras = list(problem.cameras)
    if solution.calibrations is not None:
        cameras = [Camera(c.name, c.image_size, cal.K(),
                          np.r_[cal.k(), c.dist[4:] if c.dist is not None else []], "refined")
                   for c, cal in zip(cameras, solution.calibrations)]
    if solution.noise is not None:
        pixel = list(solution.noise.pixel)
        rotation, translation = solution.noise.robot_rotation, solution.noise.robot_translation
    else:
        pixel = [0.5] * len(cameras)
        rotation, translation = np.radians(0.05) / np.sqrt(3), 0.02 * problem.board.scale
    refine = own["refine_intrinsics"]
    n = len(cameras)
    g = 6 * (1 + n) + (8 * n if refine else 0)
    state = CalibrationState(problem.board, problem.mount, cameras, solution.X, solution.Zs,
                             pixel, rotation, translation, refine, np.zeros((g, g)))
    robot = solution.robot_poses or {}
    information = np.zeros((g, g))
    by_stop: dict[int, list] = {}
    for im in corner_images(problem.replace(cameras=cameras)):
        by_stop.setdefault(im.stop, []).append((im.camera, im.points, im.corners))
    for i, views in by_stop.items():
        information += _stop_information(state, robot.get(i, problem.mount.robot_pose(
            problem.stops[i].hand_T_base)), views)
    return CalibrationState(problem.board, problem.mount, cameras, solution.X, solution.Zs,
                            pixel, rotation, translation, refine, information)


def sample_candidates(state: CalibrationState, problem: Problem, count: int,
                      rng: np.random.Generator, angle_deg=(10.0, 30.0),
                      distance_scale=(0.85, 1.2)) -> list[np.ndarray]:
    """``count`` robot poses (hand_T_base) around the stops so far: a stop's camera view
    turned about the board's centre by ``angle_deg`` (about a random axis) and moved
    nearer or further by ``distance_scale``, kept when some camera would see the board."""
    seen = [(i, d) for d, cam in enumerate(problem.cameras)
            for i in problem.pose_stops(cam.name)]
    if not seen:
        raise CalibrationError(f"{problem.source}: no stop sees the board; nothing to sample"
                               " candidates around")
    centre = state.board.points.mean(axis=0)
    out = []
    for _ in range(200 * count):
        if len(out) == count:
            break
        i, d = seen[int(rng.integers(len(seen)))]
        A = state.Zs[d] @ state.mount.robot_pose(problem.stops[i].hand_T_base) @ \
            invert(state.X)
        c = A[:3, :3] @ centre + A[:3, 3]
        axis = rng.normal(size=3)
        axis *= np.radians(rng.uniform(*angle_deg)) / np.linalg.norm(axis)
        R = _rotation(axis)
        moved = make_pose(R, rng.uniform(*distance_scale) * c - R @ c) @ A
        B = invert(state.Zs[d]) @ moved @ state.X
        hand_T_base = state.mount.hand_T_base(B)
        if candidate_views(state, hand_T_base):
            out.append(hand_T_base)
    if len(out) < count:
        raise CalibrationError(f"{problem.source}: could sample only {len(out)} of {count}"
                               " candidate stops from which a camera sees the board")
    return out


def _rotation(rotation_vector: np.ndarray) -> np.ndarray:
    return cv2.Rodrigues(np.asarray(rotation_vector, float).reshape(3, 1))[0]


def read_candidates(document, where: str = "candidates") -> list[np.ndarray]:
    """hand_T_base (4, 4) per candidate from ``{"hand_T_base": [4x4, ...]}`` or
    ``{"base_T_hand": [...]}`` (a parsed JSON document)."""
    entry = checks.obj(document, where)
    keys = [k for k in ("hand_T_base", "base_T_hand") if k in entry]
    if len(keys) != 1:
        raise CalibrationError(f"{where}: give one list of poses, under \"hand_T_base\" or"
                               " \"base_T_hand\" (4x4 matrices, row-major, dataset units)")
    key = keys[0]
    poses = checks.items(entry[key], checks.Where(where) / key, 100_000, 1, "poses")
    out = []
    for k, pose in enumerate(poses):
        at = checks.Where(where) / key / k
        matrix = checks.array(pose, at, (4, 4), "a 4x4 pose")
        problem = rotation_problem(matrix)
        if problem:
            raise CalibrationError(f"{at}: {problem}")
        checks.check_translation(matrix, at)
        matrix = orthonormalize(matrix)
        out.append(matrix if key == "hand_T_base" else invert(matrix))
    return out


__all__ = ["CalibrationState", "MAX_VIEW_ANGLE_DEG", "Ranking", "candidate_views",
           "predicted_view", "rank", "read_candidates", "sample_candidates", "state_of"]

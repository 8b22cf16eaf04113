"""Simulated datasets: Shah's pose-only protocol and rendered images of any target.

Both return a :class:`~rwhe_graph.model.problem.Problem` with ``ground_truth`` set; the
CLI writes them with :mod:`rwhe_graph.io`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np

from ..diagnostics.metrics import project
from ..errors import CalibrationError
from ..io.readers import load_dataset, native, paper
from ..model.frames import EYE_IN_HAND, Mount, reframe
from ..model.frames import mount as mount_named
from ..model.geometry import (
    invert,
    make_pose,
    quaternion_to_rotation,
    random_rotation,
    rotation_to_quaternion,
)
from ..model.problem import Camera, Observation, Problem, Stop
from ..model.targets import Chessboard, Target
from ..vision.detect import detect
from .arm import ArmConfig, SimulatedArm, stand_T_base
from .render import render as render_texture


def ground_truth_doc(mount: Mount, X, Zs, cameras=None) -> dict:
    """``ground_truth.json`` of the paper's X and Z_d, in the result's names for ``mount``."""
    doc = mount.unknowns_document(np.asarray(X), [np.asarray(z) for z in Zs])
    if cameras is not None:
        doc["intrinsics"] = [{"K": c.K.tolist(), "dist": c.dist.tolist()} for c in cameras]
    return doc


# -- Shah's protocol (paper Sect. 4) --------------------------------------------

def shah_protocol(n_stops: int = 25, eta: float = 0.0, translation_scale: float = 1.0,
                  seed: int = 0) -> Problem:
    """Pose-only dataset: random A_i, X, Z; ``B_i = Z^-1 A_i X``; noise on B's rotation.

    Translations are U(0, ``translation_scale``) per component (Simulated Dataset I:
    1, II: 1000).  Noise: the unit quaternion of each B_i gets ``eta * N(0, I_4)``
    added and is renormalised (Shah 2013, Sect. 5.1).
    """
    rng = np.random.default_rng(seed)

    def random_pose():
        return make_pose(random_rotation(rng), rng.uniform(0, translation_scale, 3))

    world_T_base, camera_T_hand = random_pose(), random_pose()
    stops = []
    for _ in range(n_stops):
        camera_T_world = random_pose()
        hand_T_base = invert(camera_T_hand) @ camera_T_world @ world_T_base
        if eta > 0:
            q = rotation_to_quaternion(hand_T_base[:3, :3]) + eta * rng.normal(size=4)
            hand_T_base = make_pose(quaternion_to_rotation(q), hand_T_base[:3, 3])
        stops.append(Stop(hand_T_base=hand_T_base,
                          observations={"camera0": Observation(camera_T_world=camera_T_world)}))
    return Problem(board=Chessboard(rows=6, cols=8, square=1.0), cameras=[Camera("camera0")],
                   stops=stops, units="mm" if translation_scale > 1 else "m",
                   source=f"shah(seed={seed}, eta={eta})",
                   ground_truth=ground_truth_doc(EYE_IN_HAND, world_T_base, [camera_T_hand]))


# -- rendered images -----------------------------------------------------------

@dataclass
class RenderConfig:
    """What the rendered simulator draws; defaults resemble the paper's Dataset 1."""

    n_stops: int = 20
    n_cameras: int = 1
    image_size: tuple[int, int] = (640, 480)
    #: Any target: a chessboard is drawn analytically (as always), others from their
    #: texture (rwhe_graph.sim.render).
    board: Target = field(default_factory=lambda: Chessboard(rows=6, cols=8, square=25.0))
    distance_mm: tuple[float, float] = (330.0, 600.0)
    max_tilt_deg: float = 40.0
    max_roll_deg: float = 30.0
    pixel_noise: float = 2.0        # grey-level std of additive image noise
    blur_px: float = 0.7            # Gaussian blur sigma, pixels
    robot_rotation_noise_deg: float = 0.0
    robot_translation_noise_mm: float = 0.0
    miss_fraction: float = 0.0      # share of stops at which the last camera misses the board
    supersample: int = 3
    mount: str = "eye-in-hand"      # or "eye-to-hand": fixed cameras, board on the hand
    render_images: bool = True      # False: projected corners + corner_noise_px, no images
    corner_noise_px: float = 0.3
    #: Share of stops whose views may cut the board (targets that allow partial views).
    partial_views: float = 0.0
    seed: int = 0
    #: A simulated arm (rwhe_graph.sim.arm): the stops carry its joint readings and the
    #: poses its controller reports (nominal kinematics at the readings) instead of the
    #: true poses with robot_*_noise; the base stands where the arm reaches the views.
    arm: ArmConfig | None = None


def _intrinsics(rng, width, height) -> Camera:
    f = width * rng.uniform(0.85, 0.95)
    K = np.array([[f * rng.uniform(0.998, 1.002), 0, width / 2 + rng.uniform(-8, 8)],
                  [0, f, height / 2 + rng.uniform(-8, 8)], [0, 0, 1]])
    # k1 k2 p1 p2 k3 with k3 = 0: the model gtsam's Cal3DS2 shares with OpenCV.
    dist = np.array([rng.uniform(-0.2, -0.08), rng.uniform(0.02, 0.12),
                     rng.uniform(-1e-3, 1e-3), rng.uniform(-1e-3, 1e-3), 0.0])
    return K, dist


def _rig(rng, n_cameras):
    """camera_T_rig per camera: forward-looking cameras 70 mm apart, about 90 mm out."""
    camera_T_rigs = []
    for d in range(n_cameras):
        rig_R_camera = quaternion_to_rotation(np.r_[1.0, rng.normal(scale=0.04, size=3)])
        rig_t_camera = np.array([70.0 * d - 35.0 * (n_cameras - 1), 40.0, 90.0]) \
            + rng.normal(scale=3.0, size=3)
        camera_T_rigs.append(invert(make_pose(rig_R_camera, rig_t_camera)))
    return camera_T_rigs


_FLIP = np.diag([1.0, -1.0, -1.0])

#: carrier_T_board by what carries the board: fixed by the base it lies flat in front of
#: the robot (z down into the table); on the hand it sits 120 mm out from the flange.
_BOARD_ON = {
    "base": lambda rng: make_pose(_FLIP @ quaternion_to_rotation(
        np.r_[1.0, rng.normal(scale=0.05, size=3)]), np.array([550.0, -100.0, 20.0])),
    "hand": lambda rng: make_pose(quaternion_to_rotation(np.r_[1.0, rng.normal(scale=0.1, size=3)]),
                                  np.array([0.0, 20.0, 120.0])),
}
#: rig_T_carrier by what carries the cameras: the flange itself, or a stand ~1 m from the base.
_RIG_ON = {"hand": np.eye(4), "base": make_pose(_FLIP, [-800.0, 0.0, 900.0])}


def _look_at(camera_center, target, down_hint):
    z = target - camera_center
    z /= np.linalg.norm(z)
    y = down_hint - z * (down_hint @ z)
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    world_R_camera = np.column_stack([x, y, z])
    return invert(make_pose(world_R_camera, camera_center))  # camera_T_world


def _rays(K, dist, size, supersample):
    """Undistorted normalised rays (3, H*s, W*s) of every sub-pixel centre."""
    w, h = size
    s = supersample
    u, v = np.meshgrid((np.arange(w * s) + 0.5) / s - 0.5, (np.arange(h * s) + 0.5) / s - 0.5)
    pts = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 60, 1e-12)
    und = cv2.undistortPoints(pts, K, dist, None, None, None, criteria).reshape(-1, 2)
    return np.vstack([und.T, np.ones(len(und))]).reshape(3, h * s, w * s)


def _render(rays, camera_T_world, board: Chessboard, rng, cfg: RenderConfig) -> np.ndarray:
    w, h = cfg.image_size
    s = cfg.supersample
    world_R_camera = camera_T_world[:3, :3].T
    center = -world_R_camera @ camera_T_world[:3, 3]
    dirs = np.tensordot(world_R_camera, rays, axes=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = -center[2] / dirs[2]
    x = center[0] + lam * dirs[0]
    y = center[1] + lam * dirs[1]
    sq = board.square
    margin = 0.9 * sq
    on_paper = (lam > 0) & (x > -sq - margin) & (x < board.cols * sq + margin) \
        & (y > -sq - margin) & (y < board.rows * sq + margin)
    on_squares = (x > -sq) & (x < board.cols * sq) & (y > -sq) & (y < board.rows * sq)
    ix = np.floor(np.where(on_paper, x, 0) / sq).astype(int)
    iy = np.floor(np.where(on_paper, y, 0) / sq).astype(int)
    black = on_squares & ((ix + iy) % 2 == 0) & on_paper
    # Background: smooth random clutter, so detection sees something like a real scene.
    low = cv2.resize(rng.uniform(40, 200, size=(6, 8)), (w * s, h * s),
                     interpolation=cv2.INTER_CUBIC)
    img = np.where(on_paper, np.where(black, 25.0, 215.0), low)
    gy, gx = np.mgrid[0:h * s, 0:w * s] / (s * max(w, h))
    img *= 1.0 + 0.12 * (rng.uniform(-1, 1) * gx + rng.uniform(-1, 1) * gy)
    img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
    if cfg.blur_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), cfg.blur_px)
    img += rng.normal(scale=cfg.pixel_noise, size=img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def _sees_board(camera_T_world, K, dist, board, size, pad, partial=False):
    """(ids, pixels) of the points the camera sees: the whole board with its outline,
    or with ``partial`` any part of it with enough points (not all); else None."""
    pts = np.vstack([board.points, board.outline()])
    cam = (camera_T_world[:3, :3] @ pts.T).T + camera_T_world[:3, 3]
    if np.any(cam[:, 2] < 50):
        return None
    px = project(K, dist, camera_T_world, pts)
    w, h = size
    inside = (px[:, 0] > pad) & (px[:, 0] < w - pad) & (px[:, 1] > pad) & (px[:, 1] < h - pad)
    n = board.n_points
    if not partial:
        return (np.arange(n), px[:n]) if inside.all() else None
    ids = np.flatnonzero(inside[:n])
    enough = max(board.min_points, int(0.25 * n))
    if enough <= len(ids) < n:
        return ids, px[ids]
    return None


def _draw(rays, camera_T_world, board, rng, cfg):
    """One camera image: the chessboard analytically (every rendered set so far was made
    so), any other target from its texture."""
    if isinstance(board, Chessboard):
        return _render(rays, camera_T_world, board, rng, cfg)
    return render_texture(rays, camera_T_world, _texture(board), cfg.image_size,
                          cfg.supersample, rng, cfg.blur_px, cfg.pixel_noise)


@lru_cache(maxsize=4)
def _texture(board):
    return board.texture()


def _ordering_is_unambiguous(board, corners_px, min_dv=15.0):
    """The paper's rule puts corner 0 below the last corner; keep a clear margin (only
    targets whose origin rests on that rule need it)."""
    return board.ambiguity is None or corners_px[0, 1] - corners_px[-1, 1] > min_dv


def rendered(cfg: RenderConfig):
    """Render a multi-camera eye-in-hand dataset.

    Returns (problem, images) where ``images[d][i]`` is camera d's uint8 image at
    stop i.  Every camera has an image at every stop (the paper's layout needs
    one); where a camera does not see the whole board the image shows it partly
    or not at all, and detection reports it missing.

    With ``cfg.arm`` the hand poses are held by a simulated arm (:mod:`.arm`): poses it
    cannot reach are drawn again, the problem's ``robot`` is the nominal model, each
    stop's ``joints`` the controller's readings and ``hand_T_base`` the nominal
    kinematics at them; the ground truth adds the true model, its deviations and the
    true joint angles (``hand_T_base`` there is the true kinematics at the true angles).
    """
    arm = _arm(cfg)
    rng = np.random.default_rng(cfg.seed)
    board = cfg.board
    w, h = cfg.image_size
    cams = []
    for d in range(cfg.n_cameras):
        K, dist = _intrinsics(rng, w, h)
        cams.append(Camera(name=f"camera{d}", image_size=(w, h), K=K, dist=dist))
    mount = mount_named(cfg.mount)
    # Cameras rigid with mount.camera_on, the board with mount.board_on (frames.py).
    rig_T_carrier = _RIG_ON[mount.camera_on] if arm is None or mount.camera_on == "hand" \
        else stand_T_base(cfg.arm.camera_stand_mm)  # where the arm reaches into the views
    camera_T_carriers = [z @ rig_T_carrier for z in _rig(rng, cfg.n_cameras)]
    carrier_T_board = _BOARD_ON[mount.board_on](rng)
    if arm is not None and mount.board_on == "base":
        # The board where the arm reaches above it; its tilt as drawn.
        carrier_T_board[:3, 3] = np.asarray(cfg.arm.board_centre_mm, float) - \
            carrier_T_board[:3, :3] @ np.r_[cfg.board.points[:, :2].mean(axis=0), 0.0]
    board_frames = (mount.board_on, mount.board)
    X = reframe(carrier_T_board, board_frames, mount.X)
    X_inv = reframe(carrier_T_board, board_frames, mount.X[::-1])
    Zs = [reframe(z, ("camera", mount.camera_on), mount.Z) for z in camera_T_carriers]
    board_center = np.r_[board.points[:, :2].mean(axis=0), 0.0]
    board_width = np.ptp(board.points[:, 0]) + board.scale
    if cfg.partial_views > 0 and not board.partial_views:
        raise CalibrationError(f"a {board.describe()} is found whole or not at all; partial"
                               " views need a ChArUco board or a tag grid")
    partial_plan = rng.uniform(size=cfg.n_stops) < cfg.partial_views \
        if cfg.partial_views > 0 else np.zeros(cfg.n_stops, bool)
    rays = [_rays(c.K, c.dist, c.image_size, cfg.supersample) if cfg.render_images else None
            for c in cams]
    stops, images = [], [[] for _ in cams]
    true_hand_T_bases, arm_stops = [], []
    attempts = 0
    miss_plan = rng.uniform(size=cfg.n_stops) < cfg.miss_fraction
    while len(stops) < cfg.n_stops:
        attempts += 1
        if attempts > 200 * cfg.n_stops:
            raise RuntimeError("could not sample enough stops that see the board")
        miss = cfg.n_cameras > 1 and bool(miss_plan[len(stops)])
        partial = bool(partial_plan[len(stops)])
        # At a "miss" stop the last camera loses the board while camera 0 sees it.
        lead = 0 if miss else int(rng.integers(cfg.n_cameras))
        tilt = np.radians(rng.uniform(0, cfg.max_tilt_deg))
        azimuth = rng.uniform(0, 2 * np.pi)
        distance = rng.uniform(*cfg.distance_mm) * (0.7 if partial else 1.0)
        view = np.array([np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth),
                         -np.cos(tilt)])
        spread = 0.35 if partial else 0.12  # a partial view looks off the board's centre
        target = board_center + np.r_[rng.normal(scale=spread * board_width, size=2), 0]
        roll = np.radians(rng.uniform(-cfg.max_roll_deg, cfg.max_roll_deg))
        down = np.array([np.sin(roll), -np.cos(roll), 0.0])  # image down ~ world -y
        lead_A = _look_at(target + distance * view, target, down)  # lead camera_T_board
        B = invert(Zs[lead]) @ lead_A @ X
        As, seen = _views(B, X_inv, Zs, cams, board, partial, lead, miss)
        if seen is None:
            continue
        hand_T_base = mount.hand_T_base(B)
        joints = None
        if arm is not None:
            held = arm.stop(invert(hand_T_base))
            if held is None:
                continue  # out of the arm's reach: draw another view
            # The true pose, and the views from it (they move by the IK's 1e-9 mm).
            hand_T_base = invert(held.base_T_hand)
            As, seen = _views(mount.robot_pose(hand_T_base), X_inv, Zs, cams, board, partial,
                              lead, miss)
            if seen is None:
                continue
            arm_stops.append(held)
            joints = held.readings
        true_hand_T_bases.append(hand_T_base)
        observed = hand_T_base if arm is None else invert(held.reported_base_T_hand)
        if cfg.robot_rotation_noise_deg > 0 or cfg.robot_translation_noise_mm > 0:
            # The robot's error in the hand frame, whatever the mount: base_T_hand measured
            # = base_T_hand true @ noise^-1 (see frames.Mount.robot_noise_whitening).
            axis = rng.normal(size=3)
            axis *= np.radians(rng.normal(scale=cfg.robot_rotation_noise_deg)) \
                / np.linalg.norm(axis)
            noise_R, _ = cv2.Rodrigues(axis)
            observed = make_pose(noise_R, rng.normal(scale=cfg.robot_translation_noise_mm,
                                                     size=3)) @ hand_T_base
        stops.append(Stop(hand_T_base=observed, observations={}, joints=joints))
        for d, cam in enumerate(cams):
            if cfg.render_images:
                images[d].append(_draw(rays[d], As[d], board, rng, cfg))
            elif seen[d] is not None:
                ids, px = seen[d]
                stops[-1].observations[cam.name] = Observation(
                    corners=px + rng.normal(scale=cfg.corner_noise_px, size=px.shape),
                    point_ids=ids)
    gt = ground_truth_doc(mount, X, Zs, cams)
    gt["hand_T_base"] = [b.tolist() for b in true_hand_T_bases]
    gt["render"] = {k: (v.to_dict() if isinstance(v, (Target, ArmConfig)) else v)
                    for k, v in vars(cfg).items() if k != "arm" or v is not None}
    if arm is not None:
        gt.update(arm.ground_truth(arm_stops))
    problem = Problem(board=board, cameras=[Camera(c.name, c.image_size) for c in cams],
                      stops=stops, mount=mount, source=f"rendered(seed={cfg.seed})",
                      ground_truth=gt, robot=None if arm is None else arm.nominal)
    return problem, images


def _arm(cfg: RenderConfig) -> SimulatedArm | None:
    """The simulated arm of ``cfg`` (None without one)."""
    if cfg.arm is None:
        return None
    if cfg.robot_rotation_noise_deg > 0 or cfg.robot_translation_noise_mm > 0:
        raise CalibrationError("a simulated arm's pose errors are its kinematics, sag and"
                               " encoder noise (ArmConfig); leave robot_rotation_noise_deg and"
                               " robot_translation_noise_mm at 0")
    if not isinstance(cfg.arm, ArmConfig):
        raise CalibrationError(f"arm must be an ArmConfig, got {type(cfg.arm).__name__}")
    return SimulatedArm(cfg.arm, cfg.seed)


def _views(B, X_inv, Zs, cams, board, partial, lead, miss):
    """(camera_T_board per camera, what each sees) from the paper's B, or (As, None)
    when the stop does not show what it should: the lead camera always sees the board,
    the last one misses it at a "miss" stop, all others see it."""
    As = [z @ B @ X_inv for z in Zs]
    seen = [_sees_board(a, c.K, c.dist, board, c.image_size, 12, partial)
            for a, c in zip(As, cams)]
    seen = [v if v is not None and _ordering_is_unambiguous(board, v[1]) else None
            for v in seen]
    if seen[lead] is None:
        return As, None
    if not miss and any(px is None for px in seen):
        return As, None
    if miss and seen[-1] is not None:
        return As, None
    return As, seen


def corner_problem(n_cameras: int = 1, seed: int = 0, n_stops: int = 20,
                   pixel_noise: float = 0.3, robot_rotation_noise_deg: float = 0.0,
                   robot_translation_noise_mm: float = 0.0, detected: bool = True,
                   **config) -> Problem:
    """A corner-level simulated problem (no images): corners projected through a distorted
    lens plus ``pixel_noise`` px Gaussian noise, robot poses with noise (rotation: std of
    the angle about a random axis, deg; translation: std per axis, mm); with ``detected``,
    intrinsics by calibrateCamera and board poses by PnP.  ``config``: other
    :class:`RenderConfig` fields."""
    cfg = RenderConfig(n_stops=n_stops, n_cameras=n_cameras, render_images=False,
                       corner_noise_px=pixel_noise,
                       robot_rotation_noise_deg=robot_rotation_noise_deg,
                       robot_translation_noise_mm=robot_translation_noise_mm, seed=seed, **config)
    problem, _ = rendered(cfg)
    return detect(problem)[0] if detected else problem


def corners_at(board: Target, cameras, X, Zs, hand_T_base, mount: str | Mount = "eye-in-hand",
               pixel_noise: float = 0.0, rng: np.random.Generator | None = None,
               partial: bool = False, pad: float = 12.0) -> dict:
    """The corners each camera sees from one robot pose, as the simulator draws them.

    Parameters
    ----------
    board : the target; cameras : list of Camera with K, dist and image_size (pixels)
    X, Zs : (4, 4) arrays - the true paper's X and each Z_d (eye-in-hand world_T_base,
        camera_T_hand), dataset units
    hand_T_base : (4, 4) array - the robot's true pose (robot base -> hand)
    pixel_noise : Gaussian noise added per coordinate, px (needs ``rng``)
    partial : accept views that cut the board (targets that allow partial views)
    pad : the points must lie this far inside the image, px

    Returns
    -------
    {camera name: (point ids (k,), pixels (k, 2))} for the cameras that see the board
    (whole, or with ``partial`` in part), none for the others.
    """
    mount = mount_named(mount)
    B = mount.robot_pose(np.asarray(hand_T_base, float))
    X_inv = invert(np.asarray(X, float))
    out = {}
    for cam, Z in zip(cameras, Zs):
        seen = _sees_board(np.asarray(Z, float) @ B @ X_inv, cam.K, cam.dist, board,
                           cam.image_size, pad, partial)
        if seen is None:
            continue
        ids, px = seen
        if pixel_noise > 0:
            px = px + rng.normal(scale=pixel_noise, size=px.shape)
        out[cam.name] = (ids, px)
    return out


def look_at(camera_center, target, down_hint) -> np.ndarray:
    """(4, 4) camera_T_board of a camera at ``camera_center`` (board frame, dataset units)
    looking at ``target``, its image's down direction (y) towards ``down_hint``."""
    z = np.asarray(target, float) - camera_center
    z /= np.linalg.norm(z)
    y = down_hint - z * (down_hint @ z)
    y /= np.linalg.norm(y)
    return invert(make_pose(np.column_stack([np.cross(y, z), y, z]), camera_center))


def workspace_poses(rng: np.random.Generator, board: Target, X, Zs,
                    mount: str | Mount = "eye-in-hand", n: int = 60,
                    max_tilt_deg: float = 65.0, distance=(300.0, 1000.0)) -> list[np.ndarray]:
    """``n`` true robot poses (hand_T_base, (4, 4)) across the workspace in front of the
    board: camera 0 aimed near the board's centre from up to ``max_tilt_deg`` off its
    normal, ``distance`` (dataset units) away, rolled up to 45 degrees - candidate stops
    of which some do not see the board (:func:`corners_at` says which)."""
    mount = mount_named(mount)
    centre = np.r_[board.points[:, :2].mean(axis=0), 0.0]
    width = np.ptp(board.points[:, 0]) + board.scale
    out = []
    for _ in range(n):
        tilt = np.radians(rng.uniform(0, max_tilt_deg))
        azimuth = rng.uniform(0, 2 * np.pi)
        view = np.array([np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth),
                         -np.cos(tilt)])
        target = centre + np.r_[rng.normal(scale=0.25 * width, size=2), 0.0]
        roll = np.radians(rng.uniform(-45, 45))
        A = look_at(target + rng.uniform(*distance) * view, target,
                    np.array([np.sin(roll), -np.cos(roll), 0.0]))
        out.append(mount.hand_T_base(invert(np.asarray(Zs[0], float)) @ A @
                                     np.asarray(X, float)))
    return out


def write_rendered(cfg: RenderConfig, folder) -> Problem:
    """Render and write in the paper's layout plus ``ground_truth.json`` (a target, a
    mount or an arm the paper's layout cannot hold adds ``dataset.json``, the native
    layout, which the readers take first)."""
    problem, images = rendered(cfg)
    folder = Path(folder)
    seen = [{} for _ in problem.stops]
    for d, cam in enumerate(problem.cameras):
        cam_dir = folder / "images" / cam.name
        cam_dir.mkdir(parents=True, exist_ok=True)
        for i, img in enumerate(images[d]):
            path = cam_dir / f"{i:03d}.png"
            # Encoded here and written as bytes: OpenCV's imwrite cannot take every file name.
            _, data = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 9])
            path.write_bytes(data.tobytes())
            seen[i][cam.name] = Observation(image=path)
    problem = problem.replace(stops=[Stop(s.hand_T_base, o, s.joints)
                                     for s, o in zip(problem.stops, seen)])
    if isinstance(problem.board, Chessboard):
        paper.write(problem, folder)
    if not problem.mount.paper_layout or not isinstance(problem.board, Chessboard) \
            or problem.robot is not None:
        # The paper's layout says neither the mount, nor another target, nor a robot
        # model with joint readings; dataset.json does.
        native.write(problem, folder)
    return load_dataset(folder)

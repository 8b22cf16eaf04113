"""One calibration run: problem -> (detection) -> graph -> solution -> result document.

The graph works in the paper's symbols ``A_i X = Z_d B_i``; :mod:`.frames` says which
frames they are for the problem's mount, so the same graph serves both mounts.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from . import graph as graph_mod
from . import metrics
from .baselines import BASELINES
from .detect import DetectionReport, detect
from .errors import CalibrationError
from .geometry import rotation_angle_deg
from .init import STARTS, closed_form_start, identity_start
from .problem import Camera, Problem, Stop

LOOP_METHODS = ("c1", "c2", "geodesic")
SEPARABLE_METHODS = ("c1-separable", "c2-separable")
REPROJECTION_METHODS = ("rp1", "rp2")
PAPER_METHODS = LOOP_METHODS + SEPARABLE_METHODS + REPROJECTION_METHODS
BASELINE_METHODS = tuple(BASELINES)
METHODS = PAPER_METHODS + BASELINE_METHODS


@dataclass
class Calibration:
    """Everything a run produced; ``document()`` is the result.json contract."""

    method: str
    problem: Problem                   # after detection
    world_T_base: np.ndarray           # the paper's X (frames: problem.mount.X)
    camera_T_hand: list[np.ndarray]    # the paper's Z_d (frames: problem.mount.Z)
    solution: graph_mod.Solution
    detection: DetectionReport | None
    timing_s: dict
    metrics: dict = field(default_factory=dict)
    start: str | None = "closed-form"
    triangulated_corners: np.ndarray | None = None  # (m, 3), for rae and the viewer

    def robot_poses(self) -> list[np.ndarray]:
        """The B_i the graph used (frames: problem.mount.B)."""
        return loop_robot_poses(self.problem)

    def chain_stops(self):
        """The stops with the B_i the graph used (eye-to-hand: base_T_hand)."""
        return [Stop(hand_T_base=b, observations=s.observations)
                for b, s in zip(self.robot_poses(), self.problem.stops)]

    def document(self) -> dict:
        p = self.problem
        doc = {"method": self.method, "mount": p.mount.name, "units": p.units,
               "cameras": p.camera_names, "start": self.start}
        doc.update(p.mount.unknowns_document(self.world_T_base, self.camera_T_hand))
        doc["intrinsics"] = [{"K": c.K.tolist() if c.K is not None else None,
                              "dist": c.dist.tolist() if c.dist is not None else None}
                             for c in p.cameras]
        doc["metrics"] = self.metrics
        sol = self.solution
        if sol.covariance is not None:
            names = ["X"] + [f"Z{d}" for d in range(len(self.camera_T_hand))]
            doc["covariance"] = {
                "tangent": "right perturbation [rx, ry, rz (rad), tx, ty, tz (units)] of X"
                           " and each Z_d (the paper's symbols; see README Frames)",
                "variance_scale": sol.covariance["variance_scale"],
                **{n: c.tolist() for n, c in zip(names, sol.covariance["blocks"])},
                "sigma": {n: np.sqrt(np.diag(c)).tolist()
                          for n, c in zip(names, sol.covariance["blocks"])}}
        doc["optimizer"] = {"iterations": sol.iterations, "initial_error": sol.initial_error,
                            "final_error": sol.final_error}
        doc["timing_s"] = self.timing_s
        if self.detection is not None:
            doc["detection"] = {r.name: {"found_stops": r.found, "missing_images": r.missing,
                                         "internal_found": r.internal_found,
                                         "calibration_rms_px": r.calibration_rms_px,
                                         "intrinsics_from": r.intrinsics_from}
                                for r in self.detection.cameras}
        return doc


def loop_robot_poses(problem: Problem) -> list[np.ndarray]:
    return [problem.mount.robot_pose(s.hand_T_base) for s in problem.stops]


def needs_detection(problem: Problem) -> bool:
    return any(o.image is not None and not o.searched and
               (o.corners is None or o.camera_T_world is None)
               for s in problem.stops for o in s.observations.values()) or \
        any(c.K is None for c in problem.cameras if problem.corner_stops(c.name))


def loops_of(problem: Problem) -> list[graph_mod.Loop]:
    robot = loop_robot_poses(problem)
    return [graph_mod.Loop(d, problem.stops[i].observations[name].camera_T_world, robot[i])
            for d, name in enumerate(problem.camera_names) for i in problem.pose_stops(name)]


def check_motions(problem: Problem) -> None:
    """Detect robot motions that leave X or Z unobservable before solving.

    AX = ZB needs relative rotations about at least two distinct axes.
    """
    rotations = [s.hand_T_base[:3, :3] for s in problem.stops]
    axes = []
    for r in rotations[1:]:
        rel = r @ rotations[0].T
        if rotation_angle_deg(rel) > 1.0:
            axis = np.array([rel[2, 1] - rel[1, 2], rel[0, 2] - rel[2, 0], rel[1, 0] - rel[0, 1]])
            if np.linalg.norm(axis) > 1e-9:
                axes.append(axis / np.linalg.norm(axis))
    if not axes:
        raise CalibrationError(
            f"{problem.source}: the robot never rotates by more than 1 degree between stops;"
            " X and Z are unobservable. Record stops with varied hand orientations")
    spread = max(np.degrees(np.arccos(min(1.0, abs(a @ b)))) for a in axes for b in axes)
    if spread < 5.0:
        raise CalibrationError(
            f"{problem.source}: all robot rotations share one axis (spread {spread:.1f} deg);"
            " the rotation about it leaves X and Z unobservable. Add stops that rotate the hand"
            " about at least two different axes")


def starting_point(problem: Problem, loops, start: str):
    n = len(problem.cameras)
    if start == "identity":
        return identity_start(n)
    if start == "closed-form":
        per_camera = [([lp.camera_T_world for lp in loops if lp.camera == d],
                       [lp.hand_T_base for lp in loops if lp.camera == d]) for d in range(n)]
        return closed_form_start(per_camera)
    raise CalibrationError(f"unknown start {start!r}; use one of {STARTS}")


def calibrate(problem: Problem, method: str = "c2", start: str = "closed-form",
              weights: bool = True, distortion: str = "k1k2p1p2",
              record_history: bool = False,
              geodesic_sigmas: tuple[float, float] = (np.degrees(0.01), 1.0)) -> Calibration:
    """Run ``method`` on ``problem``; detects boards first when the problem has images.

    ``geodesic_sigmas``: (rotation deg, translation in dataset units) of the geodesic
    method's noise model - what one stop's loop error is expected to be.
    """
    if method not in METHODS:
        raise CalibrationError(f"unknown method {method!r}; use one of {', '.join(METHODS)}")
    t_start = time.perf_counter()
    report = None
    if needs_detection(problem):
        problem, report = detect(problem, distortion=distortion)
    check_motions(problem)
    loops = loops_of(problem)
    counts = [len(problem.pose_stops(n)) for n in problem.camera_names]
    for name, count in zip(problem.camera_names, counts):
        if count < 3:
            raise CalibrationError(
                f"{problem.source}: camera {name} has {count} stops with a board pose;"
                " at least 3 are needed")
    if method in BASELINES:  # closed forms of their own: no start
        start = None
        world_T_base0, camera_T_hand0 = None, None
    else:
        world_T_base0, camera_T_hand0 = starting_point(problem, loops, start)
    sigmas = {"rotation_sigma": np.radians(geodesic_sigmas[0]),
              "translation_sigma": geodesic_sigmas[1]} if method == "geodesic" else {}
    solution, stages = solve(problem, method, loops, world_T_base0, camera_T_hand0,
                             weights, record_history, **sigmas)
    if solution.calibrations is not None:
        problem = problem.replace(cameras=[
            Camera(c.name, c.image_size, cal.K(),
                   np.r_[cal.k(), c.dist[4:] if c.dist is not None else []])
            for c, cal in zip(problem.cameras, solution.calibrations)])
    timing = {"detection": report.detection_s if report else 0.0,
              "intrinsics": report.intrinsics_s if report else 0.0,
              "solve": sum(stages.values()), "solve_stages": stages}
    result = Calibration(method, problem, solution.world_T_base, solution.camera_T_hand,
                         solution, report, timing, start=start)
    result.metrics = compute_metrics(result)
    timing["total"] = time.perf_counter() - t_start
    return result


def corner_images(problem: Problem) -> list[graph_mod.ImageCorners]:
    robot = loop_robot_poses(problem)
    points = problem.board.points
    return [graph_mod.ImageCorners(d, robot[i], obs.corners, points[obs.point_ids])
            for d, name in enumerate(problem.camera_names) for i in problem.corner_stops(name)
            for obs in [problem.stops[i].observations[name]]]


def solve(problem: Problem, method: str, loops, world_T_base0, camera_T_hand0, weights: bool,
          record_history: bool, **sigmas):
    """Dispatch ``method``; rp1 starts from c2 and rp2 from rp1, as the paper does.

    Returns (solution, {stage: solve seconds}).
    """
    n = len(problem.cameras)
    counts = [len(problem.pose_stops(name)) for name in problem.camera_names]
    loop_weights = graph_mod.camera_weights(counts, weights)
    if method in LOOP_METHODS:
        sol = graph_mod.solve_loops(method, loops, n, world_T_base0, camera_T_hand0, loop_weights,
                                    record_history=record_history, **sigmas)
        return sol, {method: sol.solve_s}
    if method in BASELINES:
        return _solve_baseline(method, loops, n)
    if method in SEPARABLE_METHODS:
        sol = graph_mod.solve_separable(method.split("-")[0], loops, n, world_T_base0,
                                        camera_T_hand0, loop_weights, record_history=record_history)
        return sol, {method: sol.solve_s}
    images = corner_images(problem)
    if not images or any(c.K is None for c in problem.cameras):
        raise CalibrationError(
            f"{problem.source}: {method} needs detected corners and intrinsics for every camera;"
            " this dataset has board poses only (use c1, c2, geodesic or a separable method)")
    image_weights = graph_mod.camera_weights(
        [len(problem.corner_stops(name)) for name in problem.camera_names], weights)
    c2 = graph_mod.solve_loops("c2", loops, n, world_T_base0, camera_T_hand0, loop_weights,
                               covariance=False)
    intrinsics = [(c.K, c.dist) for c in problem.cameras]
    rp1 = graph_mod.solve_reprojection(images, n, intrinsics, c2.world_T_base,
                                       c2.camera_T_hand, image_weights,
                                       record_history=record_history and method == "rp1",
                                       covariance=method == "rp1")
    stages = {"c2": c2.solve_s, "rp1": rp1.solve_s}
    if method == "rp1":
        return rp1, stages
    rp2 = graph_mod.solve_reprojection(images, n, intrinsics, rp1.world_T_base,
                                       rp1.camera_T_hand, image_weights, refine_intrinsics=True,
                                       record_history=record_history)
    stages["rp2"] = rp2.solve_s
    return rp2, stages


def _solve_baseline(method, loops, n_cameras):
    """A comparison method per camera; X from the camera with the most stops."""
    t0 = time.perf_counter()
    per_camera = [BASELINES[method]([lp.camera_T_world for lp in loops if lp.camera == d],
                                    [lp.hand_T_base for lp in loops if lp.camera == d])
                  for d in range(n_cameras)]
    best = int(np.argmax([sum(lp.camera == d for lp in loops) for d in range(n_cameras)]))
    elapsed = time.perf_counter() - t0
    sol = graph_mod.Solution(world_T_base=per_camera[best][0],
                             camera_T_hand=[z for _, z in per_camera], solve_s=elapsed)
    return sol, {method: elapsed}


def compute_metrics(result: Calibration) -> dict:
    p = result.problem
    robot = result.robot_poses()
    X = result.world_T_base
    a_all, b_all, z_all = [], [], []
    rrmse, per_stop = [], []
    points = p.board.points
    for d, cam in enumerate(p.cameras):
        for i in p.pose_stops(cam.name):
            a_all.append(p.stops[i].observations[cam.name].camera_T_world)
            b_all.append(robot[i])
            z_all.append(result.camera_T_hand[d])
        idx = p.corner_stops(cam.name)
        if idx and cam.K is not None:
            seen = [p.stops[i].observations[cam.name] for i in idx]
            res = metrics.reprojection_residuals(
                cam.K, cam.dist, X, result.camera_T_hand[d], [robot[i] for i in idx],
                [o.corners for o in seen], [points[o.point_ids] for o in seen])
            rrmse.append(metrics.rms(res))
            per_stop.append({int(i): metrics.rms([r]) for i, r in zip(idx, res)})
        else:
            rrmse.append(None)
            per_stop.append({})
    # Per-loop Z (n, 4, 4): each loop with its own camera's Z (Eq. 22's sum over d).
    loop_args = (np.array(a_all), np.array(b_all), X, np.array(z_all))
    m = {"rrmse_px": rrmse, "rrmse_per_stop_px": per_stop,
         "e_R1": metrics.e_r1(*loop_args), "e_R2_deg": metrics.e_r2_deg(*loop_args),
         "e_t": metrics.e_t(*loop_args), "e_C": metrics.e_c(*loop_args)}
    if any(p.corner_stops(c.name) for c in p.cameras) and all(c.K is not None for c in p.cameras):
        result.triangulated_corners = metrics.triangulated_corners(
            [(c.name, c.K, c.dist) for c in p.cameras], X, result.camera_T_hand,
            result.chain_stops(), p.board.n_points)
        m["rae"] = metrics.rae_of_points(result.triangulated_corners, points)
    else:
        m["rae"] = None
    gt = p.ground_truth
    if gt:
        m["ground_truth"] = ground_truth_errors(result, gt)
    return m


def ground_truth_errors(result: Calibration, gt: dict) -> dict | None:
    truth = result.problem.mount.truth(gt)
    if truth is None:
        return None
    true_x, true_z = truth
    out = {"X": metrics.ground_truth_errors(result.world_T_base, true_x),
           "Z": [metrics.ground_truth_errors(z, t) for z, t in zip(result.camera_T_hand, true_z)]}
    return out

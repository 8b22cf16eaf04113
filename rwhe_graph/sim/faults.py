"""Faults injected into a problem, for the trust tests and benchmarks: robot poses
that are wrong (another stop's, or offset), and board detections that are false
(a flipped corner order, or corners of another image)."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from ..model.geometry import make_pose
from ..model.problem import Problem


def wrong_robot_poses(problem: Problem, fraction: float, kind: str, rng: np.random.Generator,
                      rotation_deg: float = 5.0, translation: float = 50.0):
    """``fraction`` of the stops get a wrong ``hand_T_base``: ``kind`` "swap" (another
    stop's) or "offset" (``rotation_deg`` about a random axis and ``translation`` in a
    random direction, hand frame).  Returns (problem, sorted indices of the bad stops)."""
    n = len(problem.stops)
    bad = sorted(rng.choice(n, size=max(1, round(fraction * n)), replace=False).tolist())
    stops = list(problem.stops)
    for i in bad:
        if kind == "swap":
            j = int(rng.choice([k for k in range(n) if k != i]))
            pose = problem.stops[j].hand_T_base
        elif kind == "offset":
            axis = rng.normal(size=3)
            axis *= np.radians(rotation_deg) / np.linalg.norm(axis)
            direction = rng.normal(size=3)
            pose = make_pose(cv2.Rodrigues(axis)[0],
                             translation * direction / np.linalg.norm(direction)) \
                @ problem.stops[i].hand_T_base
        else:
            raise ValueError(f"kind must be 'swap' or 'offset', got {kind!r}")
        stops[i] = dataclasses.replace(problem.stops[i], hand_T_base=np.array(pose),
                                       observations=dict(problem.stops[i].observations))
    return problem.replace(stops=stops), bad


def false_detections(problem: Problem, count: int, rng: np.random.Generator,
                     kind: str = "flipped"):
    """``count`` images get a false detection: "flipped" (the corner order turned by 180
    degrees, what a symmetric board gives) or "swapped" (another stop's corners).  The
    corners must not have been through PnP yet (pass the problem before detection, or
    with ``camera_T_world`` cleared).  Returns (problem, [(stop, camera name)])."""
    seen = [(i, name) for i, s in enumerate(problem.stops) for name, o in s.observations.items()
            if o.corners is not None]
    picks = [seen[k] for k in rng.choice(len(seen), size=count, replace=False)]
    stops = [dataclasses.replace(s, observations=dict(s.observations)) for s in problem.stops]
    for i, name in picks:
        obs = stops[i].observations[name]
        if kind == "flipped":
            corners, ids = obs.corners[::-1].copy(), obs.point_ids
        elif kind == "swapped":
            others = [j for j, n in seen if n == name and j != i]
            other = problem.stops[int(rng.choice(others))].observations[name]
            corners, ids = other.corners.copy(), other.point_ids
        else:
            raise ValueError(f"kind must be 'flipped' or 'swapped', got {kind!r}")
        stops[i].observations[name] = dataclasses.replace(obs, corners=corners, point_ids=ids,
                                                          camera_T_world=None)
    return problem.replace(stops=stops), sorted(picks)


def configuration_error(problem: Problem, rotation_deg: float, translation: float,
                        rng: np.random.Generator) -> Problem:
    """Every stop's reported ``hand_T_base`` off by an error that follows the hand's
    position, as an arm's kinematic error does (a stand-in for a DH model's): in the
    hand frame ``base_T_hand_reported = base_T_hand @ Exp(xi)``, ``xi`` a fixed random
    linear function of the hand's position (about ``rotation_deg`` / ``translation`` RMS
    over the stops)."""
    positions = np.array([np.linalg.inv(s.hand_T_base)[:3, 3] for s in problem.stops])
    centred = positions - positions.mean(axis=0)
    unit = centred / max(float(np.sqrt(np.mean(np.sum(centred ** 2, axis=1)))), 1e-12)
    A = rng.normal(size=(6, 3)) / np.sqrt(3)
    scale = np.r_[[np.radians(rotation_deg)] * 3, [translation] * 3] / np.sqrt(3)
    stops = []
    for stop, u in zip(problem.stops, unit):
        xi = scale * (A @ u)
        base_T_hand = np.linalg.inv(stop.hand_T_base) @ make_pose(
            cv2.Rodrigues(xi[:3].reshape(3, 1))[0], xi[3:])
        stops.append(dataclasses.replace(stop, hand_T_base=np.linalg.inv(base_T_hand),
                                         observations=dict(stop.observations)))
    return problem.replace(stops=stops)

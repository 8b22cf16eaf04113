"""Do the stops agree with each other?  Checks that need no solve, O(N).

Between two stops i and j of one camera, the camera's motion ``C = A_j A_i^-1`` and the
robot's ``H = B_j B_i^-1`` are conjugate, ``C = Z H Z^-1``, whatever X and Z are: they
turn by the same angle, and they move by the same distance along their rotation axis
(the screw pitch; conjugation keeps it).  A stop whose robot pose belongs to another
image (a log joined with an off-by-one, a sort by name), whose rotation is transposed
(row- against column-major) or inverted, breaks these with most other stops, and a stop
is called inconsistent when most of its pairs disagree beyond the data's own noise.

Also: stops that repeat one robot pose, and corners that lie outside their image.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from ..model.geometry import invert
from ..model.problem import Problem

#: Partners each stop is compared with: its neighbour in order, and the nearest in robot
#: pose of CANDIDATES random others (a smooth error of the arm's kinematics barely moves
#: between near poses; a pose that belongs to another image does not fit near ones).
PARTNERS = 6
CANDIDATES = 48
#: A pair agrees when its angle differs by less than this many of the data's own noise
#: scale (the pairs' lowest decile: half the stops wrong leave a quarter of the pairs
#: right), and by at least ANGLE_FLOOR_DEG ...
AGREE_SCALE = 10.0
SCALE_QUANTILE = 0.1
ANGLE_FLOOR_DEG = 0.5
#: ... and its pitch (pairs turning more than PITCH_MIN_ANGLE_DEG) likewise, at least
#: PITCH_FLOOR board squares.
PITCH_MIN_ANGLE_DEG = 10.0
PITCH_FLOOR = 0.1
#: A stop agreeing with fewer than this share of its partners, and whose pairs' median
#: angle difference is STANDS_OUT times that of the better-agreeing half, is inconsistent.
MIN_AGREEING = 0.25
STANDS_OUT = 4.0
#: Or: agreeing with fewer than DISCREPANT_BELOW of its partners, and its discrepancy
#: (angle and pitch over their tolerances) DISCREPANT times that of the better half and
#: at least DISCREPANT_FLOOR (wrong stops: 4.8-11; the others <= 1.1, Shah's eta = 0.1
#: noise up to 3.2).
DISCREPANT_BELOW, DISCREPANT, DISCREPANT_FLOOR = 0.5, 5.0, 4.0
#: A mending that explains the inconsistent stops leaves this share of all pairs agreeing.
MENDED_AGREEMENT = 0.8
#: Two robot poses closer than this (deg, board squares) are (nearly) the same pose: a
#: stop there adds its images' noise and next to nothing about X and Z.  (The shared real
#: sets' closest stops: 8 deg and 1.8 squares apart at least; copies of a pose with a
#: robot's 0.03 deg / 0.2 mm of noise each went unnamed at 0.01 deg / 0.001 squares.)
SAME_POSE = (0.5, 0.05)


def _angle_axis(R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation angles (rad) and unit axes of (n, 3, 3) rotations."""
    cos = np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0)
    angle = np.arccos(cos)
    axis = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0],
                     R[:, 1, 0] - R[:, 0, 1]], axis=1)
    norm = np.linalg.norm(axis, axis=1, keepdims=True)
    return angle, axis / np.where(norm > 0, norm, 1.0)


def _motions(poses_i: np.ndarray, poses_j: np.ndarray):
    """Angle (rad) and pitch (units) of the relative motions P_j P_i^-1, (n,) each."""
    relative = poses_j @ invert(poses_i)
    angle, axis = _angle_axis(relative[:, :3, :3])
    return angle, np.einsum("ij,ij->i", relative[:, :3, 3], axis)


def _partners(poses: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (a < b) of ``poses``: each with the next, and with the PARTNERS nearest
    (rotation angle and translation, each over its median) of CANDIDATES random others."""
    n = len(poses)
    pairs = {(k, k + 1) for k in range(n - 1)}
    R, t = poses[:, :3, :3], poses[:, :3, 3]
    for k in range(n):
        others = rng.choice(n, size=min(CANDIDATES, n), replace=False)
        others = others[others != k]
        if not len(others):
            continue
        turned, _ = _angle_axis(R[others] @ R[k].T)
        moved = np.linalg.norm(t[others] - t[k], axis=1)
        distance = turned / max(np.median(turned), 1e-9) + moved / max(np.median(moved), 1e-9)
        for m in others[np.argsort(distance)[:PARTNERS]]:
            pairs.add((min(k, int(m)), max(k, int(m))))
    a, b = np.array(sorted(pairs)).T
    return a, b


@dataclass(frozen=True)
class Pairs:
    """The pairs compared, per pair: camera, stops i and j, the differences of the
    camera's and the robot's motion angle (deg) and pitch (units; NaN where they turn
    too little for an axis), and the robot's and the camera's motion angles (deg)."""

    camera: np.ndarray
    i: np.ndarray
    j: np.ndarray
    angle_deg: np.ndarray
    pitch: np.ndarray
    turn_deg: np.ndarray
    camera_turn_deg: np.ndarray


def _differences(problem: Problem, robot, camera: np.ndarray, i: np.ndarray, j: np.ndarray):
    """Per pair (camera index, stops i and j): the differences of the camera's and the
    robot's (``robot``: every stop's B_i) motion angle (deg) and pitch, and the robot's
    and the camera's angles (deg)."""
    names = problem.camera_names
    angle, pitch, turn, camera_turn = (np.empty(len(i)) for _ in range(4))
    for d in np.unique(camera):
        mine = camera == d
        As = {k: problem.stops[k].observations[names[d]].camera_T_world
              for k in np.r_[i[mine], j[mine]]}
        angle_c, pitch_c = _motions(np.array([As[k] for k in i[mine]]),
                                    np.array([As[k] for k in j[mine]]))
        angle_h, pitch_h = _motions(np.array([robot[k] for k in i[mine]]),
                                    np.array([robot[k] for k in j[mine]]))
        turned = np.minimum(angle_c, angle_h) > np.radians(PITCH_MIN_ANGLE_DEG)
        angle[mine] = np.degrees(np.abs(angle_c - angle_h))
        pitch[mine] = np.where(turned, np.abs(pitch_c - pitch_h), np.nan)
        turn[mine] = np.degrees(angle_h)
        camera_turn[mine] = np.degrees(angle_c)
    return angle, pitch, turn, camera_turn


def _robot(problem: Problem) -> list[np.ndarray]:
    """Every stop's B_i as reported."""
    return [problem.mount.robot_pose(s.hand_T_base) for s in problem.stops]


def pairs_of(problem: Problem, robot=None, seed: int = 0) -> Pairs:
    """Each stop against its neighbours and random partners, camera by camera, with the
    robot poses ``robot`` (per stop, the paper's B_i; default the problem's)."""
    rng = np.random.default_rng(seed)
    Bs = np.array(robot if robot is not None else _robot(problem))
    camera, first, second = [], [], []
    for d, name in enumerate(problem.camera_names):
        stops = np.array(problem.pose_stops(name))
        if len(stops) < 3:
            continue
        a, b = _partners(Bs[stops], rng)
        camera.append(np.full(len(a), d))
        first.append(stops[a])
        second.append(stops[b])
    if not first:
        return Pairs(*(np.zeros(0) for _ in range(7)))
    camera, first, second = (np.concatenate(v) for v in (camera, first, second))
    return Pairs(camera, first, second, *_differences(problem, Bs, camera, first, second))


def with_robot(problem: Problem, pairs: Pairs, robot) -> Pairs:
    """The same pairs of stops compared with other robot poses (a mending's): the pairs
    are chosen once, their differences computed again."""
    return Pairs(pairs.camera, pairs.i, pairs.j,
                 *_differences(problem, robot, pairs.camera, pairs.i, pairs.j))


def _by_stop(pairs: Pairs, values: np.ndarray, how: str) -> dict:
    """{stop: the mean or the median of ``values`` over its pairs}, by one sort (a mask
    per stop over every pair was quadratic in the stops)."""
    stops = np.r_[pairs.i, pairs.j].astype(int)
    values = np.r_[values, values].astype(float)
    order = np.lexsort((values, stops))
    stops, values = stops[order], values[order]
    starts = np.flatnonzero(np.r_[True, stops[1:] != stops[:-1]])
    ends = np.r_[starts[1:], len(stops)]
    if how == "mean":
        result = np.add.reduceat(values, starts) / (ends - starts)
    else:  # the middle one (or the two middle ones) of each sorted group
        result = (values[(starts + ends - 1) // 2] + values[(starts + ends) // 2]) / 2
    return dict(zip(stops[starts].tolist(), result.tolist()))


@dataclass(frozen=True)
class Consistency:
    """How many of each stop's pairs agree.

    Attributes
    ----------
    agreeing : {stop: share of its pairs that agree}
    angle_tolerance_deg, pitch_tolerance : what "agree" meant
    median_deg : {stop: the median angle difference of its pairs}
    overall : the share of all pairs that agree
    discrepancy : {stop: the median over its pairs of the larger of angle and pitch
        difference over its tolerance}
    """

    agreeing: dict
    angle_tolerance_deg: float
    pitch_tolerance: float
    median_deg: dict = field(default_factory=dict)
    overall: float = 1.0
    discrepancy: dict = field(default_factory=dict)

    named: tuple | None = None

    @property
    def inconsistent(self) -> list[int]:
        """The stops that disagree with most partners and by far more than the stops that
        agree best do (heavy noise on every stop makes no stop stand out): in angle, or
        in angle and pitch together (one stop's translation off by 30 cm in a real set
        of 8 turns as the others do; only its pitch, on every pair, gives it away).  A
        good stop among wrong ones disagrees with them too: the worst is taken first and
        its pairs left out before the rest are judged again (``named``)."""
        if self.named is not None:
            return list(self.named)
        by_angle, by_both = (_reference(v) for v in (self.median_deg, self.discrepancy))
        return sorted(i for i, share in self.agreeing.items()
                      if _stands_out(share, self.median_deg.get(i, np.inf),
                                     self.discrepancy.get(i, 0.0), by_angle, by_both))


def _stands_out(share, angle, discrepancy, by_angle, by_both) -> bool:
    return (share < MIN_AGREEING and angle > STANDS_OUT * by_angle) or (
        share < DISCREPANT_BELOW and discrepancy > max(DISCREPANT * by_both, DISCREPANT_FLOOR))


#: Peeling (Consistency.inconsistent) is done for at most this many candidates (more: the
#: set is refused whole anyway).
MAX_PEELED = 64


def _peeled(found: Consistency, pairs: Pairs, agree: np.ndarray,
            discrepancy: np.ndarray) -> tuple:
    """The candidates of ``found`` that still stand out once the worst ones' pairs are
    left out, worst first."""
    candidates = found.inconsistent
    if len(candidates) > MAX_PEELED:
        return tuple(candidates)
    by_angle, by_both = (_reference(v) for v in (found.median_deg, found.discrepancy))
    rows = {k: np.flatnonzero((pairs.i == k) | (pairs.j == k)) for k in candidates}
    left = np.ones(len(pairs.i), bool)
    out: list[int] = []
    while True:
        judged = {}
        for k in candidates:
            mine = rows[k][left[rows[k]]]
            if k not in out and len(mine):
                judged[k] = (float(np.mean(agree[mine])), float(np.median(pairs.angle_deg[mine])),
                             float(np.median(discrepancy[mine])))
        standing = [k for k, v in judged.items() if _stands_out(*v, by_angle, by_both)]
        if not standing:
            return tuple(sorted(out))
        worst = max(standing, key=lambda k: judged[k][2])
        out.append(worst)
        left[rows[worst]] = False


def _reference(medians: dict) -> float:
    """The median of the better half of the stops' medians."""
    values = sorted(medians.values())
    return float(np.median(values[:max(1, len(values) // 2)])) if values else 0.0


def consistency(problem: Problem, robot=None, tolerances=None,
                pairs: Pairs | None = None) -> Consistency:
    """Every stop's share of agreeing pairs (module docstring); ``tolerances`` (angle
    deg, pitch units): what agrees, else from the data's own noise; ``pairs``: those of
    ``robot`` when the caller made them."""
    pairs = pairs if pairs is not None else pairs_of(problem, robot)
    if len(pairs.i) == 0:
        return Consistency({}, float("nan"), float("nan"))
    if tolerances is None:
        pitched = pairs.pitch[np.isfinite(pairs.pitch)]
        tolerances = (
            max(ANGLE_FLOOR_DEG,
                AGREE_SCALE * float(np.quantile(pairs.angle_deg, SCALE_QUANTILE))),
            max(PITCH_FLOOR * problem.board.scale,
                AGREE_SCALE * float(np.quantile(pitched, SCALE_QUANTILE))
                if len(pitched) else 0.0))
    angle_tol, pitch_tol = tolerances
    agree = (pairs.angle_deg < angle_tol) & ~(pairs.pitch > pitch_tol)
    pair_discrepancy = _pair_discrepancy(pairs.angle_deg, pairs.pitch, tolerances)
    shares, medians, discrepancy = (
        _by_stop(pairs, values, how) for values, how in (
            (agree, "mean"), (pairs.angle_deg, "median"), (pair_discrepancy, "median")))
    found = Consistency(shares, angle_tol, pitch_tol, medians, float(np.mean(agree)),
                        discrepancy)
    return dataclasses.replace(found, named=_peeled(found, pairs, agree, pair_discrepancy))


@dataclass(frozen=True)
class Verdict:
    """Which stops do not agree with the rest (``stops``; None: those of
    ``consistency``), and what most likely happened to them."""

    consistency: Consistency
    cause: str | None = None
    stops: tuple | None = None

    @property
    def inconsistent(self) -> list[int]:
        return list(self.stops) if self.stops is not None else self.consistency.inconsistent


def _mended(problem: Problem, stops, mend) -> list[np.ndarray]:
    """The paper's B_i of every stop, ``mend(hand_T_base)`` applied to ``stops``'."""
    mount, bad = problem.mount, set(stops)
    return [mount.robot_pose(mend(s.hand_T_base) if i in bad else s.hand_T_base)
            for i, s in enumerate(problem.stops)]


def _transposed(hand_T_base: np.ndarray) -> np.ndarray:
    out = hand_T_base.copy()
    out[:3, :3] = hand_T_base[:3, :3].T
    return out


MENDINGS = {"transposed": _transposed, "inverted": invert}

#: Every stop wrong alike leaves no good pairs to scale the noise by: a mending of all
#: stops (transposed, shifted, reversed) that shrinks the median angle difference this
#: many times (from at least WHOLE_MIN_DEG) says what happened to them all.
WHOLE_RATIO, WHOLE_MIN_DEG = 5.0, 0.5
#: Poses that belong to other images turn by angles unrelated to the camera's: the
#: pairs' median angle difference beyond this share of the robot's angle, or (where the
#: robot's angles spread by UNPAIRED_SPREAD_DEG) a rank correlation of the two below
#: UNPAIRED_CORRELATION, says that the poses as a whole do not go with the images.  The
#: shared real sets: at most 0.09 and at least 0.83; the paper's heaviest noise (Shah's
#: eta = 0.25, 20 seeds) 0.33 and 0.41; permuted logs: at least 0.40 with a rank
#: correlation of at most 0.20 (reversed and shifted ones are found by mending all
#: stops, in _whole; benchmarks/README.md).
UNPAIRED_RELATIVE = 0.4
UNPAIRED_CORRELATION = 0.25
UNPAIRED_SPREAD_DEG = 3.0


def _whole(problem: Problem, reported: list[np.ndarray], pairs: Pairs) -> str | None:
    """The mistake every stop shares, if mending it for all makes the ``pairs`` agree."""
    n = len(reported)
    given = float(np.median(pairs.angle_deg))
    if not given > WHOLE_MIN_DEG or n < 4:
        return None
    trials = {"transposed": _mended(problem, range(n), _transposed),
              "off by one": reported[1:] + reported[:1],
              "off by one (the other way)": reported[-1:] + reported[:-1],
              "reversed": reported[::-1],
              "off by two": reported[2:] + reported[:2],
              "off by two (the other way)": reported[-2:] + reported[:-2]}
    for cause, robot in trials.items():
        if float(np.median(with_robot(problem, pairs, robot).angle_deg)) * WHOLE_RATIO \
                < given:
            return cause
    return None


def unpaired(pairs: Pairs, leaving_out=()) -> bool:
    """Do the robot's motions, as a whole, not follow the camera's (the pairs without
    the stops ``leaving_out``)?"""
    kept = ~(np.isin(pairs.i, list(leaving_out)) | np.isin(pairs.j, list(leaving_out)))
    turn, camera_turn = pairs.turn_deg[kept], pairs.camera_turn_deg[kept]
    if len(turn) < 6:
        return False
    relative = pairs.angle_deg[kept] / np.maximum(turn, 1.0)
    if float(np.median(relative)) > UNPAIRED_RELATIVE:
        return True
    if np.std(turn) < UNPAIRED_SPREAD_DEG:
        return False
    # Of the ranks (Spearman's): two flipped boards' pairs, turning 180 deg apart, took
    # the plain correlation from 1.0 to 0.11.
    ranks = [np.argsort(np.argsort(v)) for v in (turn, camera_turn)]
    return float(np.corrcoef(*ranks)[0, 1]) < UNPAIRED_CORRELATION


#: A stop agreeing with fewer than MENDABLE_BELOW of its pairs is mended alone (its pose
#: inverted or transposed) and named so when its pairs with stops that agree (at least
#: MENDABLE_PAIRS) then disagree MENDED_RATIO times less: their median discrepancy (the
#: larger of angle and pitch difference over its tolerance) from at least MENDABLE_FROM
#: to below 1.  (Wrong stops: 4 to 280 down to 0.07-0.7; heavy random noise: 1.2 to 0.8.)
MENDABLE_BELOW, MENDABLE_PAIRS, MENDED_RATIO, MENDABLE_FROM = 0.6, 3, 10.0, 2.0


def _pair_discrepancy(angle_deg, pitch, tolerances) -> np.ndarray:
    """Per pair, the larger of angle and pitch difference over its tolerance (pitch 0
    where there is no axis)."""
    return np.fmax(angle_deg / tolerances[0], np.nan_to_num(pitch, nan=0.0) / tolerances[1])


def _discrepancy(angle_deg, pitch, tolerances) -> float:
    """The median over pairs of :func:`_pair_discrepancy`."""
    return float(np.median(_pair_discrepancy(angle_deg, pitch, tolerances)))


#: Rounds of mending (each mends the stops it can, and their partners' pairs then count).
MENDING_ROUNDS = 5


def _mendable(problem: Problem, found: Consistency, pairs: Pairs,
              reported: list[np.ndarray]) -> dict[int, str]:
    """Stops whose own pose, mended alone, agrees with their partners: {stop: cause}, in
    rounds (a wrong stop's partners that are wrong too count once mended).  (An inverted
    pose of a hand that looks down turns by nearly the right angles, and only the pitch,
    on fewer pairs, gives it away.)"""
    out: dict[int, str] = {}
    tolerances = found.angle_tolerance_deg, found.pitch_tolerance
    robot = list(reported)
    for _ in range(MENDING_ROUNDS):
        now = consistency(problem, tolerances=tolerances, pairs=pairs)
        candidates = [k for k, share in now.agreeing.items()
                      if share < MENDABLE_BELOW and k not in out]
        found_now = {}
        for k in candidates:
            # Its pairs with stops that agree (another wrong stop's pair cannot agree).
            mine = ((pairs.i == k) & ~np.isin(pairs.j, candidates)) \
                | ((pairs.j == k) & ~np.isin(pairs.i, candidates))
            if mine.sum() < MENDABLE_PAIRS:
                continue
            before = _discrepancy(pairs.angle_deg[mine], pairs.pitch[mine], tolerances)
            if before < MENDABLE_FROM:
                continue
            for cause, mend in MENDINGS.items():
                trial = list(robot)
                trial[k] = problem.mount.robot_pose(mend(problem.stops[k].hand_T_base))
                angle, pitch, *_ = _differences(problem, trial, pairs.camera[mine],
                                                pairs.i[mine], pairs.j[mine])
                after = _discrepancy(angle, pitch, tolerances)
                if after < 1.0 and after * MENDED_RATIO <= before:
                    found_now[k] = cause
                    break
        if not found_now:
            break
        out.update(found_now)
        for k, cause in found_now.items():
            robot[k] = problem.mount.robot_pose(MENDINGS[cause](problem.stops[k].hand_T_base))
        pairs = with_robot(problem, pairs, robot)
    return out


def diagnose(problem: Problem) -> Verdict:
    """The inconsistent stops, and the likeliest cause among the mistakes that make them:
    their rotations transposed, their poses inverted, or the poses shifted by one stop
    against the images (a join off by one); else "shuffled" (the poses belong to other
    images).  A mistake every stop shares is tested first, on all of them; poses that as
    a whole do not go with the images, with no stop standing out, are "unpaired"."""
    reported = _robot(problem)
    pairs = pairs_of(problem, reported)
    whole = _whole(problem, reported, pairs)
    found = consistency(problem, pairs=pairs)
    everyone = tuple(sorted(found.agreeing))
    if whole is not None:
        return Verdict(found, whole, everyone)
    mendable = _mendable(problem, found, pairs, reported)
    bad = sorted(set(found.inconsistent) | set(mendable))
    if unpaired(pairs, bad):  # what is left does not go with the images either
        return Verdict(found, "unpaired", everyone)
    if not bad:
        return Verdict(found)
    trials = {cause: _mended(problem, bad, mend) for cause, mend in MENDINGS.items()}
    n = len(reported)
    if n > 3:
        trials["off by one"] = reported[1:] + reported[:1]
        trials["off by one (the other way)"] = reported[-1:] + reported[:-1]
    tolerances = (found.angle_tolerance_deg, found.pitch_tolerance)
    for cause, robot in trials.items():
        mended = consistency(problem, tolerances=tolerances,
                             pairs=with_robot(problem, pairs, robot))
        # Mended, nearly every pair must agree (a wrong mending of all stops leaves none
        # standing out, but few pairs agreeing).
        if mended.overall >= max(MENDED_AGREEMENT, found.overall) \
                and len(mended.inconsistent) <= len(bad) // 4:
            return Verdict(found, cause, tuple(bad))
    turning_alike = [float(np.mean(pairs.angle_deg[(pairs.i == k) | (pairs.j == k)]
                                   < found.angle_tolerance_deg)) for k in bad]
    if min(turning_alike) >= MENDED_AGREEMENT:  # the rotations agree; the pitch does not
        return Verdict(found, "translation", tuple(bad))
    return Verdict(found, "shuffled", tuple(bad))


def repeated_poses(problem: Problem) -> list[list[int]]:
    """Groups of stops (two or more) whose robot poses are (nearly) the same
    (:data:`SAME_POSE`): candidates share a cell of a grid on the hand's position
    (O(N))."""
    cell = SAME_POSE[1] * problem.board.scale
    poses = [s.hand_T_base for s in problem.stops]
    cells: dict = {}
    for k, pose in enumerate(poses):
        cells.setdefault(tuple(np.floor(pose[:3, 3] / cell).astype(int)), []).append(k)
    groups, seen = [], set()
    for k, pose in enumerate(poses):
        if k in seen:
            continue
        base = np.floor(pose[:3, 3] / cell).astype(int)
        near = {m for offset in np.ndindex(3, 3, 3)
                for m in cells.get(tuple(base + np.array(offset) - 1), []) if m > k}
        group = [k] + sorted(
            m for m in near if m not in seen
            and np.linalg.norm(poses[m][:3, 3] - pose[:3, 3]) < cell
            and np.degrees(_angle_axis((poses[m][:3, :3] @ pose[:3, :3].T)[None])[0][0])
            < SAME_POSE[0])
        if len(group) > 1:
            seen.update(group)
            groups.append(group)
    return groups


def corners_outside(problem: Problem) -> list[tuple[int, str, int]]:
    """(stop, camera, corners outside the image) of every view with some, where the
    camera's image size is known."""
    out = []
    for cam in problem.cameras:
        if cam.image_size is None:
            continue
        w, h = cam.image_size
        for i in problem.corner_stops(cam.name):
            px = problem.stops[i].observations[cam.name].corners
            outside = int(np.sum((px[:, 0] < -0.5) | (px[:, 1] < -0.5) | (px[:, 0] > w - 0.5)
                                 | (px[:, 1] > h - 0.5)))
            if outside:
                out.append((i, cam.name, outside))
    return out


__all__ = ["Consistency", "Pairs", "Verdict", "consistency", "corners_outside", "diagnose",
           "pairs_of", "repeated_poses"]

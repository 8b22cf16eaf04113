"""Convention checks: the mistakes that give a wrong calibration without an error.

Each check tests a dataset's convention against the data, by the residual of the
loop ``A_i X = Z_d B_i`` after Shah's closed-form solve (OpenCV's algorithm,
:func:`~rwhe_graph.estimation.starts.shah_closed_form`), or by the images' own geometry,
and says what it found with the evidence and the fix:

- robot pose direction: the loop fits far better with every pose inverted
  (``hand_T_base`` <-> ``base_T_hand``, or the mount is the other one);
- the board's unit against the robot's: a scale fitted to the translations
  (1000 means a board in metres with poses in mm);
- the board's layout: z into the board (rows and cols swapped mirror it), the
  square's aspect (``square_height``), its sign (refused when read);
- which image belongs to which stop: names sorted as text (1, 10, 11, ..., 2)
  against by number, and a residual per stop that shows two stops swapped.

:func:`check` gives every finding (``rwhe check``); :func:`preflight` is what
``calibrate`` runs first: it raises on a definite problem and returns warnings.
Mixed image sizes in one camera are refused by detection itself.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ..errors import CalibrationError
from ..estimation.starts import ClosedForm
from ..io.readers.common import natural_key
from ..model.geometry import invert, rotation_angle_deg
from ..model.problem import Problem
from ..model.targets import Chessboard
from ..vision.detect import detect, needs_detection
from . import metrics
from .consistency import SAME_POSE, corners_outside, diagnose, repeated_poses
from .findings import OK, PROBLEM, WARNING, Finding
from .loop_fit import (
    DEFINITE_RATIO,
    LIKELY_RATIO,
    MEMO,
    MIN_WRONG_DEG,
    loop_errors,
    median_deg,
    problem_loops,
    solve_remembered,
)
from .mounts import mount_finding

#: Board-to-robot scale: refused outside [1/3, 3] (unit mix-ups are 10x, 25.4x, 1000x);
#: warned when it differs from 1 by more than this share and by 2 standard errors.
SCALE_REFUSED, SCALE_WARNED = 3.0, 0.05
#: The scale is checked only when the fit is this many sigmas from 0 (else the motions
#: do not resolve it: easy_handeye2's demo samples fit 0.0053 +- 0.0092).
SCALE_RESOLVED = 3.0
#: A stop whose loop error exceeds this many times the median (and 1 degree) stands out.
STOP_OUTLIER = 5.0


# -- the checks ------------------------------------------------------------------------

def pose_direction(problem: Problem) -> Finding | None:
    """Robot poses as given against all inverted, by the median loop errors: inverted
    when the rotation error shrinks DEFINITE_RATIO times, or LIKELY_RATIO times while
    the translation error shrinks DEFINITE_RATIO times (noisy sets: the Kinect set's
    rotations fit 3.4x, its translations 5.8x better in their right direction)."""
    given, flipped = loop_errors(problem), loop_errors(problem, inverted=True)
    if given is None or flipped is None:
        return None
    g, f = median_deg(given), median_deg(flipped)
    gt, ft = (float(np.median([e[3] for e in errors])) for errors in (given, flipped))
    rot, trans = g / max(f, 1e-9), gt / max(ft, 1e-12)
    units = problem.units
    evidence = (f"median loop error {g:.3g} deg / {gt:.3g} {units} with the poses as given,"
                f" {f:.3g} deg / {ft:.3g} {units} with every pose inverted")
    fix = ("invert every robot pose: the file's hand_T_base are base_T_hand or the other way"
           " round (in dataset.json write them under the other name); or the mount is not"
           f" {problem.mount.name}")
    if g >= MIN_WRONG_DEG and (rot >= DEFINITE_RATIO or (rot >= LIKELY_RATIO
                                                          and trans >= DEFINITE_RATIO)):
        return Finding("robot pose direction", PROBLEM,
                       f"{evidence}: the poses are inverted", fix)
    if g >= MIN_WRONG_DEG and rot >= LIKELY_RATIO:
        return Finding("robot pose direction", WARNING,
                       f"{evidence}: they may be inverted", fix)
    return Finding("robot pose direction", OK, evidence)


def _outliers(problem: Problem, inverted: bool = False) -> tuple[set, float, float]:
    """{(camera, stop)} whose loop rotation error stands out, the bound, the median."""
    errors = loop_errors(problem, inverted)
    if errors is None or len(errors) < 6:
        return set(), float("inf"), float("nan")
    median = median_deg(errors)
    bound = max(STOP_OUTLIER * median, 1.0)
    return {(d, i) for d, i, r, _ in errors if r > bound}, bound, median


def board_scale(problem: Problem, inverted: bool = False) -> Finding | None:
    """The scale s that best brings the board's translations to the robot's unit.

    With the closed-form rotations, ``R_A t_X + s t_A - t_Z = R_Z t_B`` is linear in
    t_X, every t_Z and s; s is 1 when the board and the robot use one unit.  Stops that
    do not fit the loop (:func:`stop_residuals`) are left out.
    """
    bad, _, _ = _outliers(problem, inverted)
    loops = [lp for lp in problem_loops(problem, inverted) if (lp[0], lp[1]) not in bad]
    solved = solve_remembered(loops, len(problem.cameras), inverted, every_loop=not bad)
    if solved is None:
        return None
    _, Zs = solved
    cams = [d for d in range(len(problem.cameras)) if Zs[d] is not None]
    col = {d: 3 + 3 * k for k, d in enumerate(cams)}
    n = 4 + 3 * len(cams)
    used = [(d, a, b) for d, _, a, b in loops if d in col]
    if not used:
        return None
    A = np.array([a for _, a, _ in used])
    B = np.array([b for _, _, b in used])
    blocks = np.zeros((len(used), 3, n))
    blocks[:, :, :3] = A[:, :3, :3]
    for k, (d, _, _) in enumerate(used):
        blocks[k, :, col[d]:col[d] + 3] = -np.eye(3)
    blocks[:, :, -1] = A[:, :3, 3]
    R_z = np.array([Zs[d][:3, :3] for d, _, _ in used])
    J, y = blocks.reshape(-1, n), (R_z @ B[:, :3, 3:4]).reshape(-1)
    solution, *_ = np.linalg.lstsq(J, y, rcond=None)
    s = float(solution[-1])
    dof = max(len(y) - n, 1)
    variance = float(np.sum((J @ solution - y) ** 2)) / dof
    try:
        sigma = float(np.sqrt(variance * np.linalg.inv(J.T @ J)[-1, -1]))
    except np.linalg.LinAlgError:
        return None
    units = problem.units
    evidence = f"board-to-robot scale fit {s:.4g} (1-sigma {sigma:.2g})"
    if not np.isfinite(sigma) or not abs(s) > SCALE_RESOLVED * sigma:
        # A fit whose sigma is comparable to its value says the motions cannot tell the
        # scale (small or parallel translations), not that the units differ.
        return Finding("board units", OK, f"{evidence}: these motions do not resolve the"
                       " scale, so the units are not checked")
    if s <= 0:
        return Finding("board units", WARNING, f"{evidence}: the translations do not fit a"
                       " positive scale", "check the board size and the robot's translations"
                       if problem.board_given else "check the board poses' and the robot's"
                       " translations")
    if (s > SCALE_REFUSED or s < 1 / SCALE_REFUSED) and abs(s - 1) > 5 * sigma:
        bigger = "robot's" if s > 1 else "board's"
        fix = (f"give the board's size in the robot's unit ({units}): square"
               f" {problem.board.scale:g} -> {problem.board.scale * s:.4g}, or convert the robot"
               " poses") if problem.board_given else (
               "give the board poses and the robot poses in one unit (rwhe.json's"
               " source_units says the file's)")
        return Finding("board units", PROBLEM,
                       f"{evidence}: the {bigger} translations are {max(s, 1 / s):.3g}x the"
                       " other's; the board and the robot poses are in different units", fix)
    if abs(s - 1) > max(SCALE_WARNED, 2 * sigma):
        return Finding(
            "board units", WARNING,
            f"{evidence}: the board's translations are {s:.3f}x the robot's, beyond their"
            " uncertainty",
            f"measure the printed square (stated {problem.board.scale:g} {units}; the fit says"
            f" {problem.board.scale * s:.4g}) and the robot's calibration"
            if problem.board_given else "check the tracking system's and the robot's scale")
    return Finding("board units", OK, evidence)


def board_orientation(problem: Problem) -> Finding | None:
    """Detected views must see the board's z axis point away from the camera (z into the
    board): a mirrored layout (rows and cols swapped) points it at the camera."""
    facing = []
    for name in problem.camera_names:
        for i in problem.corner_stops(name):
            pose = problem.stops[i].observations[name].camera_T_world
            if pose is not None:
                facing.append(pose[2, 2] > 0)
    if not facing:
        return None
    toward = len(facing) - int(np.sum(facing))
    evidence = f"the board's z axis points at the camera in {toward} of {len(facing)} views"
    if toward > len(facing) / 2:
        return Finding("board layout", PROBLEM,
                       f"{evidence}: the board's layout is mirrored",
                       _mirror_fix(problem))
    if toward:
        return Finding("board layout", WARNING, f"{evidence}: those views see a mirrored"
                       " board", "check those images (a reflection, or a second board)")
    return Finding("board layout", OK, evidence)


#: Share of views whose board x axis runs up-down the image beyond which rows and cols
#: look swapped (real sets: 0-38%; a swapped description: 100%).
STEEP_SHARE = 0.75


def board_axes(problem: Problem) -> Finding | None:
    """A board described with rows and cols swapped is the same board in a frame turned
    by 90 degrees: every residual stays small and X turns by 90 degrees.  The data
    cannot tell, but a board's rows usually run across the image, so a board whose x
    axis (along its ``cols`` points) runs up-down in nearly every view is warned."""
    board = problem.board.to_dict()
    if "rows" not in board or "cols" not in board or board["rows"] == board["cols"] \
            or problem.board.partial_views:
        return None
    steep = []
    for cam in problem.cameras:
        poses = [problem.stops[i].observations[cam.name].camera_T_world
                 for i in problem.corner_stops(cam.name)]
        poses = np.array([p for p in poses if p is not None], float)
        if cam.K is None or not len(poses):
            continue
        # The board's origin and its first square along x, in every view's camera at once.
        ends = np.stack([poses[:, :3, 3], poses[:, :3, 3] + problem.board.scale
                         * poses[:, :3, 0]], axis=1)
        px = metrics.project(cam.K, cam.dist, np.eye(4), ends.reshape(-1, 3)).reshape(-1, 2, 2)
        du, dv = (px[:, 1] - px[:, 0]).T
        steep += list(np.abs(dv) > np.abs(du))
    if len(steep) < 3:
        return None
    share = float(np.mean(steep))
    evidence = (f"the board's x axis (along its {board['cols']} cols) runs up-down the image"
                f" in {int(np.sum(steep))} of {len(steep)} views")
    if share > STEEP_SHARE:
        return Finding("board rows and cols", WARNING,
                       f"{evidence}: rows and cols may be swapped (then X is turned by 90"
                       " degrees about the board's z axis; nothing else shows it)",
                       f"if the board's rows of {board['cols']} points run across the images,"
                       f" all is well; if its {board['rows']} do, swap rows and cols")
    return Finding("board rows and cols", OK, evidence)


def _mirror_fix(problem: Problem) -> str:
    board = problem.board.to_dict()
    if "rows" in board and "cols" in board and board["rows"] != board["cols"]:
        return (f"swap rows and cols: the board has {board['cols']} points along its rows"
                f" direction and {board['rows']} along its cols (rows={board['cols']},"
                f" cols={board['rows']})")
    return "the board's frame must have z into the board; check its description"


def square_aspect(problem: Problem) -> Finding | None:
    """A chessboard with ``square_height`` != ``square``: do the images fit that layout
    better than square squares?  (calibrateCamera on both, up to 12 views.)"""
    board = problem.board
    height = getattr(board, "square_height", None)
    if height is None or abs(height / board.square - 1) < 1e-6:
        return None

    square = Chessboard(board.rows, board.cols, board.square)
    results = {}
    for name in problem.camera_names:
        cam = problem.camera(name)
        views = [problem.stops[i].observations[name] for i in problem.corner_stops(name)][:12]
        if len(views) < 3 or cam.image_size is None:
            continue
        for label, target in (("given", board), ("square", square)):
            obj = [np.asarray(target.points[o.point_ids], np.float32) for o in views]
            img = [np.asarray(o.corners, np.float32).reshape(-1, 1, 2) for o in views]
            rms = cv2.calibrateCamera(obj, img, tuple(cam.image_size), None, None,
                                      flags=cv2.CALIB_FIX_K3)[0]
            results.setdefault(label, []).append(rms)
    if not results:
        return None
    given, square_rms = float(np.mean(results["given"])), float(np.mean(results["square"]))
    evidence = (f"square {board.square:g} x {height:g}: the corners fit it to {given:.3g} px"
                f" RMSE, square squares to {square_rms:.3g} px")
    if square_rms * 2 < given and given > 0.5:
        return Finding("square aspect", PROBLEM, f"{evidence}: the squares are square",
                       f"drop square_height (or set it to {board.square:g})")
    return Finding("square aspect", OK, evidence)


def image_order(problem: Problem) -> Finding | None:
    """Stops' image names sorted as text where they hold numbers (1, 10, 11, ..., 2), or
    by number where text order was meant: the other order is tried against the loop
    residual, and an order that fits far better is a definite problem."""
    findings = []
    for name in problem.camera_names:
        stops = [i for i, s in enumerate(problem.stops) if name in s.observations
                 and s.observations[name].image is not None]
        names = [Path(problem.stops[i].observations[name].image).name for i in stops]
        if len(names) < 3 or not all(any(ch.isdigit() for ch in n) for n in names):
            continue
        by_text, by_number = sorted(names), sorted(names, key=natural_key)
        if by_text == by_number:
            continue
        if names == by_text:
            current, other, wanted = "text", "number", by_number
        elif names == by_number:
            current, other, wanted = "number", "text", by_text
        else:
            continue
        # Stop k holds names[k]; the other order gives stop k the image wanted[k].
        where = dict(zip(names, stops))
        order = {name: {i: where[w] for i, w in zip(stops, wanted)}}
        now, then = loop_errors(problem), loop_errors(problem, order=order)
        if now is None or then is None:
            continue
        g, f = median_deg(now), median_deg(then)
        evidence = (f"camera {name}: images are matched to stops in {current} order"
                    f" ({', '.join(names[:4])}, ...); median loop rotation error {g:.3g} deg,"
                    f" {f:.3g} deg in {other} order")
        fix = f"match the images to the stops in {other} order ({', '.join(wanted[:4])}, ...)"
        if g / max(f, 1e-9) >= DEFINITE_RATIO and g >= MIN_WRONG_DEG:
            findings.append(Finding("image order", PROBLEM, evidence, fix))
        elif current == "text":
            findings.append(Finding("image order", WARNING, evidence + " (both fit alike)",
                                    "check which image belongs to which robot pose"))
        else:
            findings.append(Finding("image order", OK, evidence))
    if not findings:
        return None
    return max(findings, key=lambda f: (PROBLEM, WARNING, OK)[::-1].index(f.level))


def stop_residuals(problem: Problem, inverted: bool = False) -> Finding | None:
    """Stops whose loop error stands out; two that fit once their images are swapped."""
    bad, bound, median = _outliers(problem, inverted)
    if not np.isfinite(bound):
        return None
    bad = sorted(bad)
    if not bad:
        return Finding("stops", OK, f"every stop fits the loop within {bound:.2g} deg (median"
                       f" {median:.2g} deg)")
    swaps = []
    # Each candidate swap is tested against one solution from the stops that fit (O(1) a
    # pair); re-solving per pair cost O(N) each, O(N^3) when the outliers grow with N.
    loops = {(d, i): (a, b) for d, i, a, b in problem_loops(problem, inverted)}
    outlying = set(bad)
    fitting = [(d, i, a, b) for (d, i), (a, b) in loops.items() if (d, i) not in outlying]
    reference = solve_remembered(fitting, len(problem.cameras), inverted)
    for k, (d, i) in enumerate(bad):
        for d2, j in bad[k + 1:]:
            if d2 != d:
                continue
            name = problem.camera_names[d]
            if reference is not None and reference[1][d] is not None:
                X, Z = reference[0], reference[1][d]
                fixed = [rotation_angle_deg((invert(loops[d, m][0] @ X) @ Z
                                             @ loops[d, r][1])[:3, :3])
                         for m, r in ((j, i), (i, j))]
            else:
                swapped = loop_errors(problem, inverted, order={name: {i: j, j: i}})
                fixed = [r for c, s, r, _ in swapped if c == d and s in (i, j)]
            if len(fixed) == 2 and max(fixed) <= bound:
                swaps.append((name, i, j))
    if swaps:
        listed = ", ".join(f"{i} and {j} (camera {name})" for name, i, j in swaps)
        return Finding("stops", WARNING, f"stops {listed} do not fit the loop (over {bound:.2g}"
                       f" deg, median {median:.2g}) but do once their images are swapped",
                       "swap those stops' images (or their robot poses)")
    listed = ", ".join(f"{i} (camera {problem.camera_names[d]})" for d, i in bad)
    return Finding("stops", WARNING, f"stops {listed} do not fit the loop (over {bound:.2g} deg,"
                   f" median {median:.2g} deg)",
                   "check those stops' images and robot poses")


#: Inconsistent stops beyond this share (and 2 stops) are refused: too many to drop.
MAX_INCONSISTENT_SHARE = 0.2
_CAUSES = {
    "transposed": "their rotations are transposed (a row- against column-major mix-up)",
    "inverted": "their poses are inverted (base_T_hand given as hand_T_base)",
    "off by one": "the robot poses are shifted by one stop against the images (a log joined"
                  " off by one)",
    "off by one (the other way)": "the robot poses are shifted by one stop against the"
                                  " images (a log joined off by one)",
    "reversed": "the robot poses are in the reverse order of the images",
    "off by two": "the robot poses are shifted by two stops against the images",
    "off by two (the other way)": "the robot poses are shifted by two stops against the"
                                  " images",
    "shuffled": "their poses seem to belong to other images (a log joined to the images by"
                " name or time in another order, or a stop skipped)",
    "translation": "their translations are wrong (their rotations agree with the images;"
                   " a number mistyped, or a unit mixed up)",
    "unpaired": "the robot poses as a whole do not go with the images (the robot turns by"
                " angles unrelated to the camera's: another order, another recording, or"
                " another robot's or camera's poses)"}


def stop_consistency(problem: Problem) -> Finding | None:
    """Stops whose relative motions disagree with the rest's (no solve needed:
    :mod:`.consistency`); refused when too many to drop, with the likely cause."""
    verdict = diagnose(problem)
    found = verdict.consistency
    if not found.agreeing:
        return None
    bad = verdict.inconsistent
    tolerance = f"{found.angle_tolerance_deg:.2g} deg, pitch {found.pitch_tolerance:.2g}" \
        f" {problem.units}"
    if not bad:
        return Finding("stop consistency", OK, f"every stop's motions agree with the others'"
                       f" (camera and robot turn alike, within {tolerance})")
    cause = _CAUSES[verdict.cause]
    evidence = (f"{len(bad)} of {len(found.agreeing)} stops ({_listed(bad)}) move unlike the"
                f" camera's images with most other stops (rotation angle or screw pitch of"
                f" the motion between two stops off by more than {tolerance}): likely {cause}")
    if len(bad) > max(2, MAX_INCONSISTENT_SHARE * len(found.agreeing)):
        return Finding("stop consistency", PROBLEM, evidence,
                       "pair each image with its own robot pose (check the log's order and"
                       " its join to the images) and the pose convention")
    return Finding("stop consistency", WARNING, evidence,
                   "check those stops' robot poses and images (the joint method flags and"
                   " drops stops that do not fit)")


def _listed(stops: list[int], most: int = 12) -> str:
    text = ", ".join(str(i) for i in stops[:most])
    return text + (f", ... ({len(stops) - most} more)" if len(stops) > most else "")


def repeated_stops(problem: Problem) -> Finding | None:
    """Stops that repeat one robot pose: they add nothing but their images' noise, and
    with fewer than 3 distinct poses the motions cannot make X and Z observable."""
    groups = repeated_poses(problem)
    if not groups:
        return None
    distinct = len(problem.stops) - sum(len(g) - 1 for g in groups)
    evidence = (f"{sum(len(g) for g in groups)} stops repeat {len(groups)} robot pose(s)"
                f" (within {SAME_POSE[0]:g} deg and {SAME_POSE[1]:g} board squares): "
                + "; ".join(f"stops {_listed(g, 6)}" for g in groups[:6])
                + f" ({distinct} distinct poses of {len(problem.stops)} stops)")
    fix = ("move the robot to a new pose for every stop (repeated poses add no information"
           " about X and Z); or, if the poses were recorded once and copied, record each")
    return Finding("repeated stops", PROBLEM if distinct < 3 else WARNING, evidence, fix)


def corners_in_image(problem: Problem) -> Finding | None:
    """Detected or given corners that fall outside their image."""
    outside = corners_outside(problem)
    if not outside:
        return None
    total = sum(n for *_, n in outside)
    where = ", ".join(f"stop {i} {cam}" for i, cam, _ in outside[:6])
    return Finding("corners", PROBLEM,
                   f"{total} corners in {len(outside)} views ({where}"
                   f"{', ...' if len(outside) > 6 else ''}) lie outside their image",
                   "give the corners in pixels of that image (x right, y down, from its"
                   " top-left corner): negated, swapped or scaled coordinates, or the wrong"
                   " image_size")


def board_ambiguity(problem: Problem) -> Finding | None:
    note = problem.board.ambiguity
    return None if note is None else Finding("board origin", OK, note)


# -- entry points ------------------------------------------------------------------------

def check_detected(problem: Problem, closed_form: ClosedForm | None = None) -> list[Finding]:
    """Every check that needs board poses, on a problem after detection; ``closed_form``:
    the closed-form solve of its loops (:func:`~rwhe_graph.graph.measurements.loops_of`),
    when the caller made it."""
    token = MEMO.set({"closed": closed_form})
    try:
        findings = [corners_in_image(problem), repeated_stops(problem),
                     pose_direction(problem), image_order(problem)]
        inverted = findings[0] is not None and findings[0].level == PROBLEM
        findings += [board_scale(problem, inverted), board_orientation(problem),
                     board_axes(problem), square_aspect(problem),
                     stop_residuals(problem, inverted), board_ambiguity(problem)]
        if not inverted:
            findings.append(stop_consistency(problem))
    finally:
        MEMO.reset(token)
    return [f for f in findings if f is not None]


def preflight(problem: Problem, closed_form: ClosedForm | None = None) -> list[str]:
    """What ``calibrate`` runs before solving: raises CalibrationError on a definite
    problem (one line, with the fix) and returns the likely ones as warnings."""
    findings = check_detected(problem, closed_form)
    for f in findings:
        if f.level == PROBLEM:
            raise CalibrationError(f"{problem.source}: {f.check}: {f.evidence}; fix: {f.fix}"
                                   " (rwhe check shows every finding)")
    return [f"{f.check}: {f.evidence}; {f.fix}" for f in findings if f.level == WARNING]


def check(problem: Problem, distortion: str = "k1k2p1p2", jobs: int | None = None,
          progress=None) -> list[Finding]:
    """Every check on a problem (detection first where there are images), for
    ``rwhe check``.  Findings that stop the rest (mixed image sizes, a board found
    nowhere) come back as one problem."""
    if needs_detection(problem):
        try:
            problem, _ = detect(problem, distortion=distortion, jobs=jobs, progress=progress)
        except CalibrationError as exc:
            return [Finding("detection", PROBLEM, str(exc),
                            "fix what the message says; the other checks need detected"
                            " boards")]
    mount, problem = mount_finding(problem)
    return ([mount] if mount is not None else []) + check_detected(problem)

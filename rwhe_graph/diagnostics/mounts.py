"""The mount a dataset does not say: tested against the data before anything is solved.

A layout that says nothing about the mount (ViSP's files, a bag, a CSV, easy_handeye2's
samples with an empty ``calibration_type``) is read as eye-in-hand and flagged
(``Problem.mount_from`` None).  What the other mount means for the loop
``A_i X = Z B_i`` depends on the layout:

- poses whose direction is fixed by the format (``base_T_hand`` whatever the mount):
  the other mount's B_i are the inverses of this one's, and the loop tells them apart
  (real sets fit 15-500x better the right way): the fitting mount is taken, with a
  warning saying so, or the set refused when neither fits clearly;
- poses that turn with the mount (easy_handeye's ``robot``: base->effector eye-in-hand,
  effector->base eye-on-base): both mounts give the same B_i, so the same loop fit and
  the same numbers under other names.  Only the user knows: refused, naming the mount
  whose geometry is likelier (a camera on the hand sits closer to the hand than the
  board to the base; a board on the hand closer to the hand than the camera to the base).
"""

from __future__ import annotations

import numpy as np

from ..errors import CalibrationError
from ..estimation.starts import ClosedForm
from ..graph.measurements import loops_of
from ..model.frames import EYE_IN_HAND, EYE_TO_HAND
from ..model.problem import Problem
from .findings import OK, PROBLEM, WARNING, Finding
from .loop_fit import DEFINITE_RATIO, LIKELY_RATIO, loop_errors

#: Said in place of Problem.mount_from once the fit chose the mount.
BY_FIT = "the loop fit; the dataset does not say"
#: The likelier mount is named when one of the two unknowns' distances is this many
#: times the other's.
SIZE_RATIO = 2.0
CHECK = "mount"
FIX = ("say it: --mount eye-in-hand (cameras on the hand) or --mount eye-to-hand (cameras"
       " fixed, board on the hand), or \"mount\" in rwhe.json")


def _medians(errors) -> tuple[float, float]:
    return (float(np.median([e[2] for e in errors])),
            float(np.median([e[3] for e in errors])))


def _likelier(problem: Problem) -> str:
    """"; as eye-in-hand ... : X is likelier": the distances the closed form of the loop
    gives under each mount's names (the same X and Z: Z's translation is camera-to-hand
    eye-in-hand, camera-to-base eye-to-hand; X's board-to-base, board-to-hand)."""
    try:
        X, Z = ClosedForm.of(loops_of(problem), len(problem.cameras)).solve()
    except (CalibrationError, ValueError, np.linalg.LinAlgError):
        return ""
    x, z = float(np.linalg.norm(X[:3, 3])), float(np.linalg.norm(Z[:3, 3]))
    u = problem.units
    text = (f"; as {EYE_IN_HAND.name} the camera is {z:.4g} {u} from the hand and the board"
            f" {x:.4g} {u} from the base, as {EYE_TO_HAND.name} the camera {z:.4g} {u} from"
            f" the base and the board {x:.4g} {u} from the hand")
    if x >= SIZE_RATIO * z:  # the short one is the camera on the hand
        return text + f": {EYE_IN_HAND.name} is likelier"
    if z >= SIZE_RATIO * x:
        return text + f": {EYE_TO_HAND.name} is likelier"
    return text


def mount_finding(problem: Problem) -> tuple[Finding | None, Problem]:
    """(what the test found, the problem to go on with: read as the mount that fits).

    None and the problem itself when the dataset says its mount or has too few loops
    to test (the stop checks refuse those)."""
    if problem.mount_from is not None:
        return None, problem
    given = loop_errors(problem)
    if not given:
        return None, problem
    mount, other = problem.mount, problem.mount.other
    if problem.poses_follow_mount:
        return Finding(CHECK, PROBLEM,
                       f"the dataset does not say its mount, and its robot poses turn"
                       f" with it, so {mount.name} and {other.name} fit the loop alike (the"
                       f" same numbers under other names){_likelier(problem)}", FIX), problem
    flipped = loop_errors(problem, inverted=True)
    (g, gt), (f, ft) = _medians(given), _medians(flipped)
    units = problem.units
    evidence = (f"the dataset does not say its mount: median loop error {g:.3g} deg /"
                f" {gt:.3g} {units} as {mount.name}, {f:.3g} deg / {ft:.3g} {units} as"
                f" {other.name}")
    rot, trans = g / max(f, 1e-9), gt / max(ft, 1e-12)
    if rot >= DEFINITE_RATIO or (rot >= LIKELY_RATIO and trans >= DEFINITE_RATIO):
        return (Finding(CHECK, WARNING, f"{evidence}: solved as {other.name}",
                        f"--mount {other.name} says so (and silences this)"),
                problem.with_mount(other, BY_FIT))
    back = f / max(g, 1e-9)
    if back >= DEFINITE_RATIO or (back >= LIKELY_RATIO and ft / max(gt, 1e-12)
                                  >= DEFINITE_RATIO):
        return Finding(CHECK, OK, f"{evidence}: {mount.name}"), problem.with_mount(mount,
                                                                                  BY_FIT)
    return Finding(CHECK, PROBLEM, f"{evidence}: neither fits clearly better", FIX), problem


def settle_mount(problem: Problem) -> tuple[Problem, list[str]]:
    """What ``calibrate`` does before its checks: the problem read as the mount that fits
    and the warnings; raises CalibrationError when the data cannot tell."""
    finding, settled = mount_finding(problem)
    if finding is None or finding.level == OK:
        return settled, []
    if finding.level == PROBLEM:
        raise CalibrationError(f"{problem.source}: {finding.check}: {finding.evidence}; fix:"
                               f" {finding.fix}")
    return settled, [f"{finding.check}: {finding.evidence}; {finding.fix}"]

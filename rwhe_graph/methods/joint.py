"""The joint method: every stop's robot pose is a variable, tied to what the robot said.

Graph: X, every Z_d, one Pose3 B_i per stop (and, refined, each camera's Cal3DS2);
a prior per stop between B_i and the robot's measurement with the robot's noise
(hand frame, :meth:`rwhe_graph.model.frames.Mount.robot_noise_whitening`), and one
reprojection factor per image through Z_d B_i X^-1
(:func:`factors.make_joint_reprojection_factor`).  It is the maximum-likelihood
estimate when both the corners and the robot are noisy; with the robot noise set to
zero it is rp1 (rp2 with refined intrinsics).

Noise levels (pixels per camera; robot rotation and translation) are estimated by
variance components (Foerstner): at the optimum with sigmas s_k, each group's
whitened residuals e_k and redundancy r_k = n_k - tr(Sigma A_k^T A_k) give
s_k^2 <- s_k^2 e_k^T e_k / r_k; solve again until they settle.  The robot's two
groups use the median of the per-stop ratios, so that a few wrong stops cannot
inflate them.

Outliers: a few rounds with a Cauchy kernel (default) on every robot prior and a
median variance-component step for the robot, the intrinsics held where they start
(calibrateCamera's or the dataset's: a false detection refined into them can collapse a
focal length; where the test after this stage fails in bulk, it runs again with them
free); then each stop's standardised prior residual
T_i = e_i^T (I - A_i Sigma A_i^T)^-1 e_i of the plain model (Baarda's test:
chi-square(6) for a good stop; for a prior already left out, its predicted residual
with I + A Sigma A^T) and each image's likewise flag what does not fit.  A flagged
stop loses its prior (its images stay: with a free pose they still inform the
cameras), a flagged image its factor; the plain graph is solved again with
variance components and tested again until the flags stop changing.  In the trust
study T_i > 50 flagged 492 of 492 bad stops and none of 2,788 good ones (good stops'
T: median 5.4, largest 32.7; the smallest of a bad stop 1,118).

Intrinsics are refined with the rest by default: with them held at calibrateCamera's,
their own error bounds Z from below and the sigmas cover the truth in 0-11% of trials
(the trust study); refined, in 60-78%.  ``refine_intrinsics=False`` holds them.

Covariance: the marginal of X and each Z_d at the optimum with the estimated noise;
with intrinsics held at calibrateCamera's, their own uncertainty is carried in to
first order (intrinsics given by the dataset and held are taken as exact).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import gtsam
import numpy as np

from ..estimation.arrow import ArrowSystem
from ..graph.builders import (add_joint_reprojection_factors, add_robot_priors,
                              add_skew_priors, calibration_of, pose_values)
from ..estimation.covariance import FREE_INTRINSICS, intrinsics_covariance
from ..errors import CalibrationError, UnobservableError
from ..estimation.information import (FactorNormal, covariances, linearise, redundancy,
                                      standardised)
from ..graph.keys import KEYS
from ..graph.measurements import require_stops
from ..estimation.lm import levenberg_marquardt, lm_params
from ..estimation.stats import chi2_isf, chi2_quantile, chi2_sf
from .base import Method, MethodInput, Option, Solution
from .loops import history_recorder, solve_loops
from .reprojection import solve_reprojection

#: A stop's prior is flagged above this chi-square(6) statistic (see the module doc);
#: an image above the quantile of its own dimension with the same tail probability.
PRIOR_BOUND = 50.0
VCE_MAX_ROUNDS = 20
VCE_TOLERANCE = 0.02
#: Variance components have also settled when a round moves X and every Z_d by less than
#: this share of their sigma and changes those sigmas by less than 1%: along the weakly
#: identified robot rotation / translation ridge the levels can creep for many rounds
#: without effect on the answer.
VCE_SETTLED_SIGMA = 0.02
VCE_SETTLED_CHANGE = 0.01
#: Rounds of the robust stage, and of the test / solve-again loop after it.
ROBUST_ROUNDS = 4
RETEST_ROUNDS = 3
#: The robust stage's LM stops at this relative decrease (the plain stage's: 1e-12).  Its
#: values only start the plain stage and feed the outlier test; under the kernel's
#: reweighting LM converges linearly and the last digits cost a third of joint's
#: iterations.  Against 1e-12 (24 simulated problems, 20-40 stops, 1-2 cameras, with and
#: without 15% wrong stops): X and Z within 7e-4 sigma, sigmas and noise levels within
#: 6e-4, the same flags, 20-45% fewer iterations.
ROBUST_TOLERANCE = 1e-6
#: A group whose redundancy is below this share of its rows cannot resolve a smaller
#: sigma (the data do not see that noise): it is held where it is.
MIN_REDUNDANCY_SHARE = 0.05


@dataclass
class NoiseLevels:
    """The noise the joint graph is weighted with.

    pixel : per camera, px per coordinate; rotation : the robot's, rad per axis;
    translation : the robot's, dataset units per axis (both in the hand frame);
    estimated : by variance components (False: the robot's were given).
    """

    pixel: list[float]
    rotation: float
    translation: float
    estimated: bool = True
    pixel_estimated: bool = True

    def to_dict(self) -> dict:
        return {"pixel_px": [float(p) for p in self.pixel],
                "robot_rotation_deg": float(np.degrees(self.rotation)),
                "robot_translation": float(self.translation),
                "robot_estimated": self.estimated, "pixel_estimated": self.pixel_estimated,
                "meaning": "1-sigma per image coordinate (pixels), and per axis of the robot's"
                           " pose error in the hand frame (rotation deg, translation in"
                           " dataset units)"}


@dataclass
class Flags:
    """What did not fit: stops (robot pose vs images), images (stop, camera index)."""

    stops: set = field(default_factory=set)
    images: set = field(default_factory=set)
    evidence: list = field(default_factory=list)
    warning: str | None = None
    #: what the test used: (stops, images) of the graph it took the covariance of, the
    #: noise levels, the values and that covariance (reused when nothing has changed since)
    tested_with: tuple | None = field(default=None, repr=False, compare=False)


@dataclass
class Built:
    """A joint graph built for given noise levels and flags.

    graph : the factor graph (per-image reprojection factors, robot priors, skew priors)
    groups : per factor, its variance groups; kept : the images in it (factor order);
    priors : the stops with a prior; solver : keyword arguments for
    :func:`~rwhe_graph.estimation.lm.levenberg_marquardt` (the error and the step from one pass
    per camera, :class:`~rwhe_graph.estimation.arrow.ArrowSystem`); linearise : values -> the
    factors linearised in order, for :mod:`~rwhe_graph.estimation.information`.
    """

    graph: gtsam.NonlinearFactorGraph
    groups: list
    kept: list
    priors: list
    solver: dict
    linearise: object


class JointGraph:
    """One joint problem: its measurements, and graphs built for given noise levels."""

    def __init__(self, inp: MethodInput, refine: bool):
        self.inp = inp
        self.refine = refine
        self.images = inp.images
        self.n = inp.n_cameras
        self.stops = sorted({im.stop for im in self.images})
        mount = inp.problem.mount
        self.Bs = {i: mount.robot_pose(inp.problem.stops[i].hand_T_base) for i in self.stops}
        self.calibrations = [calibration_of(c.K, c.dist) for c in inp.problem.cameras]
        self.weights = inp.image_weights()
        self.pose_keys = [KEYS.x] + [KEYS.z(d) for d in range(self.n)]
        self.k_keys = [KEYS.k(d) for d in range(self.n)]
        self.dims = dict.fromkeys(self.pose_keys, 6) | {KEYS.b(i): 6 for i in self.stops} \
            | dict.fromkeys(self.k_keys, 9)

    def build(self, noise: NoiseLevels, kernel=None, threshold=3.0,
              flags: Flags | None = None, refine: bool | None = None) -> Built:
        """The graph for these noise levels and flags, with what the solver and the
        statistics use instead of a callback per image (:class:`Built`)."""
        refine = self.refine if refine is None else refine
        flags = flags or Flags()
        graph, groups = gtsam.NonlinearFactorGraph(), []
        kept = [im for im in self.images if (im.stop, im.camera) not in flags.images]
        sigmas = [p / np.sqrt(w) if w > 0 else np.inf for p, w in zip(noise.pixel, self.weights)]
        images = add_joint_reprojection_factors(graph, kept, self.calibrations, sigmas, refine,
                                                shared=True)
        groups += [[(("pixel", im.camera), slice(None))] for im in kept]
        rest = gtsam.NonlinearFactorGraph()  # gtsam's own factors: it evaluates them
        priors = {i: B for i, B in self.Bs.items() if i not in flags.stops}
        add_robot_priors(rest, priors, noise.rotation, noise.translation, self.inp.problem.mount,
                         kernel=kernel, threshold=threshold)
        groups += [[(("rotation", i), slice(0, 3)), (("translation", i), slice(3, 6))]
                   for i in priors]
        if refine:
            add_skew_priors(rest, self.calibrations)
            groups += [[] for _ in range(self.n)]
        graph.push_back(rest)
        if any(im.error is None for im in images):  # robust images: gtsam's own passes
            return Built(graph, groups, kept, list(priors), {},
                         lambda values: linearise(graph, values, self.dims))
        solver = {"error": lambda values: sum(im.error(values) for im in images)
                  + rest.error(values),
                  "system": ArrowSystem(images, rest, self.pose_keys + (self.k_keys if refine
                                                                          else []),
                                        self.dims, [KEYS.b(i) for i in self.stops])}
        # Each camera's images' places among the factors (the builder's camera order).
        places = [[p for p, im in enumerate(kept) if im.camera == d]
                  for d in sorted({im.camera for im in kept})]
        return Built(graph, groups, kept, list(priors), solver,
                     lambda values: self._linearise(len(kept), places, images, rest, values))

    def _linearise(self, n_images, places, images, rest, values) -> list:
        """The graph's factors linearised in its order: the images in information form
        from one pass per camera, gtsam's own factors as rows."""
        out: list = [None] * n_images
        for shared, positions in zip(images, places):
            blocks = shared.blocks(values)
            N, Je = blocks.normal_form()
            widths = [6, 6, 6] + ([N.shape[1] - 18] if N.shape[1] > 18 else [])
            tail = [shared.key_k] if len(widths) == 4 else []
            for j, i in enumerate(shared.order):
                out[positions[i]] = FactorNormal(
                    [shared.key_x, shared.key_z, shared.keys_b[j]] + tail, widths, N[j],
                    -Je[j], float(blocks.ee[j]), int(shared.rows[j]))
        return out + linearise(rest, values, self.dims)

    def values(self, X, Zs, Bs) -> gtsam.Values:
        values = pose_values(X, Zs)
        for i in self.stops:
            values.insert(KEYS.b(i), gtsam.Pose3(Bs[i]))
        if self.refine:
            for key, (cal, _) in zip(self.k_keys, self.calibrations):
                values.insert(key, cal)
        return values

    def system(self, linearised, values, refine: bool | None = None):
        """(linearised factors, covariances) with the stops' poses eliminated;
        ``linearised``: a :class:`Built`'s ``linearise``."""
        refine = self.refine if refine is None else refine
        rows = linearised(values)
        return rows, covariances(rows, self.pose_keys + (self.k_keys if refine else []),
                                 self.dims, {KEYS.b(i) for i in self.stops})

    def chain_starts(self, X, Zs) -> dict[int, np.ndarray]:
        """B_i from the images (Z_d^-1 A_i X, the first camera that saw stop i): a stop
        whose robot pose is wrong starts where its images put it."""
        starts = dict(self.Bs)
        for i in self.stops:
            for d, name in enumerate(self.inp.problem.camera_names):
                obs = self.inp.problem.stops[i].observations.get(name)
                if obs is not None and obs.camera_T_world is not None:
                    starts[i] = np.linalg.inv(Zs[d]) @ obs.camera_T_world @ X
                    break
        return starts


def update_noise(noise: NoiseLevels, stats: dict, floors,
                 robust: bool = False) -> tuple[NoiseLevels, float]:
    """One variance-component step; returns the new levels and the largest relative change.

    ``stats``: :func:`~rwhe_graph.estimation.information.redundancy` of groups ("pixel", d) and
    ("rotation", i) / ("translation", i) per stop.  ``robust``: the robot's levels from
    the median of the per-stop ratios (a few bad stops cannot inflate them; the plain
    Foerstner step, the sums, after the outliers are out).
    """
    pixel, change = [], 0.0
    for d, old in enumerate(noise.pixel):
        s = stats.get(("pixel", d))
        if s is None or s["redundancy"] <= 0 or not noise.pixel_estimated:
            pixel.append(old)
            continue
        factor = np.sqrt(s["ee"] / s["redundancy"])
        pixel.append(old * factor)
        change = max(change, abs(factor - 1))
    robot = {"rotation": noise.rotation, "translation": noise.translation}
    if noise.estimated:
        for part, floor in zip(("rotation", "translation"), floors):
            per_stop = [s for key, s in stats.items() if key[0] == part and s["redundancy"] > 0]
            if not per_stop:
                continue
            red = sum(s["redundancy"] for s in per_stop)
            share = red / sum(s["n"] for s in per_stop)
            if robust:
                # Scaled so that chi-square(3)-distributed ratios give 1.
                factor = float(np.median([s["ee"] / s["redundancy"] for s in per_stop])) \
                    * 3.0 / chi2_quantile(0.5, 3)
            else:
                factor = sum(s["ee"] for s in per_stop) / red
            if factor < 1 and share < MIN_REDUNDANCY_SHARE:
                continue
            new = max(robot[part] * np.sqrt(factor), floor)
            change = max(change, abs(new / robot[part] - 1))
            robot[part] = new
    return NoiseLevels(pixel, robot["rotation"], robot["translation"], noise.estimated,
                       noise.pixel_estimated), change


#: A residual is tested only where the data can see it (MIN_TESTABLE_REDUNDANCY, in
#: :mod:`..information`: its factor's redundancy tr Q / rows must reach it).
#: Flags on more than this share of the stops (or images) mean the noise model does not
#: fit the data, not that they are outliers: nothing is dropped, and the result warns.
MAX_FLAGGED_SHARE = 0.3
#: An image is flagged only when its standardised residual is also this large in pixels
#: (RMS per coordinate).
MIN_OUTLIER_RMS_PX = 0.25


def flag_outliers(joint: JointGraph, noise: NoiseLevels, values, flags: Flags,
                  refine: bool | None = None) -> Flags:
    """Every stop's prior and every image tested (plain Gaussian model at ``values``, the
    covariance of the graph without ``flags``): the new flags, with the evidence.
    ``refine=False``: the intrinsics as held constants (values solved with them held)."""
    built = joint.build(noise, flags=flags, refine=refine)
    rows, cov = joint.system(built.linearise, values, refine=refine)
    kept, priors = built.kept, built.priors
    if flags.stops or flags.images:
        everything = joint.build(noise, refine=refine)
        rows, kept, priors = everything.linearise(values), everything.kept, everything.priors
    # else: the graph without flags is the one just linearised
    names = joint.inp.problem.camera_names
    out = Flags(tested_with=(_flag_sets(flags), _levels(noise), values, cov)
                if refine is None else None)
    tail = chi2_sf(PRIOR_BOUND, 6)
    tested = rows[:len(kept) + len(priors)]
    statistics = standardised(tested, cov, [(im.stop, im.camera) not in flags.images
                                            for im in kept]
                              + [i not in flags.stops for i in priors])
    for k, i in enumerate(priors):
        T = statistics[len(kept) + k]
        if T is not None and T > PRIOR_BOUND:
            out.stops.add(i)
            out.evidence.append({"stop": i, "test": "the robot's pose against the images",
                                 "statistic": T, "bound": PRIOR_BOUND,
                                 "meaning": "standardised prior residual, chi-square(6) for a"
                                            " good stop"})
    for k, im in enumerate(kept):
        dof = 2 * len(im.corners)
        bound = chi2_isf(tail, dof)
        T = statistics[k]
        # Significant is not enough: at an estimated 0.03 px, rendering and detection bias
        # make clean images "fail" at 0.05-0.1 px (datasets/sample); a wrong board misses
        # by pixels.
        # (T can come out slightly negative where the data barely see the image.)
        rms_px = noise.pixel[im.camera] * np.sqrt(max(T, 0.0) / dof) if T is not None else 0.0
        if T is not None and T > bound and rms_px > MIN_OUTLIER_RMS_PX \
                and im.stop not in out.stops:
            out.images.add((im.stop, im.camera))
            out.evidence.append({"stop": im.stop, "camera": names[im.camera],
                                 "test": "the image against the rest", "statistic": T,
                                 "bound": bound,
                                 "meaning": f"standardised reprojection residual,"
                                            f" chi-square({dof}) for a good image"})
    too_many = [what for what, flagged, total in (("stops", len(out.stops), len(priors)),
                                                  ("images", len(out.images), len(kept)))
                if flagged > MAX_FLAGGED_SHARE * max(total, 1)]
    if too_many:
        out.stops, out.images = set(), set()
        out.warning = (f"{' and '.join(too_many)} fail the outlier tests in bulk: the noise model"
                       " does not fit this data (nothing was dropped); check the robot pose"
                       " direction, the board size and the intrinsics")
    return out


def _flag_sets(flags: Flags) -> tuple[frozenset, frozenset]:
    return frozenset(flags.stops), frozenset(flags.images)


def _levels(noise: NoiseLevels) -> tuple:
    return tuple(noise.pixel), noise.rotation, noise.translation


def with_intrinsics_uncertainty(joint: JointGraph, noise: NoiseLevels, values, flags: Flags):
    """[(6, 6) of X, of each Z_d] with calibrateCamera's own intrinsics uncertainty.

    With K held, the solution moves with K as G dK, G = -N_tt^-1 N_tK.  The system with
    K free gives both from its covariance blocks C: N_tt^-1 = C_tt - G C_Kt and
    G = C_tK C_KK^-1; then Sigma_t = N_tt^-1 + G Sigma_K G^T.  Skew is left out.
    """
    full = gtsam.Values(values)
    for key, (cal, _) in zip(joint.k_keys, joint.calibrations):
        full.insert(key, cal)
    _, cov = joint.system(joint.build(noise, flags=flags, refine=True).linearise,
                          full, refine=True)
    k_index = np.concatenate([cov.column[key][0] + np.array(FREE_INTRINSICS)
                              for key in joint.k_keys])
    sigma_k = np.zeros((len(k_index), len(k_index)))
    for d, cam in enumerate(joint.inp.problem.cameras):
        if cam.intrinsics_from == "calibrateCamera":
            sk = intrinsics_covariance(joint.inp.problem, cam.name, noise.pixel[d])
            block = slice(8 * d, 8 * d + 8)
            sigma_k[block, block] = sk[np.ix_(FREE_INTRINSICS, FREE_INTRINSICS)]
    C_KK = cov.global_[np.ix_(k_index, k_index)]
    out = []
    for key in joint.pose_keys:
        c, _ = cov.column[key]
        C_tK = cov.global_[c:c + 6][:, k_index]
        G = np.linalg.solve(C_KK, C_tK.T).T
        out.append(cov.global_[c:c + 6, c:c + 6] - G @ C_tK.T + G @ sigma_k @ G.T)
    return out


def _state(joint: JointGraph, values, cov):
    """X and each Z_d as one tangent vector, and their marginal sigmas."""
    vector = np.concatenate([gtsam.Pose3.Logmap(values.atPose3(k)) for k in joint.pose_keys])
    sigma = np.concatenate([np.sqrt(np.diag(cov.block(k))) for k in joint.pose_keys])
    return vector, sigma


def _settled(before, after) -> bool:
    moved = np.max(np.abs(after[0] - before[0]) / after[1])
    return moved < VCE_SETTLED_SIGMA and \
        np.max(np.abs(after[1] / before[1] - 1)) < VCE_SETTLED_CHANGE


def solve_joint(inp: MethodInput) -> Solution:
    opts = inp.options
    problem = inp.problem
    inp.require_corners("joint")
    require_stops(problem, corners=True)
    refine = opts["refine_intrinsics"]
    t0 = time.perf_counter()
    c2 = solve_loops("c2", inp, covariance=False, record_history=False)
    if opts["robot_noise"] is not None and opts["robot_noise"][0] == 0:
        # No robot noise: the B_i are exact and this is rp1 (rp2 with refined intrinsics).
        sol = solve_reprojection(inp, (c2.X, c2.Zs), refine, inp.record_history,
                                 inp.covariance)
        sol.stages = {"c2": c2.solve_s, "joint": sol.solve_s}
        return sol
    try:
        return _solve(inp, c2, refine, t0)
    except UnobservableError as exc:
        # Too few stops to tell the robot's noise from the calibration: take the robot's
        # poses as exact, and say so.
        fallback = "rp2" if refine else "rp1"
        sol = solve_reprojection(inp, (c2.X, c2.Zs), refine, inp.record_history,
                                 inp.covariance)
        sol.stages = {"c2": c2.solve_s, fallback: sol.solve_s}
        sol.warnings = [f"joint: with {len(problem.stops)} stops the data cannot tell the"
                        f" robot's noise from the calibration ({exc}); solved as {fallback},"
                        " taking the robot's poses as exact: add stops (10 or more) for the"
                        " joint estimate"]
        return sol


def _solve(inp: MethodInput, c2: Solution, refine: bool, t0: float) -> Solution:
    opts = inp.options
    problem = inp.problem
    joint = JointGraph(inp, refine)
    scale = problem.board.scale
    if opts["robot_noise"] is not None:
        rot_deg, trans = opts["robot_noise"]
        noise = NoiseLevels([0.5] * joint.n, np.radians(rot_deg), trans, estimated=False)
    else:
        noise = NoiseLevels([0.5] * joint.n, np.radians(0.05) / np.sqrt(3), 0.02 * scale)
    if opts["pixel_noise"] is not None:
        noise.pixel, noise.pixel_estimated = pixel_noise_per_camera(opts["pixel_noise"],
                                                                    joint.n), False
    floors = (1e-6, 1e-6 * scale)
    kernel, threshold = opts["robust"], opts["robust_threshold"]
    values = joint.values(c2.X, c2.Zs, joint.chain_starts(c2.X, c2.Zs))
    history: list = []
    iterations = 0

    def solve(flags, robust_stage, rounds, hold=False):
        """LM with variance components until the levels (or X and Z) settle; ``hold``:
        with the intrinsics held where they are."""
        nonlocal values, noise, iterations
        previous = None
        for _ in range(rounds):
            built = joint.build(noise, kernel if robust_stage else None, threshold,
                                           flags, refine=False if hold else None)
            history.clear()
            # A variable per stop: the Python loop, with the images' passes vectorised and
            # the step solved over the stops, keeps it linear in the stops.
            params = lm_params()
            if robust_stage:
                params.setRelativeErrorTol(ROBUST_TOLERANCE)
            # Held, the calibration values stay in ``values`` (no factor moves them).
            report = levenberg_marquardt(built.graph, values, params,
                                         on_iteration=history_recorder(history, joint.n)
                                         if inp.record_history else None, python_loop=True,
                                         **built.solver)
            values, iterations = report.values, iterations + report.iterations
            rows, cov = joint.system(built.linearise, values, refine=False if hold else None)
            noise, change = update_noise(noise, redundancy(rows, cov, built.groups), floors,
                                         robust=robust_stage)
            state = _state(joint, values, cov)
            if change < VCE_TOLERANCE or (previous is not None and _settled(previous, state)):
                return
            previous = state

    flags = Flags()
    if kernel != "none":
        # The robust stage holds the intrinsics where they start (calibrateCamera's or the
        # dataset's): its kernel is on the robot priors, and a false detection (a board
        # seen flipped) refined into K collapsed a focal length 566 -> 65 px, and the plain
        # stage with it.  Its test takes K as held, as solved.  Where that test fails in
        # bulk (K's own misfit, read as the stops': 20 stops, 20% wrong, two cameras), the
        # stage runs again with K free, as it did before, and is tested so.
        start, held = (values, noise), refine
        solve(flags, True, ROBUST_ROUNDS, hold=held)
        flags = flag_outliers(joint, noise, values, flags, refine=False if held else None)
        if held and flags.warning:
            values, noise = start
            solve(Flags(), True, ROBUST_ROUNDS)
            flags = flag_outliers(joint, noise, values, Flags())
    for _ in range(RETEST_ROUNDS):
        used = flags if opts["drop_outliers"] else Flags()
        solve(used, False, VCE_MAX_ROUNDS)
        again = flag_outliers(joint, noise, values, used)
        if (again.stops, again.images) == (flags.stops, flags.images) \
                or not opts["drop_outliers"]:
            flags = again
            break
        flags = again
    used = flags if opts["drop_outliers"] else Flags()
    final = joint.build(noise, flags=used)
    tested = flags.tested_with
    if tested is not None and tested[0] == _flag_sets(used) and tested[1] == _levels(noise) \
            and tested[2] is values:
        cov = tested[3]  # the last outlier test's: the same graph at the same values
    else:
        _, cov = joint.system(final.linearise, values)
    elapsed = time.perf_counter() - t0
    covariance = None
    if inp.covariance:
        blocks = [cov.block(k) for k in joint.pose_keys]
        carried = not refine and any(c.intrinsics_from == "calibrateCamera"
                                     for c in problem.cameras)
        if carried:
            blocks = with_intrinsics_uncertainty(joint, noise, values, used)
        covariance = {"variance_scale": 1.0, "blocks": blocks,
                      "basis": "information inverse, pixel and robot noise estimated (VCE)"}
        if carried:
            covariance["intrinsics"] = "calibrateCamera's uncertainty carried in"
    names = problem.camera_names
    outliers = {"stops": sorted(flags.stops),
                "images": sorted([i, names[d]] for i, d in flags.images),
                "dropped": bool(opts["drop_outliers"]), "evidence": flags.evidence}
    if flags.warning:
        outliers["warning"] = flags.warning
    return Solution(values.atPose3(KEYS.x).matrix(),
                    [values.atPose3(KEYS.z(d)).matrix() for d in range(joint.n)],
                    stages={"c2": c2.solve_s, "joint": elapsed - c2.solve_s},
                    iterations=iterations, final_error=final.graph.error(values),
                    covariance=covariance, history=list(history), values=values,
                    calibrations=[values.atCal3DS2(k) for k in joint.k_keys] if refine else None,
                    noise=noise.to_dict(), outliers=outliers,
                    robot_poses={i: values.atPose3(KEYS.b(i)).matrix() for i in joint.stops})


def _robot_noise(value):
    if value is None:
        return None
    rot, trans = (float(v) for v in value)
    if not (np.isfinite(rot) and np.isfinite(trans) and rot >= 0 and trans >= 0) \
            or (rot == 0) != (trans == 0):
        raise CalibrationError(
            "robot noise must be two numbers, rotation (deg per axis) and translation (dataset"
            f" units per axis), both zero (exact robot) or both positive; got {list(value)}")
    return rot, trans


def _pixel_noise(value):
    """One number of pixels for every camera, or (Python API) a sequence of one per camera."""
    if value is None:
        return None
    values = [float(v) for v in np.ravel(np.asarray(value, dtype=float))]
    for v in values:
        if not (np.isfinite(v) and 0 < v < 1e4):
            raise CalibrationError(f"pixel noise must be a positive number of pixels, got {v}")
    if not values:
        raise CalibrationError("pixel noise: give a number of pixels (or one per camera)")
    return values[0] if np.ndim(value) == 0 else tuple(values)


def pixel_noise_per_camera(value, n_cameras: int) -> list[float]:
    """The ``pixel_noise`` option as one level per camera (a number serves every camera)."""
    if isinstance(value, tuple):
        if len(value) != n_cameras:
            raise CalibrationError(f"pixel noise: {len(value)} levels for {n_cameras} cameras;"
                                   " give one number or one per camera")
        return list(value)
    return [value] * n_cameras


def _kernel(value):
    if value not in ("huber", "cauchy", "none"):
        raise CalibrationError(f"robust kernel must be huber, cauchy or none, got {value!r}")
    return value


def _threshold(value):
    value = float(value)
    if not (np.isfinite(value) and value > 0):
        raise CalibrationError(f"robust threshold must be a positive number of sigmas, got"
                               f" {value}")
    return value


def _optional_bool(value):
    if value is None or isinstance(value, bool):
        return value
    raise CalibrationError(f"expected true or false, got {value!r}")


METHODS = [
    Method("joint", "every stop's robot pose a variable with the robot's noise (estimated"
           " from the data), every corner reprojected through Z B_i X^-1; robust, flags"
           " outliers", "reprojection", "ours", solve_joint, needs_corners=True,
           options=(Option("robot_noise", None, "joint: the robot's pose noise, rotation (deg"
                           " per axis) and translation (dataset units per axis), hand frame;"
                           " 0 0 makes it rp1; estimated from the data when not given",
                           nargs=2, metavar=("ROT_DEG", "TRANS"), check=_robot_noise),
                    Option("pixel_noise", None, "joint: the corners' noise, px per coordinate"
                           " (every camera); estimated from the data when not given",
                           check=_pixel_noise),
                    Option("refine_intrinsics", True, "joint: refine each camera's"
                           " intrinsics with the rest (default); --no-refine-intrinsics holds"
                           " them, carrying calibrateCamera's own uncertainty into the sigmas",
                           type=bool, check=_optional_bool),
                    Option("robust", "cauchy", "joint: robust kernel on the robot priors"
                           " (huber, cauchy, none)", type=str, check=_kernel),
                    Option("robust_threshold", 3.0, "joint: the kernel's threshold, in"
                           " sigmas", check=_threshold),
                    Option("drop_outliers", True, "joint: solve again without the flagged"
                           " stops' priors and images", type=bool,
                           check=_optional_bool))),
]

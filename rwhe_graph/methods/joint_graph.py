"""The joint method's graph: its measurements, and graphs built for given noise levels.

:class:`JointGraph` holds one problem's images, robot poses and calibrations; ``build``
gives the factor graph for a set of noise levels and flags, with what the solver and
the statistics use instead of a Python callback per image (:class:`Built`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np

from ..estimation.arrow import ArrowSystem
from ..estimation.covariance import FREE_INTRINSICS, intrinsics_covariance
from ..estimation.estimates import Evidence, NoiseLevels
from ..estimation.information import FactorNormal, covariances, linearise
from ..graph.builders import (
    add_joint_reprojection_factors,
    add_robot_priors,
    add_skew_priors,
    calibration_of,
    pose_values,
)
from ..graph.keys import KEYS
from .base import MethodInput


@dataclass
class Flags:
    """What did not fit: stops (robot pose against the images), images (stop, camera
    index), the evidence, a warning when the tests failed in bulk, and every test made
    (flagged or not)."""

    stops: set = field(default_factory=set)
    images: set = field(default_factory=set)
    evidence: list[Evidence] = field(default_factory=list)
    warning: str | None = None
    tests: list[Evidence] = field(default_factory=list)

    def same(self, other: Flags) -> bool:
        return (self.stops, self.images) == (other.stops, other.images)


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
        groups += self.add_robot_factors(rest, priors, noise, kernel, threshold)
        if refine:
            add_skew_priors(rest, self.calibrations)
            groups += [[] for _ in range(self.n)]
        graph.push_back(rest)
        if any(im.error is None for im in images):  # robust images: gtsam's own passes
            return Built(graph, groups, kept, list(priors), {},
                         lambda values: linearise(graph, values, self.dims))
        solver = {"error": lambda values: sum(im.error(values) for im in images)
                  + rest.error(values),
                  "system": ArrowSystem(images, rest, self.global_keys(refine), self.dims,
                                        [KEYS.b(i) for i in self.stops])}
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

    def global_keys(self, refine: bool | None = None) -> list[int]:
        """The variables every stop shares: X, the Z_d, (refined) the intrinsics, and
        what a subclass adds (:meth:`add_robot_factors`' own)."""
        refine = self.refine if refine is None else refine
        return self.pose_keys + (self.k_keys if refine else []) + list(self.extra_keys)

    #: global variables of the robot's factors beyond X, Z_d and K_d (none here)
    extra_keys: tuple = ()

    def add_robot_factors(self, rest, priors: dict, noise: NoiseLevels, kernel,
                          threshold) -> list:
        """The factors that tie each stop's pose to the robot (here: a prior on its
        reported B_i), added to ``rest``; returns their variance groups, in order."""
        add_robot_priors(rest, priors, noise.robot_rotation, noise.robot_translation,
                         self.inp.problem.mount, kernel=kernel, threshold=threshold)
        return [[(("rotation", i), slice(0, 3)), (("translation", i), slice(3, 6))]
                for i in priors]

    def values(self, X, Zs, Bs) -> gtsam.Values:
        values = pose_values(X, Zs)
        for i in self.stops:
            values.insert(KEYS.b(i), gtsam.Pose3(Bs[i]))
        if self.refine:
            for key, (cal, _) in zip(self.k_keys, self.calibrations):
                values.insert(key, cal)
        self.insert_extra(values)
        return values

    def insert_extra(self, values: gtsam.Values) -> None:
        """Start values of :attr:`extra_keys` (none here)."""

    def system(self, linearised, values, refine: bool | None = None):
        """(linearised factors, covariances) with the stops' poses eliminated;
        ``linearised``: a :class:`Built`'s ``linearise``."""
        refine = self.refine if refine is None else refine
        rows = linearised(values)
        return rows, covariances(rows, self.global_keys(refine), self.dims,
                                 {KEYS.b(i) for i in self.stops})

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


def with_intrinsics_uncertainty(joint: JointGraph, noise: NoiseLevels, values,
                                flags: Flags) -> np.ndarray:
    """The joint covariance of X and every Z_d, (6 (1 + D), 6 (1 + D)), with
    calibrateCamera's own intrinsics uncertainty.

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
    t_index = np.concatenate([np.arange(cov.column[k][0], cov.column[k][0] + 6)
                              for k in joint.pose_keys])
    C_tK = cov.global_[np.ix_(t_index, k_index)]
    G = np.linalg.solve(C_KK, C_tK.T).T
    return cov.global_[np.ix_(t_index, t_index)] - G @ C_tK.T + G @ sigma_k @ G.T

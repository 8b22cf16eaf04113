"""calibrateCamera's own uncertainty carried into a method that holds its intrinsics.

A method that takes the intrinsics as exact (c1, c2, geodesic, the separable ones, rp1)
reports a covariance conditional on them; when calibrateCamera estimated them from the
same images, their error moves every board pose A_i the same way and bounds Z from
below (benchmarks/README.md: how much).  Here the
intrinsics are moved along each principal direction of their covariance by one sigma
each way, the board poses moved with them (PnP's first-order response,
:class:`PnPResponse`; not for a method that does without them, ``Method.resolve``) and
the method solved again from its own answer; the spread of the
answers is added to the covariance (first order: Sigma += sum_j g_j g_j^T, g_j the
half-difference along direction j).  A method that knows its own derivative by the
intrinsics (``Method.intrinsics_sensitivity``, rp1), or by its board poses
(``Method.board_pose_sensitivity``, c1, c2 and geodesic: G is that times each pose's PnP
response), gives G directly: Sigma += G Sigma_K G^T, nothing solved again.
"""

from __future__ import annotations

import gtsam
import numpy as np

from ..errors import CalibrationError
from ..estimation.covariance import FREE_INTRINSICS, intrinsics_covariance, view_blocks
from ..estimation.estimates import Covariance
from ..graph.builders import calibration_of
from ..graph.measurements import loops_of
from ..model.problem import Camera
from ..vision.detect import solve_pnp
from .base import MethodInput

#: Directions of the intrinsics' correlation matrix whose eigenvalue is below this share
#: of the largest are left out (combinations the data pin down; PnP noise would dominate
#: the difference).  Scale-free: the intrinsics mix pixels and unitless distortion, and
#: a cut on the covariance's own eigenvalues dropped the distortion directions (0.0005
#: sigma against 3 px), which move X and Z as much as the others (half of X's carried
#: translation sigma on a 2-camera simulation).
MIN_DIRECTION_SHARE = 1e-6

#: Step sizes tried, in sigmas: a poorly determined K (weak motions, few views) can leave
#: +-1 sigma outside the valid intrinsics (a negative focal length); the difference
#: quotient is first order either way.
STEPS = (1.0, 0.1, 0.01)


def _with_intrinsics(problem, d: int, vector: np.ndarray, pnp: bool = True,
                     response: PnPResponse | None = None):
    """The problem with camera d's Cal3DS2 vector changed and (``pnp``) its board poses
    solved again - by PnP, or moved along their first-order ``response``."""
    cam = problem.cameras[d]
    fx, fy, s, u0, v0, k1, k2, p1, p2 = vector
    K = np.array([[fx, s, u0], [0.0, fy, v0], [0.0, 0.0, 1.0]])
    dist = np.r_[k1, k2, p1, p2, cam.dist[4:] if cam.dist is not None else 0.0][:len(
        cam.dist) if cam.dist is not None else 5]
    cameras = list(problem.cameras)
    cameras[d] = Camera(cam.name, cam.image_size, K, dist, cam.intrinsics_from)
    if pnp and response is not None:
        return problem.with_board_poses(cameras, cam.name, response.poses(vector))
    points = problem.board.points
    poses = {}
    for i, stop in enumerate(problem.stops if pnp else []):
        obs = stop.observations.get(cam.name)
        if obs is not None and obs.corners is not None and obs.camera_T_world is not None:
            poses[i] = solve_pnp(points[obs.point_ids], obs.corners, K, dist)
    return problem.with_board_poses(cameras, cam.name, poses)


def _through_board_poses(entry, inp, solution, views) -> dict[int, np.ndarray]:
    """For each camera d in ``views`` ({d: its view_blocks}), d(answer)/d(its intrinsics):
    the method's derivative by each board pose times that pose's PnP response."""
    by_pose = entry.board_pose_sensitivity(inp, solution)
    out = {}
    for d, camera_views in views.items():
        response = PnPResponse(inp.problem, d, views=camera_views)
        place = {i: n for n, i in enumerate(response.stops)}
        total = np.zeros((6 * (1 + inp.n_cameras), 9))
        for lp, S in zip(inp.loops, by_pose):
            if lp.camera == d and S is not None and lp.stop in place:
                total += S @ response.D[place[lp.stop]]
        out[d] = total
    return out


class PnPResponse:
    """How each board pose of one camera moves with its intrinsics, to first order.

    PnP leaves J_c^T e = 0 at its pose, so as the intrinsics k move the pose moves by
    xi = -(J_c^T J_c)^-1 J_c^T J_k dk (left tangent: camera_T_world -> Exp(xi)
    camera_T_world), from one vectorised pass over the views (the reprojection factor's
    own Jacobians): no PnP solved again.  The carry's difference quotients are first
    order in the step, so this is what re-solving PnP gives them, to second order.
    """

    def __init__(self, problem, d: int, views=None):
        """``views``: camera d's :func:`~rwhe_graph.estimation.covariance.view_blocks`, when
        known."""
        if views is None:
            views = view_blocks(problem, problem.cameras[d].name)
        self.k0, self.stops, self.camera_T_world = views.k, views.stops, views.camera_T_world
        self.D = np.zeros((len(self.stops), 6, 9))
        if views.blocks is not None:
            self.D = -np.linalg.solve(views.blocks.G, views.blocks.P.transpose(0, 2, 1))

    def poses(self, vector: np.ndarray) -> dict[int, np.ndarray]:
        """{stop: camera_T_world} for the intrinsics ``vector``."""
        xi = self.D @ (np.asarray(vector, float) - self.k0)
        return {i: gtsam.Pose3.Expmap(x).matrix() @ pose
                for i, x, pose in zip(self.stops, xi, self.camera_T_world)}


def _tangent(solution, base) -> np.ndarray:
    poses = [solution.X] + list(solution.Zs)
    return np.concatenate([gtsam.Pose3.Logmap(gtsam.Pose3(b).inverse() * gtsam.Pose3(p))
                           for b, p in zip(base, poses)])


def add_intrinsics_uncertainty(entry, inp, solution) -> tuple[Covariance, list[str]]:
    """The solution's covariance of X and each Z_d with calibrateCamera's intrinsics
    uncertainty added (cameras whose intrinsics came from the dataset are exact), and
    warnings for directions that could not be carried."""
    problem = inp.problem
    base = [solution.X] + list(solution.Zs)
    n = 6 * len(base)
    extra = np.zeros((n, n))
    warnings = []

    responses: dict = {}

    def answer(d, vector):
        pnp = entry.resolve is None
        if pnp and d not in responses:
            responses[d] = PnPResponse(problem, d, views=views[d])
        moved = _with_intrinsics(problem, d, vector, pnp, responses.get(d))
        moved_inp = MethodInput(moved, loops_of(moved), (solution.X, list(solution.Zs)),
                                inp.weights, inp.options, False, False)
        return _tangent((entry.resolve or entry.solve)(moved_inp), base)

    carried = [d for d, cam in enumerate(problem.cameras)
               if cam.intrinsics_from == "calibrateCamera"]
    # One pass over each camera's views serves its intrinsics covariance and PnP's response.
    views = {d: view_blocks(problem, problem.cameras[d].name) for d in carried}
    sensitivity = None if entry.intrinsics_sensitivity is None else \
        entry.intrinsics_sensitivity(inp, solution)
    if sensitivity is None and entry.board_pose_sensitivity is not None:
        sensitivity = _through_board_poses(entry, inp, solution, views)
    for d in carried:
        cam = problem.cameras[d]
        sigma_k = intrinsics_covariance(problem, cam.name, views=views[d])[
            np.ix_(FREE_INTRINSICS, FREE_INTRINSICS)]
        if sensitivity is not None:
            G = sensitivity[d][:, FREE_INTRINSICS]
            extra += G @ sigma_k @ G.T
            continue
        scale = np.sqrt(np.diag(sigma_k))
        scale[scale == 0] = 1.0
        eigvals, eigvecs = np.linalg.eigh(sigma_k / np.outer(scale, scale))
        eigvecs = eigvecs * scale[:, None]  # sqrt(value) * column: one sigma along it
        k0 = np.asarray(calibration_of(cam.K, cam.dist)[0].vector())
        for value, direction in zip(eigvals, eigvecs.T):
            if value <= MIN_DIRECTION_SHARE * eigvals.max():
                continue
            step = np.zeros(9)
            step[FREE_INTRINSICS] = np.sqrt(value) * direction
            for h in STEPS:
                try:
                    g = (answer(d, k0 + h * step) - answer(d, k0 - h * step)) / (2 * h)
                except CalibrationError:
                    continue
                extra += np.outer(g, g)
                break
            else:
                warnings.append(
                    f"camera {cam.name}: its intrinsics are too poorly determined to carry"
                    " their uncertainty into X and Z (moving them by 1% of a sigma already"
                    " leaves no valid solution); the sigmas hold them exact - add views with"
                    " the board tilted and in the image corners, or use the joint method")
    cov = solution.covariance
    names = ["X"] + [f"Z{d}" for d in range(len(solution.Zs))]
    poses = cov.joint(names)
    return cov.replace(blocks={name: b + extra[6 * k:6 * k + 6, 6 * k:6 * k + 6]
                               for k, (name, b) in enumerate(cov.blocks.items())},
                       full=None if poses is None else poses + extra,
                       full_names=tuple(names) if poses is not None else (),
                       full_dims=(6,) * len(names) if poses is not None else ()), warnings

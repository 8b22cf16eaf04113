"""calibrateCamera's uncertainty carried into a method that holds the intrinsics: rp1's
analytic derivative by the intrinsics against its answer solved again, and the carry
against the re-solving one."""

from dataclasses import replace

import gtsam
import numpy as np
import pytest

from rwhe_graph import calibrate
from rwhe_graph.estimation.covariance import larger, pose_covariances
from rwhe_graph.graph.builders import calibration_of
from rwhe_graph.graph.measurements import loops_of
from rwhe_graph.methods import METHODS, MethodInput
from rwhe_graph.methods.base import Solution
from rwhe_graph.methods.uncertainty import _tangent, _with_intrinsics
from rwhe_graph.sim.simulate import corner_problem


@pytest.fixture(scope="module")
def two_cameras():
    problem = corner_problem(2, seed=2, n_stops=20, robot_rotation_noise_deg=0.05,
                             robot_translation_noise_mm=0.5)
    return calibrate(problem, "rp1", covariance=False)


def test_rp1_sensitivity_is_the_derivative_of_its_answer(two_cameras):
    """G's columns equal central differences of rp1's answer re-solved with one intrinsic
    moved (fx, u0 and k1 of each camera), to the Gauss-Newton level (< 1%)."""
    result = two_cameras
    entry = METHODS["rp1"]
    problem, base = result.problem, [result.X] + list(result.Z)
    inp = MethodInput(problem, loops_of(problem), (result.X, list(result.Z)))
    G = entry.intrinsics_sensitivity(inp, Solution(result.X, list(result.Z)))
    assert [g.shape for g in G] == [(18, 9), (18, 9)]
    for d, cam in enumerate(problem.cameras):
        k0 = np.asarray(calibration_of(cam.K, cam.dist)[0].vector())
        for j, h in ((0, 0.05), (3, 0.05), (5, 1e-4)):
            def answer(k, d=d):
                moved = _with_intrinsics(problem, d, k, pnp=False)
                return _tangent(entry.resolve(MethodInput(
                    moved, loops_of(moved), (result.X, list(result.Z)), covariance=False)),
                    base)
            step = np.zeros(9)
            step[j] = h
            numeric = (answer(k0 + step) - answer(k0 - step)) / (2 * h)
            assert np.linalg.norm(G[d][:, j] - numeric) < 0.01 * np.linalg.norm(numeric)
            # The other camera's Z does not move with this camera's intrinsics at first
            # order except through X: its block is not zero, but far smaller.
            other = slice(6 + 6 * (1 - d), 12 + 6 * (1 - d))
            assert np.linalg.norm(G[d][other, j]) < np.linalg.norm(G[d][6 + 6 * d:12 + 6 * d, j])


def test_analytic_carry_matches_the_resolving_one():
    """rp1's sigmas with the carry from its derivative and from +-1 sigma re-solves agree
    (the re-solves' step is finite: a few percent), and exceed the held ones (an exact
    robot: the intrinsics' error is what is left).  The re-solving carry once cut its
    directions by the covariance's own eigenvalues, in mixed units, and lost the
    distortion: X's carried translation sigma was half of this."""
    problem = corner_problem(2, seed=3, n_stops=20, robot_rotation_noise_deg=0.0,
                             robot_translation_noise_mm=0.0)
    analytic = calibrate(problem, "rp1")
    entry = METHODS["rp1"]
    try:
        METHODS["rp1"] = replace(entry, intrinsics_sensitivity=None)
        resolved = calibrate(problem, "rp1")
    finally:
        METHODS["rp1"] = entry
    assert analytic.to_json()["covariance"]["intrinsics"] == \
        "calibrateCamera's uncertainty carried in"
    held = calibrate(problem.replace(cameras=[replace(c, intrinsics_from="given")
                                              for c in problem.cameras]), "rp1")
    for name in ("X", "Z0", "Z1"):
        a = np.sqrt(np.diag(analytic.covariance.blocks[name]))
        b = np.sqrt(np.diag(resolved.covariance.blocks[name]))
        np.testing.assert_allclose(a, b, rtol=0.05)
        assert np.all(a >= np.sqrt(np.diag(held.covariance.blocks[name])) * (1 - 1e-9))
        assert np.any(a > 1.05 * np.sqrt(np.diag(held.covariance.blocks[name])))


def test_clustered_sandwich_equals_the_jackknife_in_rows(rng):
    """The CR3 sandwich from Woodbury's parameter-sized solves equals the jackknife
    written out over each cluster's rows: (I - J_c H^-1 J_c^T)^-1 b_c."""
    # A linear graph with two Pose3 keys: three factors whose rows fall in 5 clusters.
    values = gtsam.Values()
    for key in (1, 2):
        values.insert(key, gtsam.Pose3())
    graph, labels, blocks = gtsam.NonlinearFactorGraph(), [], []
    for rows in (30, 24, 18):
        A1, A2 = rng.normal(size=(rows, 6)), rng.normal(size=(rows, 6))
        b = rng.normal(size=rows)
        linear = gtsam.JacobianFactor(1, A1, 2, A2, b, gtsam.noiseModel.Unit.Create(rows))
        graph.add(gtsam.LinearContainerFactor(linear, values))
        labels.append(rng.integers(0, 5, rows))
        blocks.append((np.hstack([A1, A2]), b))
    cov = pose_covariances(graph, values, [1, 2], 72, clusters=labels)
    J = np.vstack([j for j, _ in blocks])
    r = np.concatenate([b for _, b in blocks])  # gtsam's b: the step solves J d = b
    label = np.concatenate(labels)
    H_inv = np.linalg.inv(J.T @ J)
    meat = np.zeros((12, 12))
    for c in np.unique(label):
        Jc, bc = J[label == c], r[label == c]
        g = Jc.T @ np.linalg.solve(np.eye(len(bc)) - Jc @ H_inv @ Jc.T, bc)
        meat += np.outer(g, g)
    G = len(np.unique(label))
    sandwich = H_inv @ meat @ H_inv * (G - 1) / G
    variance = float(r @ r) / (72 - 12)  # the residuals at the values given
    for k, block in enumerate(cov["blocks"]):
        o = slice(6 * k, 6 * k + 6)
        np.testing.assert_allclose(block, larger(H_inv[o, o] * variance, sandwich[o, o]),
                                   rtol=1e-9, atol=1e-12)


@pytest.fixture(scope="module")
def exact_robot():
    problem = corner_problem(2, seed=3, n_stops=20, robot_rotation_noise_deg=0.0,
                             robot_translation_noise_mm=0.0)
    return calibrate(problem, "c2", covariance=False).problem


def test_pnp_response_is_pnps_derivative(exact_robot):
    """Each view's first-order pose response to an intrinsic equals central differences
    of PnP solved again (Gauss-Newton's derivative: 0.5% typical, a few % at worst with
    0.3 px corners), whatever the step."""

    from rwhe_graph.methods.uncertainty import PnPResponse

    problem = exact_robot
    response = PnPResponse(problem, 0)
    name = problem.cameras[0].name
    for j, h in ((0, 0.5), (3, 0.5), (5, 1e-3), (7, 1e-4)):
        step = np.zeros(9)
        step[j] = h
        plus = _with_intrinsics(problem, 0, response.k0 + step)
        minus = _with_intrinsics(problem, 0, response.k0 - step)
        errors = []
        for n, i in enumerate(response.stops):
            a = gtsam.Pose3(plus.stops[i].observations[name].camera_T_world)
            b = gtsam.Pose3(minus.stops[i].observations[name].camera_T_world)
            numeric = gtsam.Pose3.Logmap(a * b.inverse()) / (2 * h)  # left tangent
            errors.append(np.linalg.norm(response.D[n][:, j] - numeric)
                          / np.linalg.norm(numeric))
        assert np.median(errors) < 0.02 and max(errors) < 0.06
        moved = response.poses(response.k0 + step)
        i = response.stops[0]
        np.testing.assert_allclose(
            gtsam.Pose3.Logmap(gtsam.Pose3(moved[i])
                               * gtsam.Pose3(response.camera_T_world[0]).inverse()),
            h * response.D[0][:, j], rtol=1e-6, atol=1e-12)


def test_linearised_pnp_carry_matches_the_pnp_one(exact_robot, monkeypatch):
    """A re-solving carry's sigmas (c1-separable) with the board poses moved by PnP's
    response equal those with PnP solved again for every move (within 3%; 0.2% seen)."""
    import rwhe_graph.methods.uncertainty as uncertainty

    fast = calibrate(exact_robot, "c1-separable")
    monkeypatch.setattr(uncertainty, "PnPResponse", lambda *args, **kwargs: None)
    slow = calibrate(exact_robot, "c1-separable")
    for name in ("X", "Z0", "Z1"):
        np.testing.assert_allclose(np.sqrt(np.diag(fast.covariance.blocks[name])),
                                   np.sqrt(np.diag(slow.covariance.blocks[name])), rtol=0.03)


@pytest.mark.parametrize("kind", ["c1", "c2", "geodesic"])
def test_loop_methods_board_pose_sensitivity(exact_robot, kind):
    """A loop method's derivative by one board pose equals central differences of the method
    re-solved with that pose moved (Gauss-Newton level), and their carry through it the
    re-solving one (0.3% seen; 2% bound)."""

    from rwhe_graph.graph.measurements import Loop

    problem = exact_robot
    entry = METHODS[kind]
    result = calibrate(problem, kind, covariance=False)
    loops = loops_of(problem)
    inp = MethodInput(problem, loops, (result.X, list(result.Z)), covariance=False)
    S = entry.board_pose_sensitivity(inp, Solution(result.X, list(result.Z)))
    base = [result.X] + list(result.Z)
    k = 3
    for j in (0, 4):
        h = 1e-4 if j < 3 else 1e-2
        answers = []
        for sign in (1, -1):
            xi = np.zeros(6)
            xi[j] = sign * h
            moved = list(loops)
            moved[k] = Loop(loops[k].camera, gtsam.Pose3.Expmap(xi).matrix() @ loops[k].A,
                            loops[k].B, loops[k].stop)
            answers.append(_tangent(entry.solve(MethodInput(
                problem, moved, (result.X, list(result.Z)), covariance=False)), base))
        numeric = (answers[0] - answers[1]) / (2 * h)
        assert np.linalg.norm(S[k][:, j] - numeric) < 0.02 * np.linalg.norm(numeric)
    fast = calibrate(problem, kind)
    try:
        METHODS[kind] = replace(entry, board_pose_sensitivity=None)
        slow = calibrate(problem, kind)
    finally:
        METHODS[kind] = entry
    for name in ("X", "Z0", "Z1"):
        np.testing.assert_allclose(np.sqrt(np.diag(fast.covariance.blocks[name])),
                                   np.sqrt(np.diag(slow.covariance.blocks[name])), rtol=0.02)

"""The Python-driven Levenberg-Marquardt against gtsam's own, on the joint graph."""

import gtsam
import numpy as np
import pytest

from rwhe_graph.estimation.lm import levenberg_marquardt
from rwhe_graph.estimation.starts import closed_form_start
from rwhe_graph.graph.measurements import loops_of, loops_per_camera
from rwhe_graph.methods.base import MethodInput
from rwhe_graph.methods.joint import JointGraph, NoiseLevels
from rwhe_graph.methods.loops import solve_loops
from rwhe_graph.sim.simulate import corner_problem


def _joint_graph(problem, refine, noise):
    """(JointGraph, its graph built for ``noise``, values from c2) of a 2-camera problem."""
    loops = loops_of(problem)
    inp = MethodInput(problem, loops, closed_form_start(loops_per_camera(loops, 2)),
                      covariance=False, options={"refine_intrinsics": refine})
    joint = JointGraph(inp, refine)
    c2 = solve_loops("c2", inp, covariance=False, record_history=False)
    return joint, joint.build(noise), joint.values(c2.X, c2.Zs,
                                                              joint.chain_starts(c2.X, c2.Zs))


def test_python_loop_takes_gtsams_steps():
    problem = corner_problem(2, seed=4, n_stops=15, robot_rotation_noise_deg=0.03,
                             robot_translation_noise_mm=0.2)
    joint, built, values = _joint_graph(problem, True, NoiseLevels([0.5, 0.5],
                                                                   np.radians(0.03), 0.2))
    graph, solver = built.graph, built.solver
    error = solver["error"]
    np.testing.assert_allclose(error(values), graph.error(values), rtol=1e-12)
    paths = ([], [], [], [])
    # gtsam's LM; the Python loop; with the one-pass error; and with the step solved over
    # the stops from the one-pass blocks.
    variants = ((False, {}), (True, {}), (True, {"error": error}), (True, solver))
    reports = [levenberg_marquardt(graph, values, python_loop=loop,
                                   on_iteration=lambda i, v, e, p=path: p.append((i, e)),
                                   **extra)
               for (loop, extra), path in zip(variants, paths)]
    gtsam_lm = reports[0]
    for python_lm, path in zip(reports[1:], paths[1:]):
        assert python_lm.iterations == gtsam_lm.iterations
        np.testing.assert_allclose([e for _, e in path], [e for _, e in paths[0]], rtol=1e-12)
        for key in gtsam_lm.values.keys():
            if key in joint.k_keys:
                np.testing.assert_allclose(python_lm.values.atCal3DS2(key).vector(),
                                           gtsam_lm.values.atCal3DS2(key).vector(), atol=1e-9)
            else:
                step = gtsam_lm.values.atPose3(key).between(python_lm.values.atPose3(key))
                assert np.abs(gtsam.Pose3.Logmap(step)).max() < 1e-9
    with pytest.raises(ValueError, match="python_loop"):
        levenberg_marquardt(graph, values, error=error)
    with pytest.raises(ValueError, match="python_loop"):
        levenberg_marquardt(graph, values, system=solver["system"])
    # A robust kernel on the images: the loss is per factor, no one-pass error or blocks.
    from rwhe_graph.graph.builders import add_joint_reprojection_factors
    shared = add_joint_reprojection_factors(gtsam.NonlinearFactorGraph(), joint.images,
                                            joint.calibrations, [0.5, 0.5], kernel="huber",
                                            shared=True)
    assert len(shared) == 2 and all(s.error is None and s.blocks is None for s in shared)


@pytest.mark.parametrize("refine", [False, True])
def test_information_form_statistics_equal_the_rows(refine):
    """Covariances, variance-component redundancies and Baarda's statistics from the
    images' information form (one pass per camera) equal those from gtsam's per-image
    linearisation, for factors in the solution and left out; a wrong stop included."""
    from rwhe_graph.estimation.information import covariances, linearise, redundancy, standardised
    from rwhe_graph.graph.keys import KEYS
    from rwhe_graph.sim.faults import wrong_robot_poses

    problem = corner_problem(2, seed=6, n_stops=14, robot_rotation_noise_deg=0.05,
                             robot_translation_noise_mm=0.5)
    problem, _ = wrong_robot_poses(problem, 0.1, "offset", np.random.default_rng(2),
                                   rotation_deg=2.0, translation=20.0)
    joint, built, values = _joint_graph(problem, refine, NoiseLevels([0.4, 0.6],
                                                                     np.radians(0.05), 0.5))
    values = levenberg_marquardt(built.graph, values, python_loop=True, **built.solver).values
    keys = joint.pose_keys + (joint.k_keys if refine else [])
    local = {KEYS.b(i) for i in joint.stops}
    rows_form = linearise(built.graph, values, joint.dims)
    normal_form = built.linearise(values)
    assert len(rows_form) == len(normal_form)
    covs = [covariances(r, keys, joint.dims, local) for r in (rows_form, normal_form)]
    scale = np.abs(covs[0].global_).max()
    np.testing.assert_allclose(covs[1].global_, covs[0].global_, atol=1e-9 * scale)
    np.testing.assert_allclose(covs[1].local_all, covs[0].local_all,
                               atol=1e-9 * np.abs(covs[0].local_all).max())
    stats = [redundancy(r, covs[0], built.groups) for r in (rows_form, normal_form)]
    assert stats[0].keys() == stats[1].keys()
    for name in stats[0]:
        for what in ("ee", "n", "redundancy"):
            np.testing.assert_allclose(stats[1][name][what], stats[0][name][what], rtol=1e-8,
                                       atol=1e-9)
    used = [k % 3 != 0 for k in range(len(rows_form))]  # some tested as left out
    T = [standardised(r, covs[0], used) for r in (rows_form, normal_form)]
    assert [t is None for t in T[0]] == [t is None for t in T[1]]
    both = [(a, b) for a, b in zip(*T) if a is not None]
    assert len(both) > len(rows_form) // 2
    np.testing.assert_allclose([b for _, b in both], [a for a, _ in both], rtol=1e-6)


def test_arrow_step_with_robust_priors_and_wrong_stops():
    """With a Cauchy kernel on the robot priors (gtsam reweights their rows) and wrong
    stops pulling on it, the step solved over the stops is still gtsam's own LM's."""
    from rwhe_graph.sim.faults import wrong_robot_poses

    problem = corner_problem(2, seed=4, n_stops=15, robot_rotation_noise_deg=0.03,
                             robot_translation_noise_mm=0.2)
    problem, _ = wrong_robot_poses(problem, 0.15, "offset", np.random.default_rng(3),
                                   rotation_deg=3.0, translation=30.0)
    joint, _, values = _joint_graph(problem, True, NoiseLevels([0.5, 0.5], np.radians(0.03),
                                                               0.2))
    built = joint.build(NoiseLevels([0.5, 0.5], np.radians(0.03), 0.2),
                                   kernel="cauchy", threshold=3.0)
    paths = ([], [])
    reports = [levenberg_marquardt(built.graph, values, python_loop=loop,
                                   on_iteration=lambda i, v, e, p=path: p.append(e), **extra)
               for (loop, extra), path in zip(((False, {}), (True, built.solver)), paths)]
    assert reports[0].iterations == reports[1].iterations > 2
    np.testing.assert_allclose(paths[1], paths[0], rtol=1e-9)
    for key in joint.pose_keys:
        step = reports[0].values.atPose3(key).between(reports[1].values.atPose3(key))
        assert np.abs(gtsam.Pose3.Logmap(step)).max() < 1e-9

"""The Python-driven Levenberg-Marquardt against gtsam's own, on the joint graph."""

import gtsam
import numpy as np
import pytest

from rwhe_graph.methods.base import MethodInput
from rwhe_graph.methods.joint import JointGraph, NoiseLevels
from rwhe_graph.methods.loops import solve_loops
from rwhe_graph.init import closed_form_start
from rwhe_graph.measurements import loops_of, loops_per_camera
from rwhe_graph.simulate import corner_problem
from rwhe_graph.solvers import levenberg_marquardt


def test_python_loop_takes_gtsams_steps():
    problem = corner_problem(2, seed=4, n_stops=15, robot_rotation_noise_deg=0.03,
                             robot_translation_noise_mm=0.2)
    loops = loops_of(problem)
    inp = MethodInput(problem, loops, closed_form_start(loops_per_camera(loops, 2)),
                      covariance=False, options={"refine_intrinsics": True})
    joint = JointGraph(inp, True)
    c2 = solve_loops("c2", inp, covariance=False, record_history=False)
    graph, _, _, _, solver = joint.build_for_solver(NoiseLevels([0.5, 0.5], np.radians(0.03),
                                                                0.2))
    error = solver["error"]
    values = joint.values(c2.X, c2.Zs, joint.chain_starts(c2.X, c2.Zs))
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
    from rwhe_graph.builders import add_joint_reprojection_factors
    shared = add_joint_reprojection_factors(gtsam.NonlinearFactorGraph(), joint.images,
                                            joint.calibrations, [0.5, 0.5], kernel="huber",
                                            shared=True)
    assert len(shared) == 2 and all(s.error is None and s.blocks is None for s in shared)

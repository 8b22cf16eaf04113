"""The frictions a new user met in the API and the CLI (issue 21), one test each."""

import subprocess
import sys

import gtsam
import numpy as np
import pytest
from conftest import SAMPLE, run_cli
from gtsam.symbol_shorthand import H, X

from rwhe_graph import Stop, calibrate, load_dataset
from rwhe_graph.errors import CalibrationError
from rwhe_graph.estimation import closed_form_start
from rwhe_graph.graph import (
    KEYS,
    ImageCorners,
    add_reprojection_factors,
    add_robot_priors,
    add_start_priors,
    calibration_of,
    loops_of,
    loops_per_camera,
    pose_values,
)
from rwhe_graph.model.frames import EYE_IN_HAND
from rwhe_graph.model.problem import Observation
from rwhe_graph.sim.simulate import corner_problem


def test_a_stop_takes_either_pose_direction():
    pose = np.eye(4)
    pose[:3, 3] = [10.0, 20.0, 30.0]
    assert np.allclose(Stop(base_T_hand=pose).hand_T_base[:3, 3], [-10.0, -20.0, -30.0])
    with pytest.raises(CalibrationError, match="not both"):
        Stop(pose, base_T_hand=pose)
    with pytest.raises(CalibrationError, match="needs its robot pose"):
        Stop()


def test_reprs_are_short():
    problem = load_dataset(SAMPLE)
    assert len(repr(problem)) < 200 and "20 stops" in repr(problem)
    assert len(repr(problem.stops[0])) < 200


def test_sigma_by_frame_name_with_units():
    result = calibrate(corner_problem(1, seed=2, n_stops=10, robot_rotation_noise_deg=0.05,
                                      robot_translation_noise_mm=0.5), "c2")
    sigma = result.sigma("world_T_base")
    assert sigma.units == "mm" and sigma.frame == "world_T_base"
    assert np.allclose(sigma.vector, result.covariance.sigma("X"))
    assert "deg" in str(sigma) and "mm" in str(sigma)
    inverse = result.sigma("base_T_world")  # the other direction, its own tangent
    # its tangent by sampling: (X Exp(xi))^-1 = X^-1 Exp(eta), eta's spread is the claim
    rng = np.random.default_rng(0)
    X = gtsam.Pose3(result.X)
    xis = rng.multivariate_normal(np.zeros(6), result.covariance.blocks["X"], 4000)
    etas = np.array([gtsam.Pose3.Logmap(X.compose(  # X^-1 inverted
        X.compose(gtsam.Pose3.Expmap(xi)).inverse())) for xi in xis])
    np.testing.assert_allclose(inverse.vector, etas.std(axis=0), rtol=0.08)
    assert not np.allclose(inverse.translation, sigma.translation, rtol=0.08)
    assert np.allclose(result.sigma("camera_T_hand").translation,
                       result.covariance.sigma("Z0")[3:])


def test_builders_take_gtsam_noise_models():
    problem = corner_problem(1, seed=3, n_stops=6)
    images = [ImageCorners(0, s.hand_T_base, o.corners, problem.board.points[o.point_ids], i)
              for i, s in enumerate(problem.stops) for o in s.observations.values()]
    cal = [calibration_of(problem.cameras[0].K, problem.cameras[0].dist)]
    X0, Zs0 = closed_form_start(loops_per_camera(loops_of(problem), 1))
    values = pose_values(X0, Zs0)
    by_number, by_model = gtsam.NonlinearFactorGraph(), gtsam.NonlinearFactorGraph()
    add_reprojection_factors(by_number, images, cal, [0.3])
    add_reprojection_factors(by_model, images, cal, [gtsam.noiseModel.Isotropic.Sigma(2, 0.3)])
    assert by_number.error(values) == pytest.approx(by_model.error(values), rel=1e-12)
    priors = gtsam.NonlinearFactorGraph()
    model = gtsam.noiseModel.Isotropic.Sigma(6, 0.01)
    add_robot_priors(priors, {0: problem.stops[0].hand_T_base}, model, None, EYE_IN_HAND)
    assert priors.at(0).noiseModel().sigmas()[0] == pytest.approx(0.01)
    with pytest.raises(CalibrationError, match="one corner"):
        add_reprojection_factors(gtsam.NonlinearFactorGraph(), images, cal,
                                 [gtsam.noiseModel.Isotropic.Sigma(6, 1.0)])


def test_default_keys_do_not_collide_with_slam_symbols():
    assert KEYS.x != X(0) and KEYS.b(3) != H(3) and KEYS.b(3) != X(3)
    assert gtsam.DefaultKeyFormatter(KEYS.x) == "X0"


def test_isam2_grows_from_the_first_stop_with_start_priors():
    """One stop at a time into ISAM2 from stop 0 threw IndeterminateSystem; with weak
    priors at a start every update is solvable."""
    problem = corner_problem(1, seed=4, n_stops=6)
    cal = [calibration_of(problem.cameras[0].K, problem.cameras[0].dist)]
    X, Zs = problem.mount.truth(problem.ground_truth)
    nudge = gtsam.Pose3(gtsam.Rot3.Rodrigues(-0.04, 0.05, 0.03), np.array([-25.0, 30.0, 20.0]))
    X0, Zs0 = X @ nudge.matrix(), [Z @ nudge.inverse().matrix() for Z in Zs]  # a rough guess
    params = gtsam.ISAM2Params()
    params.relinearizeSkip = 1
    isam = gtsam.ISAM2(params)
    for i, stop in enumerate(problem.stops):
        graph = gtsam.NonlinearFactorGraph()
        if i == 0:
            add_start_priors(graph, X0, Zs0, np.radians(10.0), 100.0)
        add_reprojection_factors(graph, [ImageCorners(0, stop.hand_T_base, o.corners,
                                                      problem.board.points[o.point_ids], i)
                                         for o in stop.observations.values()], cal, [0.3])
        isam.update(graph, pose_values(X0, Zs0) if i == 0 else gtsam.Values())
    assert np.abs(isam.calculateEstimatePose3(KEYS.x).translation() - X[:3, 3]).max() < 2.0


def test_check_exits_0_on_warnings_and_1_with_strict(tmp_path):
    # The sample's board is square-ish and its stops fit: warnings at most.
    code, out, _ = run_cli("check", SAMPLE)
    assert code == 0, out
    if "warning" in out.split("found")[-1]:
        code, _, _ = run_cli("check", SAMPLE, "--strict")
        assert code == 1


def test_an_option_for_another_method_is_named_as_its_flag():
    with pytest.raises(CalibrationError, match=r"robot_noise \(--robot-noise\)"):
        calibrate(corner_problem(1, seed=1, n_stops=6), "c2", robot_noise=(0.1, 1.0))


def test_verbose_prints_the_stages():
    code, out, _ = run_cli("-v", "calibrate", SAMPLE, "--method", "c2")
    assert code == 0 and "stages (s): load" in out


def test_version_and_help_load_neither_gtsam_nor_opencv():
    code = ("import sys; from rwhe_graph.app.cli import main\n"
            "try:\n    main(['--version'])\nexcept SystemExit:\n    pass\n"
            "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
            "print(sorted({'gtsam', 'cv2', 'rerun'} & set(sys.modules)))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0 and proc.stdout.strip().splitlines()[-1] == "[]", proc.stdout


def test_calibrate_imports_rerun_only_to_record(tmp_path):
    """calibrate's parser once imported rerun (0.7 s) for its script flags, recording or
    not."""
    from rwhe_graph.io.readers import native
    from rwhe_graph.sim.simulate import shah_protocol

    native.write(shah_protocol(n_stops=8, translation_scale=1000, seed=2), tmp_path / "d")
    code = ("import sys; from rwhe_graph.app.cli import main\n"
            f"main(['calibrate', {str(tmp_path / 'd')!r}, '-q'])\n"
            "print('rerun' in sys.modules, 'rwhe_graph.app.viz' in sys.modules)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == "False False", proc.stdout


def test_user_corners_out_of_the_boards_order_are_refused_naming_the_helper():
    problem = corner_problem(1, seed=3, n_stops=8)
    board = problem.board

    def given(order):
        return problem.replace(stops=[Stop(s.hand_T_base, {"camera0": Observation(
            corners=order(s.observations["camera0"].corners))}) for s in problem.stops])

    for wrong in (lambda c: np.roll(c, 1, axis=0),
                  lambda c: c.reshape(board.rows, board.cols, 2).transpose(1, 0, 2)
                  .reshape(-1, 2)):  # column by column
        with pytest.raises(CalibrationError, match="order_corners"):
            calibrate(given(wrong), "rp1")
    # the board's own order, and turned by 180 degrees (the origin check's business)
    for right in (lambda c: c, lambda c: c[::-1]):
        assert board.order_problem(right(problem.stops[0].observations["camera0"].corners),
                                   np.arange(board.n_points)) is None
    calibrate(given(lambda c: c), "rp1")

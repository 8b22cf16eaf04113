"""The simulated arm: its stops see the board, the controller reports the nominal
kinematics at noisy readings, the hand is where the true kinematics put it, the
kinematic error is of a real arm's size, and the simulator without an arm is unchanged."""

import dataclasses
import json

import numpy as np
import pytest
from conftest import run_cli

from rwhe_graph.errors import CalibrationError
from rwhe_graph.io.readers import load_dataset
from rwhe_graph.model.geometry import invert, rotation_angle_deg
from rwhe_graph.model.kinematics import DHModel
from rwhe_graph.sim.arm import ArmConfig, SimulatedArm
from rwhe_graph.sim.simulate import corner_problem

ENCODER_DEG = ArmConfig().encoder_noise_deg


@pytest.fixture(scope="module", params=["eye-in-hand", "eye-to-hand"])
def arm_problem(request):
    return corner_problem(seed=3, n_stops=24, arm=ArmConfig(), mount=request.param,
                          detected=False)


def _truth(problem):
    gt = problem.ground_truth
    return (np.array(gt["joints"]), np.array(gt["joint_sag"]),
            np.array([invert(np.array(p)) for p in gt["hand_T_base"]]))


def test_every_stop_sees_the_whole_board_and_carries_readings(arm_problem):
    problem = arm_problem
    assert problem.has_joints and problem.robot.n_joints == 6
    for stop in problem.stops:
        obs = stop.observations["camera0"]
        assert obs.corners.shape == (problem.board.n_points, 2)
        assert np.all((obs.corners > 0) & (obs.corners < [640, 480]))
    detected = corner_problem(seed=3, n_stops=24, arm=ArmConfig(), mount=problem.mount.name)
    assert detected.has_joints and len(detected.pose_stops("camera0")) == 24
    assert all(np.array_equal(a.joints, b.joints) for a, b in zip(problem.stops, detected.stops))


def test_readings_differ_from_the_true_angles_by_the_encoder_noise(arm_problem):
    true_joints, _, _ = _truth(arm_problem)
    readings = np.array([s.joints for s in arm_problem.stops])
    error_deg = np.degrees(readings - true_joints)
    assert 0.7 * ENCODER_DEG < error_deg.std() < 1.3 * ENCODER_DEG
    assert np.abs(error_deg).max() < 5 * ENCODER_DEG and abs(error_deg.mean()) < ENCODER_DEG / 3


def test_the_reported_pose_is_the_nominal_kinematics_at_the_readings(arm_problem):
    readings = np.array([s.joints for s in arm_problem.stops])
    reported = np.array([s.hand_T_base for s in arm_problem.stops])
    nominal = DHModel.from_dict(ArmConfig().robot_document())
    assert np.abs(nominal.hand_T_bases(readings) - reported).max() < 1e-9
    assert np.abs(arm_problem.robot.hand_T_bases(readings) - reported).max() < 1e-9


def test_the_true_hand_pose_is_the_true_kinematics_at_the_true_angles(arm_problem):
    true_joints, sag, base_T_hands = _truth(arm_problem)
    gt = arm_problem.ground_truth
    true_model = DHModel.from_dict(gt["robot"])          # the true table, as written
    assert np.abs(true_model.base_T_hands(true_joints + sag) - base_T_hands).max() < 1e-9
    nominal = arm_problem.robot
    assert gt["robot_parameters"] == list(nominal.names)
    delta = np.array(gt["robot_delta"])
    assert np.abs(nominal.base_T_hands(true_joints + sag, delta) - base_T_hands).max() < 1e-9
    # Only the shoulder and the elbow sag, by a few hundredths of a degree, downwards.
    sag_deg = np.degrees(sag)
    assert np.all(sag_deg[:, [0, 3, 4, 5]] == 0)
    assert 0.003 < np.abs(sag_deg[:, 1:3]).max() <= ArmConfig().sag_deg


def _kinematic_error(problem):
    """(n,) mm and (n,) deg the true kinematics move the hand from the nominal ones at the
    same (true, deflected) joint angles."""
    true_joints, sag, _ = _truth(problem)
    nominal, delta = problem.robot, np.array(problem.ground_truth["robot_delta"])
    true_hands = nominal.base_T_hands(true_joints + sag, delta)
    nominal_hands = nominal.base_T_hands(true_joints + sag)
    moved = np.linalg.norm(true_hands[:, :3, 3] - nominal_hands[:, :3, 3], axis=1)
    turned = [rotation_angle_deg(a[:3, :3].T @ b[:3, :3])
              for a, b in zip(true_hands, nominal_hands)]
    return moved, np.array(turned)


def test_the_kinematic_error_moves_the_hand_by_a_real_arms_millimetres(arm_problem):
    moved, turned = _kinematic_error(arm_problem)
    assert 0.3 < moved.min() and moved.max() < 5.0
    assert 0.01 < np.median(turned) < 0.5
    # Typically 1-3 mm: the median over seeds of each seed's median stop.
    medians = [np.median(_kinematic_error(corner_problem(
        seed=seed, n_stops=10, arm=ArmConfig(), detected=False))[0]) for seed in range(8)]
    assert 1.0 < np.median(medians) < 3.0 and 0.3 < min(medians) and max(medians) < 5.0, \
        medians


def test_the_deviations_are_drawn_in_their_ranges_per_seed():
    config = ArmConfig()
    arm = SimulatedArm(config, seed=5)
    names = arm.nominal.names
    for kind, (lo, hi) in (("offset", np.radians(config.offset_error_deg)),
                           ("d", config.d_error_mm), ("a", config.length_error_mm),
                           ("alpha", np.radians(config.twist_error_deg))):
        values = np.array([v for n, v in zip(names, arm.delta) if n.endswith("." + kind)])
        assert len(values) == 6 and np.all((np.abs(values) >= lo) & (np.abs(values) <= hi))
    signs = np.sign(arm.delta[arm.delta != 0])
    assert len(signs) == 18 and 3 < (signs > 0).sum() < 15
    assert np.array_equal(SimulatedArm(config, seed=5).delta, arm.delta)
    assert not np.array_equal(SimulatedArm(config, seed=6).delta, arm.delta)
    assert np.all(SimulatedArm(dataclasses.replace(config, error_scale=0.0)).delta == 0)


def test_the_arm_dataset_is_deterministic_per_seed():
    def numbers(seed):
        problem = corner_problem(seed=seed, n_stops=6, arm=ArmConfig(), detected=False)
        return (np.array([s.joints for s in problem.stops]),
                np.array([s.hand_T_base for s in problem.stops]),
                np.array([s.observations["camera0"].corners for s in problem.stops]),
                problem.ground_truth["robot_delta"])

    first, again, other = numbers(4), numbers(4), numbers(5)
    for a, b in zip(first, again):
        assert np.array_equal(a, b)
    assert not np.array_equal(first[0], other[0])


def test_without_kinematic_error_only_the_encoder_noise_is_left():
    problem = corner_problem(seed=2, n_stops=8, detected=False,
                             arm=ArmConfig(error_scale=0.0, encoder_noise_deg=0.0))
    _, sag, base_T_hands = _truth(problem)
    reported = np.array([invert(s.hand_T_base) for s in problem.stops])
    assert np.all(sag == 0) and np.abs(reported - base_T_hands).max() < 1e-9


def test_inverse_kinematics_reaches_what_the_arm_can_and_refuses_the_rest():
    arm = SimulatedArm(ArmConfig(), seed=1)
    rng = np.random.default_rng(0)
    for _ in range(5):
        link_angles = np.radians(ArmConfig().home_deg) + rng.normal(scale=0.3, size=6)
        target = arm.true_base_T_hand(link_angles)
        solved = arm.inverse(target)
        assert solved is not None
        assert np.abs(arm.true_base_T_hand(solved) - target).max() < 1e-8
    far = arm.true_base_T_hand(np.radians(ArmConfig().home_deg))
    far[:3, 3] *= 3.0                                      # 2 m out: beyond a UR5e's reach
    assert arm.inverse(far) is None and arm.stop(far) is None


def test_an_arm_takes_no_random_robot_noise():
    with pytest.raises(CalibrationError, match="kinematics, sag and encoder noise"):
        corner_problem(n_stops=4, arm=ArmConfig(), robot_rotation_noise_deg=0.1)


# Numbers of corner_problem(seed=0, n_stops=5, robot noise 0.1 deg / 0.5 mm, detected=False)
# before the arm existed: the simulator without one must give them still, to the bit.
_BEFORE_ARM = [[-0.9437493002876134, 0.2127974320807437, -0.2530899269162663, 587.0359780130703],
               [646.5130235597474, 87.555033642051, 499.3615557572694],
               [[395.444962848486, 275.388131197232], [168.9875069307273, 220.6326657521593]]]


def test_without_an_arm_the_simulator_is_unchanged():
    problem = corner_problem(seed=0, n_stops=5, robot_rotation_noise_deg=0.1,
                             robot_translation_noise_mm=0.5, detected=False)
    assert problem.robot is None and all(s.joints is None for s in problem.stops)
    assert "arm" not in problem.ground_truth["render"] and "robot" not in problem.ground_truth
    numbers = [problem.stops[0].hand_T_base[0].tolist(),
               problem.stops[4].hand_T_base[:3, 3].tolist(),
               problem.stops[2].observations["camera0"].corners[[0, 47]].tolist()]
    assert numbers == _BEFORE_ARM


def test_rwhe_simulate_writes_an_arm_dataset(tmp_path):
    code, out, err = run_cli("simulate", "--help")
    assert code == 0 and "--arm" in out and "--kinematic-error" in out and "joint" in out
    code, _, err = run_cli("simulate", "rendered", tmp_path / "arm", "--arm", "ur5e",
                           "--stops", "4", "--image-size", "320", "240", "--seed", "3")
    assert code == 0, err
    problem = load_dataset(tmp_path / "arm")
    assert problem.has_joints and problem.robot.n_joints == 6
    gt = json.loads((tmp_path / "arm" / "ground_truth.json").read_text())
    assert gt["render"]["arm"]["name"] == "ur5e" and len(gt["joints"]) == 4
    assert np.abs(np.array(gt["robot_delta"])).max() > 0
    code, _, err = run_cli("simulate", "rendered", tmp_path / "exact", "--arm", "ur5e",
                           "--kinematic-error", "none", "--stops", "3", "--image-size", "160",
                           "120")
    assert code == 0, err
    gt = json.loads((tmp_path / "exact" / "ground_truth.json").read_text())
    assert not np.any(gt["robot_delta"]) and not np.any(gt["joint_sag"])
    code, _, err = run_cli("simulate", "shah", tmp_path / "shah", "--arm", "ur5e")
    assert code != 0 and "--arm is for the rendered simulator" in err
    code, _, err = run_cli("simulate", "rendered", tmp_path / "noisy", "--arm", "ur5e",
                           "--robot-rotation-noise", "0.1")
    assert code != 0 and "kinematics, sag and encoder noise" in err

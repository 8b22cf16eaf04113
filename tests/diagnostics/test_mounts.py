"""The mount at the edge (issue 21): what a file says is honoured, --mount goes in before
any pose is turned, an unsaid mount is tested against the data, an unresolvable scale
never refuses, and pose-only messages name no board or intrinsics nobody gave."""

import json

import gtsam
import numpy as np
import pytest
import yaml
from conftest import error_line, run_cli

from rwhe_graph import CalibrationError, calibrate, load_dataset
from rwhe_graph.diagnostics.conventions import OK, PROBLEM, board_scale
from rwhe_graph.diagnostics.mounts import BY_FIT, mount_finding
from rwhe_graph.model.geometry import invert, make_pose
from rwhe_graph.model.problem import Camera, Observation, Problem, Stop
from rwhe_graph.model.targets import Chessboard


def rotation_from_axis_angle(axis, angle) -> np.ndarray:
    axis = np.asarray(axis, float)
    return gtsam.Rot3.Expmap(axis / np.linalg.norm(axis) * angle).matrix()


# A cell as easy_handeye2's demos have it, in metres: eye-in-hand, a camera 0.1 m from
# the flange and the marker 1 m from the base; eye-on-base, the camera 1 m from the base
# and the marker 0.08 m from the flange.
NEAR = make_pose(rotation_from_axis_angle([0.3, -0.2, 1.0], 0.4), [0.06, -0.05, 0.08])
FAR = make_pose(rotation_from_axis_angle([1.0, 0.4, 0.1], 2.5), [0.9, 0.2, 0.45])


def _base_T_hand(rng, n):
    poses = []
    for _ in range(n):
        R = rotation_from_axis_angle(rng.normal(size=3), rng.uniform(0.3, 0.7)) \
            @ rotation_from_axis_angle([1, 0, 0], np.pi)
        poses.append(make_pose(R, [0.45, 0.0, 0.4] + rng.uniform(-0.15, 0.15, 3)))
    return poses


def _transform(pose):
    x, y, z, w = _quaternion(pose[:3, :3])
    t = pose[:3, 3]
    return {"translation": dict(zip("xyz", map(float, t))),
            "rotation": {"x": x, "y": y, "z": z, "w": w}}


def _quaternion(R):
    q = gtsam.Rot3(R).toQuaternion()
    return float(q.x()), float(q.y()), float(q.z()), float(q.w())


def _samples(folder, mount: str, calibration_type: str = "", n: int = 12, seed: int = 0,
             calib: str | None = None):
    """easy_handeye2's samples file (its own layout and conventions, metres): ``robot``
    base->effector (base_T_hand) eye_in_hand, effector->base (hand_T_base) eye_on_base;
    ``tracking`` camera->marker.  Returns the truth (hand_T_camera or base_T_camera)."""
    rng = np.random.default_rng(seed)
    samples = []
    for base_T_hand in _base_T_hand(rng, n):
        if mount == "eye_in_hand":  # camera on the hand, marker fixed in the cell
            hand_T_camera, base_T_marker = NEAR, FAR
            camera_T_marker = invert(base_T_hand @ hand_T_camera) @ base_T_marker
            robot = base_T_hand
        else:  # camera fixed, marker on the hand
            base_T_camera, hand_T_marker = FAR, NEAR
            camera_T_marker = invert(base_T_camera) @ base_T_hand @ hand_T_marker
            robot = invert(base_T_hand)
        noise = make_pose(rotation_from_axis_angle(rng.normal(size=3), 2e-4),
                          rng.normal(0, 2e-4, 3))
        samples.append({"robot": _transform(robot),
                        "tracking": _transform(camera_T_marker @ noise)})
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "cell.samples").write_text(yaml.safe_dump({
        "parameters": {"name": "", "calibration_type": calibration_type,
                       "robot_base_frame": "", "robot_effector_frame": "",
                       "freehand_robot_movement": False},
        "samples": samples}, sort_keys=False))
    if calib is not None:
        (folder / "cell.calib").write_text(yaml.safe_dump({
            "parameters": {"name": "cell", "calibration_type": calib},
            "transform": _transform(np.eye(4))}))
    return NEAR if mount == "eye_in_hand" else FAR


def _camera_pose(doc) -> np.ndarray:
    """hand_T_camera (eye-in-hand) or base_T_camera (eye-to-hand) from result.json, m."""
    name = "camera_T_hand" if doc["mount"] == "eye-in-hand" else "camera_T_base"
    pose = invert(np.array(doc[name][0]))
    pose[:3, 3] /= 1000.0
    return pose


def _close(pose, truth, mm=1.0, deg=0.05):
    turn = pose[:3, :3].T @ truth[:3, :3]
    angle = np.degrees(np.arccos(np.clip((np.trace(turn) - 1) / 2, -1, 1)))
    return np.linalg.norm(pose[:3, 3] - truth[:3, 3]) * 1000 < mm and angle < deg


@pytest.mark.parametrize("mount,name", [("eye_on_base", "eye-to-hand"),
                                        ("eye_in_hand", "eye-in-hand")])
def test_the_mount_from_the_samples_file_or_the_calib_beside_it(tmp_path, mount, name):
    for folder, kw in [(tmp_path / "said", {"calibration_type": mount}),
                       (tmp_path / "calib", {"calib": mount})]:
        truth = _samples(folder, mount, **kw)
        out = folder.parent / f"{folder.name}.json"
        code, _, err = run_cli("calibrate", folder, "-o", out)
        assert code == 0, err
        doc = json.loads(out.read_text())
        assert doc["mount"] == name and _close(_camera_pose(doc), truth)
        assert doc["mount_from"] == ("cell.samples" if folder.name == "said" else "cell.calib")
        assert not any("units" in w for w in doc["warnings"]), doc["warnings"]


@pytest.mark.parametrize("mount,name", [("eye_on_base", "eye-to-hand"),
                                        ("eye_in_hand", "eye-in-hand")])
def test_mount_flag_goes_in_before_the_poses_are_turned(tmp_path, mount, name):
    """Was: --mount eye-to-hand refused with "the poses are inverted", as the CLI set the
    mount after the reader had turned the poses for eye-in-hand."""
    truth = _samples(tmp_path / "d", mount)
    out = tmp_path / "r.json"
    code, stdout, err = run_cli("calibrate", tmp_path / "d", "--mount", name, "-o", out)
    assert code == 0, err
    doc = json.loads(out.read_text())
    assert doc["mount"] == name and doc["mount_from"] == "--mount"
    assert _close(_camera_pose(doc), truth)
    assert "(eye-in-hand from --mount" in stdout or "(eye-to-hand from --mount" in stdout


@pytest.mark.parametrize("mount,likelier", [("eye_on_base", "eye-to-hand"),
                                            ("eye_in_hand", "eye-in-hand")])
def test_an_unsaid_mount_is_refused_naming_the_likelier(tmp_path, mount, likelier):
    """Was: an eye-on-base samples file solved as eye-in-hand with exit 0 (the printed
    camera_T_hand really camera_T_base) and rwhe check saying nothing."""
    _samples(tmp_path / "d", mount)
    code, _, err = run_cli("calibrate", tmp_path / "d")
    error_line(code, err, "does not say its mount", f"{likelier} is likelier", "--mount")
    code, out, _ = run_cli("check", tmp_path / "d")
    assert code == 1 and "problem mount:" in out and "not said" in out


def _fixed_direction(mount: str, seed: int = 1, n: int = 12) -> Problem:
    """A layout whose poses do not turn with the mount (ViSP, CSV, bags), mount not said."""
    rng = np.random.default_rng(seed)
    stops = []
    for pose in _base_T_hand(rng, n):
        base_T_hand = pose.copy()
        base_T_hand[:3, 3] *= 1000
        near, far = NEAR.copy(), FAR.copy()
        near[:3, 3] *= 1000
        far[:3, 3] *= 1000
        if mount == "eye-in-hand":
            camera_T_world = invert(base_T_hand @ near) @ far
        else:
            camera_T_world = invert(far) @ base_T_hand @ near
        stops.append(Stop(base_T_hand=base_T_hand,
                          observations={"c": Observation(camera_T_world=camera_T_world)}))
    return Problem(board=Chessboard(rows=6, cols=8, square=25.0), cameras=[Camera("c")],
                   stops=stops, mount_from=None)


@pytest.mark.parametrize("truth", ["eye-in-hand", "eye-to-hand"])
def test_a_fixed_direction_layout_takes_the_mount_that_fits(truth):
    problem = _fixed_direction(truth)
    assert problem.mount.name == "eye-in-hand"  # the layouts' default
    finding, settled = mount_finding(problem)
    assert settled.mount.name == truth and settled.mount_from == BY_FIT
    assert finding.level == OK if truth == "eye-in-hand" else finding.level != PROBLEM
    result = calibrate(problem, "shah")
    assert result.problem.mount.name == truth
    said = [w for w in result.warnings if w.startswith("mount:")]
    assert bool(said) == (truth == "eye-to-hand"), result.warnings
    assert result.to_json()["mount_from"] == BY_FIT


def test_with_mount_inverts_only_where_the_poses_turn_with_it():
    problem = _fixed_direction("eye-in-hand")
    other = problem.with_mount("eye-to-hand", "test")
    assert np.allclose(other.stops[0].hand_T_base, problem.stops[0].hand_T_base)
    turning = problem.replace(poses_follow_mount=True).with_mount("eye-to-hand", "test")
    assert np.allclose(turning.stops[0].hand_T_base, invert(problem.stops[0].hand_T_base))
    assert turning.mount_from == "test"


def test_a_scale_the_motions_cannot_resolve_is_not_refused():
    """Was: "board-to-robot scale fit 0.0053 (1-sigma 0.0092) ... 189x" refused samples
    whose loops fit to 0.015 deg / 1.1 mm.  Rotations about one flange point leave the
    scale unresolved."""
    rng = np.random.default_rng(4)
    stops = []
    far = FAR.copy()
    far[:3, 3] *= 1000
    near = NEAR.copy()
    near[:3, 3] *= 1000
    for _ in range(7):
        R = rotation_from_axis_angle(rng.normal(size=3), rng.uniform(0.2, 0.5))
        base_T_hand = make_pose(R, [450.0, 0.0, 400.0] + rng.normal(0, 0.05, 3))
        A = invert(base_T_hand @ near) @ far
        A = A @ make_pose(rotation_from_axis_angle(rng.normal(size=3), 2e-4),
                          rng.normal(0, 0.3, 3))
        stops.append(Stop(base_T_hand=base_T_hand, observations={"c": Observation(
            camera_T_world=A)}))
    problem = Problem(board=Chessboard(rows=6, cols=8, square=25.0), cameras=[Camera("c")],
                      stops=stops)
    finding = board_scale(problem)
    assert finding.level == OK and "do not resolve" in finding.evidence, finding
    calibrate(problem, "shah")  # no refusal


def test_pose_only_messages_name_no_board_and_no_intrinsics(tmp_path):
    _samples(tmp_path / "d", "eye_on_base", "eye_on_base")
    problem = load_dataset(tmp_path / "d")
    assert not problem.board_given and "board poses given" in repr(problem)
    assert "4X4" not in repr(problem) and "tag" not in repr(problem)
    code, out, _ = run_cli("check", tmp_path / "d")
    assert code == 0 and "4X4" not in out and "board poses given" in out
    result = calibrate(problem)
    assert "intrinsics not used" in result.summary()
    assert "given by the dataset" not in result.summary()
    # a unit mix-up on pose-only samples names the poses, not a square nobody gave
    bigger = problem.replace(stops=[Stop(s.hand_T_base, {"camera0": Observation(
        camera_T_world=make_pose(s.observations["camera0"].camera_T_world[:3, :3],
                                 s.observations["camera0"].camera_T_world[:3, 3] / 1000))})
        for s in problem.stops])
    with pytest.raises(CalibrationError, match="board units") as caught:
        calibrate(bigger)
    assert "square" not in str(caught.value)

"""rwhe export: each format from a result of the sample (eye-in-hand, 2 cameras) and of an
eye-to-hand simulated set, checked against result.json by rebuilding the transforms."""

import json
import re
import shlex
import sys
import types
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import yaml
from conftest import SAMPLE, error_line, run_cli

from rwhe_graph.io.writers import json_text
from rwhe_graph.model.geometry import invert, quaternion_to_rotation, random_rotation
from rwhe_graph.pipeline import calibrate


@pytest.fixture(scope="module")
def sample_result(tmp_path_factory):
    """The sample calibrated by the joint method: result.json and the Result."""
    result = calibrate(SAMPLE, "joint")
    path = tmp_path_factory.mktemp("export") / "sample.json"
    path.write_text(json_text(result.to_json()))
    return path, result


@pytest.fixture(scope="module")
def eye_to_hand_result(tmp_path_factory):
    from rwhe_graph.sim.simulate import RenderConfig, rendered
    from rwhe_graph.vision.detect import detect

    cfg = RenderConfig(n_stops=8, n_cameras=1, render_images=False, mount="eye-to-hand", seed=3)
    result = calibrate(detect(rendered(cfg)[0])[0], "c2")
    path = tmp_path_factory.mktemp("export") / "e2h.json"
    path.write_text(json_text(result.to_json()))
    return path, result


def _pose(translation, rotation) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = rotation, translation
    return pose


def _static_tf_poses(text: str) -> dict:
    """(parent, child) -> parent_T_child rebuilt from each printed ros2 line."""
    out = {}
    for line in text.splitlines():
        if not line.startswith("ros2 run tf2_ros static_transform_publisher"):
            continue
        words = shlex.split(line.rstrip(" &"))[4:]
        flags = dict(zip(words[::2], words[1::2]))
        q = [float(flags[f"--q{a}"]) for a in "wxyz"]
        assert abs(np.linalg.norm(q) - 1) < 1e-12
        pose = _pose([float(flags[f"--{a}"]) for a in "xyz"], quaternion_to_rotation(
            np.array(q)))
        out[(flags["--frame-id"], flags["--child-frame-id"])] = pose
    return out


def _metres(pose, factor=1e-3):
    pose = np.array(pose, dtype=float)
    pose[:3, 3] *= factor
    return pose


def test_ros2_line_is_the_inverse_of_camera_T_hand_in_metres(sample_result):
    path, _ = sample_result
    doc = json.loads(path.read_text())
    code, out, err = run_cli("export", path, "--format", "ros2-static-tf")
    assert code == 0, err
    poses = _static_tf_poses(out)
    assert len(poses) == 3  # two cameras, then the board
    for name, camera_T_hand in zip(doc["cameras"], doc["camera_T_hand"]):
        printed = poses[("tool0", f"{name}_optical_frame")]
        np.testing.assert_allclose(printed, _metres(invert(np.array(camera_T_hand))),
                                   atol=1e-9)
    printed = poses[("base_link", "board")]
    np.testing.assert_allclose(printed, _metres(invert(np.array(doc["world_T_base"]))),
                               atol=1e-9)


def test_eye_to_hand_frames(eye_to_hand_result, tmp_path):
    path, _ = eye_to_hand_result
    doc = json.loads(path.read_text())
    out = tmp_path / "tf.sh"
    code, _, err = run_cli("export", path, "-o", out, "-q")
    assert code == 0, err
    text = out.read_text()
    assert text.startswith("#!/bin/sh") and text.rstrip().endswith("wait")
    poses = _static_tf_poses(text)
    factor = {"mm": 1e-3, "m": 1.0}[doc["units"]]
    np.testing.assert_allclose(poses[("base_link", "camera0_optical_frame")],
                               _metres(invert(np.array(doc["camera_T_base"][0])), factor),
                               atol=1e-9)
    np.testing.assert_allclose(poses[("tool0", "board")],
                               _metres(np.array(doc["hand_T_board"]), factor), atol=1e-9)


def test_launch_file_is_python_with_a_node_per_transform(sample_result, tmp_path,
                                                         monkeypatch):
    path, _ = sample_result
    out = tmp_path / "calibration.launch.py"
    code, _, err = run_cli("export", path, "-o", out, "--format", "launch", "-q")
    assert code == 0, err
    source = out.read_text()
    code_object = compile(source, str(out), "exec")
    # Run it against stand-ins of ROS 2's launch modules: each Node's arguments rebuild
    # the same transforms as the static tf lines.
    nodes = []
    launch = types.ModuleType("launch")
    launch.LaunchDescription = list
    launch_ros = types.ModuleType("launch_ros")
    actions = types.ModuleType("launch_ros.actions")
    actions.Node = lambda **kw: nodes.append(kw) or kw
    for name, module in (("launch", launch), ("launch_ros", launch_ros),
                         ("launch_ros.actions", actions)):
        monkeypatch.setitem(sys.modules, name, module)
    scope = {}
    exec(code_object, scope)
    assert len(scope["generate_launch_description"]()) == 3
    lines = "\n".join("ros2 run tf2_ros static_transform_publisher " + shlex.join(n["arguments"])
                      for n in nodes)
    _, printed, _ = run_cli("export", path, "--format", "ros2-static-tf")
    assert _static_tf_poses(lines).keys() == _static_tf_poses(printed).keys()
    for key, pose in _static_tf_poses(printed).items():
        np.testing.assert_allclose(_static_tf_poses(lines)[key], pose, atol=1e-15)
    assert all(n["package"] == "tf2_ros" and n["executable"] == "static_transform_publisher"
               and re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", n["name"]) for n in nodes)


def _rpy_matrix(roll, pitch, yaw):
    def rx(a):
        return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])

    def ry(a):
        return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])

    def rz(a):
        return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])

    return rz(yaw) @ ry(pitch) @ rx(roll)  # URDF: fixed axes x, y, z


def test_urdf_joint_origin(sample_result, tmp_path):
    path, _ = sample_result
    doc = json.loads(path.read_text())
    out = tmp_path / "cell.urdf"
    code, _, err = run_cli("export", path, "-o", out, "--parent", "flange", "--child",
                           "cam{index}_optical", "-q")
    assert code == 0, err
    robot = ET.fromstring(out.read_text())
    joints = {j.find("child").get("link"): j for j in robot.iter("joint")}
    assert set(joints) == {"cam0_optical", "cam1_optical", "board"}
    assert {link.get("name") for link in robot.iter("link")} == set(joints)
    for d, camera_T_hand in enumerate(doc["camera_T_hand"]):
        joint = joints[f"cam{d}_optical"]
        assert joint.get("type") == "fixed" and joint.find("parent").get("link") == "flange"
        origin = joint.find("origin")
        xyz = [float(v) for v in origin.get("xyz").split()]
        rpy = [float(v) for v in origin.get("rpy").split()]
        np.testing.assert_allclose(_pose(xyz, _rpy_matrix(*rpy)),
                                   _metres(invert(np.array(camera_T_hand))), atol=1e-9)


def test_easy_handeye_yaml(sample_result, eye_to_hand_result, tmp_path):
    path, _ = sample_result
    doc = json.loads(path.read_text())
    code, _, err = run_cli("export", path, "--format", "easy-handeye")
    error_line(code, err, "--camera")
    out = tmp_path / "calib.yaml"
    code, _, err = run_cli("export", path, "--format", "easy-handeye", "--camera", "camera1",
                           "-o", out, "-q")
    assert code == 0, err
    calib = yaml.safe_load(out.read_text())
    params = calib["parameters"]
    assert params["eye_on_hand"] is True
    assert params["robot_base_frame"] == "base_link"
    assert params["robot_effector_frame"] == "tool0"
    assert params["tracking_base_frame"] == "camera1_optical_frame"
    assert params["tracking_marker_frame"] == "board"
    t = calib["transformation"]
    assert set(t) == {"x", "y", "z", "qx", "qy", "qz", "qw"}
    effector_T_camera = _pose([t["x"], t["y"], t["z"]], quaternion_to_rotation(
        np.array([t["qw"], t["qx"], t["qy"], t["qz"]])))
    np.testing.assert_allclose(effector_T_camera,
                               _metres(invert(np.array(doc["camera_T_hand"][1]))), atol=1e-9)
    # Eye-on-base: base -> camera.
    path, _ = eye_to_hand_result
    doc = json.loads(path.read_text())
    code, out, err = run_cli("export", path, "--format", "easy-handeye")
    assert code == 0, err
    calib = yaml.safe_load(out)
    assert calib["parameters"]["eye_on_hand"] is False
    t = calib["transformation"]
    base_T_camera = _pose([t["x"], t["y"], t["z"]], quaternion_to_rotation(
        np.array([t["qw"], t["qx"], t["qy"], t["qz"]])))
    factor = {"mm": 1e-3, "m": 1.0}[doc["units"]]
    np.testing.assert_allclose(base_T_camera,
                               _metres(invert(np.array(doc["camera_T_base"][0])), factor),
                               atol=1e-9)


def test_json_and_yaml_hold_every_frame_with_sigmas(sample_result, tmp_path):
    path, result = sample_result
    code, _, err = run_cli("export", path, "-o", tmp_path / "frames.json", "-q")
    assert code == 0, err
    code, _, err = run_cli("export", path, "-o", tmp_path / "frames.yml", "-q")
    assert code == 0, err
    as_json = json.loads((tmp_path / "frames.json").read_text())
    as_yaml = yaml.safe_load((tmp_path / "frames.yml").read_text())
    assert as_json == as_yaml
    assert as_json["units"] == "m" and as_json["dataset_units"] == "mm"
    assert [(t["parent"], t["child"]) for t in as_json["transforms"]] == [
        ("tool0", "camera0_optical_frame"), ("tool0", "camera1_optical_frame"),
        ("base_link", "board")]
    assert set(as_json["intrinsics_px"]) == {"camera0", "camera1"}
    # hand_T_camera's rotation covariance is Z's turned by Z's rotation (Ad_Z): the same
    # total variance (the trace).
    z0 = result.covariance.blocks["Z0"]
    sigma = as_json["transforms"][0]["sigma"]
    assert np.isclose(np.sum(np.radians(sigma["rotation_deg"]) ** 2), np.trace(z0[:3, :3]))
    assert all(s > 0 for s in sigma["translation_m"])


def test_units_are_converted_to_metres(sample_result, tmp_path):
    path, _ = sample_result
    doc = json.loads(path.read_text())
    expected = _metres(invert(np.array(doc["camera_T_hand"][0])))
    for unit, per_mm in (("m", 1e3), ("cm", 10.0), ("in", 25.4)):
        changed = dict(doc, units=unit)
        # The same transform in another unit: translations divided by its size in mm.
        changed["camera_T_hand"] = [_metres(z, 1 / per_mm).tolist() for z in doc["camera_T_hand"]]
        other = tmp_path / f"{unit}.json"
        other.write_text(json_text(changed))
        _, out, err = run_cli("export", other, "--format", "ros2-static-tf")
        np.testing.assert_allclose(_static_tf_poses(out)[("tool0", "camera0_optical_frame")],
                                   expected, atol=1e-9, err_msg=err)
    other = tmp_path / "furlong.json"
    other.write_text(json_text(dict(doc, units="furlong")))
    error_line(*run_cli("export", other, "--format", "json")[::2], "furlong", "metres")


def test_unknown_suffix_and_missing_format_are_refused(sample_result, tmp_path):
    path, _ = sample_result
    code, _, err = run_cli("export", path, "-o", tmp_path / "calibration.xml")
    error_line(code, err, "'.xml'", "--format")
    assert not list(tmp_path.iterdir())
    error_line(*run_cli("export", path)[::2], "--format")
    # --format wins over the ending.
    code, _, err = run_cli("export", path, "--format", "json", "-o", tmp_path / "a.xml", "-q")
    assert code == 0 and json.loads((tmp_path / "a.xml").read_text())["units"] == "m"


def test_frame_names_are_checked(sample_result):
    path, _ = sample_result
    error_line(*run_cli("export", path, "--format", "json", "--child", "cam")[::2],
               "'cam'", "{camera}")
    error_line(*run_cli("export", path, "--format", "json", "--parent", "a",
                        "--hand-frame", "b")[::2], "--parent")
    error_line(*run_cli("export", path, "--format", "json", "--board-frame", "my board")[::2],
               "'my board'")
    error_line(*run_cli("export", path, "--format", "json", "--camera", "camera7")[::2],
               "camera7", "camera0")
    code, out, err = run_cli("export", path, "--format", "ros2-static-tf", "--camera",
                             "camera1", "--child", "eye", "--base-frame", "world")
    assert code == 0, err
    assert set(_static_tf_poses(out)) == {("tool0", "eye"), ("world", "board")}


def test_export_refuses_what_is_not_a_result(tmp_path):
    bad = tmp_path / "dataset.json"
    bad.write_text(json.dumps({"stops": []}))
    error_line(*run_cli("export", bad, "--format", "json")[::2], "not a result.json")
    error_line(*run_cli("export", tmp_path / "missing.json", "--format", "json")[::2],
               "no such file")


def test_quaternions_round_trip():
    from rwhe_graph.export import StaticTransform

    rng = np.random.default_rng(5)
    rotations = [random_rotation(rng) for _ in range(200)]
    rotations += [np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]), np.eye(3)]
    for R in rotations:
        t = StaticTransform("a", "b", _pose(rng.normal(size=3), R), "board", None, "test")
        q = t.quaternion_xyzw
        assert abs(np.linalg.norm(q) - 1) < 1e-15 and q[3] >= 0
        np.testing.assert_allclose(quaternion_to_rotation(np.r_[q[3], q[:3]]), R, atol=1e-12)
        np.testing.assert_allclose(_rpy_matrix(*t.rpy), R, atol=1e-12)


def test_cli_lists_the_library_formats():
    from rwhe_graph.app.cli import export as command
    from rwhe_graph.export import FORMATS

    assert command.FORMATS == tuple(FORMATS)

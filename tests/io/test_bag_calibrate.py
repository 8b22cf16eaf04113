"""A ROS 2 bag end to end (issue 21): ``rwhe calibrate BAG`` with the bag flags and
``--board``, rwhe.json inside or beside the bag, CameraInfo read as the intrinsics, and
the summary saying which topics and frames it used."""

import json
import shutil

import numpy as np
import pytest
from conftest import error_line, run_cli
from fuzzing import write_bag

from rwhe_graph.io.readers import camera_info, load_dataset

pytest.importorskip("rosbags")

BOARD = {"type": "chessboard", "rows": 6, "cols": 8, "square": 25.0}
FLAGS = ["--base-frame", "base", "--hand-frame", "tool0", "--image-topic", "/cam/image"]


def _with_camera_info(K, dist, model="plumb_bob", topic="/cam/camera_info", size=(480, 360)):
    def edit(types, messages):
        header = types["std_msgs/msg/Header"](
            stamp=types["builtin_interfaces/msg/Time"](sec=0, nanosec=600_000_000),
            frame_id="cam")
        info = types["sensor_msgs/msg/CameraInfo"](
            header=header, height=size[1], width=size[0], distortion_model=model,
            d=np.asarray(dist, float), k=np.asarray(K, float).ravel(),
            r=np.eye(3).ravel(), p=np.zeros(12), binning_x=0, binning_y=0,
            roi=types["sensor_msgs/msg/RegionOfInterest"](
                x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))
        return messages + [(topic, "sensor_msgs/msg/CameraInfo", 600_000_000, info)]
    return edit


@pytest.fixture(scope="module")
def recording(rendered_small, tmp_path_factory):
    """(the folder holding a ROS 2 bag of the rendered set with CameraInfo, the truth)."""
    truth = json.loads((rendered_small / "ground_truth.json").read_text())
    problem = load_dataset(rendered_small)
    K, dist = truth["intrinsics"][0]["K"], truth["intrinsics"][0]["dist"]
    folder = tmp_path_factory.mktemp("recording")
    write_bag(folder / "calib", problem, ros1=False, edit=_with_camera_info(K, dist))
    return folder, truth


def test_calibrate_a_bag_with_its_flags_and_camera_info(recording, tmp_path):
    """Was: calibrate said to pass --base-frame --hand-frame --image-topic, then refused
    them ("unrecognized arguments"), and CameraInfo was not read."""
    folder, truth = recording
    out = tmp_path / "r.json"
    code, stdout, err = run_cli("calibrate", folder / "calib", *FLAGS, "--board",
                                json.dumps(BOARD), "--method", "rp1", "-o", out)
    assert code == 0, err
    doc = json.loads(out.read_text())
    np.testing.assert_allclose(doc["intrinsics"][0]["K"], truth["intrinsics"][0]["K"])
    X, X_true = np.array(doc["world_T_base"]), np.array(truth["world_T_base"])
    assert np.linalg.norm(X[:3, 3] - X_true[:3, 3]) < 5.0
    assert "read: tf base -> tool0, images /cam/image (intrinsics from /cam/camera_info)" \
        in stdout
    assert "12 stops" in doc["reading"]


@pytest.mark.parametrize("where", ["inside", "beside"])
def test_rwhe_json_inside_or_beside_the_bag(recording, tmp_path, where):
    folder, _ = recording
    bag = tmp_path / "calib"
    shutil.copytree(folder / "calib", bag)
    settings = {"board": BOARD, "base_frame": "base", "hand_frame": "tool0",
                "image_topic": "/cam/image"}
    (bag if where == "inside" else tmp_path).joinpath("rwhe.json").write_text(
        json.dumps(settings))
    for given in (bag, tmp_path):  # the bag's folder, or the folder that holds it
        problem = load_dataset(given)
        assert len(problem.stops) == 12 and problem.cameras[0].K is not None
        assert problem.cameras[0].image_size == (480, 360)


def test_camera_info_off_or_of_a_model_rwhe_does_not_have(rendered_small, tmp_path):
    problem = load_dataset(rendered_small)
    K = json.loads((rendered_small / "ground_truth.json").read_text())["intrinsics"][0]["K"]
    write_bag(tmp_path / "fish", problem, ros1=False,
              edit=_with_camera_info(K, [0.1, 0.0, 0.0, 0.0], model="equidistant"))
    code, _, err = run_cli("calibrate", tmp_path / "fish", *FLAGS, "--board",
                           json.dumps(BOARD))
    error_line(code, err, "equidistant", "camera_info")
    off = load_dataset(tmp_path / "fish", board=BOARD, base_frame="base", hand_frame="tool0",
                       image_topic=["/cam/image"], camera_info=False)
    assert off.cameras[0].K is None
    named = {"base_frame": "base", "hand_frame": "tool0", "image_topic": ["/cam/image"],
             "board": BOARD, "camera_info_topic": ["/other/camera_info"]}
    with pytest.raises(Exception, match="/other/camera_info"):
        load_dataset(tmp_path / "fish", **named)


def test_camera_info_topic_beside_the_image_topic():
    assert camera_info.topic_for("/cam/image_raw") == "/cam/camera_info"
    assert camera_info.topic_for("/cam/image_raw/compressed") == "/cam/camera_info"
    assert camera_info.topic_for("/image") == "/camera_info"


def _with_joint_states(problem, names, frames_per_stop):
    """JointState beside every image, the stop's readings under ``names``."""
    def edit(types, messages):
        images = sorted(m[2] for m in messages if m[0] == "/cam/image")
        out = list(messages)
        for k, stamp in enumerate(images):
            q = problem.stops[k // frames_per_stop].joints
            header = types["std_msgs/msg/Header"](
                stamp=types["builtin_interfaces/msg/Time"](sec=stamp // 10**9,
                                                           nanosec=stamp % 10**9),
                frame_id="")
            out.append(("/joint_states", "sensor_msgs/msg/JointState", stamp + 2_000_000,
                        types["sensor_msgs/msg/JointState"](
                            header=header, name=list(names), position=np.asarray(q, float),
                            velocity=np.zeros(0), effort=np.zeros(0))))
        return out
    return edit


@pytest.fixture(scope="module")
def arm_set(tmp_path_factory):
    from rwhe_graph.sim.arm import ArmConfig
    from rwhe_graph.sim.simulate import RenderConfig, write_rendered

    folder = tmp_path_factory.mktemp("arm")
    write_rendered(RenderConfig(n_stops=10, image_size=(480, 360), arm=ArmConfig(), seed=5),
                   folder)
    return load_dataset(folder), json.loads((folder / "dataset.json").read_text())["robot"]


def test_joint_states_give_each_stop_its_readings(arm_set, tmp_path):
    """Issue 22: joints from bags (sensor_msgs/JointState), by name in the model's order or
    by joint_names; the tf poses checked against the model's kinematics."""
    problem, robot = arm_set
    controller = [f"ur_{n}" for n in problem.robot.joint_names]
    write_bag(tmp_path / "b", problem, ros1=False, frames_per_stop=4,
              edit=_with_joint_states(problem, controller, 4))
    settings = {"board": BOARD, "base_frame": "base", "hand_frame": "tool0",
                "image_topic": "/cam/image", "robot": robot}
    with pytest.raises(Exception, match="joint_names"):  # the controller's names differ
        load_dataset(tmp_path / "b", **settings)
    read = load_dataset(tmp_path / "b", **settings, joint_names=controller)
    assert read.has_joints and len(read.stops) == len(problem.stops)
    for mine, theirs in zip(read.stops, problem.stops):
        np.testing.assert_allclose(mine.joints, theirs.joints)
    assert "joints from /joint_states" in read.reading
    # readings that do not move the hand where tf says are refused
    shuffled = _with_joint_states(problem, controller[1:] + controller[:1], 4)
    write_bag(tmp_path / "c", problem, ros1=False, frames_per_stop=4, edit=shuffled)
    with pytest.raises(Exception, match="disagree"):
        load_dataset(tmp_path / "c", **settings, joint_names=controller)

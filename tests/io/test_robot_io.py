"""A dataset's robot model and joint readings: dataset.json and poses.csv read and write
them, compute the poses the stops leave out, and refuse joints that do not fit."""

import json
import math
import os

import numpy as np
import pytest

from rwhe_graph.errors import CalibrationError
from rwhe_graph.io.readers import csv_poses, input_paths, load_dataset, native
from rwhe_graph.io.readers import robot as robot_io
from rwhe_graph.io.readers.common import settings
from rwhe_graph.model.geometry import invert
from rwhe_graph.model.kinematics import DHModel, URDFModel
from rwhe_graph.sim.arm import UR5E_LINKS, ArmConfig
from rwhe_graph.sim.simulate import RenderConfig, corner_problem, write_rendered


def ur5e_urdf() -> str:
    """The UR5e's standard-DH table as a URDF: joint i's origin is link i-1's Tz(d) Tx(a)
    Rx(alpha), in metres; a fixed joint to the flange."""
    parts = ['<?xml version="1.0"?>', '<robot name="ur5e">', '<link name="base"/>']
    parent, origin = "base", (0.0, 0.0, 0.0)
    for i, (d, a, alpha, _) in enumerate(UR5E_LINKS):
        parts += [f'<link name="link{i + 1}"/>',
                  f'<joint name="j{i + 1}" type="revolute"><parent link="{parent}"/>'
                  f'<child link="link{i + 1}"/><origin xyz="{origin[0] / 1000} 0'
                  f' {origin[1] / 1000}" rpy="{origin[2]} 0 0"/><axis xyz="0 0 1"/>'
                  '<limit lower="-6.3" upper="6.3" effort="1" velocity="1"/></joint>']
        parent, origin = f"link{i + 1}", (a, d, alpha)
    parts += ['<link name="flange"/>', f'<joint name="flange_joint" type="fixed"><parent'
              f' link="{parent}"/><child link="flange"/><origin xyz="{origin[0] / 1000} 0'
              f' {origin[1] / 1000}" rpy="{origin[2]} 0 0"/></joint>', '</robot>']
    return "\n".join(parts)


URDF_ENTRY = {"model": "urdf", "file": "robot.urdf", "base": "base", "hand": "flange"}


@pytest.fixture(scope="module")
def arm_problem():
    return corner_problem(seed=1, n_stops=6, arm=ArmConfig(), detected=False)


@pytest.fixture
def arm_folder(arm_problem, tmp_path):
    folder = tmp_path / "arm"
    native.write(arm_problem, folder)
    return folder


def _edit(folder, change):
    path = folder / native.FILE
    doc = json.loads(path.read_text())
    change(doc)
    path.write_text(json.dumps(doc))


def _refused(folder, *parts):
    with pytest.raises(CalibrationError) as info:
        load_dataset(folder)
    for part in parts:
        assert part in str(info.value), str(info.value)
    return str(info.value)


# -- dataset.json --------------------------------------------------------------------

def test_a_simulated_arm_dataset_round_trips(arm_problem, arm_folder):
    again = load_dataset(arm_folder)
    assert isinstance(again.robot, DHModel) and again.has_joints
    assert again.robot.to_dict() == arm_problem.robot.to_dict()
    for a, b in zip(arm_problem.stops, again.stops):
        assert np.array_equal(a.joints, b.joints)
        assert np.abs(a.hand_T_base - b.hand_T_base).max() < 1e-12
        assert np.array_equal(a.observations["camera0"].corners,
                              b.observations["camera0"].corners)
    gt = again.ground_truth
    assert gt["robot_delta"] == arm_problem.ground_truth["robot_delta"]
    assert gt["robot"] == arm_problem.ground_truth["robot"]
    # Written again, the robot and the joints are the same.
    native.write(again, arm_folder.parent / "again")
    first, second = (json.loads((folder / native.FILE).read_text())
                     for folder in (arm_folder, arm_folder.parent / "again"))
    assert first["robot"] == second["robot"] == arm_problem.robot.to_dict()
    assert [s["joints"] for s in first["stops"]] == [s["joints"] for s in second["stops"]]


@pytest.mark.parametrize("keep", [None, "base_T_hand"])
def test_a_stop_with_joints_alone_takes_the_nominal_kinematics(arm_problem, arm_folder, keep):
    def change(doc):
        for stop in doc["stops"]:
            hand_T_base = stop.pop("hand_T_base")
            if keep:
                stop[keep] = invert(np.array(hand_T_base)).tolist()

    _edit(arm_folder, change)
    again = load_dataset(arm_folder)
    Q = np.array([s.joints for s in arm_problem.stops])
    expected = arm_problem.robot.hand_T_bases(Q)
    assert np.abs(np.array([s.hand_T_base for s in again.stops]) - expected).max() < 1e-9


def test_poses_that_disagree_with_the_joints_are_refused(arm_folder):
    def swap(doc):  # two joints in the wrong order at stop 2
        q = doc["stops"][2]["joints"]
        q[1], q[2] = q[2], q[1]

    _edit(arm_folder, swap)
    message = _refused(arm_folder, "stops[2]: the pose and the robot model's kinematics at its"
                       " joints disagree", "joint order")
    assert "other stops" not in message


def test_joints_in_degrees_are_refused(arm_folder):
    def degrees(doc):
        for stop in doc["stops"]:
            stop["joints"] = np.degrees(stop["joints"]).tolist()

    _edit(arm_folder, degrees)
    _refused(arm_folder, "stops[0]:", "disagree", "(and 5 other stops)", "in rad")
    # With nothing to check them against, readings past 2 pi cannot be radians.
    _edit(arm_folder, lambda doc: [s.pop("hand_T_base") for s in doc["stops"]])
    _refused(arm_folder, "dataset.json: stops[", ": joint joint", "more than 2 pi", "radians")


def test_a_wrong_joint_count_is_refused(arm_folder):
    _edit(arm_folder, lambda doc: doc["stops"][1]["joints"].pop())
    _refused(arm_folder, "stops[1].joints: 5 joint readings but the robot model has 6 joints",
             "joint1, joint2")


@pytest.mark.parametrize("change, parts", [
    (lambda doc: doc.pop("robot"), ("stops[0].joints", "no robot model", '"robot"')),
    (lambda doc: doc["stops"][3]["joints"].__setitem__(0, "x"),
     ("stops[3].joints[0]", "a joint reading (rad)")),
    (lambda doc: doc["stops"][3].update(joints=5), ("stops[3].joints",)),
    (lambda doc: doc["robot"].update(model="screw"), ("robot.model", "dh", "urdf")),
    (lambda doc: doc.update(units="px"), ("dataset.json: units", "unknown length unit")),
    (lambda doc: [s.pop("hand_T_base") for s in doc["stops"][:2]] and
     doc["stops"][0].pop("joints"), ("stops[0]", "neither hand_T_base nor base_T_hand",
                                     "its joints")),
])
def test_bad_robot_entries_are_refused(arm_folder, change, parts):
    _edit(arm_folder, change)
    _refused(arm_folder, "dataset.json", *parts)


def test_a_dataset_without_a_robot_reads_as_before(tmp_path):
    problem = corner_problem(seed=0, n_stops=4, detected=False)
    native.write(problem, tmp_path)
    doc = json.loads((tmp_path / native.FILE).read_text())
    assert "robot" not in doc and all("joints" not in s for s in doc["stops"])
    again = load_dataset(tmp_path)
    assert again.robot is None and not again.has_joints


# -- URDF ------------------------------------------------------------------------------

def _with_urdf(folder, file="robot.urdf", text=None):
    (folder / "robot.urdf").write_text(text or ur5e_urdf())
    _edit(folder, lambda doc: doc.update(robot={**URDF_ENTRY, "file": file}))


def test_a_urdf_robot_inside_the_folder(arm_problem, arm_folder, tmp_path):
    pytest.importorskip("yourdfpy")
    _with_urdf(arm_folder)
    again = load_dataset(arm_folder)
    assert isinstance(again.robot, URDFModel) and again.robot.joint_names[0] == "j1"
    Q = np.array([s.joints for s in again.stops])
    assert np.abs(again.robot.base_T_hands(Q) - arm_problem.robot.base_T_hands(Q)).max() < 1e-9
    files, _ = input_paths(arm_folder, again)
    assert arm_folder / "robot.urdf" in files                # no output may overwrite it
    # Written back, the entry names the same file; copied, the file comes along.
    native.write(again, arm_folder)
    assert json.loads((arm_folder / native.FILE).read_text())["robot"] == URDF_ENTRY
    copied = native.copy_images(again, tmp_path / "copy")
    native.write(copied, tmp_path / "copy")
    moved = load_dataset(tmp_path / "copy")
    assert moved.robot.file == str(tmp_path / "copy" / robot_io.URDF_COPY)
    assert np.abs(moved.robot.base_T_hands(Q) - again.robot.base_T_hands(Q)).max() == 0


def test_a_urdf_file_outside_the_folder_is_refused(arm_folder):
    pytest.importorskip("yourdfpy")
    (arm_folder.parent / "outside.urdf").write_text(ur5e_urdf())
    _edit(arm_folder, lambda doc: doc.update(robot={**URDF_ENTRY, "file": "../outside.urdf"}))
    _refused(arm_folder, "robot.file", "outside the dataset folder", "--allow-outside")
    assert isinstance(load_dataset(arm_folder, allow_outside=True).robot, URDFModel)
    os.symlink(arm_folder.parent / "outside.urdf", arm_folder / "link.urdf")
    _edit(arm_folder, lambda doc: doc.update(robot={**URDF_ENTRY, "file": "link.urdf"}))
    _refused(arm_folder, "robot.file", "outside the dataset folder")


@pytest.mark.parametrize("file, text, parts", [
    ("missing.urdf", None, ("missing.urdf", "no such file")),
    ("robot.urdf", '<!DOCTYPE r [<!ENTITY a "b">]>' + ur5e_urdf().split("?>", 1)[1],
     ("robot.file", "DTD or an entity")),
    ("robot.urdf", "<robot", ("not a readable URDF file",)),
])
def test_bad_urdf_files_are_refused(arm_folder, file, text, parts):
    pytest.importorskip("yourdfpy")
    _with_urdf(arm_folder, file, text)
    _refused(arm_folder, *parts)


def test_a_urdf_entry_takes_only_its_keys(arm_folder):
    _with_urdf(arm_folder)
    _edit(arm_folder, lambda doc: doc["robot"].update(joint_origins={}))
    _refused(arm_folder, "robot.joint_origins", "unknown key", "URDF file itself")


# -- poses.csv -----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def rendered_arm(tmp_path_factory):
    folder = tmp_path_factory.mktemp("rendered_arm")
    cfg = RenderConfig(n_stops=4, image_size=(320, 240), seed=2, arm=ArmConfig())
    return write_rendered(cfg, folder)


def test_write_rendered_keeps_the_arm(rendered_arm):
    assert rendered_arm.has_joints and isinstance(rendered_arm.robot, DHModel)
    assert "dataset.json" in str(rendered_arm.source)


def test_csv_round_trips_joints_and_the_robot(rendered_arm, tmp_path):
    csv_poses.write(rendered_arm, tmp_path)
    lines = (tmp_path / csv_poses.FILE).read_text().splitlines()
    assert lines[1] == "x,y,z,qx,qy,qz,qw,q1,q2,q3,q4,q5,q6"
    again = load_dataset(tmp_path)
    assert again.robot.to_dict() == rendered_arm.robot.to_dict()
    for a, b in zip(rendered_arm.stops, again.stops):
        assert np.array_equal(a.joints, b.joints)
        assert np.abs(a.hand_T_base - b.hand_T_base).max() < 1e-6


def test_csv_lines_of_joints_alone_and_their_checks(rendered_arm, tmp_path):
    csv_poses.write(rendered_arm, tmp_path)
    path = tmp_path / csv_poses.FILE
    lines = path.read_text().splitlines()
    rows = [line.split(",")[7:] for line in lines[2:]]
    path.write_text("\n".join([lines[0], "q1,q2,q3,q4,q5,q6"] + [",".join(r) for r in rows])
                    + "\n")
    again = load_dataset(tmp_path)
    Q = np.array([s.joints for s in rendered_arm.stops])
    assert np.abs(np.array([s.hand_T_base for s in again.stops])
                  - rendered_arm.robot.hand_T_bases(Q)).max() < 1e-9
    swapped = [r[1:2] + r[:1] + r[2:] for r in rows]
    path.write_text("\n".join([lines[0], "x,y,z,qx,qy,qz,qw,q1,q2,q3,q4,q5,q6"]
                              + [lines[2 + k].rsplit(",", 6)[0] + "," + ",".join(r)
                                 for k, r in enumerate(swapped)]) + "\n")
    _refused(tmp_path, "poses.csv: line 3: the pose (base_T_hand) and the robot model's"
             " kinematics", "joint order")
    path.write_text("\n".join([lines[0], "x,y,z,qx,qy,qz,qw,q1,q2,q4,q5,q6"] + lines[2:])
                    + "\n")
    _refused(tmp_path, "poses.csv: line 2", "q1..q6", "missing: q3")
    settings_doc = json.loads((tmp_path / "rwhe.json").read_text())
    settings_doc.pop("robot")
    (tmp_path / "rwhe.json").write_text(json.dumps(settings_doc))
    path.write_text("\n".join(lines) + "\n")
    _refused(tmp_path, "poses.csv", "joint columns q1..qN but no robot model", "rwhe.json")


def test_layouts_without_joints_take_no_robot(tmp_path):
    (tmp_path / "rwhe.json").write_text(json.dumps({"robot": ArmConfig().robot_document()}))
    with pytest.raises(CalibrationError, match=r"rwhe\.json: robot: this layout has no joint"):
        settings(tmp_path)
    assert settings(tmp_path, robot=True)["robot"]["model"] == "dh"


def test_agreement_tolerance_is_a_degree_and_a_percent_of_the_reach(arm_problem):
    robot = arm_problem.robot
    assert robot_io.reach(robot) == pytest.approx(sum(abs(v) for link in UR5E_LINKS
                                                      for v in link[:2]))
    q = arm_problem.stops[0].joints
    hand_T_base = robot.hand_T_base(q)
    shifted = hand_T_base.copy()
    shifted[0, 3] += 0.9 * robot_io.AGREE_REACH * robot_io.reach(robot)
    assert robot_io.stop_poses([shifted], [q], robot, str)[0] is shifted
    turned = robot.hand_T_base(q + np.r_[0, 0, 0, 0, 0, math.radians(1.2)])
    with pytest.raises(CalibrationError, match=r"disagree by 1\.2 deg"):
        robot_io.stop_poses([turned], [q], robot, str)

"""Other tools' layouts: each reader converts its convention once (round trips where it has
a writer) and reads a sample made here in the tool's own format."""

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest
from conftest import ROOT
from fuzzing import write_bag

from rwhe_graph.errors import CalibrationError
from rwhe_graph.io.readers import (
    READERS,
    csv_poses,
    easy_handeye,
    load_dataset,
    native,
    rosbag,
    rwhe_calib,
    visp,
)
from rwhe_graph.model.geometry import invert, make_pose
from rwhe_graph.sim.simulate import shah_protocol

BOARD = {"type": "chessboard", "rows": 6, "cols": 8, "square": 25.0}


@pytest.fixture(scope="module")
def problem(rendered_small):
    return load_dataset(rendered_small)


def _same_poses(a, b, tol=1e-9):
    assert len(a.stops) == len(b.stops)
    for s, t in zip(a.stops, b.stops):
        assert np.allclose(s.hand_T_base, t.hand_T_base, atol=tol), (s.hand_T_base,
                                                                     t.hand_T_base)


def _same_images(a, b):
    for s, t in zip(a.stops, b.stops):
        for cam, obs in s.observations.items():
            other = t.observations[cam if cam in t.observations else "camera0"]
            assert np.array_equal(cv2.imread(str(obs.image)), cv2.imread(str(other.image)))


@pytest.mark.parametrize("reader", [visp, rwhe_calib, csv_poses])
def test_round_trip(problem, tmp_path, reader):
    reader.write(problem, tmp_path)
    assert reader.recognises(tmp_path)
    again = load_dataset(tmp_path)
    _same_poses(problem, again, 1e-6)  # metres in text: 1e-6 mm is the 17th digit
    _same_images(problem, again)
    assert again.board == problem.board and again.mount == problem.mount


def test_easy_handeye_round_trip_both_mounts(tmp_path):
    for k, mount in enumerate(("eye-in-hand", "eye-to-hand")):
        original = shah_protocol(n_stops=6, translation_scale=500.0, seed=k).replace(mount=mount)
        easy_handeye.write(original, tmp_path / mount)
        again = load_dataset(tmp_path / mount)
        _same_poses(original, again, 1e-6)
        assert again.mount == original.mount
        for s, t in zip(original.stops, again.stops):
            assert np.allclose(s.observations["camera0"].camera_T_world,
                               t.observations["camera0"].camera_T_world, atol=1e-6)


def test_visp_sample_in_its_own_format(tmp_path):
    """vpPoseVector files (m, theta-u) are base_T_hand; the camera XML's kud is k1."""
    rvec = np.array([-2.98899, 0.0539466, 0.807445])
    (tmp_path / "franka_pose_rPe_1.yaml").write_text(
        "rows: 6\ncols: 1\ndata: \n  - [0.619641]\n  - [0.00368001]\n  - [0.396531]\n"
        f"  - [{rvec[0]}]\n  - [{rvec[1]}]\n  - [{rvec[2]}]\n")
    for n in (2, 3):
        (tmp_path / f"franka_pose_rPe_{n}.yaml").write_text(
            f"rows: 6\ncols: 1\ndata:\n  - [0.{n}]\n  - [0.1]\n  - [0.4]\n  - [3.0]\n"
            f"  - [0.{n}]\n  - [0.1]\n")
        (tmp_path / f"franka_pose_cPo_{n}.yaml").write_text(
            "rows: 6\ncols: 1\ndata:\n  - [0.01]\n  - [0.02]\n  - [0.5]\n  - [0.1]\n"
            "  - [0.2]\n  - [0.0]\n")
    (tmp_path / "franka_pose_cPo_1.yaml").write_text((tmp_path / "franka_pose_cPo_2.yaml")
                                                     .read_text())
    (tmp_path / "franka_camera.xml").write_text(
        '<?xml version="1.0"?>\n<root><camera><name>Camera</name><image_width>640'
        "</image_width><image_height>480</image_height><model><type>"
        "perspectiveProjWithDistortion</type><px>607.59</px><py>607.57</py><u0>323.46</u0>"
        "<v0>243.25</v0><kud>-0.05</kud><kdu>0.05</kdu></model></camera></root>\n")
    with pytest.raises(CalibrationError, match="does not say which board"):
        load_dataset(tmp_path)
    problem = load_dataset(tmp_path, board=BOARD, mount="eye-to-hand")
    base_T_hand = make_pose(cv2.Rodrigues(rvec)[0], [619.641, 3.68001, 396.531])
    assert np.allclose(problem.stops[0].hand_T_base, invert(base_T_hand), atol=1e-9)
    cam = problem.cameras[0]
    assert cam.image_size == (640, 480) and cam.K[0, 0] == 607.59 and cam.dist[0] == -0.05
    A = problem.stops[1].observations["camera0"].camera_T_world
    assert np.allclose(A[:3, 3], [10, 20, 500]) and problem.mount.name == "eye-to-hand"


def test_csv_in_both_forms_and_its_direction_header(problem, tmp_path):
    folder = tmp_path / "csv16"
    csv_poses.write(problem, folder)  # for the images and rwhe.json
    rows = ["# hand_T_base mm"] + [" ".join(map(repr, s.hand_T_base.ravel().tolist()))
                                   for s in problem.stops]
    (folder / csv_poses.FILE).write_text("\n".join(rows) + "\n")
    _same_poses(problem, load_dataset(folder))
    (folder / csv_poses.FILE).write_text("\n".join(rows[1:]) + "\n")
    with pytest.raises(CalibrationError, match="first line must say the poses' direction"):
        load_dataset(folder)
    (folder / csv_poses.FILE).write_text("# base_T_hand m\n1 2 3 0 0 0 2\n")
    with pytest.raises(CalibrationError, match="quaternion norm"):
        load_dataset(folder)


def test_rwhe_calib_sample_is_base_T_hand_in_metres(tmp_path):
    base_T_hand = make_pose(cv2.Rodrigues(np.array([0.1, -0.2, 0.3]))[0], [0.5, -0.25, 0.75])
    (tmp_path / rwhe_calib.FILE).write_text("\n".join(
        " ".join(map(repr, base_T_hand.ravel().tolist())) for _ in range(3)) + "\n")
    (tmp_path / "rwhe.json").write_text(json.dumps({"board": BOARD}))
    problem = load_dataset(tmp_path)
    assert np.allclose(invert(problem.stops[0].hand_T_base)[:3, 3], [500, -250, 750])


def test_readers_recognise_only_their_own_layout(problem, tmp_path):
    """Each written layout is recognised by its own reader before any later one."""
    for reader in (visp, rwhe_calib, csv_poses, native):
        folder = tmp_path / reader.NAME
        reader.write(problem, folder)
        first = next(r for r in READERS if r.recognises(folder))
        assert first is reader, (reader.NAME, first.NAME)


# -- ROS bags ------------------------------------------------------------------------

@pytest.mark.parametrize("ros1", [False, True], ids=["ros2", "ros1"])
def test_rosbag_stops_from_tf_and_images(problem, tmp_path, ros1):
    """A recording that stands still 4 frames at each stop and moves 2 frames between
    them: the still stretches are the stops, the hand pose comes through a static and a
    moving tf link, images match by time."""
    pytest.importorskip("rosbags")
    folder = tmp_path / "recording"
    folder.mkdir()
    bag = folder / "calib.bag" if ros1 else folder / "bag2"
    write_bag(bag, problem, ros1, frames_per_stop=4, moving=2)
    (folder / "rwhe.json").write_text(json.dumps(
        {"board": BOARD, "base_frame": "base", "hand_frame": "tool0",
         "image_topic": "/cam/image", "tolerance": 0.01}))
    assert rosbag.recognises(folder if ros1 else bag)
    read = load_dataset(folder) if ros1 else load_dataset(bag, **json.loads(
        (folder / "rwhe.json").read_text()))
    _same_poses(problem, read, 1e-6)
    _same_images(problem, read)
    with pytest.raises(CalibrationError, match="no chain from 'base' to 'tool9'"):
        load_dataset(folder if ros1 else bag, board=BOARD, base_frame="base",
                     hand_frame="tool9", image_topic="/cam/image")


def test_convert_writes_the_native_layout(problem, tmp_path):
    """rwhe convert IN OUT: any layout in, dataset.json with copied images out."""
    source = tmp_path / "visp"
    visp.write(problem, source)
    out = tmp_path / "native"
    proc = subprocess.run([sys.executable, "-m", "rwhe_graph.app.cli", "convert", str(source),
                           str(out)], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert "12 stops" in proc.stdout
    again = load_dataset(out)
    assert (out / native.FILE).exists() and (out / "images" / "camera0" / "000.png").exists()
    _same_poses(problem, again, 1e-6)
    _same_images(problem, again)


def test_easy_handeye_sample_in_its_own_shapes(tmp_path):
    """Flat x y z qx qy qz qw transforms, 'tracking' for 'optical', eye-on-base: the robot
    transform is tf's base in the effector (hand_T_base), kept; metres become mm."""
    sample = {"robot": {"x": 0.1, "y": 0.2, "z": 0.3, "qx": 0.0, "qy": 0.0, "qz": 0.0,
                        "qw": 1.0},
              "tracking": {"transform": {"translation": {"x": 0.0, "y": 0.0, "z": 0.8},
                                         "rotation": {"x": 1.0, "y": 0.0, "z": 0.0,
                                                      "w": 0.0}}}}
    import yaml
    (tmp_path / "ur5_eye_on_base_samples.yaml").write_text(yaml.safe_dump(
        {"parameters": {"eye_on_hand": False, "robot_base_frame": "base_link"},
         "samples": [sample] * 3}))
    problem = load_dataset(tmp_path)
    assert problem.mount.name == "eye-to-hand"
    assert np.allclose(problem.stops[0].hand_T_base[:3, 3], [100, 200, 300])
    A = problem.stops[0].observations["camera0"].camera_T_world
    assert np.allclose(A[:3, 3], [0, 0, 800]) and np.allclose(np.diag(A[:3, :3]), [1, -1, -1])

"""Every bad input gives one clear line, exit status 2 and no result file."""

import json
import shutil
import subprocess
import sys

import cv2
import numpy as np
import pytest
from conftest import SAMPLE


def _subset(tmp_path, n_stops=5, cameras=("camera0",)):
    """A paper-layout copy of the sample with its first ``n_stops`` stops."""
    folder = tmp_path / "data"
    lines = (SAMPLE / "robot_cali.txt").read_text().split("\n")
    (folder / "images").mkdir(parents=True)
    for cam in cameras:
        (folder / "images" / cam).mkdir()
        for i in range(n_stops):
            shutil.copy(SAMPLE / "images" / cam / f"{i:03d}.png", folder / "images" / cam)
    (folder / "robot_cali.txt").write_text("\n".join([str(n_stops)] + lines[1:1 + 4 * n_stops]))
    shutil.copy(SAMPLE / "calibration_object.txt", folder)
    return folder


def _run(*args):
    return subprocess.run([sys.executable, "-m", "rwhe_graph.app.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=300)


def _assert_clean_failure(proc, output, needle):
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rwhe: error:"), proc.stderr
    assert "Traceback" not in proc.stderr
    assert needle in lines[0], lines[0]
    assert not output.exists()


def _edit_robot_pose(folder, stop, row, col, value):
    tokens = (folder / "robot_cali.txt").read_text().split()
    tokens[1 + 16 * stop + 4 * row + col] = value
    (folder / "robot_cali.txt").write_text(" ".join(tokens))


def test_missing_robot_cali(tmp_path):
    folder = _subset(tmp_path)
    (folder / "robot_cali.txt").unlink()
    out = tmp_path / "r.json"
    _assert_clean_failure(_run("calibrate", folder, "--output", out), out, "robot_cali.txt")


def test_stop_count_differs_from_image_count(tmp_path):
    folder = _subset(tmp_path)
    (folder / "images" / "camera0" / "004.png").unlink()
    out = tmp_path / "r.json"
    _assert_clean_failure(_run("calibrate", folder, "--output", out), out, "4 images but")


def test_non_orthonormal_rotation(tmp_path):
    folder = _subset(tmp_path)
    _edit_robot_pose(folder, 2, 0, 0, "1.3")
    out = tmp_path / "r.json"
    _assert_clean_failure(_run("calibrate", folder, "--output", out), out, "stop 2")


def test_nan_in_robot_pose(tmp_path):
    folder = _subset(tmp_path)
    _edit_robot_pose(folder, 1, 1, 3, "nan")
    out = tmp_path / "r.json"
    proc = _run("calibrate", folder, "--output", out)
    _assert_clean_failure(proc, out, "NaN")


def test_fewer_than_three_stops(tmp_path):
    folder = _subset(tmp_path, n_stops=2)
    out = tmp_path / "r.json"
    _assert_clean_failure(_run("calibrate", folder, "--output", out), out, "at least 3")


def test_fewer_than_three_usable_stops(tmp_path):
    """Four stops, two of whose images show no board: two usable stops remain."""
    folder = _subset(tmp_path, n_stops=4)
    gt = json.loads((SAMPLE / "ground_truth.json").read_text())
    doc = {"units": "mm", "board": {"type": "chessboard", "rows": 6, "cols": 8, "square": 25.0},
           "cameras": [{"name": "camera0", "image_size": [512, 384],
                        "K": gt["intrinsics"][0]["K"], "dist": gt["intrinsics"][0]["dist"]}],
           "stops": []}
    tokens = (folder / "robot_cali.txt").read_text().split()
    for i in range(4):
        image = folder / "images" / "camera0" / f"{i:03d}.png"
        if i >= 2:
            cv2.imwrite(str(image), np.full((384, 512), 128, np.uint8))
        doc["stops"].append({"hand_T_base": np.array(tokens[1 + 16 * i:17 + 16 * i], float)
                             .reshape(4, 4).tolist(), "images": {"camera0": str(
                                 image.relative_to(folder))}})
    (folder / "dataset.json").write_text(json.dumps(doc))
    out = tmp_path / "r.json"
    _assert_clean_failure(_run("calibrate", folder, "--output", out), out, "only 2 usable stops")


def test_board_found_in_no_image(tmp_path):
    folder = _subset(tmp_path, n_stops=3)
    (folder / "calibration_object.txt").write_text(
        "chess_mm_height 25\nchess_mm_width 25\nchess_height 5\nchess_width 11\n")
    out = tmp_path / "r.json"
    _assert_clean_failure(_run("calibrate", folder, "--output", out), out, "found in none")


def test_single_rotation_axis_is_degenerate(tmp_path):
    from rwhe_graph.io.readers.native import write as write_native
    from rwhe_graph.model.geometry import make_pose
    from rwhe_graph.model.problem import Camera, Chessboard, Observation, Problem, Stop

    stops = []
    for k in range(6):
        angle = 0.3 * k
        rz = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0],
                       [0, 0, 1]])
        stops.append(Stop(make_pose(rz, [k, 2 * k, 0]),
                          {"camera0": Observation(camera_T_world=make_pose(rz, [0, 0, 500]))}))
    write_native(Problem(Chessboard(6, 8, 25.0), [Camera("camera0")], stops), tmp_path / "d")
    out = tmp_path / "r.json"
    _assert_clean_failure(_run("calibrate", tmp_path / "d", "--output", out), out, "one axis")


def test_not_a_dataset(tmp_path):
    out = tmp_path / "r.json"
    _assert_clean_failure(_run("calibrate", tmp_path, "--output", out), out, "not a dataset")


@pytest.mark.parametrize("command", [[], ["calibrate"], ["simulate"]])
def test_help(command):
    proc = _run(*command, "--help")
    assert proc.returncode == 0 and "usage: rwhe" in proc.stdout

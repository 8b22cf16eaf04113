"""Convention mistakes: each is refused or warned, never a silent wrong answer.

Every case starts from the small rendered set (paper layout, 12 stops) and changes one
thing in its files, as a user's mistake would.
"""

import dataclasses
import shutil
import subprocess
import sys

import cv2
import numpy as np
import pytest
from conftest import ROOT

from rwhe_graph.diagnostics.conventions import PROBLEM, WARNING, check, preflight
from rwhe_graph.errors import CalibrationError
from rwhe_graph.io.readers import load_dataset, native
from rwhe_graph.model.geometry import invert
from rwhe_graph.model.problem import Stop
from rwhe_graph.pipeline import calibrate
from rwhe_graph.vision.detect import detect


@pytest.fixture
def copy(rendered_small, tmp_path):
    def make(name="set"):
        folder = tmp_path / name
        shutil.copytree(rendered_small, folder)
        return folder
    return make


def _robot(folder, change):
    tokens = (folder / "robot_cali.txt").read_text().split()
    n = int(tokens[0])
    poses = change(np.array(tokens[1:], float).reshape(n, 4, 4))
    rows = [" ".join(repr(float(v)) for v in row) for pose in poses for row in pose]
    (folder / "robot_cali.txt").write_text(f"{n}\n" + "\n".join(rows) + "\n")


def _board(folder, height, width, rows, cols):
    (folder / "calibration_object.txt").write_text(
        f"chess_mm_height {height}\nchess_mm_width {width}\nchess_height {rows}\n"
        f"chess_width {cols}\n")


def _levels(findings):
    return {f.check: f.level for f in findings}


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "rwhe_graph.app.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=300, cwd=ROOT)


def test_a_clean_set_has_no_findings(rendered_small):
    findings = check(load_dataset(rendered_small))
    assert all(f.level == "ok" for f in findings), [f.line() for f in findings]
    assert {"robot pose direction", "board units", "board layout", "stops"} <= \
        set(_levels(findings))


def test_inverted_robot_poses_are_refused(copy):
    """base_T_hand written where the layout wants hand_T_base: the loop fits ~100x better
    inverted.  rwhe check exits 1, calibrate refuses (exit 2) naming the fix."""
    folder = copy()
    _robot(folder, lambda poses: np.array([invert(p) for p in poses]))
    with pytest.raises(CalibrationError, match=r"robot pose direction.*invert every robot pose"):
        calibrate(folder, "c2")
    proc = _cli("check", folder)
    assert proc.returncode == 1 and "problem robot pose direction" in proc.stdout, proc.stdout
    proc = _cli("calibrate", folder, "--method", "c2")
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert "invert every robot pose" in proc.stderr


@pytest.mark.parametrize("height, width", [(-25, -25), (-25, 25), (25, -25)])
def test_negative_square_sizes_are_refused(copy, height, width):
    folder = copy()
    _board(folder, height, width, 6, 8)
    with pytest.raises(CalibrationError, match=r"positive.*mirrors the board"):
        load_dataset(folder)
    proc = _cli("check", folder)
    assert proc.returncode == 1 and "problem dataset" in proc.stdout


def test_board_in_metres_with_poses_in_mm_is_refused(copy):
    folder = copy()
    _board(folder, 0.025, 0.025, 6, 8)
    with pytest.raises(CalibrationError, match=r"board units: .*scale fit 1e\+03|board units:"
                                               r" .*scale fit 100\d"):
        calibrate(folder, "c2")
    finding = next(f for f in check(load_dataset(folder)) if f.check == "board units")
    assert finding.level == PROBLEM and "0.025 -> 25" in finding.fix


def test_swapped_rows_and_cols_are_warned(copy):
    """The same board described 8x6 for 6x8 is the same board in a frame turned by 90
    degrees: residuals stay small, X turns by 90 degrees.  Warned, with the evidence."""
    folder = copy()
    _board(folder, 25, 25, 8, 6)
    result = calibrate(folder, "c2")
    warning = [w for w in result.warnings if "rows and cols may be swapped" in w]
    assert warning and "12 of 12 views" in warning[0], result.warnings
    assert result.metrics.ground_truth.X.angle_deg > 80  # the wrong answer it warns about


def test_square_aspect_that_the_images_contradict_is_refused(copy):
    folder = copy()
    _board(folder, 50, 25, 6, 8)
    with pytest.raises(CalibrationError, match=r"square aspect.*drop square_height"):
        calibrate(folder, "c2")


def test_one_image_of_another_size_is_refused(copy):
    folder = copy()
    path = folder / "images" / "camera0" / "005.png"
    cv2.imwrite(str(path), cv2.resize(cv2.imread(str(path), cv2.IMREAD_GRAYSCALE), (640, 480)))
    with pytest.raises(CalibrationError, match=r"differ in size.*480x360 but 1 at 640x480"
                                               r" \(005.png\)"):
        calibrate(folder, "c2")
    findings = check(load_dataset(folder))
    assert findings[0].level == PROBLEM and "differ in size" in findings[0].evidence


def test_numbered_images_are_matched_in_number_order(copy, tmp_path):
    """1.png ... 12.png: the paper's layout pairs them with the stops by number (text
    order would give 1, 10, 11, 12, 2, ...); a native dataset that lists them in text
    order is refused with the order that fits."""
    folder = copy()
    for k, path in enumerate(sorted((folder / "images" / "camera0").iterdir())):
        path.rename(path.with_name(f"{k + 1}.png"))
    problem = load_dataset(folder)
    assert [s.observations["camera0"].image.name for s in problem.stops][8:11] == \
        ["9.png", "10.png", "11.png"]
    result = calibrate(problem, "c2")
    assert result.metrics.ground_truth.Z[0].angle_deg < 0.5
    assert not [w for w in result.warnings if w.startswith(("image order", "stops"))]
    by_text = sorted((s.observations["camera0"].image for s in problem.stops),
                     key=lambda p: p.name)
    stops = [Stop(s.hand_T_base, {"camera0": dataclasses.replace(s.observations["camera0"],
                                                                 image=image)})
             for s, image in zip(problem.stops, by_text)]
    # The native dataset beside the images (a dataset reads only files inside its folder).
    native.write(problem.replace(stops=stops), folder)
    with pytest.raises(CalibrationError, match=r"image order: .*text order \(1.png, 10.png,"
                                               r" 11.png.*fix: match the images to the stops"
                                               r" in number order"):
        calibrate(folder, "c2")


def test_two_swapped_stops_are_warned(copy):
    folder = copy()
    images = folder / "images" / "camera0"
    (images / "003.png").rename(images / "tmp.png")
    (images / "008.png").rename(images / "003.png")
    (images / "tmp.png").rename(images / "008.png")
    # (calibrate itself trips over this set in the rae triangulation, metrics.py: a
    # singular system from the two wrong views; issue 11 guards the numerics there.)
    problem = detect(load_dataset(folder))[0]
    warnings = preflight(problem)
    assert any("stops 3 and 8 (camera camera0)" in w and "swapped" in w
               for w in warnings), warnings
    assert _levels(check(problem))["stops"] == WARNING


def test_checks_can_be_skipped(copy):
    folder = copy()
    _robot(folder, lambda poses: np.array([invert(p) for p in poses]))
    result = calibrate(folder, "c2", checks=False)
    assert result.metrics.ground_truth.X.e_t > 100  # what the check would have prevented

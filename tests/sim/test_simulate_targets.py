"""The rendered simulator draws any target; ChArUco with partial views calibrates as well
as the chessboard does."""

import json
import subprocess
import sys

import pytest
from conftest import ROOT

from rwhe_graph.errors import CalibrationError
from rwhe_graph.io.readers import load_dataset
from rwhe_graph.model.targets import Charuco, Chessboard
from rwhe_graph.pipeline import calibrate
from rwhe_graph.sim.simulate import RenderConfig, rendered, write_rendered


def _ground_truth_errors(board, partial, folder):
    cfg = RenderConfig(n_stops=14, image_size=(480, 360), board=board, partial_views=partial,
                       robot_rotation_noise_deg=0.02, robot_translation_noise_mm=0.2, seed=2)
    result = calibrate(write_rendered(cfg, folder), "rp1")
    truth = result.metrics.ground_truth
    return result, [truth.X.angle_deg, truth.X.e_t, truth.Z[0].angle_deg, truth.Z[0].e_t]


def test_charuco_with_partial_views_is_as_accurate_as_the_chessboard(tmp_path):
    """Same lens, stops and noise; the chessboard (8x6 inner corners) is always whole, the
    ChArUco board (9x7 squares, the same 48 corners) is cut by the image edge at about
    half the stops.  Its ground-truth errors (X and Z, deg and mm) are within the
    chessboard's (measured: 0.02/0.5/0.05/0.05 against 0.10/0.9/0.13/0.6)."""
    _, chess = _ground_truth_errors(Chessboard(rows=6, cols=8, square=25.0), 0.0,
                                    tmp_path / "chess")
    result, charuco = _ground_truth_errors(Charuco(9, 7, 25.0, 18.0), 0.5, tmp_path / "charuco")
    partial = [i for i in result.problem.pose_stops("camera0")
               if len(result.problem.stops[i].observations["camera0"].point_ids) < 48]
    assert len(partial) >= 5
    assert all(c <= 1.2 * h for c, h in zip(charuco, chess)), (charuco, chess)


def test_partial_views_need_a_target_that_has_them():
    with pytest.raises(CalibrationError, match="partial views need"):
        rendered(RenderConfig(n_stops=3, render_images=False, partial_views=0.5))


def test_corner_level_partial_views_carry_point_ids():
    problem, _ = rendered(RenderConfig(n_stops=6, render_images=False, partial_views=1.0,
                                       board=Charuco(9, 7, 25.0, 18.0), seed=4))
    for stop in problem.stops:
        obs = stop.observations["camera0"]
        assert 12 <= len(obs.point_ids) < 48 and obs.corners.shape == (len(obs.point_ids), 2)


def test_simulate_cli_renders_any_board(tmp_path):
    board = {"type": "apriltag", "rows": 2, "cols": 2, "square": 40, "spacing": 10}
    out = tmp_path / "tags"
    proc = subprocess.run([sys.executable, "-m", "rwhe_graph.app.cli", "simulate", "rendered",
                           str(out), "--stops", "4", "--image-size", "320", "240",
                           "--board", json.dumps(board), "--partial-views", "0.5"],
                          capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    problem = load_dataset(out)  # native layout: the paper's holds chessboards only
    assert (out / "dataset.json").exists() and not (out / "robot_cali.txt").exists()
    assert problem.board.describe() == "2x2 grid of APRILTAG_36h11 tags"
    assert json.loads((out / "ground_truth.json").read_text())["render"]["board"]["type"] == \
        "apriltag"

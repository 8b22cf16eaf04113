"""A recording of the sample, read back with rerun's own CLI (no viewer, no network)."""

import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import SAMPLE

from rwhe_graph.io.readers import load_dataset
from rwhe_graph.model.geometry import invert
from rwhe_graph.pipeline import calibrate

RERUN = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))


def _print(path, verbosity="-v"):
    proc = subprocess.run([RERUN, "rrd", "print", verbosity, str(path)], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def _chunks(summary: str) -> dict:
    """entity path -> list of (rows, [columns]) from `rerun rrd print -v`."""
    out: dict = {}
    pattern = re.compile(r"with (\d+) rows .* - (/\S+) - data columns: \[(.*)\]")
    for line in summary.splitlines():
        m = pattern.search(line)
        if m:
            out.setdefault(m.group(2), []).append((int(m.group(1)), m.group(3).split()))
    return out


def _rows(chunks, path, column):
    return sum(n for n, cols in chunks.get(path, []) if any(c.endswith(column) for c in cols))


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    from rwhe_graph.app.viz import log_calibration

    result = calibrate(load_dataset(SAMPLE), "rp1", record_history=True)
    path = tmp_path_factory.mktemp("rrd") / "sample.rrd"
    log_calibration(result, path)
    return result, path


def test_recording_verifies(recording):
    _, path = recording
    proc = subprocess.run([RERUN, "rrd", "verify", str(path)], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr


def test_entities_archetypes_and_stop_counts(recording):
    result, path = recording
    chunks = _chunks(_print(path))
    n_stops = len(result.problem.stops)
    assert _rows(chunks, "/world/board", "Points3D:positions") == 1
    assert _rows(chunks, "/world/board", "LineStrips3D:strips") == 1
    assert _rows(chunks, "/world", "ViewCoordinates:xyz") == 1
    assert _rows(chunks, "/world/base", "Transform3D:translation") == 1
    assert _rows(chunks, "/world/base/hand", "Transform3D:translation") == n_stops
    assert _rows(chunks, "/world/truth/base", "Transform3D:translation") == 1
    assert _rows(chunks, "/world/rae/triangulated", "Points3D:positions") == 1
    assert _rows(chunks, "/plots/optimizer/rp1/error", "Scalars:scalars") == len(
        result.optimizer.history)
    for cam in result.problem.camera_names:
        image = f"/world/base/hand/{cam}/image"
        seen = len(result.problem.corner_stops(cam))
        assert _rows(chunks, image, "Pinhole:image_from_camera") == 1
        assert _rows(chunks, image, "EncodedImage:blob") == n_stops
        assert _rows(chunks, f"{image}/detected", "Points2D:positions") == seen
        assert _rows(chunks, f"{image}/reprojected", "Points2D:positions") == seen
        assert _rows(chunks, f"{image}/residuals", "LineStrips2D:strips") == seen
        assert _rows(chunks, f"/plots/rmse_per_stop/{cam}", "Scalars:scalars") == seen
        posed = len(result.problem.pose_stops(cam))
        for part in ("rotation_deg", "translation"):
            assert _rows(chunks, f"/plots/loop_error/{part}/{cam}", "Scalars:scalars") == posed
    # 3-sigma ellipsoids of X and every Z_d, the sigmas as text, the stops as points.
    assert _rows(chunks, "/world/base/uncertainty", "Ellipsoids3D:half_sizes") == 1
    for cam in result.problem.camera_names:
        assert _rows(chunks, f"/world/base/hand/{cam}/uncertainty", "Ellipsoids3D:half_sizes") == 1
    assert _rows(chunks, "/uncertainty", "TextDocument:text") == 1
    assert _rows(chunks, "/world/robot_stops", "Points3D:positions") == 1
    # camera1 misses the board at a stop: its overlays are cleared there.
    assert any(_rows(chunks, f"/world/base/hand/{c}/image/detected", "Clear:is_recursive")
               for c in result.problem.camera_names)


def _logged_translation(text: str, entity: str) -> np.ndarray:
    start = re.search(rf"\* entity_path: {re.escape(entity)} +│", text).end()
    block = text[start:].split("\n\n", 1)[0]
    header = next(line for line in block.splitlines() if "Transform3D:translation" in line)
    column = [c.strip() for c in header.split("┆")].index("Transform3D:translation")
    row = next(line for line in block.splitlines() if line.strip("│ ").startswith("row_"))
    cell = [c.strip() for c in row.split("┆")][column]
    return np.array([float(v) for v in re.findall(r"-?\d+\.?\d*(?:e-?\d+)?", cell)])


def test_logged_camera_pose_equals_calibrated(recording):
    result, path = recording
    text = _print(path, "-vvv")
    for d, cam in enumerate(result.problem.camera_names):
        hand_T_camera = invert(result.camera_T_hand[d])
        logged = _logged_translation(text, f"/world/base/hand/{cam}")
        np.testing.assert_allclose(logged, hand_T_camera[:3, 3], rtol=1e-5, atol=1e-3)
    logged = _logged_translation(text, "/world/base")
    np.testing.assert_allclose(logged, result.world_T_base[:3, 3], rtol=1e-5, atol=1e-3)


def test_cli_rerun_flag_and_compare(tmp_path):
    out = tmp_path / "c.rrd"
    proc = subprocess.run([sys.executable, "-m", "rwhe_graph.app.cli", "compare", str(SAMPLE),
                           "--output-dir", str(tmp_path), "--methods", "c2", "rp1", "--rerun",
                           str(out), "-q"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    chunks = _chunks(_print(out))
    for method in ("c2", "rp1"):
        assert _rows(chunks, f"/world/methods/{method}/world/base", "Transform3D:translation") == 1
    assert not list(tmp_path.glob(".*.tmp"))


def test_rerun_to_missing_folder_is_a_clean_error(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "rwhe_graph.app.cli", "calibrate", str(SAMPLE),
                           "--rerun", str(tmp_path / "nope" / "x.rrd")], capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 2 and "folder does not exist" in proc.stderr


def test_math_modules_do_not_import_rerun():
    code = ("import sys, rwhe_graph, rwhe_graph.pipeline, rwhe_graph.app.compare, factors;"
            " print('rerun' in sys.modules)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.stdout.strip() == "False"


def test_eye_to_hand_tree(tmp_path):
    """Cameras fixed under base, the board under base/hand."""
    from rwhe_graph.app.viz import log_calibration
    from rwhe_graph.sim.simulate import RenderConfig, rendered
    from rwhe_graph.vision.detect import detect

    cfg = RenderConfig(n_stops=8, n_cameras=1, render_images=False, mount="eye-to-hand", seed=3)
    problem = detect(rendered(cfg)[0])[0]
    result = calibrate(problem, "c2", record_history=True)
    log_calibration(result, tmp_path / "e2h.rrd")
    chunks = _chunks(_print(tmp_path / "e2h.rrd"))
    assert _rows(chunks, "/base/camera0", "Transform3D:translation") == 1
    assert _rows(chunks, "/base/hand", "Transform3D:translation") == 8
    assert _rows(chunks, "/base/hand/board", "Points3D:positions") == 1
    assert _rows(chunks, "/base/truth/hand/board", "Transform3D:translation") == 1
    assert _rows(chunks, "/base/camera0/image/detected", "Points2D:positions") == 8


def test_flagged_stops_are_marked(tmp_path):
    """A joint calibration with a wrong robot pose: the stop is red and its evidence logged."""
    import numpy as np

    from rwhe_graph.app.viz import log_calibration
    from rwhe_graph.sim.faults import wrong_robot_poses
    from rwhe_graph.sim.simulate import corner_problem

    problem = corner_problem(1, seed=6, robot_rotation_noise_deg=0.05,
                             robot_translation_noise_mm=0.5)
    faulty, bad = wrong_robot_poses(problem, 0.1, "offset", np.random.default_rng(3))
    result = calibrate(faulty, "joint")
    assert list(result.outliers.stops) == bad
    log_calibration(result, tmp_path / "o.rrd", images=False)
    chunks = _chunks(_print(tmp_path / "o.rrd"))
    assert _rows(chunks, "/outliers", "TextLog:text") == len(result.outliers.evidence) >= 2
    text = _print(tmp_path / "o.rrd", "-vvv")
    assert "robot's pose against the images" in text


def test_estimated_poses_statistics_histograms_coverage_and_rotation_cones(tmp_path):
    """A joint calibration with a wrong robot pose: the estimated hand per stop beside the
    reported one, the corrections and the tests' statistics per stop, a residual bar chart
    and the corners of every stop per camera, rotation ellipsoids on X and every Z_d."""
    from rwhe_graph.app.viz import log_calibration
    from rwhe_graph.sim.faults import wrong_robot_poses
    from rwhe_graph.sim.simulate import corner_problem

    problem = corner_problem(2, seed=6, robot_rotation_noise_deg=0.05,
                             robot_translation_noise_mm=0.5)
    faulty, _ = wrong_robot_poses(problem, 0.1, "offset", np.random.default_rng(3))
    result = calibrate(faulty, "joint")
    log_calibration(result, tmp_path / "d.rrd", images=False)
    chunks = _chunks(_print(tmp_path / "d.rrd"))
    n = len(result.problem.stops)
    assert _rows(chunks, "/world/base/hand_estimated", "Transform3D:translation") == n
    for part in ("rotation_deg", "translation"):
        assert _rows(chunks, f"/plots/robot_correction/{part}", "Scalars:scalars") == n
    tested = sum(_rows(chunks, path, "Scalars:scalars") for path in chunks
                 if path.startswith("/plots/outlier_tests/") and path.endswith("/statistic"))
    # every stop's and image's test on the stop timeline, not only the flagged ones
    assert tested == len(result.outliers.tests) > len(result.outliers.evidence) >= 2
    for cam in result.problem.camera_names:
        for key in ("residuals_px", "residuals_estimated_px"):
            assert _rows(chunks, f"/histograms/{key}/{cam}", "BarChart:values") == 1
        assert _rows(chunks, f"/coverage/{cam}/corners", "Points2D:positions") == 1
        assert _rows(chunks, f"/coverage/{cam}/image", "LineStrips2D:strips") == 1
        assert _rows(chunks, f"/world/base/hand/{cam}/rotation_uncertainty",
                     "Ellipsoids3D:half_sizes") == 1
    assert _rows(chunks, "/world/base/rotation_uncertainty", "Ellipsoids3D:half_sizes") == 1


def test_rotation_uncertainty_of_a_frame_placed_by_an_inverse(rng):
    """The ellipsoids' covariances against samples: U perturbed on the right, the frame
    placed by U^-1, its axis tips seen in the frame itself."""
    import gtsam

    from rwhe_graph.app.viz_diagnostics import frame_rotation_covariance, tip_covariances
    from rwhe_graph.model.geometry import make_pose, random_rotation

    U = make_pose(random_rotation(rng), rng.normal(size=3) * 100)
    A = rng.normal(size=(6, 6)) * 1e-3
    covariance = A @ A.T
    xi = rng.multivariate_normal(np.zeros(6), covariance, size=20000)
    length = 50.0
    tips = {k: [] for k in range(3)}
    for x in xi:
        moved = invert(U @ gtsam.Pose3.Expmap(x).matrix())  # the frame, placed by U^-1
        in_frame = U @ moved  # (U^-1)^-1 @ moved: the moved frame in the nominal one
        for k in range(3):
            tips[k].append(in_frame[:3, :3] @ (length * np.eye(3)[k]))
    expected = tip_covariances(frame_rotation_covariance(covariance, U, True), length)
    for k in range(3):
        sampled = np.cov(np.array(tips[k]).T)
        np.testing.assert_allclose(sampled, expected[k], atol=0.05 * np.abs(expected[k]).max())

"""Issue 11's measured defects, one test (or one case) each: hostile or careless input
gives exit 0, or exit 2 with one ``rwhe: error:`` line that says what to fix; never a
crash, a hang, a traceback or an internal error.  Outputs: tests/io/test_outputs.py."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import SAMPLE, SHARED_DATASETS, error_line, run_cli
from fuzzing import paper_subset, pose_only

from rwhe_graph.errors import CalibrationError
from rwhe_graph.io.readers import load_dataset, native
from rwhe_graph.model.problem import Camera, Stop
from rwhe_graph.pipeline import calibrate

cli = run_cli


def run(*args, timeout=120):
    """``rwhe ARGS`` as a user runs it (real stderr, signals, hangs)."""
    return subprocess.run([sys.executable, "-m", "rwhe_graph.app.cli", *map(str, args)],
                          capture_output=True, timeout=timeout,
                          env=dict(os.environ, OPENBLAS_NUM_THREADS="1"))


@pytest.fixture(scope="module")
def seeds(tmp_path_factory):
    base = tmp_path_factory.mktemp("seeds")
    return {"paper": paper_subset(base / "paper"), "poses": pose_only(base / "poses")}


@pytest.fixture
def paper(seeds, tmp_path):
    return Path(shutil.copytree(seeds["paper"], tmp_path / "paper"))


@pytest.fixture
def poses(seeds, tmp_path):
    return Path(shutil.copytree(seeds["poses"], tmp_path / "poses"))


def _edit_json(path: Path, change):
    doc = json.loads(path.read_text())
    doc = change(doc) or doc
    path.write_text(json.dumps(doc))


# -- crash and hang ------------------------------------------------------------------

def test_non_utf8_image_and_camera_folder_names_calibrate(paper, tmp_path):
    """cv2.imread on a str with a lone surrogate segfaulted (exit 139).  The last image is
    renamed, so that the images keep their order (renaming the first one made it the
    last: each image then met another stop's robot pose, which is now refused)."""
    images = os.fsencode(paper / "images")
    os.rename(images + b"/camera0/003.png", images + b"/camera0/\xff003.png")
    os.rename(images + b"/camera0", images + b"/camera\xff")
    proc = run("calibrate", paper, "--method", "c2", "-o", tmp_path / "r.json")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((tmp_path / "r.json").read_text())
    assert doc["cameras"] == ["camera\\xff"]


def test_image_that_is_a_fifo_is_refused_without_opening_it(paper):
    """An image that is a FIFO hung forever."""
    image = paper / "images" / "camera0" / "001.png"
    image.unlink()
    os.mkfifo(image)
    proc = run("calibrate", paper, timeout=60)
    error_line(proc.returncode, proc.stderr.decode(), "001.png", "FIFO")


# -- tracebacks instead of the error line --------------------------------------------

@pytest.mark.parametrize("name", ["robot_cali.txt", "calibration_object.txt",
                                  "ground_truth.json"])
def test_non_utf8_text_files(paper, name):
    with open(paper / name, "ab") as fh:
        fh.write(b"\ncaf\xe9\n")
    error_line(*cli("calibrate", paper)[::2], name, "not UTF-8", "line")


def test_non_utf8_dataset_json(poses):
    (poses / "dataset.json").write_bytes(b'{"units": "m\xff"}')
    error_line(*cli("calibrate", poses)[::2], "dataset.json", "not UTF-8")


@pytest.mark.parametrize("count", ["nan", "inf", "-1", "1e400", "4.5"])
def test_stop_count_not_a_whole_number(paper, count):
    lines = (paper / "robot_cali.txt").read_text().split("\n")
    (paper / "robot_cali.txt").write_text("\n".join([count] + lines[1:]))
    error_line(*cli("calibrate", paper)[::2], "robot_cali.txt")


@pytest.mark.parametrize("value", ["nan", "inf", "1e308", "100000"])
def test_board_rows_not_usable_in_the_paper_layout(paper, value):
    (paper / "calibration_object.txt").write_text(
        f"chess_mm_height 25\nchess_mm_width 25\nchess_height {value}\nchess_width 8\n")
    error_line(*cli("calibrate", paper)[::2], "calibration_object.txt", "chess_height")


@pytest.mark.parametrize("board, needle", [
    ({"rows": float("nan"), "cols": 8, "square": 25}, "rows"),
    ({"rows": 6, "cols": float("inf"), "square": 25}, "cols"),
    ({"rows": 100000, "cols": 100000, "square": 25}, "rows"),
    ({"rows": 6, "cols": 8, "square": 1e308}, "square"),
    ({"rows": 6, "cols": 8, "square": 25, "square_height": 0}, "square_height"),
    ({"rows": 6, "cols": 8, "square": 25, "square_height": float("nan")}, "square_height"),
    ({"rows": 6, "cols": 8, "square": 25, "square_height": 1e308}, "square_height"),
    ({"rows": 6, "cols": 8, "square": 25, "square_height": "abc"}, "square_height"),
    ({"rows": "abc", "cols": 8, "square": 25}, "rows"),
    ({"rows": 6.5, "cols": 8, "square": 25}, "rows"),
    ({"rows": True, "cols": 8, "square": 25}, "rows"),
    ({"rows": 6, "cols": 8, "square": 25, "corner_order": 3}, "corner_order"),
])
def test_board_fields_are_checked_even_for_pose_only_data(poses, board, needle):
    """A 100000x100000 board allocated 74 GiB (world_t_corners on pose-only data)."""
    _edit_json(poses / "dataset.json", lambda d: d.update(board=board))
    error_line(*cli("calibrate", poses)[::2], "dataset.json", "board", needle)


def test_board_of_two_rows_cannot_be_detected(paper):
    """rows/cols 2 reached OpenCV's detector (cv2.error)."""
    (paper / "calibration_object.txt").write_text(
        "chess_mm_height 25\nchess_mm_width 25\nchess_height 2\nchess_width 8\n")
    error_line(*cli("calibrate", paper)[::2], "3x3")


def test_one_pixel_image(paper):
    import cv2

    cv2.imwrite(str(paper / "images" / "camera0" / "002.png"), np.zeros((1, 1), np.uint8))
    error_line(*cli("calibrate", paper)[::2], "002.png", "1x1")


@pytest.mark.parametrize("change, needle", [
    (lambda d: [1, 2], "expected an object"),
    (lambda d: d.update(board=[6, 8]), "board"),
    (lambda d: d["cameras"][0].update(K=[["a", "b", "c"]] * 3), "cameras[0].K"),
    (lambda d: d["stops"].__setitem__(0, 5), "stops[0]"),
    (lambda d: d["stops"][0].update(images=["x.png"]), "stops[0].images"),
    (lambda d: d.update(cameras={"name": "camera0"}), "cameras"),
    (lambda d: d.update(stops="many"), "stops"),
    (lambda d: d["stops"][1].update(hand_T_base="identity"), "stops[1].hand_T_base"),
    (lambda d: d["stops"][1]["hand_T_base"][2].__setitem__(1, None), "stops[1].hand_T_base"),
    (lambda d: d["stops"][2].update(camera_T_world={"camera0": [[1, 0], [0, 1]]}),
     "camera_T_world"),
    (lambda d: d["stops"][2].update(corners={"camera0": [[1, 2, 3]]}), "corners"),
    (lambda d: d["stops"][2].update(camera_T_world={"camera9": None, "camera0": None}),
     "camera9"),
    (lambda d: d.update(mount=["eye-in-hand"]), "mount"),
    (lambda d: d.update(units=7), "units"),
    (lambda d: d["cameras"][0].update(name=""), "name"),
    (lambda d: d["cameras"][0].update(image_size=[0, 480]), "image_size"),
    (lambda d: d.update(internal_images={"camera0": "x.png"}), "internal_images"),
])
def test_wrong_json_types_anywhere(poses, change, needle):
    _edit_json(poses / "dataset.json", change)
    error_line(*cli("calibrate", poses)[::2], "dataset.json", needle)


def test_directory_named_dataset_json(tmp_path):
    (tmp_path / "d" / "dataset.json").mkdir(parents=True)
    error_line(*cli("calibrate", tmp_path / "d")[::2], "dataset.json", "directory")


def test_deep_nesting(poses):
    (poses / "dataset.json").write_text('{"board": ' + "[" * 100_000 + "]" * 100_000 + "}")
    error_line(*cli("calibrate", poses)[::2], "dataset.json", "nested")


@pytest.mark.parametrize("truth, needle", [
    ({"world_T_base": np.eye(3).tolist(), "camera_T_hand": [np.eye(4).tolist()]},
     "world_T_base"),
    ("a string", "expected an object"),
    ({"world_T_base": np.eye(4).tolist(), "camera_T_hand": [np.eye(4).tolist()] * 2},
     "camera_T_hand"),
    ({"world_T_base": np.eye(4).tolist(), "camera_T_hand": "identity"}, "camera_T_hand"),
])
def test_ground_truth_is_checked_when_loaded_not_after_the_solve(poses, truth, needle):
    (poses / "ground_truth.json").write_text(json.dumps(truth))
    with pytest.raises(CalibrationError, match=needle):
        load_dataset(poses)
    error_line(*cli("calibrate", poses)[::2], needle)


def test_ground_truth_null_for_eye_to_hand_is_skipped_with_a_note(poses):
    """hand_T_board: null gave an IndexError after minutes of detection; then it refused
    the whole calibration (issue 20): an unknown entry is left out, with a note."""
    _edit_json(poses / "dataset.json", lambda d: d.update(mount="eye-to-hand"))
    (poses / "ground_truth.json").write_text(json.dumps(
        {"hand_T_board": None, "camera_T_base": [np.eye(4).tolist()]}))
    truth = load_dataset(poses).ground_truth
    assert "hand_T_board" not in truth and "hand_T_board is null" in truth["_skipped"][0]
    # what is known is still compared: Z (camera_T_base) without X
    # (the poses are eye-in-hand ones: no check, only the comparison matters here)
    gt = calibrate(load_dataset(poses), "shah", checks=False).metrics.ground_truth
    assert gt.X is None and gt.Z[0] is not None and gt.Z[0].e_t > 0


def test_one_cameras_unknown_truth_leaves_the_others_compared(poses):
    """A per-camera list with one null entry: that camera is skipped, not every camera."""
    problem = load_dataset(poses)
    Z = problem.ground_truth["camera_T_hand"][0]
    two = problem.replace(ground_truth=None, cameras=[*problem.cameras, Camera("camera1")], stops=[
        Stop(s.hand_T_base, {**s.observations, "camera1": s.observations["camera0"]})
        for s in problem.stops])
    native.write(two, poses.parent / "two")
    (poses.parent / "two" / "ground_truth.json").write_text(json.dumps(
        {"world_T_base": problem.ground_truth["world_T_base"], "camera_T_hand": [Z, None]}))
    loaded = load_dataset(poses.parent / "two")
    assert "camera_T_hand[1] is null" in loaded.ground_truth["_skipped"][0]
    gt = calibrate(loaded, "c2-separable").metrics.ground_truth
    assert gt.X is not None and gt.Z[0] is not None and gt.Z[1] is None
    assert "Z1 unknown" in calibrate(loaded, "c2-separable").summary()


def test_huge_translations_are_refused_as_a_scale_problem(poses):
    """Translations of 1e200 raised LinAlgError in the covariance; one of 1e12 was blamed on
    the rotations."""
    for size, stops in ((1e200, range(6)), (1e12, [2])):
        def change(d, size=size, stops=stops):
            for i in stops:
                d["stops"][i]["hand_T_base"][0][3] = size
        _edit_json(poses / "dataset.json", change)
        line = error_line(*cli("calibrate", poses)[::2], "hand_T_base", "units")
        assert "rotations" not in line


def test_covariance_guards_its_scaling():
    """A graph whose information overflows, or is zero, gives a CalibrationError that
    names scale or sigmas, never LinAlgError."""
    import gtsam

    from rwhe_graph.estimation.covariance import pose_covariances
    from rwhe_graph.graph.builders import add_loop_factors, pose_values
    from rwhe_graph.graph.keys import KEYS
    from rwhe_graph.graph.measurements import loops_of
    from rwhe_graph.sim.simulate import shah_protocol

    problem = shah_protocol(n_stops=6, eta=0.01, translation_scale=1000, seed=1)
    loops = loops_of(problem)
    truth = problem.ground_truth
    keys = [KEYS.x, KEYS.z(0)]
    for sigma, needle in ((1e-170, "scale"), (1e200, "sigmas")):
        graph = gtsam.NonlinearFactorGraph()
        add_loop_factors(graph, "c2", loops, {0: gtsam.noiseModel.Isotropic.Sigma(12, sigma)})
        values = pose_values(np.asarray(truth["world_T_base"]),
                             [np.asarray(truth["camera_T_hand"][0])])
        with pytest.raises(CalibrationError, match=needle):
            pose_covariances(graph, values, keys, 12 * len(loops))


def test_triangulation_never_raises_and_counts_what_it_leaves_out():
    """rae's triangulation raised LinAlgError: Singular matrix after a successful solve."""
    from rwhe_graph.diagnostics.metrics import left_out, triangulate_views
    from rwhe_graph.model.geometry import make_pose

    K = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])
    world = np.array([[0.0, 0, 0], [100, 0, 0], [0, 100, 0], [100, 100, 0]])
    views = []
    for x in (-200.0, 200.0):
        camera_T_world = make_pose(np.eye(3), [x, 0, 1000])
        from rwhe_graph.diagnostics.metrics import project
        views.append((K, None, camera_T_world, project(K, None, camera_T_world, world)))
    good = triangulate_views(views)
    np.testing.assert_allclose(good, world, atol=1e-6)
    # The same camera twice: parallel rays, nothing can be triangulated.
    same = triangulate_views([views[0], views[0]])
    assert np.isnan(same).all() and left_out(np.full(4, 2), same) == 4
    # One view with a pose a thousand times too far, one with NaN pixels: no exception.
    far = (K, None, make_pose(np.eye(3), [0, 0, 1e9]), views[1][3])
    nan = (K, None, views[1][2], np.full((4, 2), np.nan))
    for bad in (far, nan):
        points = triangulate_views([views[0], bad])
        assert points.shape == (4, 3)


def test_focal_length_5_solves_and_rp2_names_the_intrinsics(paper, tmp_path):
    """K with a focal length of 5: LinAlgError in rae for c2, and rp2 blamed the rotations."""
    from rwhe_graph.io.readers import native
    from rwhe_graph.model.problem import Observation, Stop
    from rwhe_graph.vision.detect import detect

    detected, _ = detect(load_dataset(paper))
    stops = [Stop(s.hand_T_base, {k: Observation(corners=o.corners, point_ids=o.point_ids,
                                                 camera_T_world=o.camera_T_world)
                                  for k, o in s.observations.items() if o.corners is not None})
             for s in detected.stops]
    folder = tmp_path / "f5"
    native.write(detected.replace(stops=stops, ground_truth=None), folder)
    _edit_json(folder / "dataset.json",
               lambda d: (d["cameras"][0]["K"][0].__setitem__(0, 5),
                          d["cameras"][0]["K"][1].__setitem__(1, 5)) and None)
    code, _, err = cli("calibrate", folder, "--method", "c2", "-q")
    assert code == 0, err
    line = error_line(*cli("calibrate", folder, "--method", "rp2")[::2], "intrinsics", "fx =")
    assert "rotations" not in line


def test_infinite_sigmas_are_named(poses):
    line = error_line(*cli("calibrate", poses, "--method", "geodesic", "--geodesic-sigmas",
                           "1e300", "1e300")[::2], "sigmas")
    assert "rotations about" not in line


@pytest.mark.parametrize("length", [1, 3, 20])
def test_dist_of_the_wrong_length(poses, length):
    _edit_json(poses / "dataset.json", lambda d: d["cameras"][0].update(
        K=[[500, 0, 320], [0, 500, 240], [0, 0, 1]], dist=[0.01] * length))
    error_line(*cli("calibrate", poses)[::2], "dist", str(length))


@pytest.mark.parametrize("sigmas", [("0", "0"), ("-1", "1"), ("nan", "nan"), ("inf", "1")])
def test_geodesic_sigmas_out_of_range(poses, sigmas):
    error_line(*cli("calibrate", poses, "--method", "geodesic", "--geodesic-sigmas",
                    *sigmas)[::2], "geodesic sigmas")


def test_bad_dist_is_reported_as_the_intrinsics_pnp_used(paper):
    """A dist that makes PnP fail was reported as a bad camera_T_world 'in the file'."""
    truth = json.loads((paper / "ground_truth.json").read_text())
    tokens = (paper / "robot_cali.txt").read_text().split()
    doc = {"board": {"rows": 6, "cols": 8, "square": 25.0},
           "cameras": [{"name": "camera0", "image_size": [512, 384],
                        "K": truth["intrinsics"][0]["K"], "dist": [0, 0, 9999, 0, 0]}],
           "stops": [{"hand_T_base": np.array(tokens[1 + 16 * i:17 + 16 * i], float)
                      .reshape(4, 4).tolist(),
                      "images": {"camera0": f"images/camera0/{i:03d}.png"}} for i in range(4)]}
    (paper / "ground_truth.json").unlink()
    (paper / "dataset.json").write_text(json.dumps(doc))
    line = error_line(*cli("calibrate", paper)[::2], "PnP", "dist")
    assert "in the file" not in line


@pytest.mark.parametrize("args, needle", [
    (["simulate", "rendered", "{tmp}/s", "--cameras", "0"], "--cameras"),
    (["simulate", "shah", "{tmp}/s", "--stops", "-3"], "--stops"),
    (["simulate", "shah", "{tmp}/s", "--eta", "nan"], "--eta"),
    (["simulate", "rendered", "{tmp}/s", "--image-size", "0", "0"], "--image-size"),
    (["simulate", "shah", "{tmp}/file"], "not a folder"),
    (["experiment", "shah", "--workers", "-1"], "--workers"),
    (["experiment", "shah", "--trials", "0"], "--trials"),
    (["experiment", "shah", "--output-dir", "{tmp}/file"], "not a folder"),
])
def test_simulate_and_experiment_options(tmp_path, args, needle):
    (tmp_path / "file").write_text("keep")
    error_line(*cli(*[a.format(tmp=tmp_path) for a in args])[::2], needle)
    assert (tmp_path / "file").read_text() == "keep" and not (tmp_path / "s").exists()


# -- reading outside the dataset -----------------------------------------------------

@pytest.mark.parametrize("image", ["../outside.png", "{abs}"])
def test_image_paths_outside_the_dataset_are_refused(poses, tmp_path, image):
    shutil.copy(SAMPLE / "images" / "camera0" / "000.png", tmp_path / "outside.png")
    name = image.format(abs=tmp_path / "outside.png")
    _edit_json(poses / "dataset.json",
               lambda d: d["stops"][0].update(images={"camera0": name}))
    error_line(*cli("calibrate", poses)[::2], "outside the dataset folder", "--allow-outside")


def test_symlinks_out_of_the_paper_layout_are_refused(paper, tmp_path):
    outside = tmp_path / "elsewhere.png"
    shutil.copy(SAMPLE / "images" / "camera0" / "003.png", outside)
    (paper / "images" / "camera0" / "003.png").unlink()
    (paper / "images" / "camera0" / "003.png").symlink_to(outside)
    error_line(*cli("calibrate", paper)[::2], "003.png", "outside the dataset folder")
    code, _, err = cli("calibrate", paper, "--allow-outside", "-q")
    assert code == 0, err


def test_a_text_file_posing_as_an_image_never_enters_a_recording(paper, tmp_path):
    """With corners, K and poses in the JSON, a 'png' symlinked to a text file outside
    went verbatim into the .rrd."""
    from rwhe_graph.io.readers import native
    from rwhe_graph.vision.detect import detect

    detected, _ = detect(load_dataset(paper))
    secret = tmp_path / "secret.txt"
    secret.write_text("SECRET-NOT-AN-IMAGE " * 50)
    folder = tmp_path / "native"
    native.write(detected.replace(ground_truth=None), folder)
    (folder / "images" / "camera0").mkdir(parents=True)
    for i in range(4):
        shutil.copy(paper / "images" / "camera0" / f"{i:03d}.png", folder / "images" / "camera0")
    (folder / "images" / "camera0" / "001.png").unlink()
    (folder / "images" / "camera0" / "001.png").symlink_to(secret)
    _edit_json(folder / "dataset.json", lambda d: [s.update(images={"camera0": (
        f"images/camera0/{i:03d}.png")}) for i, s in enumerate(d["stops"])] and None)
    rrd = tmp_path / "r.rrd"
    error_line(*cli("calibrate", folder, "--rerun", rrd)[::2], "outside the dataset folder")
    assert not rrd.exists()
    code, _, err = cli("calibrate", folder, "--rerun", rrd, "--allow-outside", "-q")
    assert code == 0, err
    assert b"SECRET-NOT-AN-IMAGE" not in rrd.read_bytes()


# -- noise on stderr -----------------------------------------------------------------

@pytest.mark.parametrize("damage", ["truncated", "dangling"])
def test_library_warnings_never_come_before_the_error_line(paper, damage):
    image = paper / "images" / "camera0" / "002.png"
    if damage == "truncated":  # past the first IDAT chunk: libpng says "Read Error"
        image.write_bytes(image.read_bytes()[:60000])
    else:
        image.unlink()
        image.symlink_to(paper / "nowhere.png")
    proc = run("calibrate", paper)
    error_line(proc.returncode, proc.stderr.decode(), "002.png")


def test_numpy_warnings_are_kept_until_after_the_error_line(monkeypatch, poses):
    import warnings

    calibrate_module = sys.modules["rwhe_graph.pipeline"]

    def noisy(*args, **kwargs):
        np.ones(2) / np.zeros(2)
        warnings.warn("a library said something", RuntimeWarning, stacklevel=1)
        raise CalibrationError("the real problem")

    monkeypatch.setattr(calibrate_module, "calibrate", noisy)
    error_line(*cli("calibrate", poses)[::2], "the real problem")
    code, _, err = cli("--debug", "calibrate", poses)
    lines = err.splitlines()
    assert code == 2 and lines[0] == "rwhe: error: the real problem"
    assert "RuntimeWarning" in err


@pytest.mark.skipif(not (SHARED_DATASETS / "rwhe_kuka_2").is_dir(),
                    reason="shared KUKA dataset absent")
def test_kuka_compare_prints_its_table():
    """On the real KUKA set rp2's triangulation raised and compare printed no table."""
    code, out, err = cli("compare", SHARED_DATASETS / "rwhe_kuka_2", "--methods", "rp2", "-q")
    assert code == 0, err
    assert any(line.startswith("rp2 ") for line in out.splitlines()), out


def test_quaternion_baselines_take_memory_linear_in_the_stops():
    """The five quaternion baselines asked for 240 GiB at 300 stops (a full SVD over all
    stop pairs in consistent_quaternions, which zhuang, both dornaika-horaud and hirsh
    call, and in li-dual-quaternion)."""
    import tracemalloc

    from rwhe_graph.estimation.baselines import BASELINES, consistent_quaternions
    from rwhe_graph.sim.simulate import shah_protocol

    problem = shah_protocol(n_stops=300, eta=0.01, translation_scale=1000, seed=2)
    A = np.array([s.observations["camera0"].camera_T_world for s in problem.stops])
    B = np.array([s.hand_T_base for s in problem.stops])
    truth = np.asarray(problem.ground_truth["world_T_base"])
    for name, solve in (("pairs", lambda: consistent_quaternions(A, B, with_x=True)),
                        ("zhuang", lambda: BASELINES["zhuang"](A, B)),
                        ("li-dual-quaternion", lambda: BASELINES["li-dual-quaternion"](A, B))):
        tracemalloc.start()
        try:
            answer = solve()
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
        assert peak < 64 * 2**20, (name, peak)
        if name != "pairs":
            assert np.abs(answer[0][:3, :3] - truth[:3, :3]).max() < 0.05, name
    for name in ("dornaika-horaud", "hirsh"):
        world_T_base, _ = BASELINES[name](A, B)
        assert np.abs(world_T_base[:3, :3] - truth[:3, :3]).max() < 0.05, name


def test_one_image_of_another_size_is_named(paper):
    """One image of another size ended in LinAlgError in rae (intrinsics from mixed sizes)."""
    import cv2

    image = paper / "images" / "camera0" / "003.png"
    gray = cv2.imdecode(np.frombuffer(image.read_bytes(), np.uint8), cv2.IMREAD_GRAYSCALE)
    image.write_bytes(cv2.imencode(".png", cv2.resize(gray, (640, 480)))[1].tobytes())
    error_line(*cli("calibrate", paper)[::2], "003.png", "640x480", "one size")


@pytest.mark.parametrize("method", ["c2", "rp1", "rp2"])
def test_one_bad_robot_pose_is_never_an_internal_error(paper, method):
    """One bad robot pose (3 m off) made rae's triangulation raise after the solve."""
    tokens = (paper / "robot_cali.txt").read_text().split()
    tokens[1 + 16 * 2 + 3] = "3000"
    (paper / "robot_cali.txt").write_text(" ".join(tokens))
    code, _, err = cli("calibrate", paper, "--method", method, "-q")
    if code != 0:
        line = error_line(code, err)
        assert "rotations about at least two" not in line

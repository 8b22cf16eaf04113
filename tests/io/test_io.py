import json
import shutil

import numpy as np
import pytest
from conftest import SAMPLE, SHARED_DATASETS

from rwhe_graph.errors import CalibrationError
from rwhe_graph.io.readers import load_dataset
from rwhe_graph.io.readers.native import write as write_native
from rwhe_graph.io.readers.paper import read_robot_cali
from rwhe_graph.io.readers.paper import write as write_paper_layout
from rwhe_graph.io.writers import write_json_atomic
from rwhe_graph.model.geometry import invert
from rwhe_graph.sim.simulate import shah_protocol


def _same_problem(a, b, with_poses=True):
    assert a.board == b.board and a.mount == b.mount and a.units == b.units
    assert a.camera_names == b.camera_names
    assert len(a.stops) == len(b.stops)
    for sa, sb in zip(a.stops, b.stops):
        np.testing.assert_allclose(sa.hand_T_base, sb.hand_T_base, atol=1e-12)
        assert set(sa.observations) == set(sb.observations)
        if with_poses:
            for k in sa.observations:
                np.testing.assert_allclose(sa.observations[k].camera_T_world,
                                           sb.observations[k].camera_T_world, atol=1e-12)


def test_native_round_trip(tmp_path):
    problem = shah_protocol(n_stops=7, eta=0.05, translation_scale=1000, seed=3)
    write_native(problem, tmp_path)
    again = load_dataset(tmp_path)
    _same_problem(problem, again)
    assert again.ground_truth == json.loads(json.dumps(problem.ground_truth))
    write_native(again, tmp_path / "second")
    _same_problem(again, load_dataset(tmp_path / "second"))


def test_native_base_T_hand_is_inverted_at_the_edge(tmp_path):
    problem = shah_protocol(n_stops=4, seed=1)
    doc = json.loads(json.dumps({"units": "mm", "board": {"type": "chessboard", "rows": 6,
                                 "cols": 8, "square": 25}, "cameras": [{"name": "camera0"}],
                                 "stops": [{"base_T_hand": invert(s.hand_T_base).tolist(),
                                            "camera_T_world": {"camera0": s.observations[
                                                "camera0"].camera_T_world.tolist()}}
                                           for s in problem.stops]}))
    (tmp_path / "dataset.json").write_text(json.dumps(doc))
    loaded = load_dataset(tmp_path)
    for s, t in zip(problem.stops, loaded.stops):
        np.testing.assert_allclose(s.hand_T_base, t.hand_T_base, atol=1e-12)


def test_paper_layout_round_trip(tmp_path):
    source = load_dataset(SAMPLE)
    folder = tmp_path / "copy"
    shutil.copytree(SAMPLE / "images", folder / "images")
    write_paper_layout(source, folder)
    again = load_dataset(folder)
    _same_problem(source, again, with_poses=False)
    for sa, sb in zip(source.stops, again.stops):
        for k in sa.observations:
            assert sa.observations[k].image.name == sb.observations[k].image.name


def test_robot_cali_format(tmp_path):
    poses = [np.eye(4), np.diag([1.0, -1.0, -1.0, 1.0])]
    poses[1][:3, 3] = [1.5, -2.25, 1000.0]
    text = "2\n" + "\n".join(" ".join(str(v) for v in p.ravel()) for p in poses)
    (tmp_path / "robot_cali.txt").write_text(text)
    for got, want in zip(read_robot_cali(tmp_path / "robot_cali.txt"), poses):
        np.testing.assert_array_equal(got, want)


def test_robot_cali_count_mismatch(tmp_path):
    (tmp_path / "robot_cali.txt").write_text("3\n" + " ".join(["0"] * 32))
    with pytest.raises(CalibrationError, match="header says 3 poses"):
        read_robot_cali(tmp_path / "robot_cali.txt")


def test_atomic_json_leaves_old_file_on_failure(tmp_path):
    path = tmp_path / "r.json"
    write_json_atomic(path, {"a": 1})
    with pytest.raises(TypeError):
        write_json_atomic(path, {"a": object()})
    assert json.loads(path.read_text()) == {"a": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["r.json"]


@pytest.mark.skipif(not SHARED_DATASETS.exists(), reason="shared third-party datasets absent")
def test_loads_shared_native_dataset():
    problem = load_dataset(SHARED_DATASETS / "visp_eye_in_hand")
    assert len(problem.stops) == 8 and problem.board.cols == 9 and problem.board.rows == 6
    assert problem.cameras[0].K is not None

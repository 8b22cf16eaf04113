"""Every target: its dataset.json entry, its points, and its detector on rendered views."""

import pickle

import numpy as np
import pytest

from rwhe_graph.diagnostics.metrics import project
from rwhe_graph.errors import CalibrationError
from rwhe_graph.model.geometry import invert, make_pose
from rwhe_graph.model.targets import (
    TARGETS,
    AprilGrid,
    AprilTags,
    Charuco,
    Chessboard,
    CircleGrid,
    Detection,
    TagGrid,
    target_from_dict,
)
from rwhe_graph.sim.render import pixel_rays, render

SIZE = (480, 360)
K = np.array([[430.0, 0, 242.0], [0, 430.4, 178.0], [0, 0, 1]])
DIST = np.array([-0.12, 0.06, 4e-4, -3e-4, 0.0])

# The shared datasets' board entries, as they are written there.
VISP_TAG = {"type": "apriltag", "rows": 1, "cols": 1, "square": 48.0, "family": "tag36h11",
            "dictionary": "DICT_APRILTAG_36h11", "tag_id": 10, "tag_id_note": "...",
            "origin": "tag centre"}
IC_CIRCLES = {"type": "circles", "rows": 10, "cols": 10, "square": 25.4, "grid": "symmetric",
              "dot_color": "dark on white", "origin_marker": "one large dot at a grid corner",
              "square_candidates": [20.0, 25.4]}

TARGETS_UNDER_TEST = {
    "chessboard": Chessboard(rows=5, cols=7, square=20.0),
    "charuco": Charuco(7, 5, 24.0, 17.0, "DICT_5X5_100"),
    "single tag": AprilTags(square=60.0, first_id=10),
    "tag grid": TagGrid(rows=2, cols=3, square=36.0, spacing=12.0, dictionary="DICT_4X4_50"),
    "aprilgrid": AprilGrid(tag_rows=3, tag_cols=4, square=30.0, tag_spacing=0.3),
    "circles + origin dot": CircleGrid(rows=6, cols=6, square=25.0, origin_marker="large_dot",
                                       dot_diameter=10.0),
    "asymmetric circles": CircleGrid(rows=7, cols=4, square=18.0, grid="asymmetric",
                                     dot_diameter=9.0),
}


def _look_at(rng, centre, distance, roll_deg):
    tilt = np.radians(rng.uniform(5, 35))
    azimuth = rng.uniform(0, 2 * np.pi)
    view = np.array([np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth),
                     -np.cos(tilt)])
    eye = centre + distance * view
    z = (centre - eye) / np.linalg.norm(centre - eye)
    roll = np.radians(roll_deg)
    down = np.array([np.sin(roll), -np.cos(roll), 0.0])  # image down ~ board -y (as simulate)
    y = down - z * (down @ z)
    y /= np.linalg.norm(y)
    return invert(make_pose(np.column_stack([np.cross(y, z), y, z]), eye))  # camera_T_board


@pytest.fixture(scope="module")
def rays():
    return pixel_rays(K, DIST, SIZE, 2)


@pytest.mark.parametrize("name", list(TARGETS_UNDER_TEST))
def test_detector_finds_rendered_points(rays, name):
    """Rendered through a distorted lens at random tilts and rolls (up to 60 degrees;
    the chessboard's 'paper' rule holds to 90), every target is found with the right
    point ids, to well under a pixel."""
    target = TARGETS_UNDER_TEST[name]
    rng = np.random.default_rng(3)
    texture = target.texture()
    centre = np.r_[target.points[:, :2].mean(axis=0), 0.0]
    span = np.ptp(target.points[:, :2], axis=0).max() + 2 * target.scale
    errors = []
    for _ in range(3):
        camera_T_board = _look_at(rng, centre, 2.0 * span * K[0, 0] / SIZE[0],
                                  rng.uniform(-60, 60))
        image = render(rays, camera_T_board, texture, SIZE, 2, rng, 0.6, 1.5)
        found = target.detect(image)
        assert found is not None, name
        assert target.check(found) is None
        truth = project(K, DIST, camera_T_board, target.points[found.ids])
        errors.append(np.linalg.norm(found.pixels - truth, axis=1))
    errors = np.concatenate(errors)
    assert errors.mean() < 0.15 and errors.max() < 0.8, (name, errors.mean(), errors.max())


@pytest.mark.parametrize("name", ["circles + origin dot", "asymmetric circles"])
def test_circle_grids_are_found_in_either_polarity(rays, name):
    """White dots on black (a print's negative, as a real eye-to-hand set has) are found
    as dark dots on white are, with the same point order and origin."""
    target = TARGETS_UNDER_TEST[name]
    rng = np.random.default_rng(5)
    centre = np.r_[target.points[:, :2].mean(axis=0), 0.0]
    span = np.ptp(target.points[:, :2], axis=0).max() + 2 * target.scale
    for _ in range(2):
        camera_T_board = _look_at(rng, centre, 2.0 * span * K[0, 0] / SIZE[0],
                                  rng.uniform(-40, 40))
        image = render(rays, camera_T_board, target.texture(), SIZE, 2, rng, 0.6, 1.5)
        dark, light = target.detect(image), target.detect(255 - image)
        assert dark is not None and light is not None, name
        np.testing.assert_array_equal(light.ids, dark.ids)
        assert np.abs(light.pixels - dark.pixels).max() < 0.5


@pytest.mark.parametrize("name", list(TARGETS_UNDER_TEST))
def test_entry_round_trip_and_pickle(name):
    """to_dict -> from_dict gives the same target; targets pickle (a process pool sends
    them) and detect the same afterwards."""
    target = TARGETS_UNDER_TEST[name]
    again = target_from_dict(target.to_dict())
    assert again == target and np.array_equal(again.points, target.points)
    assert pickle.loads(pickle.dumps(target)) == target
    assert target.points.shape == (target.n_points, 3) and not target.points.flags.writeable
    assert set(TARGETS) >= {"chessboard", "charuco", "apriltag", "aruco", "aprilgrid", "circles"}


def test_shared_board_entries_load_as_written():
    tag = target_from_dict(VISP_TAG)
    assert isinstance(tag, AprilTags) and tag.ids == (10,) and tag.dictionary == \
        "DICT_APRILTAG_36h11"
    s = 24.0
    assert np.allclose(tag.points[:, :2], [[-s, -s], [s, -s], [s, s], [-s, s]])
    circles = target_from_dict(IC_CIRCLES)
    assert isinstance(circles, CircleGrid) and circles.origin_marker == "large_dot"
    assert np.allclose(circles.points[11], [25.4, 25.4, 0])


@pytest.mark.parametrize("entry, message", [
    ({"type": "chessboard", "rows": 6, "cols": 8, "square": -25}, "positive"),
    ({"type": "chessboard", "rows": 6, "cols": 8, "square": 25, "square_height": -25},
     "positive"),
    ({"type": "chessboard", "rows": 6, "square": 25}, "missing 'cols'"),
    ({"type": "chessboard", "rows": 6.5, "cols": 8, "square": 25}, "whole number"),
    ({"type": "charuco", "squares_x": 7, "squares_y": 5, "square": 30, "marker": 40},
     "smaller than the square"),
    ({"type": "charuco", "squares_x": 30, "squares_y": 30, "square": 30, "marker": 20,
      "dictionary": "DICT_4X4_50"}, "needs 450 markers"),
    ({"type": "charuco", "squares_x": 7, "squares_y": 5, "square": 30, "marker": 20,
      "dictionary": "DICT_9X9_1"}, "not one of OpenCV's"),
    ({"type": "apriltag", "square": 48, "dictionary": "DICT_4X4_50", "family": "tag36h11"},
     "disagree"),
    ({"type": "apriltag", "rows": 2, "cols": 2, "square": 48}, "missing 'spacing'"),
    ({"type": "aprilgrid", "tag_rows": 6, "tag_cols": 6, "square": 30, "tag_spacing": 1.5},
     "share of the tag side"),
    ({"type": "circles", "rows": 4, "cols": 11, "square": 20, "grid": "asymmetric"},
     "odd number of rows"),
    ({"type": "circles", "rows": 7, "cols": 7, "square": 20}, "turned by 90 degrees"),
    ({"type": "circles", "rows": 7, "cols": 7, "square": 20, "grid": "hexagonal"}, "one of"),
    ({"type": "hexboard"}, "not supported"),
])
def test_bad_entries_are_refused_with_the_field(entry, message):
    with pytest.raises(CalibrationError, match=message):
        target_from_dict(entry)


def test_view_checks_refuse_few_repeated_and_collinear_points():
    board = Charuco(7, 5, 24.0, 17.0)
    px = np.zeros((6, 2))
    assert "needs 6" in board.check(Detection(np.arange(5), px[:5]))
    assert "twice" in board.check(Detection(np.array([0, 1, 2, 3, 4, 4]), px))
    assert "one line" in board.check(Detection(np.arange(6), px))  # ids 0..5: one row
    assert board.check(Detection(np.array([0, 1, 2, 6, 7, 8]), px)) is None


def test_ambiguity_is_stated_where_a_rule_fixes_the_origin():
    assert Chessboard(rows=6, cols=8, square=25.0).ambiguity  # 'paper' rule
    assert Chessboard(rows=6, cols=9, square=25.0, corner_order="black-corner").ambiguity is None
    assert CircleGrid(rows=5, cols=7, square=20.0).ambiguity
    for target in (Charuco(7, 5, 24.0, 17.0), AprilTags(square=48.0),
                   AprilGrid(tag_rows=3, tag_cols=4, square=30.0, tag_spacing=0.3),
                   CircleGrid(rows=10, cols=10, square=25.4, origin_marker="large_dot")):
        assert target.ambiguity is None


def test_aprilgrid_frame_is_kalibrs_turned_about_x():
    """Kalibr: tag 0 at the bottom-left, its corners bl, br, tr, tl, y up the print.
    Here: the same x, y negated (z into the board), point ids 4k + j as Kalibr's."""
    grid = AprilGrid(tag_rows=2, tag_cols=3, square=30.0, tag_spacing=0.25)
    pitch = 30.0 * 1.25
    assert np.allclose(grid.points[0:4, :2], [[0, 0], [30, 0], [30, -30], [0, -30]])
    assert np.allclose(grid.points[4 * 4, :2], [pitch, -pitch])  # tag 4: column 1, row 1
    # every tag's OpenCV corners land on its own four points
    assert sorted(np.concatenate(list(grid.tag_points.values()))) == list(range(24))


def test_charuco_legacy_pattern_must_match_the_print(rays):
    """Boards from OpenCV < 4.6 with an even squares_y start their markers one square
    later: found with legacy_pattern, not without (no wrong ids either way)."""
    legacy = Charuco(5, 6, 24.0, 17.0, legacy_pattern=True)
    rng = np.random.default_rng(5)
    centre = np.r_[legacy.points[:, :2].mean(axis=0), 0.0]
    image = render(rays, _look_at(rng, centre, 330.0, 10.0), legacy.texture(), SIZE, 2, rng)
    found = legacy.detect(image)
    assert found is not None and len(found.ids) >= 12
    modern = Charuco(5, 6, 24.0, 17.0, legacy_pattern=False)
    assert modern.detect(image) is None

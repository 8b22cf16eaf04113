"""Detection keeps only boards that fit their own pose."""

import dataclasses

import numpy as np

from rwhe_graph.model.problem import Stop
from rwhe_graph.sim.simulate import RenderConfig, rendered
from rwhe_graph.vision.detect import detect


def _corner_problem(seed=2, stops=12):
    cfg = RenderConfig(n_stops=stops, n_cameras=1, render_images=False, corner_noise_px=0.3,
                       seed=seed)
    return rendered(cfg)[0]


def _with_corners(problem, stop, corners):
    stops = list(problem.stops)
    obs = stops[stop].observations["camera0"]
    stops[stop] = Stop(stops[stop].hand_T_base,
                       {"camera0": dataclasses.replace(obs, corners=corners)})
    return problem.replace(stops=stops)


def test_false_board_is_rejected_with_a_reason():
    """A 'board' whose corners are the right pixels in the wrong order (what a detector
    finds in clutter) does not fit any pose: rejected before intrinsics are trusted."""
    problem = _corner_problem()
    rng = np.random.default_rng(0)
    bad = problem.stops[4].observations["camera0"].corners[rng.permutation(48)]
    detected, report = detect(_with_corners(problem, 4, bad))
    rejected = report.cameras[0].rejected
    assert [r["stop"] for r in rejected] == [4]
    assert "does not fit" in rejected[0]["reason"] and rejected[0]["rms_px"] > 5
    assert detected.stops[4].observations["camera0"].corners is None
    assert 4 not in detected.pose_stops("camera0") and 4 not in report.cameras[0].found
    # The good views are all kept and fit to well under a pixel.
    assert len(detected.pose_stops("camera0")) == 11
    assert max(report.cameras[0].pnp_rms_px.values()) < 1.0


def test_good_views_are_all_kept():
    detected, report = detect(_corner_problem(seed=5))
    assert report.cameras[0].rejected == []
    assert len(detected.pose_stops("camera0")) == 12


def test_intrinsics_covariance_matches_calibrate_camera():
    """Our calibrateCamera information (poses eliminated) gives OpenCV's own standard
    deviations of the intrinsics (calibrateCameraExtended) to 1e-4."""
    import cv2

    from rwhe_graph.estimation.covariance import intrinsics_covariance
    from rwhe_graph.sim.simulate import corner_problem

    problem = corner_problem(1, seed=3)
    sigma = np.sqrt(np.diag(intrinsics_covariance(problem, "camera0")))[[0, 1, 3, 4, 5, 6, 7, 8]]
    points = problem.board.points
    stops = problem.corner_stops("camera0")
    obj = [points[problem.stops[i].observations["camera0"].point_ids].astype(np.float32)
           for i in stops]
    img = [problem.stops[i].observations["camera0"].corners.astype(np.float32) for i in stops]
    out = cv2.calibrateCameraExtended(obj, img, (640, 480), None, None, flags=cv2.CALIB_FIX_K3)
    np.testing.assert_allclose(sigma, out[5].ravel()[:8], rtol=1e-4)

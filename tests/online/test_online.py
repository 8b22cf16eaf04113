"""The online mode: waits, starts, tracks, and ends where the batch joint method does."""

import gtsam
import numpy as np
import pytest

from rwhe_graph import CalibrationError, OnlineCalibrator, calibrate
from rwhe_graph.online.calibrator import replay
from rwhe_graph.sim.simulate import corner_problem


def _tangent(a, b):
    return np.abs(gtsam.Pose3.Logmap(gtsam.Pose3(np.linalg.inv(a) @ b)))


def _corners(stop):
    return {n: (o.corners, o.point_ids) for n, o in stop.observations.items()
            if o.corners is not None}


def _assert_equal_to_batch(online, batch, tol=1e-6):
    final = online.final
    for mine, theirs in zip([final.X] + final.Zs, [batch.X] + batch.Z):
        diff = _tangent(mine, theirs)
        assert diff[:3].max() < tol and diff[3:].max() < tol, diff


# Eye-to-hand cameras stand about a metre away: there the batch LM itself resolves the
# translations (mm) to about 2e-6 only (one more LM step from its answer moves it by as
# much: its error comparison reaches double precision), so 1e-5 is asked of it.
@pytest.mark.parametrize("mount, cameras, robust, tol", [("eye-in-hand", 1, "cauchy", 1e-6),
                                                         ("eye-in-hand", 2, "none", 1e-6),
                                                         ("eye-to-hand", 2, "none", 1e-5)])
def test_final_estimate_equals_the_batch_joint(mount, cameras, robust, tol):
    problem = corner_problem(cameras, seed=5, n_stops=18, robot_rotation_noise_deg=0.05,
                             robot_translation_noise_mm=0.5, mount=mount,
                             miss_fraction=0.2 if cameras > 1 else 0.0)
    online = replay(problem, robust=robust)
    assert online.started_at == 9 and online.noise.estimated
    final = online.finish()
    batch = calibrate(online.problem, "joint", **online.batch_options())
    _assert_equal_to_batch(online, batch, tol)
    # The same information at the same optimum: the same sigmas.
    for name in ["X"] + [f"Z{d}" for d in range(cameras)]:
        np.testing.assert_allclose(final.sigma(name), batch.covariance.sigma(name), rtol=1e-5)
    # The running ISAM2 estimate is close already (the robust kernel aside).
    live = online.estimate
    for mine, theirs, name in zip([live.X] + live.Zs, [batch.X] + batch.Z,
                                  ["X"] + [f"Z{d}" for d in range(cameras)]):
        assert (_tangent(mine, theirs) / batch.covariance.sigma(name)).max() < 0.8


def test_waits_until_observable_and_says_why():
    problem = corner_problem(1, seed=6, n_stops=14, robot_rotation_noise_deg=0.05,
                             robot_translation_noise_mm=0.5)
    online = OnlineCalibrator.from_problem(problem)
    first = online.add_stop(problem.stops[0].hand_T_base, corners=_corners(problem.stops[0]))
    assert not first.initialised and first.estimate is None
    assert "waiting" in first.message and "noise" in first.message
    # The same stop three times: the robot never rotates.
    given = OnlineCalibrator.from_problem(problem, robot_noise=(0.03, 0.3), pixel_noise=0.3)
    for _ in range(4):
        update = given.add_stop(problem.stops[0].hand_T_base,
                                corners=_corners(problem.stops[0]))
    assert not update.initialised and "never rotates" in update.message
    # With every noise level given, three stops that rotate suffice.
    given = OnlineCalibrator.from_problem(problem, robot_noise=(0.03, 0.3), pixel_noise=0.3)
    updates = [given.add_stop(s.hand_T_base, corners=_corners(s)) for s in problem.stops[:4]]
    assert [u.initialised for u in updates] == [False, False, True, True]
    assert "started at stop 2" in updates[2].message and not given.noise.estimated


def test_each_update_reports_estimate_sigma_and_residuals():
    problem = corner_problem(2, seed=7, n_stops=16, robot_rotation_noise_deg=0.05,
                             robot_translation_noise_mm=0.5, miss_fraction=0.3)
    online = replay(problem)
    sigmas = [u.estimate.sigma("Z1")[3:].max() for u in online.updates[online.started_at:]]
    assert sigmas[-1] < sigmas[0]  # more stops, less doubt
    last = online.updates[-1]
    assert last.residuals["robot"]["chi2"] < 30
    for name, entry in last.residuals["cameras"].items():
        assert entry["rmse_px"] < 1.0 and entry["rmse_robot_px"] > 0, name
    doc = last.to_dict()
    assert set(doc) >= {"stop", "world_T_base", "camera_T_hand", "sigma", "residuals"}
    assert len(doc["camera_T_hand"]) == 2 and set(doc["sigma"]) == {"X", "Z0", "Z1"}


def test_base_T_hand_is_the_same_stop():
    problem = corner_problem(1, seed=8, n_stops=12, robot_rotation_noise_deg=0.05,
                             robot_translation_noise_mm=0.5)
    a, b = OnlineCalibrator.from_problem(problem), OnlineCalibrator.from_problem(problem)
    for s in problem.stops:
        ua = a.add_stop(s.hand_T_base, corners=_corners(s))
        ub = b.add_stop(base_T_hand=np.linalg.inv(s.hand_T_base), corners=_corners(s))
    np.testing.assert_allclose(ua.estimate.X, ub.estimate.X, atol=1e-9)


def test_intrinsics_calibrated_once_enough_views_arrived():
    """Cameras without K: calibrateCamera runs once 10 views are in, then the start."""
    problem = corner_problem(1, seed=9, n_stops=14, robot_rotation_noise_deg=0.05,
                             robot_translation_noise_mm=0.5, detected=False)
    assert problem.cameras[0].K is None
    online = replay(problem)
    messages = [u.message for u in online.updates]
    assert "intrinsics" in messages[0] and "of the 10 board views" in messages[0]
    assert "intrinsics calibrated from 10 views" in messages[9]
    assert online.started_at is not None and online.cameras[0].intrinsics_from == \
        "calibrateCamera"
    truth = problem.ground_truth
    error = _tangent(online.estimate.Zs[0],
                     problem.mount.z_from_named(np.asarray(truth["camera_T_hand"][0])))
    assert error[3:].max() < 5.0


def test_images_are_detected(rendered_small):
    from rwhe_graph import load_dataset

    online = replay(load_dataset(rendered_small), min_stops=8)
    assert online.started_at is not None
    final = online.finish()
    batch = calibrate(online.problem, "joint", **online.batch_options())
    _assert_equal_to_batch(online, batch)
    assert final.sigma("Z0")[3:].max() < 2.0


def test_bad_input_is_refused():
    problem = corner_problem(1, seed=10, n_stops=4)
    online = OnlineCalibrator.from_problem(problem)
    stop = problem.stops[0]
    with pytest.raises(CalibrationError, match="one of them"):
        online.add_stop(stop.hand_T_base, base_T_hand=stop.hand_T_base)
    with pytest.raises(CalibrationError, match="unknown camera"):
        online.add_stop(stop.hand_T_base, corners={"camera7": stop.observations["camera0"]
                                                   .corners})
    skewed = stop.hand_T_base.copy()
    skewed[0, 0] = 3.0
    with pytest.raises(CalibrationError, match="hand_T_base"):
        online.add_stop(skewed)
    with pytest.raises(CalibrationError, match="corners"):
        online.add_stop(stop.hand_T_base, corners={0: np.zeros((5, 2))})
    with pytest.raises(CalibrationError, match="positive robot noise"):
        OnlineCalibrator.from_problem(problem, robot_noise=(0, 0))
    assert online.updates == []  # nothing was added by the refused calls

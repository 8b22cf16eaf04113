"""A mobile manipulator: base odometry plus hand-eye factors in one graph, solved by ISAM2.

An arm with a camera on its hand rides on a mobile base.  The base drives to 8 places
(its odometry is noisy: 0.5 deg and 5 mm per axis per leg); at each, the arm shows the
camera a fixed calibration board from 4 poses.  The unknowns are the base's pose in the
board's (world) frame at every place, ``world_T_base_i`` (the paper's X, one per place
here) and the one hand-eye ``camera_T_hand`` (the paper's Z).  The graph holds:

- the base's odometry: ``BetweenFactorPose3(W(i), W(i + 1), base_i_T_base_i+1)``, the
  user's own factor and keys;
- per image, one reprojection factor of all board corners on (W(i), Z) with the arm's
  pose fixed (``rwhe_graph.graph.add_reprojection_factors`` with ``Keys(x=W(i))``);
- the camera's intrinsics held (any gtsam calibration: Cal3DS2 here).

ISAM2 takes one base place per update.  The start: PnP (``rwhe_graph.vision.solve_pnp``) of
the first place's images and OpenCV's closed form
(``rwhe_graph.estimation.opencv_robot_world_hand_eye``);
each new place starts from the odometry.  The result is checked against the truth: the
camera_T_hand error lies within 3 sigma (ISAM2's marginal covariance) on every axis.

    OPENBLAS_NUM_THREADS=1 python examples/mobile_manipulator.py
"""

import gtsam
import numpy as np
from gtsam.symbol_shorthand import W

import rwhe_graph as rwhe
from rwhe_graph import graph as hand_eye
from rwhe_graph.estimation import opencv_robot_world_hand_eye
from rwhe_graph.model.geometry import invert, make_pose
from rwhe_graph.sim.simulate import RenderConfig, corners_at, rendered, workspace_poses
from rwhe_graph.vision import solve_pnp

PLACES = 8
ARM_POSES = 4
PIXEL_SIGMA = 0.3  # px per coordinate
ODOMETRY_SIGMAS = (np.radians(0.5), 5.0)  # rad, mm per axis


def rotation_about(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return gtsam.Rot3.AxisAngle(gtsam.Point3(*axis), angle).matrix()


def simulate(rng):
    """The truth and the measurements: per place, the odometry leg before it and the
    arm's poses with the corners the camera saw."""
    scene, _ = rendered(RenderConfig(n_stops=3, render_images=False, seed=2))
    X0, (Z,) = scene.mount.truth(scene.ground_truth)
    camera = rwhe.Camera("camera0", scene.cameras[0].image_size,
                         np.asarray(scene.ground_truth["intrinsics"][0]["K"]),
                         np.asarray(scene.ground_truth["intrinsics"][0]["dist"]))
    world_T_bases, legs, views = [X0], [], []
    for i in range(PLACES):
        if i:
            # The base turns a little about its vertical and drives on in its plane.
            step = make_pose(rotation_about(X0[:3, :3].T @ [0, 0, 1.0], rng.uniform(-0.2, 0.2)),
                             rng.uniform(-60, 60, 3) * [1, 1, 0.2])
            world_T_bases.append(world_T_bases[-1] @ step)
            noise = make_pose(rotation_about(rng.normal(size=3), rng.normal(
                scale=ODOMETRY_SIGMAS[0])), rng.normal(scale=ODOMETRY_SIGMAS[1], size=3))
            legs.append(step @ noise)
        stops = []
        while len(stops) < ARM_POSES:
            (hand_T_base,) = workspace_poses(rng, scene.board, world_T_bases[i], [Z], n=1,
                                             max_tilt_deg=40.0, distance=(350.0, 600.0))
            seen = corners_at(scene.board, [camera], world_T_bases[i], [Z], hand_T_base,
                              pixel_noise=PIXEL_SIGMA, rng=rng)
            if camera.name in seen:
                stops.append((hand_T_base, *seen[camera.name]))
        views.append(stops)
    return scene.board, camera, world_T_bases, Z, legs, views


def main(seed: int = 4):
    rng = np.random.default_rng(seed)
    board, camera, world_T_bases, true_Z, legs, views = simulate(rng)
    calibration = hand_eye.calibration_of(camera.K, camera.dist)
    z_key = hand_eye.KEYS.z(0)

    # The start: PnP at the first place, then OpenCV's closed form on its 4 arm poses.
    As = [solve_pnp(board.points[ids], px, camera.K, camera.dist)
          for _, ids, px in views[0]]
    X0, Z0 = opencv_robot_world_hand_eye(As, [B for B, _, _ in views[0]])

    isam = gtsam.ISAM2(gtsam.ISAM2Params())
    odometry_noise = gtsam.noiseModel.Diagonal.Sigmas(
        np.r_[[ODOMETRY_SIGMAS[0]] * 3, [ODOMETRY_SIGMAS[1]] * 3])
    estimate = None
    for i, stops in enumerate(views):
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        keys = hand_eye.Keys(x=W(i))  # this place's X; Z stays the one Z(0)
        if i == 0:
            values.insert(W(0), gtsam.Pose3(X0))
            values.insert(z_key, gtsam.Pose3(Z0))
        else:
            graph.add(gtsam.BetweenFactorPose3(W(i - 1), W(i), gtsam.Pose3(legs[i - 1]),
                                               odometry_noise))
            values.insert(W(i), estimate.atPose3(W(i - 1)).compose(gtsam.Pose3(legs[i - 1])))
        images = [hand_eye.ImageCorners(0, B, px, board.points[ids]) for B, ids, px in stops]
        hand_eye.add_reprojection_factors(graph, images, [calibration], [PIXEL_SIGMA], keys=keys)
        isam.update(graph, values)
        isam.update()  # one more relinearisation step at each place
        estimate = isam.calculateEstimate()

    Z = estimate.atPose3(z_key)
    sigma = np.sqrt(np.diag(isam.marginalCovariance(z_key)))
    error = gtsam.Pose3.Logmap(gtsam.Pose3(true_Z).between(Z))
    base_errors = [np.linalg.norm(estimate.atPose3(W(i)).translation() - X[:3, 3])
                   for i, X in enumerate(world_T_bases)]
    print(f"camera_T_hand error: rotation {np.degrees(np.abs(error[:3])).round(4)} deg,"
          f" translation {np.abs(error[3:]).round(3)} mm")
    print(f"1-sigma (ISAM2):     rotation {np.degrees(sigma[:3]).round(4)} deg,"
          f" translation {sigma[3:].round(3)} mm")
    print(f"base position error per place: {np.round(base_errors, 2)} mm")
    dead_reckoning = X0
    for leg in legs:
        dead_reckoning = dead_reckoning @ leg
    drift = np.linalg.norm(dead_reckoning[:3, 3] - world_T_bases[-1][:3, 3])
    print(f"odometry alone ends {drift:.1f} mm off")
    assert np.all(np.abs(error) < 3 * sigma), (error, sigma)
    return error, sigma, invert(Z.matrix())


if __name__ == "__main__":
    main()

import cv2
import gtsam
import numpy as np
import pytest
from gtsam.utils.numerical_derivative import (numericalDerivative31, numericalDerivative32,
                                              numericalDerivative33)

from factors.reprojection import (intrinsics_vector, make_reprojection_factor,
                                  project_with_jacobians, reprojection_residual)
from factors.rotation import ROTATION_RESIDUALS, make_rotation_factor
from gtsam.utils.numerical_derivative import numericalDerivative21, numericalDerivative22


def _scene(rng):
    """X, Z, B such that the board sits about 500 mm in front of the camera."""
    corners = np.c_[rng.uniform(0, 200, (48, 2)), np.zeros(48)]
    camera_T_world = gtsam.Pose3(gtsam.Rot3.Expmap(rng.normal(scale=0.3, size=3)),
                                 np.array([-100.0, -80.0, 500.0]))
    world_T_base = gtsam.Pose3.Expmap(np.r_[rng.normal(size=3), rng.normal(scale=300, size=3)])
    camera_T_hand = gtsam.Pose3.Expmap(np.r_[rng.normal(size=3), rng.normal(scale=50, size=3)])
    hand_T_base = camera_T_hand.inverse() * camera_T_world * world_T_base
    return corners, world_T_base, camera_T_hand, hand_T_base, camera_T_world


CALIBRATIONS = {
    "Cal3_S2": lambda: gtsam.Cal3_S2(600.0, 605.0, 0.0, 320.0, 240.0),
    "Cal3DS2": lambda: gtsam.Cal3DS2(600.0, 605.0, 0.3, 320.0, 240.0, -0.12, 0.05, 1e-3, -2e-3),
}


@pytest.mark.parametrize("cal_name", sorted(CALIBRATIONS))
@pytest.mark.parametrize("k3", [0.0, 0.02])
def test_jacobians_match_numerical(rng, cal_name, k3):
    for _ in range(3):
        corners, x, z, b, _ = _scene(rng)
        cal = CALIBRATIONS[cal_name]()
        observed = rng.normal(size=(48, 2)) + 300

        def f(x_, z_, c_, b=b, corners=corners, observed=observed):
            return reprojection_residual(x_.matrix(), z_.matrix(), intrinsics_vector(c_),
                                         b.matrix(), corners, observed, k3)

        _, d_x, d_z, d_k = reprojection_residual(x.matrix(), z.matrix(), intrinsics_vector(cal),
                                                 b.matrix(), corners, observed, k3, jacobians=True)
        for numerical, analytic in ((numericalDerivative31, d_x), (numericalDerivative32, d_z),
                                    (numericalDerivative33, d_k[:, :cal.dim()])):
            num = numerical(f, x, z, cal, 1e-6)
            np.testing.assert_allclose(analytic, num, atol=1e-6 * np.abs(num).max())


def test_projection_equals_opencv_and_gtsam(rng):
    corners, _x, _z, _b, camera_T_world = _scene(rng)
    k = np.array([600.0, 605.0, 0.0, 320.0, 240.0, -0.12, 0.05, 1e-3, -2e-3])
    points = corners @ camera_T_world.rotation().matrix().T + camera_T_world.translation()
    for k3 in (0.0, 0.03):
        mine, _, _ = project_with_jacobians(k, points, k3)
        K = np.array([[k[0], 0, k[3]], [0, k[1], k[4]], [0, 0, 1]])
        rvec, _ = cv2.Rodrigues(camera_T_world.rotation().matrix())
        cv, _ = cv2.projectPoints(corners, rvec, camera_T_world.translation(), K,
                                  np.r_[k[5:], k3])
        np.testing.assert_allclose(mine, cv.reshape(-1, 2), atol=1e-9)
    cal = gtsam.Cal3DS2(*k)
    gt = np.array([cal.uncalibrate(p[:2] / p[2]) for p in points])
    np.testing.assert_allclose(project_with_jacobians(k, points)[0], gt, atol=1e-9)


@pytest.mark.parametrize("variable", [False, True])
@pytest.mark.parametrize("cal_name", sorted(CALIBRATIONS))
def test_factor_zero_at_truth_and_linearizes(rng, variable, cal_name):
    corners, x, z, b, camera_T_world = _scene(rng)
    cal = CALIBRATIONS[cal_name]()
    points = corners @ camera_T_world.rotation().matrix().T + camera_T_world.translation()
    observed, _, _ = project_with_jacobians(intrinsics_vector(cal), points)
    values = gtsam.Values()
    values.insert(1, x)
    values.insert(2, z)
    noise = gtsam.noiseModel.Isotropic.Sigma(96, 0.5)
    if variable:
        values.insert(3, cal)
        factor = make_reprojection_factor(noise, 1, 2, b.matrix(), corners, observed,
                                          key_calibration=3)
    else:
        factor = make_reprojection_factor(noise, 1, 2, b.matrix(), corners, observed,
                                          calibration=cal)
    np.testing.assert_allclose(factor.unwhitenedError(values), 0, atol=1e-7)
    jac = factor.linearize(values).jacobian()[0]
    assert jac.shape == (96, 12 + (cal.dim() if variable else 0))


def test_factor_needs_exactly_one_intrinsics_source(rng):
    corners, _x, _z, b, _ = _scene(rng)
    with pytest.raises(ValueError):
        make_reprojection_factor(gtsam.noiseModel.Unit.Create(96), 1, 2, b.matrix(), corners,
                                 np.zeros((48, 2)))


@pytest.mark.parametrize("kind", sorted(ROTATION_RESIDUALS))
def test_rotation_factor_jacobians(rng, kind):
    for _ in range(5):
        x, z, a, b = (gtsam.Rot3.Expmap(rng.normal(size=3)) for _ in range(4))
        fn = ROTATION_RESIDUALS[kind]

        def f(x_, z_, fn=fn, a=a, b=b):
            return fn(x_.matrix(), z_.matrix(), a.matrix(), b.matrix())

        _, d_x, d_z = fn(x.matrix(), z.matrix(), a.matrix(), b.matrix(), jacobians=True)
        np.testing.assert_allclose(d_x, numericalDerivative21(f, x, z), atol=1e-8)
        np.testing.assert_allclose(d_z, numericalDerivative22(f, x, z), atol=1e-8)
        values = gtsam.Values()
        values.insert(1, x)
        values.insert(2, z)
        factor = make_rotation_factor(kind, gtsam.noiseModel.Unit.Create(9), 1, 2, a.matrix(),
                                      b.matrix())
        np.testing.assert_allclose(factor.linearize(values).jacobian()[0], np.hstack([d_x, d_z]),
                                   atol=1e-9)

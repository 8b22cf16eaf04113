import cv2
import gtsam
import numpy as np
import pytest
from gtsam.utils.numerical_derivative import (
    numericalDerivative21,
    numericalDerivative22,
    numericalDerivative31,
    numericalDerivative32,
    numericalDerivative33,
)

from factors.reprojection import (
    intrinsics_vector,
    make_reprojection_factor,
    project_with_jacobians,
    reprojection_residual,
)
from factors.rotation import ROTATION_RESIDUALS, make_rotation_factor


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


@pytest.mark.parametrize("variable", [False, True])
def test_joint_factor_jacobians_against_numerical(rng, variable):
    """The stop's robot pose as a variable: every block (X, Z, B_i[, K]) against central
    differences of the factor's own error."""
    from factor_checks import check_factor_jacobians

    from factors.reprojection import make_joint_reprojection_factor

    for _ in range(3):
        corners, x, z, b, _ = _scene(rng)
        cal = CALIBRATIONS["Cal3DS2"]()
        observed = rng.normal(size=(48, 2)) + 300
        values = gtsam.Values()
        for key, value in ((1, x), (2, z), (3, b)):
            values.insert(key, value)
        noise = gtsam.noiseModel.Isotropic.Sigma(96, 0.5)
        if variable:
            values.insert(4, cal)
            factor = make_joint_reprojection_factor(noise, 1, 2, 3, corners, observed,
                                                    key_calibration=4,
                                                    calibration_type=gtsam.Cal3DS2, k3=0.01)
        else:
            factor = make_joint_reprojection_factor(noise, 1, 2, 3, corners, observed,
                                                    calibration=cal, k3=0.01)
        check_factor_jacobians(factor, values, delta=1e-6, rtol=1e-5)
        # With B held at the same value, the joint factor is the fixed-robot factor.
        fixed = make_reprojection_factor(noise, 1, 2, b.matrix(), corners, observed,
                                         k3=0.01, **({"key_calibration": 4} if variable
                                                     else {"calibration": cal}))
        np.testing.assert_allclose(factor.unwhitenedError(values),
                                   fixed.unwhitenedError(values), atol=1e-12)


def test_reprojection_factor_jacobians_against_numerical(rng):
    from factor_checks import check_factor_jacobians

    corners, x, z, b, _ = _scene(rng)
    values = gtsam.Values()
    values.insert(1, x)
    values.insert(2, z)
    values.insert(3, CALIBRATIONS["Cal3DS2"]())
    factor = make_reprojection_factor(gtsam.noiseModel.Isotropic.Sigma(96, 2.0), 1, 2,
                                      b.matrix(), corners, rng.normal(size=(48, 2)) + 300,
                                      key_calibration=3)
    check_factor_jacobians(factor, values, delta=1e-6, rtol=1e-5)


def test_board_behind_the_camera_is_not_mirrored(rng):
    """Flip the board behind the camera: no finite mirrored residual that LM could fit;
    each point behind costs 2 fx (zero Jacobian), or raises when asked."""
    from factors.reprojection import CheiralityError

    corners, x, z, b, camera_T_world = _scene(rng)
    cal = CALIBRATIONS["Cal3DS2"]()
    points = corners @ camera_T_world.rotation().matrix().T + camera_T_world.translation()
    observed, _, _ = project_with_jacobians(intrinsics_vector(cal), points)
    # Move the camera 1000 mm forward along its axis: the board (about 500 mm) is behind.
    behind_z = gtsam.Pose3(gtsam.Rot3(), np.array([0.0, 0.0, -1000.0])) * z
    values = gtsam.Values()
    values.insert(1, x)
    values.insert(2, behind_z)
    noise = gtsam.noiseModel.Isotropic.Sigma(96, 1.0)
    factor = make_reprojection_factor(noise, 1, 2, b.matrix(), corners, observed, calibration=cal)
    np.testing.assert_allclose(factor.unwhitenedError(values), 2 * cal.fx())
    A, _ = factor.linearize(values).jacobian()
    np.testing.assert_allclose(A, 0.0)
    strict = make_reprojection_factor(noise, 1, 2, b.matrix(), corners, observed,
                                      calibration=cal, cheirality="raise")
    with pytest.raises(CheiralityError):
        reprojection_residual(x.matrix(), behind_z.matrix(), intrinsics_vector(cal),
                              b.matrix(), corners, observed, cheirality="raise")
    with pytest.raises(Exception, match="behind the camera"):
        strict.unwhitenedError(values)

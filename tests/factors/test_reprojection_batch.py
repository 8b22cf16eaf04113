"""The vectorised reprojection (one factor per camera, per-image factors sharing a pass)
against the per-image factor it must equal."""

import gtsam
import numpy as np
import pytest
from factor_checks import check_factor_jacobians

from factors.reprojection import (
    CheiralityError,
    intrinsics_vector,
    make_joint_reprojection_factor,
    make_reprojection_factor,
    reprojection_residual,
)
from factors.reprojection_batch import (
    ImageStack,
    make_camera_reprojection_factor,
    make_shared_joint_reprojection_factors,
    stack_residual,
)

CAL = gtsam.Cal3DS2(600.0, 605.0, 0.3, 320.0, 240.0, -0.12, 0.05, 1e-3, -2e-3)


def _images(rng, n=7, partial=True, behind=None):
    """X, Z and n images: (board points, noisy pixels, B_i); image ``behind`` has its board
    behind the camera."""
    world_T_base = gtsam.Pose3.Expmap(np.r_[rng.normal(size=3), rng.normal(scale=300, size=3)])
    camera_T_hand = gtsam.Pose3.Expmap(np.r_[rng.normal(size=3), rng.normal(scale=50, size=3)])
    images = []
    for i in range(n):
        m = int(rng.integers(12, 40)) if partial and i % 2 else 40
        points = np.c_[rng.uniform(0, 200, (m, 2)), np.zeros(m)]
        depth = -300.0 if i == behind else 500.0
        camera_T_world = gtsam.Pose3(gtsam.Rot3.Expmap(rng.normal(scale=0.3, size=3)),
                                     np.array([-100.0, -80.0, depth]))
        hand_T_base = camera_T_hand.inverse() * camera_T_world * world_T_base
        pixels = rng.normal(scale=2.0, size=(m, 2)) + 300
        images.append((points, pixels, hand_T_base))
    return world_T_base, camera_T_hand, images


@pytest.mark.parametrize("partial", [False, True])
@pytest.mark.parametrize("k3", [0.0, 0.02])
def test_stack_equals_each_image(rng, partial, k3):
    for _ in range(3):
        x, z, images = _images(rng, partial=partial, behind=3)
        stack = ImageStack([im[0] for im in images], [im[1] for im in images])
        robot = np.array([im[2].matrix() for im in images])[stack.order]
        k = intrinsics_vector(CAL)
        out = stack_residual(x.matrix(), z.matrix(), k, robot, stack, k3, jacobians=True,
                             intrinsics=True)
        only, behind = stack_residual(x.matrix(), z.matrix(), k, robot, stack, k3)
        np.testing.assert_array_equal(only, out[0])
        assert behind[stack.place[3]] > 0 and behind.sum() == behind[stack.place[3]]
        for i, (points, pixels, b) in enumerate(images):
            ref = reprojection_residual(x.matrix(), z.matrix(), k, b.matrix(), points, pixels,
                                        k3, jacobians=True)
            rows = stack.image_rows(i)
            for got, want in zip(out[:4], ref):
                np.testing.assert_allclose(got[rows], want, rtol=0,
                                           atol=1e-12 * max(1.0, np.abs(want).max()))


def _values(x, z, robot=(), cal=None):
    values = gtsam.Values()
    values.insert(1, x)
    values.insert(2, z)
    for i, b in enumerate(robot):
        values.insert(10 + i, b)
    if cal is not None:
        values.insert(3, cal)
    return values


@pytest.mark.parametrize("variable", [False, True])
def test_camera_factor_is_the_sum_of_image_factors(rng, variable):
    x, z, images = _images(rng)
    rows = 2 * sum(len(im[0]) for im in images)
    kwargs = {"key_calibration": 3, "calibration_type": gtsam.Cal3DS2} if variable \
        else {"calibration": CAL}
    factor = make_camera_reprojection_factor(
        gtsam.noiseModel.Isotropic.Sigma(rows, 0.7), 1, 2, [im[2].matrix() for im in images],
        [im[0] for im in images], [im[1] for im in images], k3=0.01, **kwargs)
    graph = gtsam.NonlinearFactorGraph()
    for points, pixels, b in images:
        graph.add(make_reprojection_factor(gtsam.noiseModel.Isotropic.Sigma(2 * len(points), 0.7),
                                           1, 2, b.matrix(), points, pixels, k3=0.01, **kwargs))
    values = _values(x, z, cal=CAL if variable else None)
    assert factor.dim() == rows
    np.testing.assert_allclose(factor.error(values), graph.error(values), rtol=1e-12)
    ordering = gtsam.Ordering()
    for key in (1, 2) + ((3,) if variable else ()):
        ordering.push_back(key)
    one = gtsam.GaussianFactorGraph()
    one.push_back(factor.linearize(values))
    np.testing.assert_allclose(one.hessian(ordering)[0],
                               graph.linearize(values).hessian(ordering)[0], rtol=1e-10,
                               atol=1e-9)
    check_factor_jacobians(factor, values, delta=1e-6, rtol=1e-5)


def test_camera_factor_cheirality(rng):
    x, z, images = _images(rng, behind=2)
    args = (gtsam.noiseModel.Isotropic.Sigma(2 * sum(len(im[0]) for im in images), 1.0), 1, 2,
            [im[2].matrix() for im in images], [im[0] for im in images],
            [im[1] for im in images])
    values = _values(x, z)
    error = make_camera_reprojection_factor(*args, calibration=CAL).unwhitenedError(values)
    assert np.sum(error == 2 * CAL.fx()) >= 2 * len(images[2][0])
    with pytest.raises(CheiralityError, match="behind the camera"):
        make_camera_reprojection_factor(*args, calibration=CAL,
                                        cheirality="raise").unwhitenedError(values)
    with pytest.raises(ValueError):
        make_camera_reprojection_factor(*args)


@pytest.mark.parametrize("variable", [False, True])
def test_shared_factors_equal_the_image_factors_in_any_order(rng, variable):
    """Each shared factor linearises as the per-image joint factor does, whichever factor
    gtsam asks first and at whichever values: a factor's error depends on its variables
    only."""
    x, z, images = _images(rng, behind=4)
    kwargs = {"key_calibration": 3, "calibration_type": gtsam.Cal3DS2} if variable \
        else {"calibration": CAL}
    noises = [gtsam.noiseModel.Isotropic.Sigma(2 * len(im[0]), 0.5) for im in images]
    shared = make_shared_joint_reprojection_factors(
        noises, 1, 2, [10 + i for i in range(len(images))], [im[0] for im in images],
        [im[1] for im in images], k3=0.01, **kwargs)
    alone = [make_joint_reprojection_factor(noise, 1, 2, 10 + i, im[0], im[1], k3=0.01,
                                            **kwargs)
             for i, (noise, im) in enumerate(zip(noises, images))]
    base = _values(x, z, [im[2] for im in images], CAL if variable else None)
    moved = base.retract(_delta(rng, base))
    order = rng.permutation(len(images))
    for values in (base, moved, base):
        for i in order:
            for f in (shared[i], alone[i]):
                assert f.keys() == alone[i].keys()
            np.testing.assert_allclose(shared[i].unwhitenedError(values),
                                       alone[i].unwhitenedError(values), atol=1e-9)
            A, b = shared[i].linearize(values).jacobian()
            A0, b0 = alone[i].linearize(values).jacobian()
            np.testing.assert_allclose(A, A0, atol=1e-9)
            np.testing.assert_allclose(b, b0, atol=1e-9)
        # Values that change under one factor only: the others keep their rows.
        changed = gtsam.Values(values)
        changed.update(10 + int(order[0]), values.atPose3(10 + int(order[0])).retract(
            np.full(6, 1e-3)))
        np.testing.assert_allclose(shared[order[0]].unwhitenedError(changed),
                                   alone[order[0]].unwhitenedError(changed), atol=1e-9)
        np.testing.assert_allclose(shared[order[1]].unwhitenedError(changed),
                                   alone[order[1]].unwhitenedError(changed), atol=1e-9)
    check_factor_jacobians(shared[1], base, delta=1e-6, rtol=1e-5)


def _delta(rng, values):
    delta = gtsam.VectorValues()
    for key in values.keys():
        dim = 9 if key == 3 else 6
        delta.insert(key, rng.normal(scale=1e-3, size=dim))
    return delta


def test_shared_factors_solve_as_the_image_factors(rng):
    """The same graph either way: LM ends at the same values."""
    x, z, images = _images(rng, n=10, partial=True)
    truth = _values(x, z, [im[2] for im in images])
    k = intrinsics_vector(CAL)
    pixels = [-reprojection_residual(x.matrix(), z.matrix(), k, b.matrix(), p,
                                     np.zeros((len(p), 2))).reshape(-1, 2)
              + rng.normal(scale=0.3, size=(len(p), 2)) for p, _, b in images]
    graphs = []
    for shared in (False, True):
        graph = gtsam.NonlinearFactorGraph()
        noises = [gtsam.noiseModel.Isotropic.Sigma(2 * len(im[0]), 0.3) for im in images]
        if shared:
            for f in make_shared_joint_reprojection_factors(
                    noises, 1, 2, [10 + i for i in range(len(images))],
                    [im[0] for im in images], pixels, calibration=CAL):
                graph.add(f)
        else:
            for i, (im, px) in enumerate(zip(images, pixels)):
                graph.add(make_joint_reprojection_factor(noises[i], 1, 2, 10 + i, im[0], px,
                                                         calibration=CAL))
        for i, (_, _, b) in enumerate(images):
            graph.add(gtsam.PriorFactorPose3(10 + i, b, gtsam.noiseModel.Isotropic.Sigma(6, 1e-3)))
        graphs.append(graph)
    start = truth.retract(_delta(np.random.default_rng(5), truth))
    results = [gtsam.LevenbergMarquardtOptimizer(g, start).optimize() for g in graphs]
    for key in (1, 2, 10, 15):
        np.testing.assert_allclose(results[0].atPose3(key).matrix(),
                                   results[1].atPose3(key).matrix(), atol=1e-8)


def _camera_factor_args(images, noise):
    return (noise, 1, 2, [im[2].matrix() for im in images], [im[0] for im in images],
            [im[1] for im in images])


def _hessian(factor, values, keys):
    ordering = gtsam.Ordering()
    for key in keys:
        ordering.push_back(key)
    linear = gtsam.GaussianFactorGraph()
    linear.push_back(factor.linearize(values))
    return linear.hessian(ordering)


@pytest.mark.parametrize("calibration", [None, gtsam.Cal3DS2, gtsam.Cal3_S2])
@pytest.mark.parametrize("diagonal", [False, True])
@pytest.mark.parametrize("behind", [None, 2])
def test_reduced_camera_factor_has_the_rows_normal_equations(rng, calibration, diagonal,
                                                             behind):
    """The reduced factor's error and linearised cost are those of the rows (with an image
    behind the camera too), and its gradient is the numerical one of its own error (when
    none is: behind, the residual is 2 fx with zero Jacobian rows, by design)."""
    x, z, images = _images(rng, behind=behind)
    rows = 2 * sum(len(im[0]) for im in images)
    noise = gtsam.noiseModel.Diagonal.Sigmas(rng.uniform(0.5, 2.0, rows)) if diagonal \
        else gtsam.noiseModel.Isotropic.Sigma(rows, 0.7)
    cal = gtsam.Cal3_S2(600.0, 605.0, 0.3, 320.0, 240.0) if calibration is gtsam.Cal3_S2 \
        else CAL
    kwargs = {"key_calibration": 3, "calibration_type": calibration} if calibration \
        else {"calibration": CAL}
    args = _camera_factor_args(images, noise)
    full = make_camera_reprojection_factor(*args, k3=0.01, **kwargs)
    reduced = make_camera_reprojection_factor(*args, k3=0.01, reduced=True, **kwargs)
    values = _values(x, z, cal=cal if calibration else None)
    keys = (1, 2, 3) if calibration else (1, 2)
    p = 12 + (cal.dim() if calibration else 0)
    assert reduced.dim() == p + 1 and list(reduced.keys()) == list(keys)
    np.testing.assert_allclose(reduced.error(values), full.error(values), rtol=1e-12)
    (H, g), (H0, g0) = _hessian(reduced, values, keys), _hessian(full, values, keys)
    np.testing.assert_allclose(H, H0, rtol=0, atol=1e-12 * np.abs(H0).max())
    np.testing.assert_allclose(g, g0, rtol=0, atol=1e-12 * np.abs(g0).max())
    if behind is not None:
        return
    # d error / d delta at 0 is J^T e = -g (gtsam's hessian() gives the information vector).
    step = 1e-7
    numeric = np.empty(p)
    for j in range(p):
        plus, minus = gtsam.VectorValues(), gtsam.VectorValues()
        column = 0
        for key in keys:
            dim = 6 if key != 3 else cal.dim()
            e = np.zeros(dim)
            if column <= j < column + dim:
                e[j - column] = step
            plus.insert(key, e)
            minus.insert(key, -e)
            column += dim
        numeric[j] = (reduced.error(values.retract(plus)) -
                      reduced.error(values.retract(minus))) / (2 * step)
    np.testing.assert_allclose(-g, numeric, rtol=1e-5, atol=1e-6 * np.abs(g).max())


def test_reduced_camera_factor_solves_as_the_rows(rng):
    """gtsam's LM ends at the same X and Z from the reduced factor as from the rows, and
    with all corners of a camera behind it (zero rows) the reduced form still linearises."""
    x, z, images = _images(rng, n=10, partial=True)
    k = intrinsics_vector(CAL)
    images = [(p, -reprojection_residual(x.matrix(), z.matrix(), k, b.matrix(), p,
                                         np.zeros((len(p), 2))).reshape(-1, 2)
               + rng.normal(scale=0.3, size=(len(p), 2)), b) for p, _, b in images]
    rows = 2 * sum(len(im[0]) for im in images)
    start = _values(x, z).retract(_delta(np.random.default_rng(5), _values(x, z)))
    results = []
    for reduced in (False, True):
        graph = gtsam.NonlinearFactorGraph()
        graph.add(make_camera_reprojection_factor(
            *_camera_factor_args(images, gtsam.noiseModel.Isotropic.Sigma(rows, 0.3)),
            calibration=CAL, reduced=reduced))
        results.append(gtsam.LevenbergMarquardtOptimizer(graph, start).optimize())
    for key in (1, 2):
        np.testing.assert_allclose(results[0].atPose3(key).matrix(),
                                   results[1].atPose3(key).matrix(), atol=1e-8)
    flipped = _values(x, gtsam.Pose3(gtsam.Rot3.Rx(np.pi), np.zeros(3)) * z)
    factor = make_camera_reprojection_factor(
        *_camera_factor_args(images, gtsam.noiseModel.Isotropic.Sigma(rows, 0.3)),
        calibration=CAL, reduced=True)
    full = make_camera_reprojection_factor(
        *_camera_factor_args(images, gtsam.noiseModel.Isotropic.Sigma(rows, 0.3)),
        calibration=CAL)
    np.testing.assert_allclose(factor.error(flipped), full.error(flipped), rtol=1e-12)
    A, b = factor.linearize(flipped).jacobian()
    assert np.all(np.isfinite(A)) and np.all(np.isfinite(b))
    np.testing.assert_allclose(0.5 * b @ b, full.error(flipped), rtol=1e-9)


def test_reduced_camera_factor_refuses_what_it_cannot_reduce(rng):
    _, _, images = _images(rng)
    rows = 2 * sum(len(im[0]) for im in images)
    robust = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(1.0),
                                            gtsam.noiseModel.Isotropic.Sigma(rows, 1.0))
    with pytest.raises(ValueError, match="diagonal noise model"):
        make_camera_reprojection_factor(*_camera_factor_args(images, robust), calibration=CAL,
                                        reduced=True)
    with pytest.raises(ValueError, match="calibration_type"):
        make_camera_reprojection_factor(
            *_camera_factor_args(images, gtsam.noiseModel.Isotropic.Sigma(rows, 1.0)),
            key_calibration=3, reduced=True)


def test_shared_pass_error_is_the_sum_of_its_factors(rng):
    """The one-pass error of shared joint factors equals the sum of their errors at any
    values (an image behind the camera and partial views included), and after it the
    factors still linearise as the per-image ones (the pass is refreshed, not reused)."""
    from factors.reprojection_batch import shared_joint_reprojection

    x, z, images = _images(rng, behind=4)
    noises = [gtsam.noiseModel.Isotropic.Sigma(2 * len(im[0]), 0.5 + 0.1 * i)
              for i, im in enumerate(images)]
    shared = shared_joint_reprojection(
        noises, 1, 2, [10 + i for i in range(len(images))], [im[0] for im in images],
        [im[1] for im in images], calibration=CAL, k3=0.01)
    factors, error = shared.factors, shared.error
    base = _values(x, z, [im[2] for im in images])
    for values in (base, base.retract(_delta(rng, base))):
        np.testing.assert_allclose(error(values), sum(f.error(values) for f in factors),
                                   rtol=1e-12)
        alone = make_joint_reprojection_factor(noises[2], 1, 2, 12, images[2][0],
                                               images[2][1], calibration=CAL, k3=0.01)
        A, b = factors[2].linearize(values).jacobian()
        A0, b0 = alone.linearize(values).jacobian()
        np.testing.assert_allclose(A, A0, atol=1e-9)
        np.testing.assert_allclose(b, b0, atol=1e-9)
    robust = [gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(1.0), n)
              for n in noises]
    assert shared_joint_reprojection(robust, 1, 2, [10 + i for i in range(len(images))],
                                     [im[0] for im in images], [im[1] for im in images],
                                     calibration=CAL).error is None


def test_shared_pass_in_pieces_equals_one_piece(rng, monkeypatch):
    """The one-pass error and blocks cut into cache-sized pieces (here a few images
    each) equal the uncut ones, with per-image sigmas and partial views."""
    import factors.reprojection_batch as batch

    x, z, images = _images(rng, n=9, partial=True)
    noises = [gtsam.noiseModel.Isotropic.Sigma(2 * len(im[0]), 0.5 + 0.1 * i)
              for i, im in enumerate(images)]
    args = (noises, 1, 2, [10 + i for i in range(len(images))], [im[0] for im in images],
            [im[1] for im in images])
    kwargs = {"key_calibration": 3, "calibration_type": gtsam.Cal3DS2, "k3": 0.01}
    whole = batch.shared_joint_reprojection(*args, **kwargs)
    monkeypatch.setattr(batch, "CHUNK_CORNERS", 60)
    cut = batch.shared_joint_reprojection(*args, **kwargs)
    values = _values(x, z, [im[2] for im in images], CAL)
    np.testing.assert_allclose(cut.error(values), whole.error(values), rtol=1e-12)
    a, b = whole.blocks(values), cut.blocks(values)
    for name in ("G", "g", "P", "Q", "q", "ad", "ee"):
        np.testing.assert_allclose(getattr(b, name), getattr(a, name), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(b.total, a.total, rtol=1e-12)

"""Reprojection of many images in one vectorised pass: one factor per camera, or per-image
factors that share the pass.

The residual and Jacobians are those of :func:`factors.reprojection.reprojection_residual`
(same chain ``Z_d B_i X^-1``, same lens model, same cheirality rule), computed for every
corner of every image at once, so that the Python cost of a linearisation does not grow
with the number of images:

- :func:`make_camera_reprojection_factor`: one ``CustomFactor`` on (X, Z_d) [and K_d]
  holding all images of one camera whose robot poses are fixed (rp1 / rp2).  Its error is
  the per-image factors' errors one after the other, so a graph of it is the graph of
  those factors.
- :func:`make_shared_joint_reprojection_factors`: one factor per image on (X, Z_d, B_i)
  [and K_d], as :func:`factors.make_joint_reprojection_factor` makes, whose callbacks
  share one evaluation of all images.  The first callback at new values evaluates every
  image; the others find their rows there.  A factor uses those rows only if the values of
  its own variables are bit for bit the ones they were computed from, so each factor's
  error is a function of its own variables, whatever order gtsam calls them in.

Rows: image by image (images with fewer corners first, otherwise in the order given: with
whole boards, the order given), each image's corners in order, u then v (as the per-image
factor); :meth:`ImageStack.image_rows` says where an image's rows are.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from .lie import invert
from .reprojection import (CALIBRATION_READERS, CheiralityError, Lens,
                           _reader_for, intrinsics_vector)


class ImageStack:
    """The constant data of many images: their board points and detected corners.

    Inside, the images are ordered by their corner counts (stable), so that images of
    equal count form runs that one batched product handles; :meth:`image_rows` says where
    an image's rows are.

    Parameters
    ----------
    world_t_corners : list of (m_i, 3) arrays - each image's board points, board frame
    corners_px : list of (m_i, 2) arrays - the detected points, pixels
    """

    def __init__(self, world_t_corners, corners_px):
        points = [np.asarray(p, float).reshape(-1, 3) for p in world_t_corners]
        pixels = [np.asarray(c, float).reshape(-1, 2) for c in corners_px]
        if len(points) != len(pixels) or not points:
            raise ValueError("give the board points and the corners of one or more images")
        if any(len(p) != len(c) for p, c in zip(points, pixels)):
            raise ValueError("each image needs as many corners as board points")
        counts = np.array([len(p) for p in points])
        self.n_images = len(points)
        #: images in the internal order, and each image's place in it
        self.order = np.argsort(counts, kind="stable")
        self.place = np.empty(self.n_images, int)
        self.place[self.order] = np.arange(self.n_images)
        self.counts = counts[self.order]
        #: first corner of each image, internal order (n + 1,)
        self.offsets = np.r_[0, np.cumsum(self.counts)]
        self.points = np.concatenate([points[i] for i in self.order])
        self.corners = np.concatenate([pixels[i] for i in self.order])
        #: runs of equal count: (first image, images, corners each), internal order
        starts = np.flatnonzero(np.r_[True, self.counts[1:] != self.counts[:-1]])
        ends = np.r_[starts[1:], self.n_images]
        self.runs = [(int(a), int(b - a), int(self.counts[a])) for a, b in zip(starts, ends)]
        self.behind_image = np.repeat(np.arange(self.n_images), self.counts)

    @property
    def rows(self) -> int:
        return 2 * len(self.points)

    def image_rows(self, i: int) -> slice:
        """The residual rows of image ``i`` (given order)."""
        j = self.place[i]
        return slice(2 * int(self.offsets[j]), 2 * int(self.offsets[j + 1]))

    def per_image(self, i: int, rows: np.ndarray) -> np.ndarray:
        """(n_i, ...) rows of image ``i`` out of per-corner rows in the internal order."""
        j = self.place[i]
        return rows[self.offsets[j]:self.offsets[j + 1]]

    def rotate(self, per_image: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """``rows[r] @ per_image[image of r]`` for (M, d) or (2M, d) ``rows`` (per corner,
        or per residual row) and (n, d, d) matrices (internal order), one batched product
        per run of images of equal count."""
        d = per_image.shape[-1]
        per_corner = len(rows) // len(self.points)
        if len(self.runs) == 1:
            return (rows.reshape(self.n_images, -1, d) @ per_image).reshape(rows.shape)
        out = np.empty_like(rows)
        for first, n, _ in self.runs:
            a = per_corner * self.offsets[first]
            b = per_corner * self.offsets[first + n]
            out[a:b] = (rows[a:b].reshape(n, -1, d) @ per_image[first:first + n]) \
                .reshape(rows[a:b].shape)
        return out

    def chunks(self, max_corners: int) -> list[tuple[slice, ImageStack]]:
        """The images (internal order) cut into consecutive pieces of about
        ``max_corners`` corners (:func:`pieces`), each as (its slice of the internal
        order, its own stack, whose internal order is the same)."""
        return [(slice(images.start, images.stop), ImageStack(
            [self.points[self.offsets[i]:self.offsets[i + 1]] for i in images],
            [self.corners[self.offsets[i]:self.offsets[i + 1]] for i in images]))
            for images in pieces(self.counts, max_corners)]

    def repeat(self, per_image: np.ndarray) -> np.ndarray:
        """(M, ...) each image's value for each of its corners (internal order)."""
        return np.repeat(per_image, self.counts, axis=0)


def pieces(counts, max_corners: int) -> list[range]:
    """Consecutive images (of ``counts`` corners each) cut into pieces of about
    ``max_corners`` corners, each of at least one image: batched work per piece stays in
    cache (:data:`CHUNK_CORNERS`)."""
    out, first, total = [], 0, 0
    for j, count in enumerate(counts):
        total += int(count)
        if total >= max_corners or j == len(counts) - 1:
            out.append(range(first, j + 1))
            first, total = j + 1, 0
    return out


def _adjoints(poses: np.ndarray) -> np.ndarray:
    """(n, 6, 6) gtsam adjoint maps [[R, 0], [[t]x R, R]] of (n, 4, 4) poses."""
    R, t = poses[:, :3, :3], poses[:, :3, 3]
    out = np.zeros((len(poses), 6, 6))
    out[:, :3, :3] = R
    out[:, 3:, 3:] = R
    skew = np.zeros((len(poses), 3, 3))
    skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -t[:, 2], t[:, 1], -t[:, 0]
    skew[:, 1, 0], skew[:, 2, 0], skew[:, 2, 1] = t[:, 2], -t[:, 1], t[:, 0]
    out[:, 3:, :3] = skew @ R
    return out


def stack_residual(world_T_base, camera_T_hand, k, hand_T_bases, stack: ImageStack, k3=0.0,
                   jacobians=False, intrinsics=False):
    """Every image's ``x_ij - project(K, Z B_i X^-1 P_j)`` at once.

    Parameters
    ----------
    world_T_base, camera_T_hand : (4, 4) X and Z (dataset units)
    k : (9,) intrinsics [fx, fy, s, u0, v0, k1, k2, p1, p2]; k3 : OpenCV's k3 (fixed)
    hand_T_bases : (n, 4, 4) each image's robot pose B_i, in the stack's internal order
        (``given[stack.order]``)
    stack : the images' points and corners
    jacobians : also the Jacobians; intrinsics : with them, d/dk as well

    Returns
    -------
    residual (2M,); with ``jacobians`` d/dX (2M, 6), d/dZ (2M, 6), d/dk (2M, 9) or None;
    and always the points behind the camera per image (n,) (their residual is 2 fx, their
    Jacobian rows 0: the per-image factor's "penalize" rule).  Rows and counts are in the
    stack's internal order (:meth:`ImageStack.image_rows`).

    The Jacobians come from the one of a perturbation of each image's chain
    ``C_i = Z B_i X^-1`` in the camera frame, J_c: Z Exp(xi) B X^-1 = Exp(Ad_Z xi) C and
    Z B (X Exp(xi))^-1 = Exp(-Ad_ZB xi) C, so d/dZ = J_c Ad_Z and d/dX = -J_c Ad_(Z B_i).
    """
    out = _camera_terms(world_T_base, camera_T_hand, k, hand_T_bases, stack, k3, jacobians,
                        intrinsics)
    if not jacobians:
        return out[0], out[-1]
    residual, J_c, d_k, behind_counts = out
    d_z = J_c @ _adjoints(camera_T_hand[None])[0]
    d_b = stack.rotate(_adjoints(camera_T_hand @ np.asarray(hand_T_bases)), J_c)
    return residual, np.negative(d_b, out=d_b), d_z, d_k, behind_counts


def _camera_terms(world_T_base, camera_T_hand, k, hand_T_bases, stack, k3, jacobians,
                  intrinsics):
    """stack_residual's residual, behind counts and, with ``jacobians``, the Jacobian J_c
    (2M, 6) by a left perturbation of each image's camera and d/dk (or None)."""
    camera_T_world = camera_T_hand @ np.asarray(hand_T_bases) @ invert(world_T_base)
    R_c = np.ascontiguousarray(camera_T_world[:, :3, :3].transpose(0, 2, 1))
    cam = stack.rotate(R_c, stack.points) + stack.repeat(camera_T_world[:, :3, 3])
    X, Y, Z = np.ascontiguousarray(cam.T)  # elementwise work on contiguous columns
    behind = Z <= 0
    any_behind = bool(behind.any())
    inv_z = 1 / Z
    x, y = X * inv_z, Y * inv_z
    lens = Lens(k, x, y, k3)
    residual = np.subtract(stack.corners, lens.pixels_into(np.empty((len(x), 2))))
    if any_behind:
        residual[behind] = 2.0 * k[0]
    behind_counts = np.bincount(stack.behind_image[behind], minlength=stack.n_images) \
        if any_behind else np.zeros(stack.n_images, int)
    residual = residual.reshape(-1)
    if not jacobians:
        return residual, behind_counts
    m = len(x)
    xx, yy, xy = lens.xx, lens.yy, lens.xy
    a00, a01, a10, a11 = lens.by_normalised()
    # A pixel row's derivative by the normalised point (x, y) is (a, b); by the camera
    # point p = Z (x, y, 1) it is (a, b, -(a x + b y)) / Z.  The residual's by a left
    # perturbation of the camera (p -> p + w x p + v) is [cross(d, p), -d] for that
    # row d, whose rotation part reduces to the entries below (Z cancels).
    J_c = np.empty((m, 2, 6))
    for row, (a, b) in enumerate(((a00, a01), (a10, a11))):
        J_c[:, row, 0] = b + b * yy + a * xy
        J_c[:, row, 1] = -(a + a * xx + b * xy)
        J_c[:, row, 2] = a * y - b * x
        J_c[:, row, 3] = -a * inv_z
        J_c[:, row, 4] = -b * inv_z
        J_c[:, row, 5] = (a * x + b * y) * inv_z
    if any_behind:
        J_c[behind] = 0.0
    d_k = None
    if intrinsics:
        d_k = lens.by_intrinsics(-1.0)
        if any_behind:
            d_k[behind] = 0.0
        d_k = d_k.reshape(-1, 9)
    return residual, J_c.reshape(-1, 6), d_k, behind_counts


@dataclass
class ImageBlocks:
    """Per image (the stack's internal order), the whitened normal-equation pieces of its
    rows J_c,i [-Ad_i, Ad_Z, (+Ad_i for its robot pose), d_k,i] with Ad_i = Ad(Z B_i):
    G = J_c^T J_c (n, 6, 6), g = J_c^T e (n, 6), P = d_k^T J_c (n, 9, 6), Q = d_k^T d_k
    (n, 9, 9), q = d_k^T e (n, 9) (the last three None without intrinsics), ad = Ad_i
    (n, 6, 6), ad_z = Ad_Z (6, 6), e^T e in all and per image (n,), and the points
    behind the camera per image."""

    G: np.ndarray
    g: np.ndarray
    P: np.ndarray | None
    Q: np.ndarray | None
    q: np.ndarray | None
    ad: np.ndarray
    ad_z: np.ndarray
    total: float
    behind: np.ndarray
    ee: np.ndarray

    @classmethod
    def concatenate(cls, parts: list[ImageBlocks]) -> ImageBlocks:
        """One set of blocks from those of consecutive pieces of a stack (same Z)."""
        if len(parts) == 1:
            return parts[0]
        return cls(*[None if getattr(parts[0], name) is None else
                     np.concatenate([getattr(b, name) for b in parts])
                     for name in ("G", "g", "P", "Q", "q", "ad")],
                   parts[0].ad_z, sum(b.total for b in parts),
                   np.concatenate([b.behind for b in parts]),
                   np.concatenate([b.ee for b in parts]))

    def normal_form(self) -> tuple[np.ndarray, np.ndarray]:
        """Each image's joint-factor normal equations over its keys [X, Z, B_i (, K)]:
        (J^T J (n, p, p), J^T e (n, p)), J = J_c [-Ad_i, Ad_Z, Ad_i, d_k]."""
        G, ad, ad_z = self.G, self.ad, self.ad_z
        k = 0 if self.P is None else self.P.shape[1]
        n = len(G)
        N, Je = np.empty((n, 18 + k, 18 + k)), np.empty((n, 18 + k))
        G_ad = G @ ad
        L = ad.transpose(0, 2, 1) @ G_ad  # Ad^T G Ad
        XZ = -(ad.transpose(0, 2, 1) @ G) @ ad_z
        ZB = ad_z.T @ G_ad
        N[:, :6, :6], N[:, 12:18, 12:18], N[:, :6, 12:18] = L, L, -L
        N[:, 6:12, 6:12] = ad_z.T @ G @ ad_z
        N[:, :6, 6:12], N[:, 6:12, 12:18] = XZ, ZB
        adT_g = (ad.transpose(0, 2, 1) @ self.g[..., None])[..., 0]
        Je[:, :6], Je[:, 6:12], Je[:, 12:18] = -adT_g, self.g @ ad_z, adT_g
        if k:
            P_ad = self.P @ ad
            N[:, 18:, :6], N[:, 18:, 6:12], N[:, 18:, 12:18] = -P_ad, self.P @ ad_z, P_ad
            N[:, 18:, 18:] = self.Q
            Je[:, 18:] = self.q
            N[:, :18, 18:] = N[:, 18:, :18].transpose(0, 2, 1)
        N[:, 6:12, :6] = XZ.transpose(0, 2, 1)
        N[:, 12:18, :6] = -L.transpose(0, 2, 1)
        N[:, 12:18, 6:12] = ZB.transpose(0, 2, 1)
        return N, Je


def image_blocks(world_T_base, camera_T_hand, k, hand_T_bases, stack: ImageStack, k3=0.0,
                 intrinsics=False, scale=1.0) -> ImageBlocks:
    """:class:`ImageBlocks` of :func:`stack_residual`'s rows times ``scale`` (a number, or
    one per row), without forming J: one batched product per run of equal-count images."""
    e, J_c, d_k, behind = _camera_terms(world_T_base, camera_T_hand, k, hand_T_bases, stack,
                                        k3, True, intrinsics)
    uniform = np.ndim(scale) == 0  # scale the sums, not the rows
    if not uniform:
        rows = np.reshape(scale, (-1, 1))
        e, J_c = e * rows[:, 0], J_c * rows
        d_k = None if d_k is None else d_k * rows
    n = stack.n_images
    G, g, ee = np.empty((n, 6, 6)), np.empty((n, 6)), np.empty(n)
    P, Q, q = (np.empty((n, 9, 6)), np.empty((n, 9, 9)), np.empty((n, 9))) if intrinsics \
        else (None, None, None)
    for first, count, corners in stack.runs:
        a, b = 2 * stack.offsets[first], 2 * stack.offsets[first + count]
        block = J_c[a:b].reshape(count, 2 * corners, 6)
        blockT = block.transpose(0, 2, 1)
        here = slice(first, first + count)
        rows_e = e[a:b].reshape(count, -1, 1)
        G[here] = blockT @ block
        g[here] = (blockT @ rows_e)[..., 0]
        ee[here] = np.einsum("nri,nri->n", rows_e, rows_e)
        if intrinsics:
            kT = d_k[a:b].reshape(count, -1, 9).transpose(0, 2, 1)
            P[here] = kT @ block
            Q[here] = kT @ kT.transpose(0, 2, 1)
            q[here] = (kT @ rows_e)[..., 0]
    total = float(e @ e)
    if uniform:
        s2 = float(scale) ** 2
        G *= s2
        g *= s2
        ee *= s2
        total *= s2
        if intrinsics:
            P *= s2
            Q *= s2
            q *= s2
    return ImageBlocks(G, g, P, Q, q, _adjoints(camera_T_hand @ np.asarray(hand_T_bases)),
                       _adjoints(camera_T_hand[None])[0], total, behind, ee)


def stack_normal_equations(world_T_base, camera_T_hand, k, hand_T_bases, stack: ImageStack,
                           k3=0.0, intrinsics=False, scale=1.0):
    """The normal equations of :func:`stack_residual`'s rows times ``scale`` (a number, or
    one per row): (J^T J (p, p), J^T e (p,), e^T e, behind counts (n,)) over
    [X, Z] (p = 12) or [X, Z, k] (p = 21), without forming J.

    Each image's rows are J_c,i [-Ad_(Z B_i), Ad_Z, ...], so per image only J_c,i^T J_c,i
    (6 x 6) is needed (:func:`image_blocks`).
    """
    blocks = image_blocks(world_T_base, camera_T_hand, k, hand_T_bases, stack, k3,
                          intrinsics, scale)
    G, g, P, ad, ad_z = blocks.G, blocks.g, blocks.P, blocks.ad, blocks.ad_z
    adT_G = ad.transpose(0, 2, 1) @ G
    p = 21 if intrinsics else 12
    information, gradient = np.empty((p, p)), np.empty(p)
    # Sums over images of 6 x 6 products as one product of stacked blocks.
    information[:6, :6] = adT_G.transpose(1, 0, 2).reshape(6, -1) @ ad.reshape(-1, 6)
    information[:6, 6:12] = -adT_G.sum(0) @ ad_z
    information[6:12, 6:12] = ad_z.T @ G.sum(0) @ ad_z
    gradient[:6] = -(ad.reshape(-1, 6).T @ g.reshape(-1))
    gradient[6:12] = ad_z.T @ g.sum(0)
    if intrinsics:
        information[12:, :6] = -(P.transpose(1, 0, 2).reshape(9, -1) @ ad.reshape(-1, 6))
        information[12:, 6:12] = P.sum(0) @ ad_z
        information[12:, 12:] = blocks.Q.sum(0)
        gradient[12:] = blocks.q.sum(0)
        information[:12, 12:] = information[12:, :12].T
    information[6:12, :6] = information[:6, 6:12].T
    return information, gradient, blocks.total, blocks.behind


def _check_calibration(calibration, key_calibration, cheirality):
    if (calibration is None) == (key_calibration is None):
        raise ValueError("pass exactly one of calibration (fixed) or key_calibration (variable)")
    if cheirality not in ("penalize", "raise"):
        raise ValueError(f"cheirality must be 'penalize' or 'raise', got {cheirality!r}")


class _Intrinsics:
    """Reads a camera's intrinsics vector from Values (or holds fixed ones)."""

    def __init__(self, calibration, key_calibration, calibration_type):
        self.key = key_calibration
        self.fixed = None if calibration is None else intrinsics_vector(calibration)
        self.reader = None if calibration_type is None else CALIBRATION_READERS[calibration_type]

    def read(self, values):
        """(k (9,), dim of the variable: 0 when fixed)."""
        if self.fixed is not None:
            return self.fixed, 0
        if self.reader is None:
            self.reader = _reader_for(values, self.key)
        calibration = self.reader(values, self.key)
        return intrinsics_vector(calibration), calibration.dim()


def _raise_behind(count: int) -> None:
    raise CheiralityError(f"{int(count)} board points lie behind the camera")


def make_camera_reprojection_factor(noise, key_world_T_base, key_camera_T_hand, hand_T_bases,
                                    world_t_corners, corners_px, calibration=None,
                                    key_calibration=None, k3: float = 0.0,
                                    calibration_type=None,
                                    cheirality: str = "penalize",
                                    reduced: bool = False) -> gtsam.CustomFactor:
    """All images of one camera, robot poses fixed, in one factor on (X, Z) [and K].

    Parameters
    ----------
    noise : gtsam noise model of dimension 2 * (all corners) (pixels), e.g. isotropic
    key_world_T_base, key_camera_T_hand : keys of the Pose3 variables X and Z
    hand_T_bases : list of (4, 4) - each image's robot pose B_i (dataset units)
    world_t_corners : list of (m_i, 3) - each image's board points, board frame
    corners_px : list of (m_i, 2) - each image's detected points, pixels
    calibration, key_calibration, k3, calibration_type, cheirality : as for
        :func:`factors.make_reprojection_factor`
    reduced : return the rows' square-root information form instead of the rows
        (:func:`square_root_form` of :func:`stack_normal_equations`): p + 1 rows for p
        unknowns instead of two per corner, the
        same error and the same linearised cost, so gtsam's optimizer moves the same way
        but handles a (p + 1) x p Jacobian instead of one with two rows per corner.
        Needs a diagonal ``noise`` (whitened inside; the factor's own model is unit) and,
        with ``key_calibration``, its ``calibration_type``.  Not for clustered covariances
        or robust kernels, which need the rows.

    The error is the per-image factors' errors one after the other (image, corner, u/v).
    """
    _check_calibration(calibration, key_calibration, cheirality)
    stack = ImageStack(world_t_corners, corners_px)
    robot = np.array([np.asarray(b, float) for b in hand_T_bases])
    if robot.shape != (stack.n_images, 4, 4):
        raise ValueError("give one (4, 4) robot pose per image")
    robot = robot[stack.order]
    intrinsics = _Intrinsics(calibration, key_calibration, calibration_type)
    keys = [key_world_T_base, key_camera_T_hand] + \
        ([key_calibration] if key_calibration is not None else [])

    def inputs(values):
        k, dim = intrinsics.read(values)
        return values.atPose3(keys[0]).matrix(), values.atPose3(keys[1]).matrix(), k, dim

    def check(behind):
        if cheirality == "raise" and behind.any():
            _raise_behind(behind.sum())

    def error(this, values, H):
        world_T_base, camera_T_hand, k, dim = inputs(values)
        out = stack_residual(world_T_base, camera_T_hand, k, robot, stack, k3,
                             jacobians=H is not None, intrinsics=dim > 0)
        check(out[-1])
        if H is None:
            return out[0]
        residual, d_x, d_z, d_k, _ = out
        H[0] = d_x
        H[1] = d_z
        if dim:
            H[2] = d_k[:, :dim]
        return residual

    if not reduced:
        return gtsam.CustomFactor(noise, keys, error)
    if not isinstance(noise, gtsam.noiseModel.Diagonal):
        raise ValueError("a reduced factor needs a diagonal noise model (it whitens inside),"
                         f" got {type(noise).__name__}")
    sigmas = noise.sigmas()
    scale = 1.0 / sigmas[0] if np.all(sigmas == sigmas[0]) else 1.0 / sigmas
    p = 12 + _calibration_dim(key_calibration, calibration_type)

    def reduced_error(this, values, H):
        world_T_base, camera_T_hand, k, dim = inputs(values)
        if H is None:
            residual, behind = stack_residual(world_T_base, camera_T_hand, k, robot, stack,
                                              k3)
            check(behind)
            out = np.zeros(p + 1)
            out[p] = np.linalg.norm(residual * scale)
            return out
        information, gradient, total, behind = stack_normal_equations(
            world_T_base, camera_T_hand, k, robot, stack, k3, intrinsics=dim > 0, scale=scale)
        check(behind)
        r, R = square_root_form(information[:p, :p], gradient[:p], total)
        H[0], H[1] = R[:, :6], R[:, 6:12]
        if dim:
            H[2] = R[:, 12:]
        return r

    return gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(p + 1), keys, reduced_error)


def _calibration_dim(key_calibration, calibration_type) -> int:
    if key_calibration is None:
        return 0
    if calibration_type is None:
        raise ValueError("a reduced factor with key_calibration needs its calibration_type")
    return calibration_type.Dim()


def square_root_form(information: np.ndarray, gradient: np.ndarray, total: float):
    """(r (p + 1,), R (p + 1, p)) with ``|R d + r|^2 = |J d + e|^2`` for every d, from the
    normal equations J^T J, J^T e and e^T e of rows e, J: R's first p rows are the Cholesky
    factor of J^T J, r's the gradient through it, and the last holds the part of e that no
    step reaches.

    A rank-deficient J^T J (a camera whose points all lie behind it has zero rows) falls
    back to its eigen-decomposition, which keeps the same identity.
    """
    p = len(gradient)
    R = np.zeros((p + 1, p))
    try:
        lower = np.linalg.cholesky(information)
        R[:p] = lower.T
        reach = np.linalg.solve(lower, gradient)
    except np.linalg.LinAlgError:
        w, V = np.linalg.eigh(information)
        keep = w > max(w[-1], 0.0) * 1e-13
        root = np.sqrt(np.where(keep, w, 1.0))
        R[:p] = np.where(keep, root, 0.0)[:, None] * V.T
        reach = np.where(keep, V.T @ gradient / root, 0.0)
    r = np.empty(p + 1)
    r[:p] = reach
    r[p] = np.sqrt(max(total - reach @ reach, 0.0))
    return r, R


class _SharedPass:
    """The last evaluation of every image of one camera, and the inputs it came from."""

    #: A miss refreshes every image only if at least this share of the factors used the
    #: last refresh; otherwise the factor is evaluated alone (a caller that visits a few
    #: factors at changing values, as an incremental solver may, stays O(1) per factor).
    MIN_SHARE = 0.25

    def __init__(self, stack, key_world_T_base, key_camera_T_hand, keys_hand_T_base,
                 intrinsics, k3, cheirality):
        self.stack = stack
        self.cheirality = cheirality
        self.key_x, self.key_z = key_world_T_base, key_camera_T_hand
        #: the robot pose keys in the stack's internal order
        self.keys_b = [keys_hand_T_base[i] for i in stack.order]
        self.intrinsics = intrinsics
        self.k3 = k3
        self.inputs = None  # per image: bytes of (X, Z, B_i, k)
        self.out = None
        self.jacobians = False
        self.uses = 0

    def inputs_of(self, world_T_base, camera_T_hand, hand_T_base, k) -> bytes:
        return world_T_base.tobytes() + camera_T_hand.tobytes() + hand_T_base.tobytes() \
            + k.tobytes()

    def evaluate(self, i, values, H, world_T_base, camera_T_hand, hand_T_base, k, dim):
        """(residual rows, d/dX, d/dZ, d/dk or None, behind count) of image ``i``."""
        key = self.inputs_of(world_T_base, camera_T_hand, hand_T_base, k)
        jac = H is not None
        if self.inputs is not None and self.inputs[i] == key and (self.jacobians or not jac):
            self.uses += 1
            return self._rows(i, jac)
        if self.inputs is None or self.uses >= self.MIN_SHARE * self.stack.n_images:
            self._refresh(values, jac, dim)
            if self.inputs[i] == key:
                self.uses = 1
                return self._rows(i, jac)
        return self._alone(i, jac, world_T_base, camera_T_hand, hand_T_base, k, dim)

    def _refresh(self, values, jac, dim):
        """Evaluate every image at ``values`` (with Jacobians: ``jac``) and keep it."""
        world_T_base = values.atPose3(self.key_x).matrix()
        camera_T_hand = values.atPose3(self.key_z).matrix()
        k, _ = self.intrinsics.read(values)
        robot = np.array([values.atPose3(b).matrix() for b in self.keys_b])
        self.out = stack_residual(world_T_base, camera_T_hand, k, robot, self.stack, self.k3,
                                  jacobians=jac, intrinsics=jac and dim > 0)
        self.jacobians = jac
        common = world_T_base.tobytes() + camera_T_hand.tobytes()
        tail = k.tobytes()
        inputs = [common + b.tobytes() + tail for b in robot]
        self.inputs = [inputs[j] for j in self.stack.place]
        self.uses = 0

    def _rows(self, i, jac):
        rows = self.stack.image_rows(i)
        behind = self.out[-1][self.stack.place[i]]
        if not jac:
            return self.out[0][rows], None, None, None, behind
        residual, d_x, d_z, d_k, _ = self.out
        return (residual[rows], d_x[rows], d_z[rows], None if d_k is None else d_k[rows],
                behind)

    def _alone(self, i, jac, world_T_base, camera_T_hand, hand_T_base, k, dim):
        one = ImageStack([self.stack.per_image(i, self.stack.points)],
                         [self.stack.per_image(i, self.stack.corners)])
        out = stack_residual(world_T_base, camera_T_hand, k, hand_T_base[None], one, self.k3,
                             jacobians=jac, intrinsics=jac and dim > 0)
        if not jac:
            return out[0], None, None, None, out[-1][0]
        return out[0], out[1], out[2], out[3], out[-1][0]


def make_shared_joint_reprojection_factors(noises, key_world_T_base, key_camera_T_hand,
                                           keys_hand_T_base, world_t_corners, corners_px,
                                           calibration=None, key_calibration=None,
                                           k3: float = 0.0, calibration_type=None,
                                           cheirality: str = "penalize"
                                           ) -> list[gtsam.CustomFactor]:
    """One factor per image of one camera on (X, Z, B_i) [and K], evaluated together.

    Parameters
    ----------
    noises : one noise model per image (dimension 2 m_i), or one for all
    key_world_T_base, key_camera_T_hand : keys of X and of this camera's Z
    keys_hand_T_base : per image, the key of its stop's Pose3 B_i
    world_t_corners, corners_px : per image, (m_i, 3) board points and (m_i, 2) pixels
    calibration, key_calibration, k3, calibration_type, cheirality : as for
        :func:`factors.make_joint_reprojection_factor`

    Each factor is the one :func:`factors.make_joint_reprojection_factor` makes for its
    image (the same error and Jacobians); see the module docstring for how they share.
    """
    return shared_joint_reprojection(noises, key_world_T_base, key_camera_T_hand,
                                     keys_hand_T_base, world_t_corners, corners_px,
                                     calibration, key_calibration, k3, calibration_type,
                                     cheirality).factors


@dataclass
class SharedImages:
    """One camera's shared joint reprojection factors and what a solver can ask of their
    pass as a whole (see :func:`shared_joint_reprojection`).

    factors : the per-image factors, in the order given
    error : ``error(values) -> float``, the sum of their errors; None when a noise model
        is not isotropic (a robust kernel's loss is per factor)
    blocks : ``blocks(values) -> ImageBlocks`` (stack's internal order), None likewise
    keys_b : each image's robot pose key, in the stack's internal order
    key_x, key_z, key_k : the keys of X, Z and the calibration (None when fixed)
    order : the stack's internal order (each internal image's index in the order given)
    rows : each image's residual rows, internal order
    """

    factors: list
    error: object
    blocks: object
    keys_b: list[int]
    key_x: int
    key_z: int
    key_k: int | None
    order: np.ndarray
    rows: np.ndarray


#: Corners per batched piece of images (the joint's one-pass evaluations, the per-view
#: blocks, the metrics' passes): about 0.5 MB per per-corner array, so that the work
#: stays in cache (at 48,000 corners in one piece a pass took 30% longer per corner than
#: at 14,000).
CHUNK_CORNERS = 4096


def shared_joint_reprojection(noises, key_world_T_base, key_camera_T_hand, keys_hand_T_base,
                              world_t_corners, corners_px, calibration=None,
                              key_calibration=None, k3: float = 0.0, calibration_type=None,
                              cheirality: str = "penalize"):
    """As :func:`make_shared_joint_reprojection_factors`, with the sum of those factors'
    errors and their whitened normal-equation blocks as functions of Values (one
    vectorised pass each, no callback per image): a :class:`SharedImages`.
    ``error(values)`` equals ``sum(f.error(values))``; ``blocks(values)`` the pieces of
    ``sum(J_f^T J_f)`` and ``sum(J_f^T e_f)``.
    """
    _check_calibration(calibration, key_calibration, cheirality)
    stack = ImageStack(world_t_corners, corners_px)
    keys_b = [int(b) for b in keys_hand_T_base]
    if len(keys_b) != stack.n_images:
        raise ValueError("give one robot pose key per image")
    if not isinstance(noises, (list, tuple)):
        noises = [noises] * stack.n_images
    intrinsics = _Intrinsics(calibration, key_calibration, calibration_type)
    shared = _SharedPass(stack, key_world_T_base, key_camera_T_hand, keys_b, intrinsics, k3,
                         cheirality)
    factors = []
    for i, key_b in enumerate(keys_b):
        keys = [key_world_T_base, key_camera_T_hand, key_b] + \
            ([key_calibration] if key_calibration is not None else [])
        factors.append(gtsam.CustomFactor(noises[i], keys, _shared_error(shared, i, keys)))
    out = SharedImages(factors, None, None, shared.keys_b, key_world_T_base,
                       key_camera_T_hand, key_calibration, stack.order, 2 * stack.counts)
    if not all(isinstance(n, gtsam.noiseModel.Isotropic) for n in noises):
        return out
    # Per piece of the stack (cache-sized), its images' 1 / sigma per row (a number when
    # they share one).
    image_scale = 1.0 / np.array([noises[i].sigma() for i in stack.order])
    pieces = []
    for images, sub in stack.chunks(CHUNK_CORNERS):
        scale = image_scale[images]
        pieces.append((images, sub, float(scale[0]) if np.all(scale == scale[0])
                       else np.repeat(scale, 2 * sub.counts)))

    def inputs(values):
        k, dim = intrinsics.read(values)
        robot = np.array([values.atPose3(b).matrix() for b in shared.keys_b])
        return (values.atPose3(key_world_T_base).matrix(),
                values.atPose3(key_camera_T_hand).matrix(), k, dim, robot)

    def error(values) -> float:
        world_T_base, camera_T_hand, k, _, robot = inputs(values)
        total, behind = 0.0, 0
        for images, sub, scale in pieces:
            residual, out = stack_residual(world_T_base, camera_T_hand, k, robot[images], sub,
                                           k3)
            whitened = residual * scale
            total += float(whitened @ whitened)
            behind += int(out.sum())
        if cheirality == "raise" and behind:
            _raise_behind(behind)
        return 0.5 * total

    def blocks(values) -> ImageBlocks:
        world_T_base, camera_T_hand, k, dim, robot = inputs(values)
        out = ImageBlocks.concatenate([
            image_blocks(world_T_base, camera_T_hand, k, robot[images], sub, k3,
                         intrinsics=dim > 0, scale=scale) for images, sub, scale in pieces])
        if cheirality == "raise" and out.behind.any():
            _raise_behind(out.behind.sum())
        if dim and dim < 9:  # Cal3_S2: its 5 parameters
            out.P, out.Q, out.q = out.P[:, :dim], out.Q[:, :dim, :dim], out.q[:, :dim]
        return out

    out.error, out.blocks = error, blocks
    return out


def _shared_error(shared: _SharedPass, i: int, keys: list[int]):
    variable_k = len(keys) == 4

    def error(this, values, H):
        world_T_base = values.atPose3(keys[0]).matrix()
        camera_T_hand = values.atPose3(keys[1]).matrix()
        hand_T_base = values.atPose3(keys[2]).matrix()
        k, dim = shared.intrinsics.read(values)
        residual, d_x, d_z, d_k, behind = shared.evaluate(i, values, H, world_T_base,
                                                          camera_T_hand, hand_T_base, k, dim)
        if behind and shared.cheirality == "raise":
            _raise_behind(behind)
        if H is not None:
            H[0] = d_x
            H[1] = d_z
            # B Exp(xi) moves a point in the hand frame exactly as X Exp(-xi) does.
            H[2] = -d_x
            if variable_k and dim:
                H[3] = d_k[:, :dim]
        return residual

    return error


__all__ = ["ImageStack", "stack_residual", "make_camera_reprojection_factor",
           "square_root_form", "stack_normal_equations",
           "make_shared_joint_reprojection_factors", "shared_joint_reprojection",
           "SharedImages", "ImageBlocks", "image_blocks"]

"""Many images' reprojection in one vectorised pass: the stacked images, their residuals
and Jacobians, and their whitened normal-equation blocks.

The residual and Jacobians are those of :func:`factors.reprojection.reprojection_residual`
(same chain ``Z_d B_i X^-1``, same lens model, same cheirality rule), computed for every
corner of every image at once, so that the Python cost of a linearisation does not grow
with the number of images.  The gtsam factors built on them: :mod:`factors.reprojection_batch`.

Rows: image by image (images with fewer corners first, otherwise in the order given: with
whole boards, the order given), each image's corners in order, u then v (as the per-image
factor); :meth:`ImageStack.image_rows` says where an image's rows are.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .lie import invert
from .reprojection import Lens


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
    cache (:data:`factors.reprojection_batch.CHUNK_CORNERS`)."""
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


__all__ = ["ImageStack", "pieces", "stack_residual", "ImageBlocks", "image_blocks",
           "stack_normal_equations", "square_root_form"]

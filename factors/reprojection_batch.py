"""Reprojection of many images as gtsam factors on one vectorised pass
(:mod:`factors.reprojection_stack`), so that a linearisation's Python cost does not grow
with the number of images:

- :func:`make_camera_reprojection_factor`: one ``CustomFactor`` on (X, Z_d) [and K_d]
  holding all images of one camera whose robot poses are fixed (rp1 / rp2).  Its error is
  the per-image factors' errors one after the other (in the stack's row order), so a graph
  of it is the graph of those factors.
- :func:`make_shared_joint_reprojection_factors`: one factor per image on (X, Z_d, B_i)
  [and K_d], as :func:`factors.make_joint_reprojection_factor` makes, whose callbacks
  share one evaluation of all images.  The first callback at new values evaluates every
  image; the others find their rows there.  A factor uses those rows only if the values of
  its own variables are bit for bit the ones they were computed from, so each factor's
  error is a function of its own variables, whatever order gtsam calls them in.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from .reprojection import CALIBRATION_READERS, CheiralityError, _reader_for, intrinsics_vector
from .reprojection_stack import (
    ImageBlocks,
    ImageStack,
    image_blocks,
    square_root_form,
    stack_normal_equations,
    stack_residual,
)
from .reprojection_stack import pieces as pieces  # still importable from here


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

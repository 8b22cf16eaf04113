"""Images of any target through a distorted lens, from its texture (``Target.texture``).

Every sub-pixel centre is undistorted to a ray, the ray meets the board plane z = 0,
and the texture is sampled there (bilinear, ``cv2.remap``); rays that miss the
print see a smooth random background.  The supersampled image is then area-averaged
to the image size, blurred and noised.  On rendered views the detectors find points
to 0.02-0.05 px of their true projections (chessboard 0.033 px mean), so the
texture's own sampling error is far below what calibration sees.
"""

from __future__ import annotations

import cv2
import numpy as np

from ..model.targets import Texture

#: Grey levels of ink and paper (a real print is neither 0 nor 255).
INK, PAPER = 25.0, 215.0


def pixel_rays(K: np.ndarray, dist: np.ndarray | None, size: tuple[int, int],
               supersample: int) -> np.ndarray:
    """(3, H*s, W*s) undistorted rays (z = 1) through every sub-pixel centre.

    Parameters
    ----------
    K : (3, 3) intrinsics, pixels; dist : (5,) OpenCV k1 k2 p1 p2 k3
    size : (width, height) pixels; supersample : sub-pixels per pixel along each axis
    """
    w, h = size
    s = supersample
    u, v = np.meshgrid((np.arange(w * s) + 0.5) / s - 0.5, (np.arange(h * s) + 0.5) / s - 0.5)
    pts = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 60, 1e-12)
    und = cv2.undistortPoints(pts, K, np.zeros(5) if dist is None else dist, None, None, None,
                              criteria).reshape(-1, 2)
    return np.vstack([und.T, np.ones(len(und))]).reshape(3, h * s, w * s)


def board_hits(rays: np.ndarray, camera_T_board: np.ndarray):
    """Where each ray meets the board plane: (x, y) in the board frame (dataset units)
    and the ray parameter (> 0 in front of the camera)."""
    board_R_camera = camera_T_board[:3, :3].T
    centre = -board_R_camera @ camera_T_board[:3, 3]
    dirs = np.tensordot(board_R_camera, rays, axes=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = -centre[2] / dirs[2]
    return centre[0] + lam * dirs[0], centre[1] + lam * dirs[1], lam


def render(rays: np.ndarray, camera_T_board: np.ndarray, texture: Texture,
           size: tuple[int, int], supersample: int, rng: np.random.Generator,
           blur_px: float = 0.7, pixel_noise: float = 2.0) -> np.ndarray:
    """(H, W) uint8 image of the textured board seen through ``rays`` (:func:`pixel_rays`).

    Parameters
    ----------
    camera_T_board : (4, 4) board frame -> camera frame, dataset units
    blur_px : Gaussian blur sigma, pixels; pixel_noise : grey-level std of the noise
    """
    w, h = size
    s = supersample
    x, y, lam = board_hits(rays, camera_T_board)
    x0, y0, x1, y1 = texture.extent
    th, tw = texture.image.shape
    # Texel centres sit at x0 + (j + 1/2) * texel (y alike, signed when rows run to -y).
    mx = np.where(lam > 0, (x - x0) / ((x1 - x0) / tw) - 0.5, -10).astype(np.float32)
    my = np.where(lam > 0, (y - y0) / ((y1 - y0) / th) - 0.5, -10).astype(np.float32)
    sampled = cv2.remap(texture.image.astype(np.float32), mx, my, cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_CONSTANT, borderValue=-1.0)
    inside = (mx >= 0) & (mx <= tw - 1) & (my >= 0) & (my <= th - 1)
    background = cv2.resize(rng.uniform(40, 200, size=(6, 8)), (w * s, h * s),
                            interpolation=cv2.INTER_CUBIC)
    image = np.where(inside, INK + (PAPER - INK) * np.clip(sampled, 0, 1), background)
    gy, gx = np.mgrid[0:h * s, 0:w * s] / (s * max(w, h))
    image *= 1.0 + 0.12 * (rng.uniform(-1, 1) * gx + rng.uniform(-1, 1) * gy)
    image = cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA)
    if blur_px > 0:
        image = cv2.GaussianBlur(image, (0, 0), blur_px)
    if pixel_noise > 0:
        image += rng.normal(scale=pixel_noise, size=image.shape)
    return np.clip(np.rint(image), 0, 255).astype(np.uint8)

"""Frames by mount: the one place that knows which physical frames the paper's A, B, X, Z are.

The paper's loop ``A_i X = Z_d B_i`` holds for both mounts, between other frames:

=============  ================  ================  ==============  ==============
mount          A_i (PnP)         B_i (robot)       X               Z_d
=============  ================  ================  ==============  ==============
eye-in-hand    camera_T_world    hand_T_base       world_T_base    camera_T_hand
eye-to-hand    camera_T_board    base_T_hand       board_T_hand    camera_T_base
=============  ================  ================  ==============  ==============

(``world`` is the board's frame in the paper's eye-in-hand setup.)  The graph,
the metrics and the viewer work in the paper's symbols; this module converts
them to and from the named frames of the problem (always ``hand_T_base``) and
of the result (``world_T_base`` + ``camera_T_hand``, or ``hand_T_board`` +
``camera_T_base``).  No other module asks which mount it is.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from ..errors import CalibrationError
from .geometry import invert

Frames = tuple[str, str]  # (a, b) names the pose a_T_b


def frames_of(name: str) -> Frames:
    """``"camera_T_hand"`` -> ``("camera", "hand")``."""
    a, _, b = name.partition("_T_")
    return a, b


def reframe(a_T_b: np.ndarray, have: Frames, want: Frames) -> np.ndarray:
    """The pose ``a_T_b`` (frames ``have``) as the pose between ``want``: itself or its inverse."""
    if tuple(want) == tuple(have):
        return a_T_b
    if tuple(want) == tuple(have)[::-1]:
        return invert(a_T_b)
    raise ValueError(f"a {have[0]}_T_{have[1]} pose cannot give {want[0]}_T_{want[1]}")


@dataclass(frozen=True)
class Mount:
    """Where the cameras and the board are rigidly fixed, and what that makes A, B, X, Z.

    The two mounts are :data:`EYE_IN_HAND` and :data:`EYE_TO_HAND`; :func:`mount` finds
    one by name.  ``A``, ``B``, ``X``, ``Z`` are (a, b) frame pairs meaning a_T_b;
    ``robot_pose``, ``named_x``, ``truth``... convert between the paper's symbols, the
    problem's ``hand_T_base`` and the result's names.
    """

    name: str
    #: The board's frame (the paper's "world" when the board stands still).
    board: str
    #: The frame the cameras are rigid with, and the frame the board is rigid with.
    camera_on: str
    board_on: str
    #: Result names of the unknowns (result.json keys).
    x_name: str
    z_name: str
    #: The viewer's tree: (parent, child) links, root first; "camera" stands for each camera.
    scene_links: tuple[Frames, ...]
    #: The paper's own layout (robot_cali.txt + images/) can express this mount.
    paper_layout: bool

    # -- the paper's symbols as frame pairs ------------------------------------------

    @property
    def A(self) -> Frames:
        return ("camera", self.board)

    @property
    def B(self) -> Frames:
        return (self.camera_on, self.board_on)

    @property
    def X(self) -> Frames:
        return (self.board, self.board_on)

    @property
    def Z(self) -> Frames:
        return ("camera", self.camera_on)

    # -- conversions -------------------------------------------------------------

    @property
    def other(self) -> Mount:
        """The other mount (what a dataset that does not say its own may be)."""
        return next(m for m in MOUNTS.values() if m != self)

    def robot_pose(self, hand_T_base: np.ndarray) -> np.ndarray:
        """The paper's B_i from a stop's ``hand_T_base``."""
        return reframe(hand_T_base, ("hand", "base"), self.B)

    def hand_T_base(self, B: np.ndarray) -> np.ndarray:
        """A stop's ``hand_T_base`` from the paper's B_i."""
        return reframe(B, self.B, ("hand", "base"))

    def robot_noise_whitening(self, B: np.ndarray, rotation_sigma: float,
                              translation_sigma: float) -> np.ndarray:
        """(6, 6) W such that ``W @ Log(B_measured^-1 B)`` is the whitened robot error.

        The robot's error is taken in the hand (tool) frame, the same for both mounts:
        ``base_T_hand_measured = base_T_hand_true @ Exp(xi)``, ``xi`` with
        ``rotation_sigma`` (rad) on each rotation axis and ``translation_sigma``
        (dataset units) on each translation axis.  When B is hand_T_base that error is
        a left perturbation of B, so it reaches gtsam's right tangent through Ad(B^-1).
        """
        scale = 1.0 / np.array([rotation_sigma] * 3 + [translation_sigma] * 3)
        if self.B[0] == "hand":
            # Row scaling: the same numbers as diag(scale) @ Ad, without a 6x6 product.
            return scale[:, None] * gtsam.Pose3(B).AdjointMap()
        return np.diag(scale)

    def named_x(self, X: np.ndarray) -> np.ndarray:
        """X as the result names it (``x_name``)."""
        return reframe(X, self.X, frames_of(self.x_name))

    def x_from_named(self, pose: np.ndarray) -> np.ndarray:
        return reframe(pose, frames_of(self.x_name), self.X)

    def named_z(self, Z: np.ndarray) -> np.ndarray:
        """Z_d as the result names it (``z_name``)."""
        return reframe(Z, self.Z, frames_of(self.z_name))

    def z_from_named(self, pose: np.ndarray) -> np.ndarray:
        return reframe(pose, frames_of(self.z_name), self.Z)

    def symbol(self, name: str) -> str:
        """How a result name relates to the paper's symbols: ``"X"``, ``"X^-1"``, ``"Z"``..."""
        for symbol, frames in (("X", self.X), ("Z", self.Z)):
            if frames_of(name) == frames:
                return symbol
            if frames_of(name) == frames[::-1]:
                return symbol + "^-1"
        raise ValueError(f"{name} is neither X nor Z in {self.name}")

    def unknowns_document(self, X: np.ndarray, Zs) -> dict:
        """The result's named unknowns: ``{x_name: 4x4, z_name: [4x4 per camera]}``."""
        return {self.x_name: self.named_x(X).tolist(),
                self.z_name: [self.named_z(z).tolist() for z in Zs]}

    def truth(self, ground_truth: dict | None):
        """(X, [Z_d]) from a ground-truth document in the result's names, or None unless
        it holds all of them."""
        known = self.partial_truth(ground_truth)
        if known is None or known[0] is None or not known[1] or \
                any(z is None for z in known[1]):
            return None
        return known

    def partial_truth(self, ground_truth: dict | None):
        """(X or None, [Z_d or None per camera]) from a ground-truth document: what it
        knows (a real set may give one and not the other); None when it knows neither."""
        if not ground_truth or (self.x_name not in ground_truth
                                and self.z_name not in ground_truth):
            return None
        try:
            X = None if ground_truth.get(self.x_name) is None else \
                self.x_from_named(np.asarray(ground_truth[self.x_name], dtype=float))
            Zs = [None if z is None else self.z_from_named(np.asarray(z, dtype=float))
                  for z in ground_truth.get(self.z_name) or []]
        except (TypeError, ValueError, IndexError):
            raise CalibrationError(
                f"ground truth: {self.x_name} / {self.z_name} must be 4x4 matrices") from None
        return X, Zs

    # -- the viewer's tree -------------------------------------------------------

    @property
    def scene_root(self) -> str:
        return self.scene_links[0][0]

    def scene_path(self, frame: str, camera: str | None = None) -> str:
        """Entity path of ``frame`` ("camera" with ``camera`` for one camera's frame)."""
        parents = {child: parent for parent, child in self.scene_links}
        parts = [camera if frame == "camera" and camera else frame]
        while frame in parents:
            frame = parents[frame]
            parts.append(frame)
        return "/".join(reversed(parts))

    def link_pose(self, link: Frames, X, Z, B) -> np.ndarray | None:
        """parent_T_child of a scene link from the unknowns (None for a fixed identity link)."""
        for pose, frames in ((X, self.X), (Z, self.Z), (B, self.B)):
            if set(frames) == set(link):
                return None if pose is None else reframe(pose, frames, link)
        return np.eye(4)

    def link_source(self, link: Frames) -> str | None:
        """Which of "X", "Z", "B" places a scene link (None: an identity link)."""
        for symbol, frames in (("X", self.X), ("Z", self.Z), ("B", self.B)):
            if set(frames) == set(link):
                return symbol
        return None


EYE_IN_HAND = Mount(
    name="eye-in-hand", board="world", camera_on="hand", board_on="base",
    x_name="world_T_base", z_name="camera_T_hand",
    scene_links=(("world", "base"), ("base", "hand"), ("hand", "camera"), ("world", "board")),
    paper_layout=True)

EYE_TO_HAND = Mount(
    name="eye-to-hand", board="board", camera_on="base", board_on="hand",
    x_name="hand_T_board", z_name="camera_T_base",
    scene_links=(("base", "hand"), ("hand", "board"), ("base", "camera")),
    paper_layout=False)

MOUNTS = {m.name: m for m in (EYE_IN_HAND, EYE_TO_HAND)}


def mount(name: str | Mount) -> Mount:
    """The Mount called ``name`` (a Mount passes through)."""
    if isinstance(name, Mount):
        return name
    if name not in MOUNTS:
        raise CalibrationError(f"mount must be one of {tuple(MOUNTS)}, got {name!r}")
    return MOUNTS[name]

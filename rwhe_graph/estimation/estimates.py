"""What a method returns beside X and the Z_d: noise levels, covariances, outliers.

Typed values, so that every layer above (the pipeline, the online calibrator, the
suggestions, the result file) reads one shape; each has ``to_dict`` for result.json.
Angles are radians inside and degrees only in documents and text.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

#: The tangent of every covariance block (gtsam's right perturbation).
TANGENT = ("right perturbation [rx, ry, rz (rad), tx, ty, tz (units)] of X and each Z_d (the"
           " paper's symbols; see README Frames)")

_NOISE_MEANING = ("1-sigma per image coordinate (pixels), and per axis of the robot's pose"
                  " error in the hand frame (rotation deg, translation in dataset units)")


@dataclass(frozen=True)
class NoiseLevels:
    """The noise a graph is weighted with.

    Attributes
    ----------
    pixel : per camera, px per image coordinate
    robot_rotation : the robot's, rad per axis (hand frame,
        :meth:`~rwhe_graph.model.frames.Mount.robot_noise_whitening`)
    robot_translation : the robot's, dataset units per axis (hand frame)
    robot_estimated, pixel_estimated : by variance components (False: given)
    held : fixed at a start and held since (the online mode)
    """

    pixel: tuple[float, ...]
    robot_rotation: float
    robot_translation: float
    robot_estimated: bool = True
    pixel_estimated: bool = True
    held: bool = False

    @property
    def estimated(self) -> bool:
        return self.robot_estimated or self.pixel_estimated

    def replace(self, **changes) -> NoiseLevels:
        return dataclasses.replace(self, **changes)

    def robot_option(self) -> tuple[float, float]:
        """The robot's levels as the ``robot_noise`` option takes them: (deg, units)."""
        return float(np.degrees(self.robot_rotation)), float(self.robot_translation)

    def text(self, units: str) -> str:
        rot_deg, trans = self.robot_option()
        return ", ".join(f"{p:.3f} px" for p in self.pixel) + \
            f"; robot {rot_deg:.4f} deg, {trans:.4f} {units}"

    def to_dict(self) -> dict:
        """result.json's ``noise``."""
        rot_deg, trans = self.robot_option()
        return {"pixel_px": [float(p) for p in self.pixel], "robot_rotation_deg": rot_deg,
                "robot_translation": trans, "robot_estimated": self.robot_estimated,
                "pixel_estimated": self.pixel_estimated,
                "meaning": _NOISE_MEANING + (", held from the start on" if self.held else "")}


@dataclass(frozen=True)
class Sigma:
    """One unknown's 1-sigma per axis of its right tangent, by the frame it was asked by.

    Attributes
    ----------
    frame : str - the name asked for ("world_T_base", "base_T_world", "X", "Z0", ...)
    rotation_deg : (3,) array - about the pose's own x, y, z axes, degrees
    translation : (3,) array - along x, y, z, in ``units``
    units : str - the dataset's length unit
    """

    frame: str
    rotation_deg: np.ndarray
    translation: np.ndarray
    units: str

    @property
    def vector(self) -> np.ndarray:
        """(6,) rotation in radians x3, translation x3: the layout of Covariance.sigma."""
        return np.concatenate([np.radians(self.rotation_deg), self.translation])

    def __str__(self) -> str:
        r, t = (np.round(v, 4).tolist() for v in (self.rotation_deg, self.translation))
        return f"1-sigma {self.frame}: rotation {r} deg, translation {t} {self.units}"


@dataclass(frozen=True)
class Covariance:
    """Marginal covariances of the paper's X and each Z_d.

    Attributes
    ----------
    blocks : {"X": (6, 6), "Z0": (6, 6), ...} - right-perturbation tangent
        ``[rx, ry, rz (rad), tx, ty, tz (dataset units)]``
    variance_scale : the residual variance the blocks were scaled by
    basis : how the blocks were computed, i.e. which errors they account for
    intrinsics : how the cameras' intrinsics enter them ("refined with the rest",
        "calibrateCamera's uncertainty carried in", "taken as exact (given by the
        dataset)", "held exact")
    full : the joint covariance of ``full_names`` (X, the Z_d and, where solved, the
        intrinsics "K0", ... as Cal3DS2 9-vectors), or None: what a prediction through
        the chain Z_d B X^-1 needs, since X and the Z_d are strongly correlated
    full_names, full_dims : its variables and their tangent dimensions, in its order
    """

    blocks: dict[str, np.ndarray]
    variance_scale: float = 1.0
    basis: str = ""
    intrinsics: str = ""
    full: np.ndarray | None = field(default=None, repr=False)
    full_names: tuple[str, ...] = ()
    full_dims: tuple[int, ...] = ()

    @classmethod
    def of(cls, blocks, variance_scale: float = 1.0, basis: str = "",
           intrinsics: str = "") -> Covariance:
        """From blocks in the order X, Z_0, Z_1, ...."""
        names = ["X"] + [f"Z{d}" for d in range(len(blocks) - 1)]
        return cls(dict(zip(names, blocks)), variance_scale, basis, intrinsics)

    @classmethod
    def from_document(cls, doc: dict, names: dict | None = None) -> Covariance:
        """From :func:`~rwhe_graph.estimation.covariance.pose_covariances`' dict;
        ``names``: {gtsam key: "X", "Z0", "K0", ...} of the variables its ``full`` holds
        (without it, or where a variable has no name, there is no joint covariance)."""
        cov = cls.of(doc["blocks"], doc["variance_scale"], doc.get("basis", ""))
        keys = doc.get("full_keys")
        if doc.get("full") is None or names is None or keys is None \
                or any(k not in names for k in keys):
            return cov
        return cov.replace(full=doc["full"], full_names=tuple(names[k] for k in keys),
                           full_dims=tuple(doc["full_dims"]))

    def joint(self, names) -> np.ndarray | None:
        """The joint covariance of ``names`` (from ``full``), or None without it."""
        if self.full is None or any(n not in self.full_names for n in names):
            return None
        starts = np.cumsum((0,) + self.full_dims)
        index = np.concatenate([np.arange(starts[k], starts[k] + self.full_dims[k])
                                for k in (self.full_names.index(n) for n in names)])
        return self.full[np.ix_(index, index)]

    def replace(self, **changes) -> Covariance:
        return dataclasses.replace(self, **changes)

    def ordered(self) -> list[np.ndarray]:
        """The blocks in the order X, Z_0, Z_1, ...."""
        return list(self.blocks.values())

    def sigma(self, name: str) -> np.ndarray:
        """(6,) one-sigma per axis of ``name`` ("X", "Z0", ...): rad, then dataset units."""
        return np.sqrt(np.diag(self.blocks[name]))

    def to_dict(self) -> dict:
        return {"tangent": TANGENT, "variance_scale": self.variance_scale,
                "basis": self.basis, "intrinsics": self.intrinsics,
                **{n: c.tolist() for n, c in self.blocks.items()},
                "sigma": {n: self.sigma(n).tolist() for n in self.blocks}}


@dataclass(frozen=True)
class Evidence:
    """Why a stop or an image was flagged: its test's statistic above its bound."""

    stop: int
    test: str
    statistic: float
    bound: float
    meaning: str
    camera: str | None = None

    def to_dict(self) -> dict:
        doc = {"stop": self.stop}
        if self.camera is not None:
            doc["camera"] = self.camera
        return doc | {"test": self.test, "statistic": self.statistic, "bound": self.bound,
                      "meaning": self.meaning}


@dataclass(frozen=True)
class Outliers:
    """The stops and images that did not fit, with the evidence.

    Attributes
    ----------
    stops : stop indices whose robot pose does not fit the images
    images : (stop, camera name) of images that do not fit the rest
    dropped : whether the answer was solved again without them
    evidence : one :class:`Evidence` per flag
    warning : what the tests said about the data as a whole (flags in bulk)
    note : how this result treats outliers, where it differs from the batch methods
    tests : every test made, flagged or not (the joint method's: each stop's and image's
        statistic and bound)
    """

    stops: tuple[int, ...] = ()
    images: tuple[tuple[int, str], ...] = ()
    dropped: bool = False
    evidence: tuple[Evidence, ...] = field(default=())
    warning: str | None = None
    note: str | None = None
    tests: tuple[Evidence, ...] = ()

    def to_dict(self) -> dict:
        doc = {"stops": [int(i) for i in self.stops],
               "images": [[int(i), camera] for i, camera in self.images],
               "dropped": self.dropped, "evidence": [e.to_dict() for e in self.evidence]}
        if self.warning is not None:
            doc["warning"] = self.warning
        if self.note is not None:
            doc["note"] = self.note
        if self.tests:
            doc["tests"] = [{k: v for k, v in t.to_dict().items() if k != "meaning"}
                            for t in self.tests]
        return doc


__all__ = ["TANGENT", "Covariance", "Evidence", "NoiseLevels", "Outliers"]

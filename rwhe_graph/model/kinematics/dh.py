"""Denavit-Hartenberg tables (standard or modified), as dataset.json's ``robot`` gives."""

from __future__ import annotations

from collections.abc import Sequence

from .. import checks, limits
from .chain import (
    _X,
    _Z,
    CONVENTIONS,
    JOINT_TYPES,
    MM_PER,
    Chain,
    KinematicModel,
    Screw,
    units_of,
    where_of,
)


class DHModel(KinematicModel):
    """A serial robot given by a Denavit-Hartenberg table, standard or modified (Craig).

    Link i (1-based) of a standard table is ``Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``, of
    a modified table ``Rx(alpha_i) Tx(a_i) Rz(theta_i) Tz(d_i)`` (its alpha and a are
    Craig's alpha_{i-1}, a_{i-1}).  A revolute joint has ``theta_i = q_i + offset_i``; a
    prismatic one (``"joint": "prismatic"``) has a constant ``theta`` and
    ``d_i = q_i + offset_i``.  base is frame 0; hand is the last link's frame (the flange).

    Parameters per link, in this order: ``joint{i}.offset``, ``link{i}.d`` (prismatic:
    ``link{i}.theta``), ``link{i}.a``, ``link{i}.alpha``.
    """

    def __init__(self, links: Sequence[dict], convention: str, source_units: str,
                 units: str = "mm", extra: dict | None = None):
        self.links = [dict(link) for link in links]     # as read: source units
        self.convention = convention
        self.source_units = source_units
        self.extra = dict(extra or {})
        scale = MM_PER[source_units] / MM_PER[units]
        elements, names, angular = [], [], []
        for i, link in enumerate(self.links):
            n = i + 1
            p = len(names)
            prismatic = link.get("joint", "revolute") == "prismatic"
            names += [f"joint{n}.offset", f"link{n}.theta" if prismatic else f"link{n}.d",
                      f"link{n}.a", f"link{n}.alpha"]
            angular += [not prismatic, prismatic, False, True]
            if prismatic:
                theta = Screw(True, _Z, link["theta"], parameter=p + 1)
                d = Screw(False, _Z, link["offset"] * scale, joint=i, parameter=p)
            else:
                theta = Screw(True, _Z, link["offset"], joint=i, parameter=p)
                d = Screw(False, _Z, link["d"] * scale, parameter=p + 1)
            a = Screw(False, _X, link["a"] * scale, parameter=p + 2)
            alpha = Screw(True, _X, link["alpha"], parameter=p + 3)
            elements += [theta, d, a, alpha] if convention == "standard" else [alpha, a, theta, d]
        super().__init__(Chain(elements, len(self.links), len(names)), names,
                         [f"joint{i + 1}" for i in range(len(self.links))], angular, units)
        self._scale = scale

    @classmethod
    def from_dict(cls, doc, units: str = "mm", where="robot") -> DHModel:
        """A DH model from ``{"model": "dh", "convention": "standard" | "modified",
        "units": "mm", "links": [{"d", "a", "alpha", "offset"}, ...]}``.

        Parameters
        ----------
        doc : dict
            Lengths (d, a; a prismatic joint's offset) in ``doc["units"]``, angles (alpha,
            offset; a prismatic joint's theta) in rad.  A link may say ``"joint":
            "prismatic"`` (then ``theta`` replaces ``d``); other keys are kept as they are.
        units : str
            The dataset's length unit: the model converts to it once, here.
        where : str or checks.Where
            Where the document is, for messages (``"dataset.json: robot"``).

        Raises
        ------
        CalibrationError
            Naming the key: a missing or unknown model, convention, units or link value,
            no links, a non-finite number.
        """
        where = where_of(where)
        doc = checks.obj(doc, where)
        checks.choice(checks.require(doc, "model", where), where / "model", ("dh",))
        convention = checks.choice(checks.require(doc, "convention", where),
                                   where / "convention", CONVENTIONS)
        source_units = units_of(checks.require(doc, "units", where), where / "units")
        units = units_of(units, "dataset")
        links = checks.items(checks.require(doc, "links", where), where / "links",
                             limits.MAX_JOINTS, 1, "links")
        parsed = []
        for i, value in enumerate(links):
            here = where / "links" / i
            link = checks.obj(value, here)
            joint = checks.choice(link.get("joint", "revolute"), here / "joint", JOINT_TYPES)
            angles = ("theta", "alpha") if joint == "prismatic" else ("alpha", "offset")
            entry = dict(link)
            for key in ("theta" if joint == "prismatic" else "d", "a", "alpha", "offset"):
                bound = limits.MAX_DH_ANGLE if key in angles else limits.MAX_TRANSLATION
                what = "an angle in rad" if key in angles else f"a length in {source_units}"
                entry[key] = checks.real(checks.require(link, key, here), here / key, -bound,
                                         bound, what=what)
            parsed.append(entry)
        extra = {k: v for k, v in doc.items() if k not in ("model", "convention", "units",
                                                            "links")}
        return cls(parsed, convention, source_units, units, extra)

    def to_dict(self, delta=None) -> dict:
        """The corrected table (deviations applied) in the form :meth:`from_dict` reads,
        in the units it was read in."""
        delta = self._delta(delta)
        links = []
        for i, link in enumerate(self.links):
            entry = dict(link)
            prismatic = link.get("joint", "revolute") == "prismatic"
            offset, second, a, alpha = delta[4 * i:4 * i + 4]
            entry["offset"] = link["offset"] + (offset / self._scale if prismatic else offset)
            if prismatic:
                entry["theta"] = link["theta"] + second
            else:
                entry["d"] = link["d"] + second / self._scale
            entry["a"] = link["a"] + a / self._scale
            entry["alpha"] = link["alpha"] + alpha
            links.append(entry)
        return {"model": "dh", "convention": self.convention, "units": self.source_units,
                **self.extra, "links": links}



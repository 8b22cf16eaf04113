"""Every calibration method, one registry entry each.

The CLI's ``--method`` choices and help, ``rwhe compare``, ``rwhe experiment`` and
the benchmarks read this registry.  To add a method: write a module here with a
``METHODS`` list of :class:`~.base.Method` entries and add it to ``_MODULES``.
"""

from __future__ import annotations

from . import comparison, joint, kinematic, loops, reprojection, separable
from .base import COMMON_OPTIONS, Method, MethodInput, Option, Solution

_MODULES = (loops, separable, reprojection, joint, kinematic, comparison)

#: name -> Method, in the order the CLI and tables list them.
METHODS: dict[str, Method] = {m.name: m for module in _MODULES for m in module.METHODS}


def method_options(method: str, options: dict) -> dict:
    """The method's own options, defaults filled in and each checked; unknown ones refused."""
    return METHODS[method].checked_options(options)


def method_names(**where) -> list[str]:
    """Names of the methods whose attributes equal ``where`` (e.g. ``family="loop"``)."""
    return [name for name, m in METHODS.items()
            if all(getattr(m, k) == v for k, v in where.items())]


__all__ = ["COMMON_OPTIONS", "METHODS", "Method", "MethodInput", "Option", "Solution",
           "method_names", "method_options"]

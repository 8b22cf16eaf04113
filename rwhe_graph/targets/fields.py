"""Reading a ``board`` entry of dataset.json: each field checked, with a message that says
what to write.  Keys a target does not know (``origin``, notes) are left alone: the
shared datasets document their boards in the same entry."""

from __future__ import annotations

import math

from ..errors import CalibrationError


class Fields:
    """Typed access to one ``board`` entry; every error names the entry and the field."""

    def __init__(self, entry: dict, kind: str):
        if not isinstance(entry, dict):
            raise CalibrationError(f"board: expected an object with a type and its fields,"
                                   f" got {entry!r}")
        self.entry, self.kind = entry, kind

    def _missing(self, key: str, what: str):
        raise CalibrationError(f"board ({self.kind}): missing {key!r} ({what})")

    def _bad(self, key: str, what: str):
        raise CalibrationError(
            f"board ({self.kind}): {key} must be {what}, got {self.entry[key]!r}")

    def has(self, key: str) -> bool:
        return self.entry.get(key) is not None

    def integer(self, key: str, what: str, minimum: int = 1, default: int | None = None) -> int:
        if not self.has(key):
            if default is None:
                self._missing(key, what)
            return default
        value = self.entry[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not float(value).is_integer() or value < minimum:
            self._bad(key, f"a whole number >= {minimum} ({what})")
        return int(value)

    def number(self, key: str, what: str, default: float | None = None,
               positive: bool = True) -> float:
        if not self.has(key):
            if default is None:
                self._missing(key, what)
            return default
        value = self.entry[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value) or (positive and value <= 0):
            sign = "a positive number" if positive else "a finite number"
            hint = "; a negative size mirrors the board" if positive and \
                isinstance(value, (int, float)) and value < 0 else ""
            self._bad(key, f"{sign} ({what}){hint}")
        return float(value)

    def choice(self, key: str, options, default=None):
        if not self.has(key):
            if default is None:
                self._missing(key, "one of " + ", ".join(map(str, options)))
            return default
        if self.entry[key] not in options:
            self._bad(key, "one of " + ", ".join(map(repr, options)))
        return self.entry[key]

    def text(self, key: str, what: str, default: str | None = None) -> str:
        if not self.has(key):
            if default is None:
                self._missing(key, what)
            return default
        if not isinstance(self.entry[key], str):
            self._bad(key, f"a string ({what})")
        return self.entry[key]

    def flag(self, key: str, default: bool) -> bool:
        if not self.has(key):
            return default
        if not isinstance(self.entry[key], bool):
            self._bad(key, "true or false")
        return self.entry[key]

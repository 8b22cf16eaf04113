"""Reading a ``board`` entry of dataset.json: each field checked (by :mod:`..checks`,
the bounds in :mod:`..limits`), with a message that names the field and says what to
write.  Keys a target does not know (``origin``, notes) are left alone: the shared
datasets document their boards in the same entry."""

from __future__ import annotations

from .. import checks, limits


class Fields:
    """Typed access to one ``board`` entry; every error names the entry and the field."""

    def __init__(self, entry: dict, kind: str):
        self.entry = checks.obj(entry, "board")
        self.kind = kind

    def _where(self, key: str) -> str:
        return f"board ({self.kind}): {key}"

    def _missing(self, key: str, what: str):
        checks.fail(f"board ({self.kind})", f"missing {key!r} ({what})")

    def has(self, key: str) -> bool:
        return self.entry.get(key) is not None

    def integer(self, key: str, what: str, minimum: int = 1, default: int | None = None,
                maximum: int = limits.MAX_BOARD_SIDE) -> int:
        if not self.has(key):
            if default is None:
                self._missing(key, what)
            return default
        return checks.whole(self.entry[key], self._where(key), minimum, maximum,
                            f"a whole number ({what})")

    def number(self, key: str, what: str, default: float | None = None,
               positive: bool = True, maximum: float = limits.MAX_SQUARE) -> float:
        if not self.has(key):
            if default is None:
                self._missing(key, what)
            return default
        value = self.entry[key]
        if positive and checks.is_number(value) and value < 0:
            checks.fail(self._where(key), f"expected a positive number ({what}), got {value!r}:"
                        " a negative size mirrors the board and turns X by 180 degrees")
        return checks.real(value, self._where(key), 0.0 if positive else -maximum, maximum,
                           open_lo=positive, what=f"a positive number ({what})" if positive
                           else f"a finite number ({what})")

    def choice(self, key: str, options, default=None):
        if not self.has(key):
            if default is None:
                self._missing(key, "one of " + ", ".join(map(str, options)))
            return default
        if self.entry[key] not in options:
            checks.fail(self._where(key), "expected one of " + ", ".join(map(repr, options))
                        + f", got {checks.kind(self.entry[key])}")
        return self.entry[key]

    def text(self, key: str, what: str, default: str | None = None) -> str:
        if not self.has(key):
            if default is None:
                self._missing(key, what)
            return default
        return checks.text(self.entry[key], self._where(key))

    def flag(self, key: str, default: bool) -> bool:
        if not self.has(key):
            return default
        if not isinstance(self.entry[key], bool):
            checks.fail(self._where(key), f"expected true or false, got"
                        f" {checks.kind(self.entry[key])}")
        return self.entry[key]

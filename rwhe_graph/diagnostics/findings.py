"""What a check found: :class:`Finding` and its levels."""

from __future__ import annotations

from dataclasses import dataclass

OK, WARNING, PROBLEM = "ok", "warning", "problem"


@dataclass(frozen=True)
class Finding:
    """What one check found.

    Attributes
    ----------
    check : str - what was checked ("robot pose direction", "board units", ...)
    level : "ok", "warning" (likely wrong) or "problem" (definitely wrong)
    evidence : str - the numbers behind it
    fix : str - what to change (empty when all is well)
    """

    check: str
    level: str
    evidence: str
    fix: str = ""

    def line(self) -> str:
        text = f"{self.level:8s}{self.check}: {self.evidence}"
        return text + (f"\n        fix: {self.fix}" if self.fix else "")

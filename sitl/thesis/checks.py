"""Done-criteria of a reproduction: named pass/fail results with the figures behind them."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Check:
    """One criterion: its name, whether it held, and the numbers that decided it."""

    name: str
    passed: bool
    detail: str

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "passed": self.passed, "detail": self.detail}


def failures(checks: list[Check]) -> list[Check]:
    return [c for c in checks if not c.passed]

"""Validation helpers shared by the core's parameter dataclasses and the configuration.

Each refusal is a `KeyedValueError`: the key of the value refused and the reason apart, so that a
configuration loader names the full dotted key (`control.rate_hz`) the user sets in a file or
with `--set`, and anyone else reads `key: reason`.
"""

from __future__ import annotations

import math


class KeyedValueError(ValueError):
    """A refusal of the value at a dotted `key` (below the table a `validate` checks; a check
    across the keys of several sections names the one to change) for `reason`."""

    def __init__(self, key: str, reason: str) -> None:
        self.key = key
        self.reason = reason
        super().__init__(f"{key}: {reason}")

    def below(self, prefix: str) -> KeyedValueError:
        """The same refusal, its key under `prefix` (the key of the table that was checked, as
        seen from the one holding it)."""
        return KeyedValueError(f"{prefix}.{self.key}", self.reason)


def require_positive(obj: object, *keys: str) -> None:
    """Refuse the first of `keys` whose value on obj is not positive and finite."""
    for key in keys:
        value = getattr(obj, key)
        if not (value > 0.0 and math.isfinite(value)):
            raise KeyedValueError(key, f"must be positive and finite, got {value}")


def require_positive_at_most(obj: object, top: float, *keys: str) -> None:
    """Refuse the first of `keys` whose value on obj is not in (0, top]."""
    for key in keys:
        value = getattr(obj, key)
        if not 0.0 < value <= top:
            raise KeyedValueError(key, f"must be positive and at most {top:g}, got {value}")


def require_non_negative(obj: object, *keys: str) -> None:
    """Refuse the first of `keys` whose value on obj is negative or not finite."""
    for key in keys:
        value = getattr(obj, key)
        if not (value >= 0.0 and math.isfinite(value)):
            raise KeyedValueError(key, f"must be >= 0 and finite, got {value}")


def is_whole_multiple(value: float, step: float) -> bool:
    """True when `value` is a whole number of `step`s, to rounding (a relative 1e-9)."""
    ratio = value / step
    return abs(ratio - round(ratio)) <= 1e-9 * max(1.0, ratio)

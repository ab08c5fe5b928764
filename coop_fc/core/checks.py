"""Validation helpers shared by the core's parameter dataclasses and the configuration."""

from __future__ import annotations

import math


def require_positive(obj: object, *keys: str) -> None:
    """Raise ValueError naming the first of `keys` whose value on obj is not positive and finite."""
    for key in keys:
        value = getattr(obj, key)
        if not (value > 0.0 and math.isfinite(value)):
            raise ValueError(f"{key} must be positive and finite, got {value}")


def require_positive_at_most(obj: object, top: float, *keys: str) -> None:
    """Raise ValueError naming the first of `keys` whose value on obj is not in (0, top]."""
    for key in keys:
        value = getattr(obj, key)
        if not 0.0 < value <= top:
            raise ValueError(f"{key} must be positive and at most {top:g}, got {value}")


def require_non_negative(obj: object, *keys: str) -> None:
    """Raise ValueError naming the first of `keys` whose value on obj is negative or not finite."""
    for key in keys:
        value = getattr(obj, key)
        if not (value >= 0.0 and math.isfinite(value)):
            raise ValueError(f"{key} must be >= 0 and finite, got {value}")


def is_whole_multiple(value: float, step: float) -> bool:
    """True when `value` is a whole number of `step`s, to rounding (a relative 1e-9)."""
    ratio = value / step
    return abs(ratio - round(ratio)) <= 1e-9 * max(1.0, ratio)

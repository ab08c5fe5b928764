"""Building frozen dataclass records on per-tick paths.

The `__init__` a frozen dataclass gets sets every field through `object.__setattr__`; for the
control tick's 14-field `TickOutputs` that alone cost more than the tick's arithmetic. `record`
makes the same instance by filling its instance dict in one step.
"""

from __future__ import annotations

from typing import Any, TypeVar

_R = TypeVar("_R")
_new = object.__new__
_set = object.__setattr__


def record(cls: type[_R], values: dict[str, Any]) -> _R:
    """`cls(**values)` for a frozen dataclass without `__post_init__` or slots.

    `values` must hold every field, in field order (the flight-log codec encodes the instance dict
    in its order). The result is equal to, and has the repr of, the constructor-built instance.
    """
    obj = _new(cls)
    _set(obj, "__dict__", values)
    return obj

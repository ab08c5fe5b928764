"""Building frozen dataclass records on per-tick paths, and marking their later fields.

The `__init__` a frozen dataclass gets sets every field through `object.__setattr__`; for the
control tick's 14-field `TickOutputs` that alone cost more than the tick's arithmetic. `record`
makes the same instance by filling its instance dict in one step.

The records are also what a flight log holds: a field added to one after the log's first schema
is marked `since_schema`, so that a record of an older log, written without it, reads with its
default (`coop_fc.flightlog.codec`).
"""

from __future__ import annotations

import dataclasses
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


SINCE_SCHEMA = "coop_fc_since_schema"
"""The field metadata key `since_schema` sets: the flight-log schema version the field came in."""


def since_schema(version: int, default: Any) -> Any:
    """A record field added in log schema `version`, with the `default` its records in older
    logs decode with (an immutable JSON value, decoded as the field's type: no factory)."""
    return dataclasses.field(default=default, metadata={SINCE_SCHEMA: version})

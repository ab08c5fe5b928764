"""How messages word what they report: the team's members, one name in the singular, several in
the plural; and signed values, a value that shows as zero with no sign.

Pure, as `keys`, `schema` and `command_check`: the companion's refusals, the operator tools'
reports and the log tools word members and values through it alike.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence


def agree(count: int, one: str, many: str) -> str:
    """`one` for a count of one, else `many` (a noun, verb or pronoun agreeing with a list)."""
    return one if count == 1 else many


def named(noun: str, names: Sequence[str]) -> str:
    """`noun` and `names` after it, joined by ", ", the noun in the plural for two names or
    more: ("teammate", ["a"]) → "teammate a", ("teammate", ["a", "b"]) → "teammates a, b"."""
    return f"{agree(len(names), noun, noun + 's')} {', '.join(names)}"


def number(value: float, spec: str = ".2f") -> str:
    """`format(value, spec)`, but a value that shows as zero shows no sign: -0.001 to two
    decimals reads "0.00", not "-0.00" (mocap noise about the origin would flip it)."""
    text = format(value, spec)
    if "-" in text and math.isfinite(value) and not any(c in "123456789" for c in text):
        return format(0.0, spec)
    return text


def point(values: Iterable[float], spec: str = ".2f") -> str:
    """A position or vector as "(x, y, z)", each coordinate a `number`."""
    return "(" + ", ".join(number(v, spec) for v in values) + ")"

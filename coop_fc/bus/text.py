"""How messages name the team's members: one name in the singular, several in the plural.

Pure, as `keys`, `schema` and `command_check`: the companion's refusals and the operator
tools' reports name agents and teammates through it alike.
"""

from __future__ import annotations

from collections.abc import Sequence


def agree(count: int, one: str, many: str) -> str:
    """`one` for a count of one, else `many` (a noun, verb or pronoun agreeing with a list)."""
    return one if count == 1 else many


def named(noun: str, names: Sequence[str]) -> str:
    """`noun` and `names` after it, joined by ", ", the noun in the plural for two names or
    more: ("teammate", ["a"]) → "teammate a", ("teammate", ["a", "b"]) → "teammates a, b"."""
    return f"{agree(len(names), noun, noun + 's')} {', '.join(names)}"

"""The `natnet` library's packet parsers, fed arguments that answer their questions from caches.

`natnet.DataFrame.read_from_buffer(buffer, protocol_version)` asks `protocol_version >= V` before
nearly every field (28 times for a frame of three rigid bodies, each answered by a Python loop
over the components), and reads every value through `PacketBuffer.read(fmt)`, which makes a new
`struct.Struct` from its format string each time. Both arguments are the library's public types,
so the adapter passes subclasses that give the same answers from caches:

- `CachedVersion` orders as `natnet.Version` 0.3 does: over the components the two versions have
  in common (its `zip`), so (4, 1) equals (4, 1, 0, 0); each other version's result is kept by
  its components;
- `CachedBuffer` keeps one `struct.Struct` per format string.

The parse of our three-body frame goes from ~150 to ~105 µs back to back on the development VM
(docs/companion.md, Timing); the frames parsed are equal to the library's own
(tests/adapters/test_natnet_parse.py, which also checks the ordering against the library's).
"""

from __future__ import annotations

import struct
from typing import Any

import natnet
from natnet.packet_buffer import PacketBuffer

_STRUCTS: dict[str, struct.Struct] = {}


class CachedVersion(natnet.Version):  # type: ignore[misc]  # natnet is untyped
    """A protocol version whose comparisons with another version are worked out once."""

    def __init__(self, version: natnet.Version) -> None:
        super().__init__(*version.components)
        self._order: dict[tuple[int, ...], int] = {}  # other's components → -1, 0, 1

    def _compare(self, other: natnet.Version) -> int:
        theirs = other.components
        order = self._order.get(theirs)
        if order is None:
            mine = self.components
            n = min(len(mine), len(theirs))
            a, b = mine[:n], theirs[:n]
            order = self._order[theirs] = (a > b) - (a < b)
        return order

    def __ge__(self, other: natnet.Version) -> bool:
        return self._compare(other) >= 0

    def __gt__(self, other: natnet.Version) -> bool:
        return self._compare(other) > 0

    def __le__(self, other: natnet.Version) -> bool:
        return self._compare(other) <= 0

    def __lt__(self, other: natnet.Version) -> bool:
        return self._compare(other) < 0

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, natnet.Version):
            return NotImplemented
        return self._compare(other) == 0

    def __ne__(self, other: object) -> bool:
        if not isinstance(other, natnet.Version):
            return NotImplemented
        return self._compare(other) != 0


class CachedBuffer(PacketBuffer):  # type: ignore[misc]  # natnet is untyped
    """`PacketBuffer` reading each value with a `struct.Struct` made once per format string."""

    def read(self, data_type: struct.Struct | str) -> tuple[Any, ...]:
        if isinstance(data_type, str):
            compiled = _STRUCTS.get(data_type)
            if compiled is None:
                compiled = _STRUCTS[data_type] = struct.Struct(data_type)
            data_type = compiled
        values = data_type.unpack_from(self.data, self.pointer)
        self.pointer += data_type.size
        return values

"""MAVLink 2 framing of the messages streamed every tick, without pymavlink's generic send path.

pymavlink's `encode` + `send` builds a message object, a header object and computes the X.25
checksum byte by byte in Python: ~14 µs per SET_ATTITUDE_TARGET. `FrameEncoder` takes the
message's layout (payload struct, id, CRC_EXTRA) from pymavlink's message class once and frames
with one `struct.pack` and a checksum in C: the same bytes, a few µs. Unsigned frames only (the
companion does not sign its link).

The checksum is CRC-16/MCRF4XX (X.25 polynomial 0x1021 reflected, init 0xFFFF, no final xor):
the reflected CRC of the data equals the bit-reversed non-reflected CRC (`binascii.crc_hqx`,
CRC-CCITT) of the data with every byte bit-reversed, for the bit-reversed initial value (0xFFFF).
"""

from __future__ import annotations

import binascii
import struct
from typing import Any

_MAGIC_V2 = 0xFD
_REVERSE8 = bytes(int(f"{b:08b}"[::-1], 2) for b in range(256))
_REVERSE16_HI = [int(f"{b:08b}"[::-1], 2) for b in range(256)]
_crc_hqx = binascii.crc_hqx


def x25_crc(data: bytes) -> int:
    """MAVLink's CRC-16/MCRF4XX of `data` (the CRC_EXTRA byte included by the caller)."""
    c = _crc_hqx(data.translate(_REVERSE8), 0xFFFF)
    return (_REVERSE16_HI[c & 0xFF] << 8) | _REVERSE16_HI[c >> 8]


class FrameEncoder:
    """Frames one message type: `frame(seq, *fields)` with the fields in wire order
    (`msg_class.ordered_fieldnames`, arrays flattened) → the datagram bytes.

    A payload that ends in a non-zero byte keeps its full length, so its header depends on the
    sequence number alone: the 256 headers and the checksum state after each are computed once,
    and framing is one pack, one checksum over the payload and two joins.
    """

    __slots__ = ("_extra", "_full_crcs", "_full_headers", "_head", "_pack", "_tail")

    def __init__(self, msg_class: Any, sysid: int, compid: int) -> None:
        layout = struct.Struct(msg_class.unpacker.format)
        self._pack = layout.pack
        msgid = int(msg_class.id)
        # Bytes after (len, incompat, compat, seq): sysid, compid, 24-bit message id.
        self._head = bytes((sysid, compid, msgid & 0xFF, (msgid >> 8) & 0xFF, msgid >> 16))
        self._tail = bytes((int(msg_class.crc_extra),))
        self._extra = self._tail.translate(_REVERSE8)
        size = layout.size
        self._full_headers = tuple(
            bytes((_MAGIC_V2, size, 0, 0, seq)) + self._head for seq in range(256)
        )
        self._full_crcs = tuple(
            _crc_hqx(header[1:].translate(_REVERSE8), 0xFFFF) for header in self._full_headers
        )

    def frame(self, seq: int, *fields: Any) -> bytes:
        payload = self._pack(*fields)
        if payload[-1]:
            # x25_crc(header[1:] + payload + CRC_EXTRA), continued from the header's state; the
            # big-endian bytes of the bit-reversed CRC, each bit-reversed, are its wire bytes.
            c = _crc_hqx(self._extra, _crc_hqx(payload.translate(_REVERSE8), self._full_crcs[seq]))
            return self._full_headers[seq] + payload + c.to_bytes(2, "big").translate(_REVERSE8)
        # MAVLink 2 drops the payload's trailing zero bytes (at least one byte stays).
        payload = payload.rstrip(b"\x00") or b"\x00"
        body = bytes((len(payload), 0, 0, seq)) + self._head + payload
        crc = x25_crc(body + self._tail)
        return bytes((_MAGIC_V2,)) + body + bytes((crc & 0xFF, crc >> 8))

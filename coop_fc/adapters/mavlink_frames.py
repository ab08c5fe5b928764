"""MAVLink 2 framing of the messages streamed every tick, without pymavlink's generic send path.

pymavlink's `encode` + `send` builds a message object and a header object for every message:
~3.5 µs per SET_ATTITUDE_TARGET with its checksum in C (`fastcrc`, which current pymavlink
requires), ~10 µs with its pure-Python fallback. `FrameEncoder` takes the message's layout
(payload struct, id, CRC_EXTRA) from pymavlink's message class once and frames with one
`struct.pack` and a checksum in C: the same bytes in ~1 µs, whichever checksum pymavlink has.
`frame_signed` signs the frame as pymavlink does (`coop_fc.adapters.mavlink_signing`): one
SHA-256 more, the timestamp taken from and stepped in pymavlink's signing state, so the frames
of both encoders share one timestamp sequence.

The checksum is CRC-16/MCRF4XX (X.25 polynomial 0x1021 reflected, init 0xFFFF, no final xor):
the reflected CRC of the data equals the bit-reversed non-reflected CRC (`binascii.crc_hqx`,
CRC-CCITT) of the data with every byte bit-reversed, for the bit-reversed initial value (0xFFFF).
"""

from __future__ import annotations

import binascii
import hashlib
import struct
from typing import Any

_MAGIC_V2 = 0xFD
_REVERSE8 = bytes(int(f"{b:08b}"[::-1], 2) for b in range(256))
_crc_hqx = binascii.crc_hqx
_sha256 = hashlib.sha256
_IFLAG_SIGNED = 0x01


class FrameEncoder:
    """Frames one message type: `frame(seq, *fields)` with the fields in wire order
    (`msg_class.ordered_fieldnames`, arrays flattened) → the datagram bytes.

    MAVLink 2 drops the payload's trailing zero bytes, so a header depends on the trimmed
    payload's length and the sequence number alone: each header met and the checksum state after
    it are computed once and kept (at most 256 per length; a message type's payloads mostly
    trim to one or two lengths), and framing is one pack, one strip, one checksum over the
    payload and two joins.
    """

    __slots__ = ("_extra", "_head", "_headers", "_incompat", "_pack", "_signing")

    def __init__(self, msg_class: Any, sysid: int, compid: int, signing: Any = None) -> None:
        """`signing`: pymavlink's `MAVLinkSigning` of the link's encoder, with its key, for
        `frame_signed` (None: unsigned frames only)."""
        self._signing = signing
        self._incompat = 0 if signing is None else _IFLAG_SIGNED
        self._pack = struct.Struct(msg_class.unpacker.format).pack
        msgid = int(msg_class.id)
        # Bytes after (len, incompat, compat, seq): sysid, compid, 24-bit message id.
        self._head = bytes((sysid, compid, msgid & 0xFF, (msgid >> 8) & 0xFF, msgid >> 16))
        self._extra = bytes((int(msg_class.crc_extra),)).translate(_REVERSE8)
        self._headers: dict[int, tuple[bytes, int]] = {}  # length << 8 | seq → header, CRC state

    def frame(self, seq: int, *fields: Any) -> bytes:
        payload = self._pack(*fields).rstrip(b"\x00") or b"\x00"  # at least one byte stays
        key = len(payload) << 8 | seq
        entry = self._headers.get(key)
        if entry is None:
            entry = self._headers[key] = self._header(len(payload), seq)
        header, state = entry
        # x25_crc(header[1:] + payload + CRC_EXTRA), continued from the header's state; the
        # big-endian bytes of the bit-reversed CRC, each bit-reversed, are its wire bytes.
        c = _crc_hqx(self._extra, _crc_hqx(payload.translate(_REVERSE8), state))
        return header + payload + c.to_bytes(2, "big").translate(_REVERSE8)

    def frame_signed(self, seq: int, *fields: Any) -> bytes:
        """`frame`, signed: link id, the signing state's timestamp (then stepped by one) and the
        signature appended (the header's incompat flag is set from the start)."""
        signing = self._signing
        stamp: int = signing.timestamp  # pymavlink is untyped: its timestamp is an int
        signing.timestamp = stamp + 1
        key: bytes = signing.secret_key
        data = self.frame(seq, *fields) + bytes((signing.link_id,)) + stamp.to_bytes(6, "little")
        return data + _sha256(key + data).digest()[:6]

    def _header(self, length: int, seq: int) -> tuple[bytes, int]:
        """The header of a `length`-byte payload numbered `seq`, and the checksum state after
        it (the magic byte is not checksummed)."""
        header = bytes((_MAGIC_V2, length, self._incompat, 0, seq)) + self._head
        return header, _crc_hqx(header[1:].translate(_REVERSE8), 0xFFFF)

"""One vehicle's MAVLink 2 over UDP on 127.0.0.1, as PX4 SITL's links (`px4-rc.mavlink`).

Two links per vehicle: the API/offboard link (PX4 ONBOARD mode) sends to 14540+i, the GCS link
(NORMAL mode) to 14550, shared by all vehicles. Each link sends unsolicited to its remote port and,
once a packet arrives, replies to that packet's source address (the emulated ArduCopter uses the
same two links). pymavlink's `MAVLink` class
encodes (MAVLink 2 from the first packet) and decodes; garbage bytes and bad CRCs are counted and
dropped, so one bad client cannot stop the others being served.

With a signing key (`Signing`) both links sign all they send, as PX4 and ArduPilot do once
keyed, and, when it is required, drop what is not signed with the key (PX4's MAV_SIGN_CFG 1 on
a link other than USB, 2 on every link; ArduPilot on every link but USB) but the few messages
they take unsigned (`mavlink_signing.UNSIGNED_ALLOWED`), counted (`unsigned`, `bad_signature`).
"""

from __future__ import annotations

import contextlib
import math
import socket
import struct
from dataclasses import dataclass, field
from typing import Any, ClassVar

from pymavlink.dialects.v20 import common as mav

from coop_fc.adapters import mavlink_signing

# The two links of a vehicle; an emulator's reply names its link, None = every link.
LINK_API, LINK_GCS = 0, 1
Outgoing = tuple[Any, int | None]
MAX_DATAGRAM = 65535


@dataclass
class LinkCounters:
    """Per-link receive statistics."""

    received: int = 0
    bad_crc: int = 0
    garbage_bytes: int = 0
    other_system: int = 0
    unsigned: int = 0  # dropped: not signed, on a link requiring signing
    bad_signature: int = 0  # dropped: signed with another key, or replayed
    by_type: dict[str, int] = field(default_factory=dict)


@dataclass(frozen=True)
class Signing:
    """The vehicle's MAVLink 2 signing key, and whether its links require signed frames."""

    key: bytes
    required: bool



class _Sink:
    """File-like sink pymavlink writes packed frames into."""

    def __init__(self) -> None:
        self.frames: list[bytes] = []

    def write(self, data: bytes) -> None:
        self.frames.append(bytes(data))


class _Link:
    def __init__(self, sysid: int, compid: int, bind_port: int, remote_port: int,
                 link_id: int, signing: Signing | None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind(("127.0.0.1", bind_port))
        except OSError as e:
            self.sock.close()
            raise OSError(f"cannot bind MAVLink UDP 127.0.0.1:{bind_port}: {e.strerror}") from e
        self.sock.setblocking(False)
        self.remote: tuple[str, int] = ("127.0.0.1", remote_port)
        self.sink = _Sink()
        self.encoder = mav.MAVLink(self.sink, srcSystem=sysid, srcComponent=compid)
        self.decoder = mav.MAVLink(None)
        self.decoder.robust_parsing = True
        if signing is not None:
            mavlink_signing.set_up(self.encoder, signing.key, sign_outgoing=True, link_id=link_id)
            mavlink_signing.set_up(
                self.decoder, signing.key, sign_outgoing=False,
                allow_unsigned=mavlink_signing.UNSIGNED_ALLOWED if signing.required else None,
            )
        self.counters = LinkCounters()

    @property
    def port(self) -> int:
        return int(self.sock.getsockname()[1])


class MavlinkEndpoint:
    """The two UDP links of one emulated vehicle."""

    def __init__(
        self, sysid: int, api_bind_port: int, api_remote_port: int, gcs_bind_port: int,
        gcs_remote_port: int, compid: int = 1, signing: Signing | None = None,
    ) -> None:
        self.sysid = sysid
        self.links = {
            LINK_API: _Link(sysid, compid, api_bind_port, api_remote_port, LINK_API, signing),
            LINK_GCS: _Link(sysid, compid, gcs_bind_port, gcs_remote_port, LINK_GCS, signing),
        }

    def sockets(self) -> list[tuple[int, socket.socket]]:
        return [(link_id, link.sock) for link_id, link in self.links.items()]

    def receive(self, link_id: int) -> list[Any]:
        """Drain `link_id`'s socket; returns messages addressed to this system or broadcast."""
        link = self.links[link_id]
        out: list[Any] = []
        while True:
            try:
                data, addr = link.sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return out
            except ConnectionResetError:
                continue  # an ICMP port-unreachable for an earlier send; keep serving
            msgs = self._decode(link, data)
            if msgs:
                link.remote = (addr[0], addr[1])
            out.extend(msgs)

    def _decode(self, link: _Link, data: bytes) -> list[Any]:
        c = link.counters
        decoder = link.decoder
        try:
            msgs = decoder.parse_buffer(data) or []
        except mav.MAVError:
            msgs = []
            c.garbage_bytes += len(data)
        # A datagram carries whole frames: a truncated tail is garbage, not the next one's start.
        leftover = len(decoder.buf) - decoder.buf_index
        if leftover > 0:
            c.garbage_bytes += leftover
        decoder.buf = bytearray()
        decoder.buf_index = 0
        decoder.expected_length = mav.HEADER_LEN_V1 + 2
        good = []
        for m in msgs:
            kind = m.get_type()
            if kind == "BAD_DATA":
                reason = str(getattr(m, "reason", ""))
                if reason == "Invalid signature":
                    if mavlink_signing.rejected_unsigned(m):
                        c.unsigned += 1
                    else:
                        c.bad_signature += 1
                elif "invalid MAVLink CRC" in reason:
                    c.bad_crc += 1
                else:
                    c.garbage_bytes += len(m.data)
                continue
            target = getattr(m, "target_system", 0)
            if target not in (0, self.sysid):
                c.other_system += 1
                continue
            c.received += 1
            c.by_type[kind] = c.by_type.get(kind, 0) + 1
            good.append(m)
        return good

    def send(self, outgoing: list[Outgoing]) -> None:
        """Send each message on its link, or on every link when its link is None."""
        for msg, link_id in outgoing:
            targets = self.links.values() if link_id is None else (self.links[link_id],)
            for link in targets:
                self._send(link, msg)

    def send_on(self, link_id: int, msgs: list[Any]) -> None:
        link = self.links[link_id]
        for msg in msgs:
            self._send(link, msg)

    def _send(self, link: _Link, msg: Any) -> None:
        link.encoder.send(msg)
        for frame in link.sink.frames:
            # Nobody listening yet (ECONNREFUSED) or a full buffer: UDP semantics, drop it.
            with contextlib.suppress(OSError):
                link.sock.sendto(frame, link.remote)
        link.sink.frames.clear()

    def close(self) -> None:
        for link in self.links.values():
            link.sock.close()

    def counters(self) -> dict[str, LinkCounters]:
        return {"api": self.links[LINK_API].counters, "gcs": self.links[LINK_GCS].counters}


MAVLINK_MSG_ID_PROTOCOL_VERSION = 300


class ProtocolVersionMessage(mav.MAVLink_message):  # type: ignore[misc]  # pymavlink: untyped
    """PROTOCOL_VERSION (#300), which pymavlink's generated dialects leave out (common.xml marks
    it work in progress); laid out and framed as mavgen's classes are: version, min_version,
    max_version (uint16), spec_version_hash and library_version_hash (uint8[8]), CRC_EXTRA 217.
    Only MAVLink 2 carries it (a message id above 255)."""

    id = MAVLINK_MSG_ID_PROTOCOL_VERSION
    msgname = "PROTOCOL_VERSION"
    fieldnames: ClassVar[list[str]] = [
        "version", "min_version", "max_version", "spec_version_hash", "library_version_hash"]
    ordered_fieldnames: ClassVar[list[str]] = fieldnames
    crc_extra = 217
    unpacker = struct.Struct("<HHH8s8s")
    instance_field = None
    instance_offset = -1

    def __init__(self, version: int, min_version: int, max_version: int,
                 spec_version_hash: bytes = bytes(8), library_version_hash: bytes = bytes(8),
                 ) -> None:
        mav.MAVLink_message.__init__(self, self.id, self.msgname)
        self._fieldnames = self.fieldnames
        self._instance_field = self.instance_field
        self._instance_offset = self.instance_offset
        self.version = version
        self.min_version = min_version
        self.max_version = max_version
        self.spec_version_hash = spec_version_hash
        self.library_version_hash = library_version_hash

    def pack(self, mav_: Any, force_mavlink1: bool = False) -> bytes:
        payload = self.unpacker.pack(self.version, self.min_version, self.max_version,
                                     self.spec_version_hash, self.library_version_hash)
        frame: bytes = self._pack(mav_, self.crc_extra, payload, force_mavlink1=force_mavlink1)
        return frame


# Messages an emulator sends that the dialect does not know, by id.
_NOT_IN_DIALECT = {MAVLINK_MSG_ID_PROTOCOL_VERSION: ProtocolVersionMessage.msgname}


def message_name(msg_id: int) -> str | None:
    """The MAVLink message name of an id (for SET_MESSAGE_INTERVAL, REQUEST_MESSAGE)."""
    cls = mav.mavlink_map.get(msg_id)
    return _NOT_IN_DIALECT.get(msg_id) if cls is None else str(cls.msgname)


def int_param(value: float) -> int:
    """A command parameter as an integer; NaN ("unused" for many senders) reads as -1."""
    return int(value) if math.isfinite(value) else -1

"""The raw MAVLink channel of a companion log: its datagrams, the messages in them, the load;
and the measured attitude and the battery a MAVLink message carries.

The companion logs every datagram it sends ("tx") and receives ("rx") on `TOPIC_MAVLINK` as
bytes; pymavlink parses them back, one parser per direction (a datagram may hold several
messages). `read_raw` takes from one pass over the channel (on a long flight most of the log)
what the link carried per direction and message type, the per-drone link budget measured on the
flight rather than estimated, and the measured attitude (`measured_attitude`) and the battery
the autopilot reported, from the log of either backend: the MAVSDK backend logs no bytes, but
the fields of the messages it receives as JSON text, with their sender. The autopilot is the
sender the companion takes its telemetry from (`autopilot_source`): the autopilot component of
the vehicle's system, not a gimbal or a camera of the vehicle, nor another system on the link.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Iterator, Mapping
from typing import Any

from coop_fc.adapters.link import MAV_COMP_ID_AUTOPILOT1, battery_remaining_pct
from coop_fc.core import frames, quat
from coop_fc.core.quat import Quat
from coop_fc.core.vec import Vec3
from coop_fc.flightlog import codec
from coop_fc.flightlog.reader import FlightLog
from coop_fc.flightlog.records import TOPIC_MAVLINK, MavlinkFrame

# The first byte of a MAVLink 1 and a MAVLink 2 frame. The MAVSDK backend has no raw bytes and
# logs the messages it receives as JSON text (`{"HEARTBEAT":{...}}`) on the same channel.
_MAGIC = (0xFE, 0xFD)


def holds_frames(log: FlightLog) -> bool:
    """Whether the raw channel holds MAVLink frames (the pymavlink backend's log), not the
    MAVSDK backend's decoded messages."""
    return any(data[:1] and data[0] in _MAGIC for _, _, data in datagrams(log))


def datagrams(log: FlightLog) -> Iterator[tuple[int, str, bytes]]:
    """(log_time_us, "tx" | "rx", bytes) of every logged datagram, in write order."""
    if not log.has(TOPIC_MAVLINK):
        return
    decode = codec.decoder(MavlinkFrame)
    for r in log.topic_records(TOPIC_MAVLINK):
        frame: MavlinkFrame = decode(codec.loads(r.data))
        yield r.log_time_us, frame.direction, frame.data


def _frame_parser() -> Callable[[str, bytes], list[Any]]:
    """A parse of one datagram of a direction into its pymavlink messages, with a parser per
    direction (a frame may go on in the next datagram); bytes that do not parse (a torn
    datagram) are skipped."""
    from pymavlink.dialects.v20 import common as mavlink

    parsers: dict[str, Any] = {}

    def parse(way: str, data: bytes) -> list[Any]:
        parser = parsers.get(way)
        if parser is None:
            parser = parsers[way] = mavlink.MAVLink(None)
            parser.robust_parsing = True
        return [msg for msg in parser.parse_buffer(data) or [] if msg.get_type() != "BAD_DATA"]

    return parse


def messages(log: FlightLog, direction: str | None = None) -> Iterator[tuple[int, str, Any]]:
    """(log_time_us, direction, pymavlink message) of every parsed message, optionally of one
    direction only."""
    parse = _frame_parser()
    for t_us, way, data in datagrams(log):
        if direction is None or way == direction:
            for msg in parse(way, data):
                yield t_us, way, msg


ATTITUDE_MESSAGES = ("ATTITUDE_QUATERNION", "ATTITUDE")
"""The messages a measured attitude is read from, preferred first: PX4 streams both, ArduCopter
streams ATTITUDE only (its EXTRA1 stream; ATTITUDE_QUATERNION is not in its default streams)."""


def measured_attitude(kind: str, fields: Mapping[str, Any]) -> tuple[Quat, Vec3] | None:
    """(q_enu_flu, body rates FLU rad/s) of an ATTITUDE_QUATERNION or ATTITUDE message of type
    `kind`, from its fields by name (a parsed frame's or the MAVSDK backend's text; NED/FRD on
    the wire, ATTITUDE's roll, pitch, yaw intrinsic Z-Y-X); None for any other type."""
    if kind == "ATTITUDE_QUATERNION":
        q_ned_frd: Quat = (float(fields["q1"]), float(fields["q2"]), float(fields["q3"]),
                           float(fields["q4"]))
    elif kind == "ATTITUDE":
        q_ned_frd = quat.from_euler_zyx(
            float(fields["roll"]), float(fields["pitch"]), float(fields["yaw"])
        )
    else:
        return None
    omega_frd = (float(fields["rollspeed"]), float(fields["pitchspeed"]),
                 float(fields["yawspeed"]))
    return frames.q_ned_frd_to_enu_flu(q_ned_frd), frames.frd_to_flu(omega_frd)


def autopilot_source(log: FlightLog) -> tuple[int | None, int]:
    """(system id, component id) of the sender the companion takes its telemetry from, as both
    backends do: the autopilot component (MAV_COMP_ID_AUTOPILOT1) of the system the log's
    configuration names (`vehicle.sysid`); system None, any, for a log whose configuration names
    none (not a companion's)."""
    vehicle = log.config.get("vehicle")
    sysid = vehicle.get("sysid") if isinstance(vehicle, dict) else None
    return (sysid if type(sysid) is int else None), MAV_COMP_ID_AUTOPILOT1


def _sent_by(source: tuple[int, int] | None, autopilot: tuple[int | None, int]) -> bool:
    """Whether a message from `source` is one of `autopilot` (`autopilot_source`). A MAVSDK
    backend's record of a log written before it logged the sender (no "source") is taken as the
    autopilot's: that backend logged its own system's messages only, of which component the log
    cannot tell."""
    if source is None:
        return True
    sysid, compid = autopilot
    return source[1] == compid and (sysid is None or source[0] == sysid)


def _text_message(data: bytes) -> tuple[str, Mapping[str, Any], tuple[int, int] | None] | None:
    """(message type, its fields, (system id, component id) of its sender) of a message the
    MAVSDK backend logged as JSON text, `{"SYS_STATUS":{...},"source":[1,1]}` (the sender None
    in a log written before it was logged); None for text that is no message (a line cut
    short)."""
    try:
        decoded = json.loads(data)
    except ValueError:
        return None
    if not isinstance(decoded, dict):
        return None
    source = decoded.pop("source", None)
    if len(decoded) != 1:
        return None
    ((kind, fields),) = decoded.items()
    if not isinstance(fields, dict):
        return None
    if source is None:
        return kind, fields, None
    if (isinstance(source, list) and len(source) == 2
            and all(type(i) is int for i in source)):
        return kind, fields, (source[0], source[1])
    return None


BATTERY_MESSAGE = "SYS_STATUS"
"""The message the battery is read from: the one the companion's battery checks read
(`supervisor.battery_takeoff_min_pct`, `battery_warn_pct`, `battery_land_pct`), which both
backends log."""
VOLTAGE_UNKNOWN_MV = 0xFFFF
"""SYS_STATUS voltage_battery (mV) of an autopilot that does not measure it: UINT16_MAX."""


@dataclasses.dataclass(frozen=True)
class Battery:
    remaining_pct: int | None
    """battery_remaining, %, as the companion reads it (`battery_remaining_pct`); None for -1."""
    voltage_v: float | None
    """The pack voltage, V; None where the autopilot sent UINT16_MAX."""


def battery(fields: Mapping[str, Any]) -> Battery:
    """The battery of a SYS_STATUS message's fields."""
    mv = int(fields["voltage_battery"])
    return Battery(battery_remaining_pct(int(fields["battery_remaining"])),
                   None if mv == VOLTAGE_UNKNOWN_MV else mv / 1000.0)


@dataclasses.dataclass(frozen=True)
class MessageTraffic:
    direction: str
    name: str
    count: int
    rate_hz: float
    bytes_per_s: float
    """MAVLink frame bytes (header, payload, CRC, signature if any): UDP payload."""


@dataclasses.dataclass(frozen=True)
class LinkTraffic:
    span_s: float
    """From the first to the last logged datagram."""
    tx_bytes_per_s: float
    rx_bytes_per_s: float
    by_message: tuple[MessageTraffic, ...]
    """Per direction (tx first), largest load first."""


@dataclasses.dataclass(frozen=True)
class RawChannel:
    """What `read_raw` takes from the raw channel."""

    link: LinkTraffic | None
    """The link's load over the logged span, every sender's; None without MAVLink frames (no
    raw channel, or the MAVSDK backend's text)."""
    batteries: tuple[tuple[int, Battery], ...]
    """(log_time_us, Battery) of every SYS_STATUS the autopilot sent (`autopilot_source`: not a
    gimbal's or another system's), in write order."""
    attitudes: tuple[tuple[int, str, Quat, Vec3], ...]
    """(log_time_us, message type, q_enu_flu, body rates FLU rad/s) of every ATTITUDE_QUATERNION
    and ATTITUDE the autopilot sent (`measured_attitude`), in write order."""


_READ = (BATTERY_MESSAGE, *ATTITUDE_MESSAGES)
"""The autopilot's messages `read_raw` reads the fields of."""


def read_raw(log: FlightLog) -> RawChannel:
    """The link's load and the autopilot's measured attitude and battery, from one pass over the
    raw channel: each datagram decoded once, and parsed as MAVLink frames (a pymavlink-backend
    log) or read as the MAVSDK backend's JSON text of one received message (`_text_message`),
    which opens with "{", as no frame does."""
    autopilot = autopilot_source(log)
    parse = _frame_parser()
    counts: dict[tuple[str, str], list[int]] = {}
    first = last = None
    batteries: list[tuple[int, Battery]] = []
    attitudes: list[tuple[int, str, Quat, Vec3]] = []

    def take(t_us: int, kind: str, fields: Mapping[str, Any]) -> None:
        if kind == BATTERY_MESSAGE:
            batteries.append((t_us, battery(fields)))
        elif (measured := measured_attitude(kind, fields)) is not None:
            attitudes.append((t_us, kind, *measured))

    for t_us, way, data in datagrams(log):
        if data[:1] == b"{":
            if way == "rx" and (message := _text_message(data)) is not None:
                kind, fields, source = message
                if kind in _READ and _sent_by(source, autopilot):
                    take(t_us, kind, fields)
            continue
        for msg in parse(way, data):
            first = t_us if first is None else first
            last = t_us
            kind = msg.get_type()
            entry = counts.setdefault((way, kind), [0, 0])
            entry[0] += 1
            entry[1] += len(msg.get_msgbuf())
            if (way == "rx" and kind in _READ
                    and _sent_by((msg.get_srcSystem(), msg.get_srcComponent()), autopilot)):
                take(t_us, kind, msg.to_dict())
    link = None if first is None or last is None else _link_traffic(counts, last - first)
    return RawChannel(link, tuple(batteries), tuple(attitudes))


def _link_traffic(counts: Mapping[tuple[str, str], list[int]], span_us: int) -> LinkTraffic:
    """The load of the (count, frame bytes) of each (direction, message type) over `span_us`."""
    span_s = max(span_us * 1e-6, 1e-6)
    rows = [
        MessageTraffic(way, name, n, n / span_s, size / span_s)
        for (way, name), (n, size) in counts.items()
    ]
    rows.sort(key=lambda m: (m.direction != "tx", -m.bytes_per_s))
    total = {way: sum(m.bytes_per_s for m in rows if m.direction == way) for way in ("tx", "rx")}
    return LinkTraffic(span_s, total["tx"], total["rx"], tuple(rows))

"""NatNet 4.0 packets (OptiTrack Motive 3.0's streaming protocol) as Motive lays them out.

Little-endian throughout. Every packet is `uint16 message id, uint16 payload size, payload`.
Served version: NatNet 4.0 (no per-dataset byte sizes, which 4.1 added; no precision timestamp,
which 4.1 added to the frame suffix). Rigid-body markers live in the model definitions (>= 3.0).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

NAT_CONNECT = 0
NAT_SERVERINFO = 1
NAT_REQUEST = 2
NAT_RESPONSE = 3
NAT_REQUEST_MODELDEF = 4
NAT_MODELDEF = 5
NAT_REQUEST_FRAMEOFDATA = 6
NAT_FRAMEOFDATA = 7
NAT_MESSAGESTRING = 8
NAT_DISCONNECT = 9
NAT_KEEPALIVE = 10
NAT_UNRECOGNIZED_REQUEST = 100

NATNET_VERSION = (4, 0, 0, 0)
SERVER_VERSION = (3, 0, 0, 0)
APPLICATION_NAME = "Motive"
DATASET_RIGID_BODY = 1
# Stamps in the frame suffix count ticks of this clock (reported in SERVERINFO).
CLOCK_HZ = 10_000_000


@dataclass(frozen=True)
class RigidBodySample:
    """One rigid body in one frame, already in Motive's world frame and units (m)."""

    body_id: int
    position_m: tuple[float, float, float]
    rotation_xyzw: tuple[float, float, float, float]
    tracking_valid: bool
    mean_error_m: float = 0.0002


def packet(message_id: int, payload: bytes) -> bytes:
    return struct.pack("<HH", message_id, len(payload)) + payload


def split(data: bytes) -> tuple[int, bytes]:
    """(message id, payload) of a received packet; ValueError if truncated."""
    if len(data) < 4:
        raise ValueError(f"NatNet packet of {len(data)} bytes is shorter than its header")
    message_id, size = struct.unpack_from("<HH", data)
    if len(data) - 4 < size:
        raise ValueError(f"NatNet packet declares {size} payload bytes, has {len(data) - 4}")
    return message_id, data[4 : 4 + size]


def server_info(data_port: int, multicast: bool, multicast_group: str) -> bytes:
    """NAT_SERVERINFO: app name[256], server version, NatNet version, clock, data port, mcast."""
    name = APPLICATION_NAME.encode().ljust(256, b"\0")
    group = bytes(int(part) for part in multicast_group.split("."))
    payload = (
        name
        + bytes(SERVER_VERSION)
        + bytes(NATNET_VERSION)
        + struct.pack("<QHB", CLOCK_HZ, data_port, int(multicast))
        + group
    )
    return packet(NAT_SERVERINFO, payload)


def model_definitions(bodies: list[tuple[int, str]]) -> bytes:
    """NAT_MODELDEF with one rigid-body description per (id, name); no parents, no markers."""
    parts = [struct.pack("<I", len(bodies))]
    for body_id, name in bodies:
        parts.append(struct.pack("<I", DATASET_RIGID_BODY))
        parts.append(name.encode() + b"\0")
        parts.append(struct.pack("<iifffI", body_id, -1, 0.0, 0.0, 0.0, 0))
    return packet(NAT_MODELDEF, b"".join(parts))


_RIGID_BODY = struct.Struct("<I3f4ffH")


def frame_of_data(
    frame_number: int,
    bodies: list[RigidBodySample],
    timestamp_s: float,
    exposure_ticks: int,
    received_ticks: int,
    transmit_ticks: int,
) -> bytes:
    """NAT_FRAMEOFDATA: prefix, empty marker sets and markers, rigid bodies, empty skeletons,
    labeled markers, force plates and devices, then the suffix with its timestamps."""
    parts = [struct.pack("<III", frame_number, 0, 0), struct.pack("<I", len(bodies))]
    for b in bodies:
        parts.append(
            _RIGID_BODY.pack(
                b.body_id, *b.position_m, *b.rotation_xyzw, b.mean_error_m, int(b.tracking_valid)
            )
        )
    parts.append(struct.pack("<IIII", 0, 0, 0, 0))  # skeletons, labeled markers, plates, devices
    parts.append(
        struct.pack(
            "<IIdQQQH", 0, 0, timestamp_s, exposure_ticks, received_ticks, transmit_ticks, 0
        )
    )
    return packet(NAT_FRAMEOFDATA, b"".join(parts))


def response(text: str) -> bytes:
    return packet(NAT_RESPONSE, text.encode() + b"\0")


def unrecognized() -> bytes:
    return packet(NAT_UNRECOGNIZED_REQUEST, b"")

"""Small single-vehicle flights written as a MAVLink .tlog (pymavlink) and a PX4 .ulg (by the ULog
file-format spec, read back with pyulog in the tests), with the NED/FRD truth they hold."""

from __future__ import annotations

import dataclasses
import math
import struct
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink


@dataclasses.dataclass(frozen=True)
class NedSample:
    t_us: int
    p_ned_m: tuple[float, float, float]
    v_ned_m_s: tuple[float, float, float]
    q_ned_frd: tuple[float, float, float, float]
    omega_frd_rad_s: tuple[float, float, float]


def circle_flight(n: int = 200, rate_hz: float = 50.0) -> list[NedSample]:
    """Hover 1.2 m up on a 0.5 m circle, yawing slowly, values exactly representable in float32."""
    out = []
    for i in range(n):
        t = i / rate_hz
        a = 0.4 * t
        f32 = lambda x: struct.unpack("<f", struct.pack("<f", x))[0]  # noqa: E731
        p = (f32(0.5 * math.cos(a)), f32(0.5 * math.sin(a)), f32(-1.2))
        v = (f32(-0.2 * math.sin(a)), f32(0.2 * math.cos(a)), f32(0.0))
        yaw = 0.1 * t
        q = (f32(math.cos(yaw / 2)), f32(0.0), f32(0.0), f32(math.sin(yaw / 2)))
        out.append(NedSample(round(t * 1e6) + 1_000_000, p, v, q, (0.0, 0.0, f32(0.1))))
    return out


def euler_zyx(q: tuple[float, float, float, float]) -> tuple[float, float, float]:
    """(roll, pitch, yaw) of a unit quaternion (w, x, y, z), intrinsic Z-Y-X, as MAVLink's
    ATTITUDE carries them (the textbook formulas, written here apart from coop_fc.core)."""
    w, x, y, z = q
    return (
        math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)),
        math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x)))),
        math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)),
    )


def write_tlog(path: Path, samples: list[NedSample], *, attitude: str = "quaternion") -> None:
    """A telemetry log as mavutil writes it: 8-byte big-endian µs stamp, then the packet. The
    attitude as ATTITUDE_QUATERNION (PX4), or with `attitude="euler"` as ATTITUDE (ArduCopter's
    default streams)."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    with path.open("wb") as f:
        for s in samples:
            ms = s.t_us // 1000
            msgs = [
                mavlink.MAVLink_attitude_quaternion_message(
                    ms, *s.q_ned_frd, *s.omega_frd_rad_s, [0.0, 0.0, 0.0, 0.0]
                ) if attitude == "quaternion" else mavlink.MAVLink_attitude_message(
                    ms, *euler_zyx(s.q_ned_frd), *s.omega_frd_rad_s
                ),
                mavlink.MAVLink_local_position_ned_message(ms, *s.p_ned_m, *s.v_ned_m_s),
            ]
            for msg in msgs:
                f.write(struct.pack(">Q", 1_700_000_000_000_000 + s.t_us) + msg.pack(mav))


def _ulog_msg(kind: bytes, body: bytes) -> bytes:
    return struct.pack("<HB", len(body), kind[0]) + body


def write_ulog(path: Path, samples: list[NedSample]) -> None:
    """A minimal PX4 ULog (file format version 1) with the three topics coop-fc imports."""
    formats = {
        "vehicle_local_position": "uint64_t timestamp;float x;float y;float z;"
        "float vx;float vy;float vz;",
        "vehicle_attitude": "uint64_t timestamp;float[4] q;",
        "vehicle_angular_velocity": "uint64_t timestamp;float[3] xyz;",
    }
    out = bytearray(b"ULog\x01\x12\x35" + bytes([1]) + struct.pack("<Q", samples[0].t_us))
    out += _ulog_msg(b"B", bytes(16) + struct.pack("<3Q", 0, 0, 0))
    for name, fields in formats.items():
        out += _ulog_msg(b"F", f"{name}:{fields}".encode())
    key = b"char[6] sys_name"
    out += _ulog_msg(b"I", bytes([len(key)]) + key + b"PX4sim")
    for msg_id, name in enumerate(formats):
        out += _ulog_msg(b"A", struct.pack("<BH", 0, msg_id) + name.encode())
    for s in samples:
        out += _ulog_msg(b"D", struct.pack("<HQ4f", 1, s.t_us, *s.q_ned_frd))
        out += _ulog_msg(b"D", struct.pack("<HQ3f", 2, s.t_us, *s.omega_frd_rad_s))
        out += _ulog_msg(b"D", struct.pack("<HQ6f", 0, s.t_us, *s.p_ned_m, *s.v_ned_m_s))
    path.write_bytes(bytes(out))

"""Read a single vehicle's flight from a MAVLink telemetry log (.tlog) or a PX4 ULog (.ulg).

Both become the same series of `VehicleSample`s in coop-fc's frames (ENU world, FLU body,
converted by `coop_fc.core.frames`), one per local-position sample, with the latest attitude at or
before it (zero-order hold). Time is the autopilot's boot clock (MAVLink `time_boot_ms`, ULog
`timestamp` µs), which is steadier than the ground station's receive stamps.
"""

from __future__ import annotations

import bisect
import dataclasses
from pathlib import Path

from coop_fc.core import frames
from coop_fc.core.quat import Quat
from coop_fc.core.vec import Vec3
from coop_fc.extras import needs
from coop_fc.flightlog.mavlink_traffic import ATTITUDE_MESSAGES, measured_attitude
from coop_fc.flightlog.reader import not_a_file


class FlightImportError(ValueError):
    """The file cannot be read as a flight of one vehicle."""


@dataclasses.dataclass(frozen=True)
class VehicleSample:
    """One moment of an imported flight."""

    t_us: int
    """Autopilot boot time, µs."""
    p_enu_m: Vec3
    v_enu_m_s: Vec3
    q_enu_flu: Quat
    omega_flu_rad_s: Vec3
    """Body angular velocity (zero when the log has none)."""


@dataclasses.dataclass(frozen=True)
class _Attitude:
    t_us: int
    q_enu_flu: Quat
    omega_flu_rad_s: Vec3


def _merge(
    positions: list[tuple[int, Vec3, Vec3]], attitudes: list[_Attitude], source: Path
) -> list[VehicleSample]:
    if not positions:
        raise FlightImportError(
            f"{source}: no local position (LOCAL_POSITION_NED / vehicle_local_position)"
        )
    if not attitudes:
        raise FlightImportError(
            f"{source}: no attitude (ATTITUDE_QUATERNION or ATTITUDE / vehicle_attitude)"
        )
    attitudes.sort(key=lambda a: a.t_us)
    stamps = [a.t_us for a in attitudes]
    out = []
    for t_us, p, v in sorted(positions, key=lambda s: s[0]):
        i = bisect.bisect_right(stamps, t_us) - 1
        if i < 0:
            continue  # before the first attitude: nothing to hold yet
        a = attitudes[i]
        out.append(VehicleSample(t_us, p, v, a.q_enu_flu, a.omega_flu_rad_s))
    if not out:
        raise FlightImportError(f"{source}: no position sample after the first attitude sample")
    return out


def read_tlog(path: str | Path) -> list[VehicleSample]:
    """Samples from a MAVLink telemetry log (LOCAL_POSITION_NED + ATTITUDE_QUATERNION, or
    ATTITUDE where the log has no quaternion: ArduCopter's)."""
    from pymavlink import mavutil

    p = Path(path)
    if reason := not_a_file(p):
        raise FlightImportError(f"{p}: {reason}")
    mlog = mavutil.mavlink_connection(str(p), dialect="common")
    positions: list[tuple[int, Vec3, Vec3]] = []
    attitudes: dict[str, list[_Attitude]] = {kind: [] for kind in ATTITUDE_MESSAGES}
    try:
        while True:
            msg = mlog.recv_match(type=["LOCAL_POSITION_NED", *ATTITUDE_MESSAGES])
            if msg is None:
                break
            t_us = int(msg.time_boot_ms) * 1000
            if msg.get_type() == "LOCAL_POSITION_NED":
                positions.append((
                    t_us,
                    frames.ned_to_enu((float(msg.x), float(msg.y), float(msg.z))),
                    frames.ned_to_enu((float(msg.vx), float(msg.vy), float(msg.vz))),
                ))
            elif (measured := measured_attitude(msg.get_type(), msg.to_dict())) is not None:
                attitudes[msg.get_type()].append(_Attitude(t_us, *measured))
    finally:
        mlog.close()
    # The quaternions where the autopilot sent them (PX4 sends both), else ATTITUDE (ArduCopter).
    return _merge(positions, next((a for a in attitudes.values() if a), []), p)


def read_ulog(path: str | Path) -> list[VehicleSample]:
    """Samples from a PX4 ULog (vehicle_local_position + vehicle_attitude, and
    vehicle_angular_velocity when logged)."""
    with needs("ulog"):
        from pyulog import ULog

    p = Path(path)
    if reason := not_a_file(p):
        raise FlightImportError(f"{p}: {reason}")
    wanted = ["vehicle_local_position", "vehicle_attitude", "vehicle_angular_velocity"]
    try:
        ulog = ULog(str(p), wanted)
    except Exception as e:  # pyulog raises bare exceptions on a malformed file
        raise FlightImportError(f"{p}: not a readable ULog ({e})") from None
    data = {d.name: d.data for d in ulog.data_list if d.multi_id == 0}
    positions: list[tuple[int, Vec3, Vec3]] = []
    if "vehicle_local_position" in data:
        lp = data["vehicle_local_position"]
        for i in range(len(lp["timestamp"])):
            positions.append((
                int(lp["timestamp"][i]),
                frames.ned_to_enu((float(lp["x"][i]), float(lp["y"][i]), float(lp["z"][i]))),
                frames.ned_to_enu((float(lp["vx"][i]), float(lp["vy"][i]), float(lp["vz"][i]))),
            ))
    rates: list[tuple[int, Vec3]] = []
    if "vehicle_angular_velocity" in data:
        av = data["vehicle_angular_velocity"]
        rates = [
            (int(av["timestamp"][i]),
             frames.frd_to_flu((float(av["xyz[0]"][i]), float(av["xyz[1]"][i]),
                                float(av["xyz[2]"][i]))))
            for i in range(len(av["timestamp"]))
        ]
    rate_stamps = [r[0] for r in rates]
    attitudes: list[_Attitude] = []
    if "vehicle_attitude" in data:
        va = data["vehicle_attitude"]
        for i in range(len(va["timestamp"])):
            t_us = int(va["timestamp"][i])
            q: Quat = (
                float(va["q[0]"][i]), float(va["q[1]"][i]),
                float(va["q[2]"][i]), float(va["q[3]"][i]),
            )
            j = bisect.bisect_right(rate_stamps, t_us) - 1
            omega = rates[j][1] if j >= 0 else (0.0, 0.0, 0.0)
            attitudes.append(_Attitude(t_us, frames.q_ned_frd_to_enu_flu(q), omega))
    return _merge(positions, attitudes, p)


def read_flight(path: str | Path) -> list[VehicleSample]:
    """Dispatch on the extension: .tlog or .ulg."""
    suffix = Path(path).suffix.lower()
    if suffix == ".tlog":
        return read_tlog(path)
    if suffix == ".ulg":
        return read_ulog(path)
    raise FlightImportError(f"{path}: unknown flight-log type {suffix!r} (expected .tlog or .ulg)")

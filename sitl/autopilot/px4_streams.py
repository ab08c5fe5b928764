"""Per-link telemetry scheduling at PX4's default stream rates (`mavlink_main.cpp`).

The API/offboard link runs in PX4's ONBOARD mode, the GCS link in NORMAL mode. HEARTBEAT is sent
at 1 Hz on every link and is not a configurable stream (SET_MESSAGE_INTERVAL on it fails).
"""

from __future__ import annotations

import math

ONBOARD_RATES_HZ: dict[str, float] = {
    "ATTITUDE": 100.0,
    "ATTITUDE_QUATERNION": 50.0,
    "HIGHRES_IMU": 50.0,
    "LOCAL_POSITION_NED": 30.0,
    "ODOMETRY": 30.0,
    "ALTITUDE": 10.0,
    "ATTITUDE_TARGET": 10.0,
    "TIMESYNC": 10.0,
    "SYS_STATUS": 5.0,
    "EXTENDED_SYS_STATE": 5.0,
    "ESTIMATOR_STATUS": 1.0,
    "PING": 1.0,
    "BATTERY_STATUS": 0.5,
    "HOME_POSITION": 0.5,
}

NORMAL_RATES_HZ: dict[str, float] = {
    "ATTITUDE": 15.0,
    "ATTITUDE_QUATERNION": 0.0,
    "HIGHRES_IMU": 0.0,
    "LOCAL_POSITION_NED": 1.0,
    "ODOMETRY": 0.0,
    "ALTITUDE": 1.0,
    "ATTITUDE_TARGET": 2.0,
    "TIMESYNC": 0.0,
    "SYS_STATUS": 1.0,
    "EXTENDED_SYS_STATE": 1.0,
    "ESTIMATOR_STATUS": 0.5,
    "PING": 0.1,
    "BATTERY_STATUS": 0.5,
    "HOME_POSITION": 0.5,
}

HEARTBEAT_PERIOD_S = 1.0


class StreamSchedule:
    """Which streams are due on one link; rates changeable by SET_MESSAGE_INTERVAL."""

    def __init__(self, defaults_hz: dict[str, float], start_s: float) -> None:
        self._defaults = dict(defaults_hz)
        self._period_s: dict[str, float] = {}
        self._next_s: dict[str, float] = {}
        self._next_heartbeat_s = start_s
        for name, rate in defaults_hz.items():
            self.set_rate(name, rate, start_s)

    def known(self, name: str) -> bool:
        return name in self._defaults

    def set_rate(self, name: str, rate_hz: float, now_s: float) -> None:
        """rate 0 stops the stream."""
        if rate_hz > 0.0:
            self._period_s[name] = 1.0 / rate_hz
            self._next_s[name] = now_s
        else:
            self._period_s.pop(name, None)
            self._next_s.pop(name, None)

    def set_interval_us(self, name: str, interval_us: float, now_s: float) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL semantics: <0 stop, 0 default, >0 period in µs."""
        if interval_us < 0:
            self.set_rate(name, 0.0, now_s)
        elif interval_us == 0:
            self.set_rate(name, self._defaults[name], now_s)
        else:
            self.set_rate(name, 1e6 / interval_us, now_s)

    def interval_us(self, name: str) -> int:
        """MESSAGE_INTERVAL's value: -1 when off."""
        period = self._period_s.get(name)
        return -1 if period is None else round(period * 1e6)

    def due(self, now_s: float) -> list[str]:
        """Streams due now, HEARTBEAT first; each advances by whole periods (no bursts)."""
        out: list[str] = []
        if now_s >= self._next_heartbeat_s:
            out.append("HEARTBEAT")
            self._next_heartbeat_s = _advance(self._next_heartbeat_s, HEARTBEAT_PERIOD_S, now_s)
        for name, t_next in self._next_s.items():
            if now_s >= t_next:
                out.append(name)
                self._next_s[name] = _advance(t_next, self._period_s[name], now_s)
        return out

    def next_due_s(self) -> float:
        return min([self._next_heartbeat_s, *self._next_s.values()])


def _advance(t_next: float, period_s: float, now_s: float) -> float:
    t = t_next + period_s
    if t <= now_s:  # fell behind by more than a period: skip, do not burst
        t = now_s + period_s - math.fmod(now_s - t_next, period_s)
    return t

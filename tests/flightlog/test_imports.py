"""Import of real-vehicle logs: .tlog (pymavlink) and .ulg (pyulog) into ENU/FLU samples."""

from __future__ import annotations

import math

import pytest

from coop_fc.flightlog.imports import FlightImportError, read_flight
from tests.flightlog.flights import circle_flight, write_tlog, write_ulog


def enu_expectation(s):
    """Hand conversion, independent of coop_fc.core.frames: NED (n, e, d) → ENU (e, n, -d);
    a yaw ψ about NED down is a yaw π/2 − ψ about ENU up."""
    p = (s.p_ned_m[1], s.p_ned_m[0], -s.p_ned_m[2])
    v = (s.v_ned_m_s[1], s.v_ned_m_s[0], -s.v_ned_m_s[2])
    yaw_ned = 2.0 * math.atan2(s.q_ned_frd[3], s.q_ned_frd[0])
    yaw_enu = math.pi / 2 - yaw_ned
    q = (math.cos(yaw_enu / 2), 0.0, 0.0, math.sin(yaw_enu / 2))
    omega = (s.omega_frd_rad_s[0], -s.omega_frd_rad_s[1], -s.omega_frd_rad_s[2])
    return p, v, q, omega


@pytest.mark.parametrize("suffix", [".tlog", ".ulg"])
def test_import_converts_every_sample_to_enu_flu(tmp_path, suffix):
    truth = circle_flight(n=120)
    path = tmp_path / f"flight{suffix}"
    (write_tlog if suffix == ".tlog" else write_ulog)(path, truth)
    samples = read_flight(path)
    assert len(samples) == len(truth)
    step = 1000 if suffix == ".tlog" else 1  # MAVLink carries time_boot_ms
    for got, s in zip(samples, truth, strict=True):
        p, v, q, omega = enu_expectation(s)
        assert got.t_us == (s.t_us // step) * step
        assert got.p_enu_m == pytest.approx(p, abs=1e-12)
        assert got.v_enu_m_s == pytest.approx(v, abs=1e-12)
        assert got.q_enu_flu == pytest.approx(q, abs=1e-6)
        assert got.omega_flu_rad_s == pytest.approx(omega, abs=1e-12)


def test_import_errors_are_clear(tmp_path):
    with pytest.raises(FlightImportError, match=r"unknown flight-log type '\.bin'"):
        read_flight(tmp_path / "x.bin")
    with pytest.raises(FlightImportError, match="no such file"):
        read_flight(tmp_path / "x.ulg")
    empty = tmp_path / "empty.tlog"
    empty.write_bytes(b"")
    with pytest.raises(FlightImportError, match="no local position"):
        read_flight(empty)

"""Import of real-vehicle logs: .tlog (pymavlink) and .ulg (pyulog) into ENU/FLU samples."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coop_fc.flightlog.imports import FlightImportError, read_flight
from tests.flightlog.flights import NedSample, circle_flight, write_tlog, write_ulog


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


@pytest.mark.parametrize("kind", [".tlog", ".tlog ATTITUDE", ".ulg"])
def test_import_converts_every_sample_to_enu_flu(tmp_path, kind):
    truth = circle_flight(n=120)
    suffix = kind.split()[0]
    path = tmp_path / f"flight{suffix}"
    if kind == ".ulg":
        write_ulog(path, truth)
    else:
        write_tlog(path, truth, attitude="euler" if "ATTITUDE" in kind else "quaternion")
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


def test_a_tlog_of_euler_attitudes_imports_a_tilted_attitude_as_its_rotation(tmp_path):
    """ATTITUDE's roll, pitch, yaw (NED/FRD, Z-Y-X) of a tilted vehicle: the imported ENU/FLU
    quaternion rotates as R_enu_flu = T · Rz(yaw) Ry(pitch) Rx(roll) · F, with T the NED → ENU
    axis swap and F the FLU → FRD flip, built here from rotation matrices."""
    roll, pitch, yaw = 0.3, -0.2, 1.0
    c, s = math.cos, math.sin
    rx = np.array([[1, 0, 0], [0, c(roll), -s(roll)], [0, s(roll), c(roll)]])
    ry = np.array([[c(pitch), 0, s(pitch)], [0, 1, 0], [-s(pitch), 0, c(pitch)]])
    rz = np.array([[c(yaw), -s(yaw), 0], [s(yaw), c(yaw), 0], [0, 0, 1]])
    t = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1]])
    f = np.diag([1, -1, -1])
    expected = t @ rz @ ry @ rx @ f
    half = [(c(a / 2), s(a / 2)) for a in (roll, pitch, yaw)]
    (cr, sr), (cp, sp), (cy, sy) = half
    q_ned_frd = (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                 cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)
    sample = NedSample(1_000_000, (0.0, 0.0, -1.0), (0.0, 0.0, 0.0), q_ned_frd, (0.1, 0.2, 0.3))
    path = tmp_path / "ardu.tlog"
    write_tlog(path, [sample], attitude="euler")
    (got,) = read_flight(path)
    w, x, y, z = got.q_enu_flu
    rotation = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])
    assert rotation == pytest.approx(expected, abs=1e-6)
    assert got.omega_flu_rad_s == pytest.approx((0.1, -0.2, -0.3), abs=1e-6)


def test_import_errors_are_clear(tmp_path):
    with pytest.raises(FlightImportError, match=r"unknown flight-log type '\.bin'"):
        read_flight(tmp_path / "x.bin")
    with pytest.raises(FlightImportError, match="no such file"):
        read_flight(tmp_path / "x.ulg")
    empty = tmp_path / "empty.tlog"
    empty.write_bytes(b"")
    with pytest.raises(FlightImportError, match="no local position"):
        read_flight(empty)

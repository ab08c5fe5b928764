"""pymavlink's mavutil against the SITL process over real UDP: mode names, offboard rules,
parameters, and garbage that must be dropped, counted and survived."""

from __future__ import annotations

import os
import socket
import threading
import time
from typing import Any

import pytest
from pymavlink import mavutil

from sitl.autopilot.px4_params import SPECS, decode_int32
from tests.sitl_process.conftest import SitlRun

pytestmark = pytest.mark.process

MAV = mavutil.mavlink


def connect(port: int, sysid: int) -> Any:
    c = mavutil.mavlink_connection(
        f"udpin:127.0.0.1:{port}", source_system=200 + sysid, source_component=191
    )
    hb = c.wait_heartbeat(timeout=5)
    assert hb is not None and c.target_system == sysid
    return c


def drain(c: Any) -> None:
    """Read what is queued: a client that stops reading for a second overflows its socket
    buffer with telemetry, and the kernel then drops the reply it is waiting for."""
    while c.recv_msg() is not None:
        pass


def command(c: Any, cmd: int, *params: float) -> None:
    drain(c)
    p = [*params, 0, 0, 0, 0, 0, 0, 0][:7]
    c.mav.command_long_send(c.target_system, 1, cmd, 0, *p)


def wait(c: Any, kind: str | list[str], timeout_s: float = 3.0, **fields: Any) -> Any:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        m = c.recv_match(type=kind, blocking=True, timeout=0.2)
        if m is not None and all(getattr(m, k) == v for k, v in fields.items()):
            return m
    raise AssertionError(f"no {kind} {fields} within {timeout_s} s")


def wait_mode(c: Any, name: str, timeout_s: float) -> float:
    """Seconds until the heartbeat shows PX4 mode `name`."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        c.recv_match(type="HEARTBEAT", blocking=True, timeout=0.3)
        if c.flightmode == name:
            return time.monotonic() - t0
    raise AssertionError(f"mode still {c.flightmode}, expected {name}")


class Streamer:
    """Vision pose (the vehicle's start pose, NED) and optionally attitude setpoints, 20 Hz."""

    def __init__(self, c: Any, north_m: float, east_m: float) -> None:
        self.c, self.pose = c, (north_m, east_m, -0.08)
        self.setpoints = False
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            n, e, d = self.pose
            self.c.mav.vision_position_estimate_send(int(time.time() * 1e6), n, e, d, 0, 0, 1.57)
            if self.setpoints:
                # Level, thrust below hover: the vehicle stays on the floor.
                self.c.mav.set_attitude_target_send(
                    0, self.c.target_system, 1, 7, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0.2
                )
            time.sleep(0.05)

    def close(self) -> None:
        self._stop.set()
        self._thread.join()


def test_offboard_rules_mode_names_and_params_per_vehicle(sitl: SitlRun) -> None:
    # Vehicle i starts at ENU (0, ∓0.5): NED north = y.
    starts = {1: (-0.5, 0.0), 2: (0.5, 0.0)}
    links = {i: connect(sitl.api_base + i - 1, i) for i in (1, 2)}
    for i, c in links.items():
        assert c.flightmode == "LOITER"  # AUTO.LOITER (HOLD), PX4's custom_mode 0x03040000
        # Arming refused without a fused pose, with the reason.
        command(c, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        text = wait(c, "STATUSTEXT")
        assert text.text.startswith("Arming denied")
        ack = wait(c, "COMMAND_ACK", command=MAV.MAV_CMD_COMPONENT_ARM_DISARM)
        assert ack.result == MAV.MAV_RESULT_TEMPORARILY_REJECTED
        assert (ack.target_system, ack.target_component) == (200 + i, 191)
        # OFFBOARD refused without a setpoint stream.
        drain(c)
        c.set_mode("OFFBOARD")
        ack = wait(c, "COMMAND_ACK", command=MAV.MAV_CMD_DO_SET_MODE)
        assert ack.result == MAV.MAV_RESULT_TEMPORARILY_REJECTED
    streams = {i: Streamer(c, *starts[i]) for i, c in links.items()}
    try:
        for i, c in links.items():
            streams[i].setpoints = True
            time.sleep(0.3)
            drain(c)
            c.set_mode("OFFBOARD")
            ack = wait(c, "COMMAND_ACK", command=MAV.MAV_CMD_DO_SET_MODE)
            assert ack.result == MAV.MAV_RESULT_ACCEPTED
            wait_mode(c, "OFFBOARD", 2.5)
            command(c, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            ack = wait(c, "COMMAND_ACK", command=MAV.MAV_CMD_COMPONENT_ARM_DISARM)
            assert ack.result == MAV.MAV_RESULT_ACCEPTED
            pos = wait(c, "LOCAL_POSITION_NED")
            assert abs(pos.x - starts[i][0]) < 0.05 and abs(pos.y - starts[i][1]) < 0.05
        # The stream stops: after COM_OF_LOSS_T = 1 s the failsafe (COM_OBL_RC_ACT 0: Position).
        c = links[1]
        drain(c)
        streams[1].setpoints = False
        t_stop = time.monotonic()
        wait_mode(c, "POSCTL", 3.0)
        elapsed = time.monotonic() - t_stop
        assert 0.9 <= elapsed <= 2.0, elapsed
        hb = wait(c, "HEARTBEAT")
        assert hb.system_status == MAV.MAV_STATE_CRITICAL
        # Vehicle 2 is still in offboard: the failsafe is per vehicle.
        assert links[2].flightmode == "OFFBOARD"
    finally:
        for s in streams.values():
            s.close()
    # Parameters: the full list with count/index, bytewise INT32, per-vehicle MAV_SYS_ID.
    for i, c in links.items():
        drain(c)
        c.mav.param_request_list_send(i, 1)
        seen: dict[str, Any] = {}
        deadline = time.monotonic() + 3
        while len(seen) < len(SPECS) and time.monotonic() < deadline:
            m = c.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.3)
            if m is not None:
                assert m.param_count == len(SPECS)
                seen[m.param_id] = m
        assert sorted(seen) == sorted(SPECS)
        assert sorted(m.param_index for m in seen.values()) == list(range(len(SPECS)))
        assert decode_int32(seen["MAV_SYS_ID"].param_value) == i
        assert seen["COM_OF_LOSS_T"].param_value == pytest.approx(1.0)
    c = links[2]
    drain(c)
    c.mav.param_set_send(2, 1, b"COM_OF_LOSS_T", 0.5, MAV.MAV_PARAM_TYPE_REAL32)
    m = wait(c, "PARAM_VALUE", param_id="COM_OF_LOSS_T")
    assert m.param_value == pytest.approx(0.5)
    sitl.stop()


def bad_crc_frame(sysid: int) -> bytes:
    mav = MAV.MAVLink(None, srcSystem=250, srcComponent=1)
    frame = bytearray(mav.command_long_encode(sysid, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav))
    frame[-1] ^= 0xFF
    return bytes(frame)


def test_garbage_is_dropped_counted_and_survived(sitl: SitlRun) -> None:
    c1 = connect(sitl.api_base, 1)
    c2 = connect(sitl.api_base + 1, 2)
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{sitl.gcs_port}", source_system=255)
    addr = ("127.0.0.1", sitl.served_api_port("leader"))
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for _ in range(20):
            s.sendto(os.urandom(64), addr)
        for _ in range(5):
            s.sendto(bad_crc_frame(1), addr)
        s.sendto(b"\x00\x01", ("127.0.0.1", sitl.natnet_port))  # truncated NatNet packet
    # A command for another system on vehicle 1's port: no ACK, counted.
    c1.mav.command_long_send(9, 1, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    # ... and one for another component of this system: the autopilot ignores it, counted.
    c1.mav.command_long_send(1, 42, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    time.sleep(0.5)
    # Everyone is still served: vehicle 1 answers, vehicle 2 and the GCS link still hear.
    drain(c1)
    c1.mav.param_request_read_send(1, 1, b"MAV_TYPE", -1)
    assert decode_int32(wait(c1, "PARAM_VALUE", param_id="MAV_TYPE").param_value) == 2
    assert wait(c2, "HEARTBEAT") is not None
    sysids: set[int] = set()
    deadline = time.monotonic() + 3
    while sysids != {1, 2} and time.monotonic() < deadline:
        m = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=0.3)
        if m is not None:
            sysids.add(m.get_srcSystem())
    assert sysids == {1, 2}  # both vehicles' GCS links send to the one shared GCS port
    sitl.stop()
    # Random datagrams are garbage (a rare one may pass as a frame with a bad CRC).
    assert sitl.counter("leader", "api", "bad_crc") >= 5
    assert sitl.counter("leader", "api", "garbage_bytes") >= 10 * 64
    assert sitl.counter("leader", "api", "other_system") == 1
    assert sitl.counter("leader", "autopilot", "ignored_other_target") == 1
    assert sitl.counter("natnet", "", "bad_packets") == 1
    assert "sitl: counters handler_errors: 0" in sitl.lines

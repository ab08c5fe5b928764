"""The emulated PX4's own modes flying the real world (physics, cables, load, inner loop), driven
faster than real time through `SitlProcess.advance_to`: HOLD holds the carried bar steady after an
offboard climb, LAND sets everything down and auto-disarms."""

from __future__ import annotations

import math
from typing import Any

from pymavlink.dialects.v20 import common as mav

from coop_fc.core import frames, quat
from coop_fc.core.vec import norm
from sitl.mocap.natnet_server import NatNetConfig
from sitl.process import Ports, ProcessOptions, SitlProcess
from sitl.scenario import load_scenario
from tests.netutil import free_udp_port
from tests.sitl_process.conftest import free_udp_block

ENC = mav.MAVLink(None, srcSystem=1, srcComponent=191)


def deliver(proc: SitlProcess, i: int, msg: Any) -> list[Any]:
    """Hand one encoded-then-decoded message to vehicle i's autopilot; return its replies."""
    decoded = mav.MAVLink(None).parse_buffer(msg.pack(ENC))[0]
    return [m for m, _ in proc.vehicles[i].emulator.handle(decoded, proc.world.time_s, 0)]


def forward_mocap(proc: SitlProcess) -> None:
    for i, s in enumerate(proc.world.vehicles()):
        n, e, d = frames.enu_to_ned(s.position_enu_m)
        deliver(proc, i, mav.MAVLink_vision_position_estimate_message(0, n, e, d, 0, 0, 0))


def fly(proc: SitlProcess, seconds: float, setpoint: tuple[Any, float] | None = None) -> None:
    end = proc.world.time_s + seconds
    while proc.world.time_s < end - 1e-9:
        forward_mocap(proc)
        if setpoint is not None:
            q, thrust = setpoint
            for i in range(len(proc.vehicles)):
                deliver(proc, i, mav.MAVLink_set_attitude_target_message(
                    0, i + 1, 1, 7, list(q), 0, 0, 0, thrust))
        proc.advance_to(proc.world.time_s + 0.02)


def command(proc: SitlProcess, i: int, cmd: int, *p: float) -> int:
    params = [*p, 0, 0, 0, 0, 0, 0, 0][:7]
    replies = deliver(proc, i, mav.MAVLink_command_long_message(i + 1, 1, cmd, 0, *params))
    (ack,) = [m for m in replies if m.get_type() == "COMMAND_ACK"]
    return int(ack.result)


def test_hold_then_land_with_the_bar() -> None:
    options = ProcessOptions(
        ports=Ports(free_udp_block(2), 0, free_udp_port(), 0),
        natnet=NatNetConfig(command_port=0),
    )
    proc = SitlProcess(load_scenario("thesis-experiment"), options, clock=lambda: 0.0)
    try:
        n = len(proc.vehicles)
        level_east = frames.q_enu_flu_to_ned_frd(quat.IDENTITY)  # keep the start heading
        fly(proc, 0.2, (level_east, 0.3))
        for i in range(n):
            assert command(proc, i, mav.MAV_CMD_DO_SET_MODE, 1, 6, 0) == mav.MAV_RESULT_ACCEPTED
            assert command(proc, i, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        t = proc.world.time_s
        while proc.world.load().position_enu_m[2] < 0.5 and proc.world.time_s < t + 6:
            fly(proc, 0.1, (level_east, 0.64))
        assert proc.world.load().position_enu_m[2] >= 0.5, "the bar was lifted"
        for i in range(n):  # HOLD (AUTO.LOITER); the setpoint stream stops
            assert command(proc, i, mav.MAV_CMD_DO_SET_MODE, 1, 4, 3) == mav.MAV_RESULT_ACCEPTED
        fly(proc, 6.0)
        before = [s.position_enu_m for s in proc.world.vehicles()]
        fly(proc, 2.0)
        for i, s in enumerate(proc.world.vehicles()):
            assert proc.vehicles[i].emulator.mode.name == "AUTO_LOITER"
            assert norm(s.velocity_enu_m_s) < 0.15, s.velocity_enu_m_s
            assert abs(s.position_enu_m[2] - before[i][2]) < 0.1
            assert s.position_enu_m[2] > 1.2  # holding the bar in the air
        assert proc.world.load().position_enu_m[2] > 0.2
        for i in range(n):
            assert command(proc, i, mav.MAV_CMD_NAV_LAND) == mav.MAV_RESULT_ACCEPTED
        t = proc.world.time_s
        while any(v.emulator.armed for v in proc.vehicles) and proc.world.time_s < t + 15:
            fly(proc, 0.5)
        assert not any(v.emulator.armed for v in proc.vehicles), "auto-disarmed after landing"
        assert all(proc.world.vehicle_on_ground(i) for i in range(n))
        assert proc.world.load().position_enu_m[2] < 0.05
        assert all(math.isfinite(c) for s in proc.world.vehicles() for c in s.position_enu_m)
    finally:
        proc.close()

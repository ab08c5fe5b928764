"""The SITL's emulated ArduCopter through pymavlink over real UDP (scenario
thesis-experiment-ardupilot): identity, modes, parameters, pose ingestion, and how GUIDED_NOGPS
reads SET_ATTITUDE_TARGET (thrust as a climb rate without GUID_OPTIONS bit 3, rejected setpoints
reset to level, GUID_TIMEOUT levels the vehicle), then LAND down to a disarm."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator, Sequence
from typing import Any

import pytest

from sitl.autopilot import ned
from tests.sitl_process.conftest import SitlRun, start_sitl
from tests.sitl_process.test_pymavlink_clients import MAV, command, connect, drain, wait

pytestmark = pytest.mark.process

GUIDED, LAND, GUIDED_NOGPS = 4, 9, 20
ATTITUDE_AND_THRUST = 7  # all body rates ignored
Q_FACING_EAST = ned.quat_from_euler(0.0, 0.0, math.pi / 2)  # the scenario's yaw 0 (ENU)


@pytest.fixture(scope="module")
def ardu(tmp_path_factory) -> Iterator[SitlRun]:
    run = start_sitl(tmp_path_factory.mktemp("ardu"), scenario="thesis-experiment-ardupilot")
    yield run
    run.stop()


class Client:
    """A pymavlink client of one vehicle, optionally streaming its pose and a setpoint (50 Hz)."""

    def __init__(self, port: int, sysid: int, north_m: float) -> None:
        self.c = connect(port, sysid)
        # ArduCopter streams by SRn_* rates (1 Hz by default): ask for what `settle` reads.
        for msg_id in (MAV.MAVLINK_MSG_ID_ATTITUDE, MAV.MAVLINK_MSG_ID_LOCAL_POSITION_NED):
            command(self.c, MAV.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / 30.0)
        self.pose: tuple[int, int, tuple[float, float, float]] | None = None
        self.setpoint: tuple[int, Sequence[float], float] | None = None
        self._north_m = north_m
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def stream_pose(self, frame_id: int = 20, child_frame_id: int = 12) -> None:
        self.pose = (frame_id, child_frame_id, (self._north_m, 0.0, -0.08))

    def _run(self) -> None:
        while not self._stop.wait(0.02):
            if self.pose is not None:
                frame, child, p = self.pose
                self.c.mav.odometry_send(
                    0, frame, child, *p, list(Q_FACING_EAST), 0, 0, 0, math.nan, math.nan,
                    math.nan, [math.nan] * 21, [math.nan] * 21, 0, MAV.MAV_ESTIMATOR_TYPE_VISION, 0,
                )
            if self.setpoint is not None:
                mask, q, thrust = self.setpoint
                # Target ids are another component's: ArduCopter does not check them.
                self.c.mav.set_attitude_target_send(0, self.c.target_system, 99, mask, q, 0, 0, 0,
                                                    thrust)

    def ack(self, cmd: int, *params: float) -> int:
        """The COMMAND_ACK's result; STATUSTEXTs sent with it are kept in `texts`."""
        command(self.c, cmd, *params)
        self.texts: list[str] = []
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline:
            m = self.c.recv_match(type=["COMMAND_ACK", "STATUSTEXT"], blocking=True, timeout=0.2)
            if m is not None and m.get_type() == "STATUSTEXT":
                self.texts.append(str(m.text))
            elif m is not None and m.command == cmd:
                return int(m.result)
        raise AssertionError(f"no COMMAND_ACK for {cmd}")

    def param(self, name: str, value: float | None = None) -> Any:
        drain(self.c)
        if value is None:
            self.c.mav.param_request_read_send(self.c.target_system, 1, name.encode(), -1)
        else:
            self.c.mav.param_set_send(self.c.target_system, 1, name.encode(), value,
                                      MAV.MAV_PARAM_TYPE_INT32)
        return wait(self.c, "PARAM_VALUE", param_id=name)

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        self.c.close()


def settle(c: Any, seconds: float) -> tuple[float, float]:
    """(roll rad, climb rate m/s up) averaged over the last half of `seconds`."""
    end = time.monotonic() + seconds
    rolls, climbs = [], []
    while time.monotonic() < end:
        m = c.recv_match(type=["ATTITUDE", "LOCAL_POSITION_NED"], blocking=True, timeout=0.2)
        if m is None or time.monotonic() < end - seconds / 2:
            continue
        if m.get_type() == "ATTITUDE":
            rolls.append(m.roll)
        else:
            climbs.append(-m.vz)
    assert rolls and climbs
    return sum(rolls) / len(rolls), sum(climbs) / len(climbs)


def test_identity_modes_params_and_pose_frames(ardu):
    v = Client(ardu.api_base + 1, 2, north_m=0.5)
    try:
        hb = wait(v.c, "HEARTBEAT")
        assert (hb.type, hb.autopilot, hb.custom_mode) == (2, 3, 0)  # quad, ArduPilot, STABILIZE
        assert hb.base_mode == 1 | 16 | 64 and hb.system_status == MAV.MAV_STATE_STANDBY
        assert v.c.flightmode == "STABILIZE"
        # GUIDED needs a position estimate: FAILED with ArduCopter's reason; GUIDED_NOGPS does not.
        assert v.ack(MAV.MAV_CMD_DO_SET_MODE, 1, GUIDED) == MAV.MAV_RESULT_FAILED
        assert v.texts == ["Mode change to GUIDED failed: requires position"]
        v.c.mav.set_mode_send(2, 1, GUIDED_NOGPS)
        assert wait(v.c, "COMMAND_ACK", command=11).result == MAV.MAV_RESULT_ACCEPTED
        wait(v.c, "HEARTBEAT", custom_mode=GUIDED_NOGPS)
        assert v.ack(MAV.MAV_CMD_DO_SET_MODE, 1, 99) == MAV.MAV_RESULT_FAILED
        # Parameters: ArduCopter's defaults, plain float values with their own types.
        options = v.param("GUID_OPTIONS")
        assert (options.param_value, options.param_type) == (0.0, MAV.MAV_PARAM_TYPE_INT32)
        assert v.param("GUID_TIMEOUT").param_value == pytest.approx(3.0)
        assert v.param("GUID_OPTIONS", 8.0).param_value == 8.0
        assert v.param("GUID_OPTIONS").param_value == 8.0
        for name, value in (("VISO_TYPE", 1), ("EK3_SRC1_POSXY", 6), ("DISARM_DELAY", 10)):
            assert v.param(name).param_value == value
        # ODOMETRY in LOCAL_NED is dropped: no position, arming refused.
        v.stream_pose(frame_id=MAV.MAV_FRAME_LOCAL_NED)
        time.sleep(0.5)
        drain(v.c)
        assert v.c.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=1.0) is None
        assert v.ack(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) == MAV.MAV_RESULT_FAILED
        assert v.texts == ["PreArm: Need Position Estimate"]
        # LOCAL_FRD / BODY_FRD is fused: the position shows at the SR1_POSITION rate.
        v.stream_pose()
        p = wait(v.c, "LOCAL_POSITION_NED", timeout_s=2.0)
        assert (p.x, p.y, p.z) == pytest.approx((0.5, 0.0, -0.08), abs=0.02)
        assert v.ack(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) == MAV.MAV_RESULT_ACCEPTED
        assert v.ack(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 0) == MAV.MAV_RESULT_ACCEPTED  # landed
    finally:
        v.close()


def test_guided_nogps_setpoints_timeout_and_land(ardu):
    v = Client(ardu.api_base, 1, north_m=-0.5)
    level = list(Q_FACING_EAST)
    roll_rad = 0.06
    rolled = list(ned.quat_from_euler(roll_rad, 0.0, math.pi / 2))
    back = list(ned.quat_from_euler(-roll_rad, 0.0, math.pi / 2))  # undoes the drift
    try:
        v.stream_pose()
        wait(v.c, "LOCAL_POSITION_NED", timeout_s=2.0)
        assert v.param("GUID_TIMEOUT", 1.0).param_value == pytest.approx(1.0)
        assert v.ack(MAV.MAV_CMD_DO_SET_MODE, 1, GUIDED_NOGPS) == MAV.MAV_RESULT_ACCEPTED
        assert v.ack(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) == MAV.MAV_RESULT_ACCEPTED
        # GUID_OPTIONS = 0: thrust 0.6 is a climb rate of (0.6 - 0.5) * 2 * 2.5 m/s (measured
        # before the cable lifts the bar); thrust 0.5 (about this airframe's hover thrust as
        # thrust) then holds the height.
        v.setpoint = (ATTITUDE_AND_THRUST, level, 0.6)
        assert settle(v.c, 1.6)[1] == pytest.approx(0.5, abs=0.1)
        v.setpoint = (ATTITUDE_AND_THRUST, rolled, 0.5)
        roll, climb = settle(v.c, 1.0)
        assert roll == pytest.approx(roll_rad, abs=0.02) and abs(climb) < 0.15
        # THROTTLE_IGNORE, a non-unit quaternion and a partial rate mask are each rejected:
        # the guided target is reset to level with zero climb rate.
        for mask, q, sign in ((ATTITUDE_AND_THRUST | 64, back, -1.0),
                              (ATTITUDE_AND_THRUST, [1.02 * c for c in rolled], 1.0),
                              (3, back, -1.0)):
            v.setpoint = (ATTITUDE_AND_THRUST, q if sign < 0 else rolled, 0.5)
            assert settle(v.c, 1.0)[0] == pytest.approx(sign * roll_rad, abs=0.02)
            v.setpoint = (mask, q, 0.5)
            roll, climb = settle(v.c, 0.8)
            assert abs(roll) < roll_rad / 2 and abs(climb) < 0.2, (mask, q)
        # GUID_TIMEOUT (1 s here): no setpoints, the vehicle levels and holds its height.
        v.setpoint = (ATTITUDE_AND_THRUST, rolled, 0.5)
        assert settle(v.c, 1.0)[0] == pytest.approx(roll_rad, abs=0.02)
        v.setpoint = None
        time.sleep(1.0)
        roll, climb = settle(v.c, 0.8)
        assert abs(roll) < roll_rad / 2 and abs(climb) < 0.2
        # LAND descends at LAND_SPEED and disarms once landed.
        assert v.ack(MAV.MAV_CMD_DO_SET_MODE, 1, LAND) == MAV.MAV_RESULT_ACCEPTED
        assert settle(v.c, 1.5)[1] == pytest.approx(-0.5, abs=0.12)
        deadline = time.monotonic() + 8.0
        while time.monotonic() < deadline:
            hb = wait(v.c, "HEARTBEAT")
            if not hb.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED:
                break
        else:
            raise AssertionError("not disarmed after LAND")
    finally:
        v.close()

"""The emulated ArduCopter's GCS fail-safe, fed decoded messages and a time (no sockets): with
FS_GCS_ENABLE set, a heartbeat silence of SYSID_MYGCS longer than FS_GCS_TIMEOUT lands a flying
vehicle (after LAND_PAUSE_S holding its height), disarms a landed one, and nothing otherwise."""

from __future__ import annotations

from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mav

from sitl.autopilot.ardu_emulator import LAND_PAUSE_S, ArduCopterEmulator
from sitl.autopilot.ardu_modes import Mode
from sitl.autopilot.ardu_params import SPECS
from sitl.autopilot.px4_params import ParamTable
from tests.sitl_process.test_px4_emulator import LEVEL, decoded

COMPANION = (1, 191)  # on the vehicle's own system id, as coop-fc's companion
GCS = (255, 190)
FORCE_ARM = 2989
GUIDED_NOGPS = 20
HOVER = 0.35  # MOT_THST_HOVER


class Copter:
    """An emulated ArduCopter flying in GUIDED_NOGPS at hover thrust, plus a clock."""

    def __init__(self, **params: float) -> None:
        table = ParamTable({"GUID_OPTIONS": 8, "MOT_THST_HOVER": HOVER, **params}, SPECS,
                           bytewise=False)
        self.ap = ArduCopterEmulator(table, boot_s=0.0)
        self.t = 0.0
        self.texts: list[str] = []
        self.ap.update(self.t, LEVEL, on_ground=True)

    def send(self, msg: Any, src: tuple[int, int] = COMPANION) -> None:
        self._keep(m for m, _ in self.ap.handle(decoded(msg, src), self.t, 0))

    def heartbeat(self, src: tuple[int, int] = COMPANION) -> None:
        self.send(mav.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3), src)

    def take_off(self) -> None:
        self.send(mav.MAVLink_command_long_message(
            1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, GUIDED_NOGPS, 0, 0, 0, 0, 0))
        self.send(mav.MAVLink_command_long_message(
            1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, FORCE_ARM, 0, 0, 0, 0, 0))
        assert self.ap.armed and self.ap.mode is Mode.GUIDED_NOGPS
        self.setpoint()
        self.advance(0.5, on_ground=False)
        assert not self.ap.land_complete

    def setpoint(self, thrust: float = HOVER) -> None:
        self.send(mav.MAVLink_set_attitude_target_message(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0,
                                                          thrust))

    def advance(self, dt: float, on_ground: bool = False, beat: tuple[int, int] | None = None,
                streaming: float | None = None) -> None:
        """`dt` s of 10 ms updates; a heartbeat from `beat` every 0.5 s, setpoints of thrust
        `streaming` if given."""
        for k in range(max(1, round(dt / 0.01))):
            self.t += 0.01
            if beat is not None and k % 50 == 0:
                self.heartbeat(beat)
            if streaming is not None:
                self.setpoint(streaming)
            self._keep(m for m, _ in self.ap.update(self.t, LEVEL, on_ground))

    def thrust(self) -> float:
        command = self.ap.command()
        assert command is not None
        return -command.thrust_body[2]

    def _keep(self, out: Any) -> None:
        self.texts += [str(m.text) for m in out if m.get_type() == "STATUSTEXT"]


def test_the_companions_heartbeats_stopping_land_the_vehicle_after_a_pause():
    c = Copter(FS_GCS_ENABLE=5, FS_GCS_TIMEOUT=2.0, SYSID_MYGCS=1)
    c.take_off()
    c.advance(3.0, beat=COMPANION, streaming=HOVER)  # heard: no fail-safe
    c.heartbeat()  # the last one
    # (as tuples: an assert on the mode or the fail-safe alone would narrow it, for the type
    # check, for the rest of the test)
    assert (c.ap.mode, c.ap.gcs_failsafe) == (Mode.GUIDED_NOGPS, False)
    c.advance(1.9)  # the companion died: GUID_TIMEOUT levels the vehicle meanwhile
    assert (c.ap.mode, c.ap.gcs_failsafe) == (Mode.GUIDED_NOGPS, False)
    c.advance(0.2)
    assert (c.ap.mode, c.ap.gcs_failsafe) == (Mode.LAND, True) and "GCS Failsafe" in c.texts
    c.advance(LAND_PAUSE_S - 0.5)  # Land with pause: the height held (hover thrust, v = 0)
    assert c.thrust() == pytest.approx(HOVER, abs=0.02)
    c.advance(1.0)  # then the descent: less than hover thrust at rest
    assert c.thrust() < HOVER - 0.05
    c.advance(2.0, on_ground=True)
    assert not c.ap.armed and "Disarming motors: landed" in c.texts


def test_heard_again_the_fail_safe_clears_and_a_landed_vehicle_is_disarmed():
    c = Copter(FS_GCS_ENABLE=5, FS_GCS_TIMEOUT=2.0, SYSID_MYGCS=1)
    c.take_off()
    c.advance(1.0, beat=COMPANION)
    c.heartbeat()
    c.advance(2.5)
    assert (c.ap.mode, c.ap.gcs_failsafe) == (Mode.LAND, True)
    c.advance(0.2, beat=COMPANION)  # cleared; the landing goes on
    assert (c.ap.mode, c.ap.gcs_failsafe) == (Mode.LAND, False)
    assert "GCS Failsafe Cleared" in c.texts
    c.advance(3.0, on_ground=True, beat=COMPANION)  # LAND down to its disarm
    assert not c.ap.armed
    c = Copter(FS_GCS_ENABLE=5, FS_GCS_TIMEOUT=2.0, SYSID_MYGCS=1, DISARM_DELAY=0)
    c.take_off()
    c.advance(1.0, beat=COMPANION, streaming=HOVER)
    # touched down at zero thrust: landed, armed in GUIDED_NOGPS (no auto-disarm)
    c.advance(1.5, on_ground=True, beat=COMPANION, streaming=0.0)
    c.heartbeat()
    assert (c.ap.land_complete, c.ap.armed) == (True, True)
    c.advance(2.5, on_ground=True, streaming=0.0)
    assert not c.ap.armed and "GCS Failsafe - Disarming" in c.texts


@pytest.mark.parametrize(("params", "beat"), [
    ({"FS_GCS_TIMEOUT": 2.0, "SYSID_MYGCS": 1}, COMPANION),  # FS_GCS_ENABLE 0, upstream's
    ({"FS_GCS_ENABLE": 5, "FS_GCS_TIMEOUT": 2.0}, COMPANION),  # SYSID_MYGCS 255: not ours
    ({"FS_GCS_ENABLE": 5, "FS_GCS_TIMEOUT": 2.0, "SYSID_MYGCS": 1}, None),  # never heard
], ids=["disabled", "another_gcs", "never_heard"])
def test_no_fail_safe_unless_enabled_on_heartbeats_heard_from_my_gcs(params, beat):
    c = Copter(**params)
    c.take_off()
    c.advance(1.0, beat=beat, streaming=HOVER)
    c.advance(4.0)  # GUID_TIMEOUT levels it: it hovers
    assert c.ap.mode is Mode.GUIDED_NOGPS and not c.ap.gcs_failsafe and c.ap.armed

"""MAVSDK (the `mavsdk` package) flies both SITL vehicles: discovery, health, telemetry, arming,
offboard, and a pitch-forward attitude setpoint that moves each vehicle north in the simulated
world (checked against the ground-truth log). The mocap pose reaches the autopilots the lab way:
NatNet (the `natnet` client) → ENU → NED → MAVSDK's VISION_POSITION_ESTIMATE."""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path
from typing import Any

import natnet
import pytest
from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.action.action import Action, ActionError
from mavsdk.plugins.mocap.mocap import (
    AngleBody,
    Covariance,
    Mocap,
    PositionBody,
    VisionPositionEstimate,
)
from mavsdk.plugins.offboard.offboard import Attitude, Offboard
from mavsdk.plugins.telemetry.telemetry import FlightMode, Telemetry

from coop_fc.core import frames, quat
from coop_fc.flightlog.reader import FlightLog
from sitl.process import TRUTH_TOPIC, TruthSample
from tests.sitl_process.conftest import start_sitl

pytestmark = pytest.mark.process


def wait_until(predicate: Any, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


class MocapBridge:
    """NatNet rigid body i+1 → VISION_POSITION_ESTIMATE to vehicle i, as a companion does."""

    def __init__(self, natnet_port: int, mocaps: dict[int, Mocap]) -> None:
        self.mocaps = mocaps
        self.client = natnet.NatNetClient(
            server_ip_address="127.0.0.1", local_ip_address="127.0.0.1",
            command_port=natnet_port, use_multicast=False,
        )
        self._latest: dict[int, Any] = {}
        self._lock = threading.Lock()
        self.client.on_data_frame_received_event.handlers.append(self._frame)
        self._stop = threading.Event()
        self.client.connect(timeout=5.0)
        self.client.run_async()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _frame(self, frame: Any) -> None:
        with self._lock:
            for rb in frame.rigid_bodies:
                self._latest[rb.id_num] = rb

    def _run(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                latest = dict(self._latest)
            for body_id, mocap in self.mocaps.items():
                rb = latest.get(body_id)
                if rb is None or not rb.tracking_valid:
                    continue
                x, y, z = rb.pos  # Motive Y-up
                n, e, d = frames.enu_to_ned((x, -z, y))
                mocap.set_vision_position_estimate(
                    VisionPositionEstimate(
                        0, PositionBody(n, e, d), AngleBody(0.0, 0.0, 0.0), Covariance([math.nan])
                    )
                )
            time.sleep(0.02)

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        self.client.shutdown()


def test_mavsdk_arms_offboard_and_pitch_forward_flies_north(tmp_path: Path) -> None:
    run = start_sitl(tmp_path)
    # One MAVSDK instance per vehicle, as one companion per drone: VISION_POSITION_ESTIMATE has
    # no target system, so one instance with both links would feed each pose to both vehicles.
    drones = [
        Mavsdk(Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER))
        for _ in range(2)
    ]
    bridge = None
    try:
        for i, drone in enumerate(drones):
            drone.add_any_connection(f"udpin://127.0.0.1:{run.api_base + i}")
        for drone in drones:
            wait_until(lambda d=drone: len(d.get_systems()) == 1, 5.0, "a system per link")
        systems = {s.get_system_id(): s for d in drones for s in d.get_systems()}
        assert sorted(systems) == [1, 2]
        for s in systems.values():
            wait_until(s.is_connected, 5.0, "connected")
            assert s.has_autopilot()
        tel = {i: Telemetry(s) for i, s in systems.items()}
        act = {i: Action(s) for i, s in systems.items()}
        off = {i: Offboard(s) for i, s in systems.items()}
        # No mocap forwarded yet: not armable, and arming is refused.
        wait_until(lambda: tel[1].health().is_gyrometer_calibration_ok, 3.0, "health")
        assert not tel[1].health().is_armable
        with pytest.raises(ActionError, match="DENIED"):
            act[1].arm()
        bridge = MocapBridge(run.natnet_port, {i: Mocap(s) for i, s in systems.items()})
        for i, t in tel.items():
            wait_until(lambda t=t: t.health().is_armable and t.health().is_home_position_ok,
                       6.0, f"vehicle {i} armable with home")
            h = t.health()
            assert h.is_gyrometer_calibration_ok and h.is_accelerometer_calibration_ok
            assert h.is_local_position_ok and not h.is_global_position_ok
            assert t.flight_mode() == FlightMode.HOLD and not t.armed()
            # LOCAL_POSITION_NED reflects the fused mocap: the start pose, NED.
            p = t.position_velocity_ned().position
            north = -0.5 if i == 1 else 0.5
            assert (p.north_m, p.east_m) == pytest.approx((north, 0.0), abs=0.02)
        for i in systems:
            act[i].arm()
            off[i].set_attitude(Attitude(0.0, 0.0, 0.0, 0.58))  # yaw 0: face north, climb
            off[i].start()
        wait_until(lambda: all(t.flight_mode() == FlightMode.OFFBOARD for t in tel.values()),
                   3.0, "OFFBOARD")
        assert all(t.armed() for t in tel.values())
        time.sleep(1.2)
        for i in systems:
            off[i].set_attitude(Attitude(0.0, -10.0, 0.0, 0.56))  # nose down 10°
        time.sleep(2.0)
    finally:
        if bridge is not None:
            bridge.close()
        for drone in drones:
            drone.destroy()
        run.stop()
    truth = FlightLog(run.out_dir / "sitl-truth.mcap").decoded(TRUTH_TOPIC, TruthSample)
    for i in range(2):
        # The pitch-forward setpoint starts where the vehicle first tilts nose-down past 5°.
        pitched = [(r.t_s, r.vehicles[i]) for _, r in truth if r.modes[i] == "OFFBOARD"
                   and quat.to_euler_zyx(r.vehicles[i].q_enu_flu)[1] > math.radians(5)]
        assert pitched, "never pitched forward"
        start, end = pitched[0][1].position_enu_m, truth[-1][1].vehicles[i].position_enu_m
        north, east = end[1] - start[1], end[0] - start[0]
        assert start[2] > 0.3, "took off first"
        assert north > 0.3 and abs(east) < 0.2 * north, (north, east)

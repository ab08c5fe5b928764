"""A world whose state stops being finite ends the real-time SITL before any of it is served:
no NaN reaches the autopilots (hence MAVLink), the NatNet frames or the truth log."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import astuple
from pathlib import Path
from typing import Any

import pytest

from coop_fc.flightlog.reader import FlightLog
from sitl import SimulationDivergedError
from sitl.mocap.natnet_server import NatNetConfig
from sitl.process import TRUTH_TOPIC, Ports, ProcessOptions, SitlProcess, TruthSample
from sitl.scenario import load_scenario
from tests.netutil import free_udp_port
from tests.sitl_process.conftest import free_udp_block

# A 10 g bar on a very stiff floor: the 1 ms step diverges within a few tens of steps.
DIVERGING = ("ground.stiffness_n_m=1e9", "load.spec.mass_kg=0.01")


def finite(*values: Any) -> bool:
    """Every number in (nested tuples of) values is finite."""
    return all(finite(*v) if isinstance(v, tuple) else math.isfinite(v) for v in values)


def recording(seen: list[Any], f: Callable[..., Any]) -> Callable[..., Any]:
    def wrapper(*args: Any) -> Any:
        seen.append(args)
        return f(*args)

    return wrapper


def test_a_diverging_world_stops_before_serving_a_non_finite_state(tmp_path: Path) -> None:
    options = ProcessOptions(
        ports=Ports(free_udp_block(2), 0, free_udp_port(), 0),
        natnet=NatNetConfig(command_port=0), out_dir=tmp_path,
    )
    proc = SitlProcess(load_scenario("thesis-experiment", DIVERGING), options, clock=lambda: 0.0)
    sensors: list[Any] = []
    frames: list[Any] = []
    try:
        for v in proc.vehicles:
            v.emulator.update = recording(sensors, v.emulator.update)  # type: ignore[method-assign]
        proc.natnet.capture = recording(frames, proc.natnet.capture)  # type: ignore[method-assign]
        with pytest.raises(SimulationDivergedError, match=r"non-finite state at t = .*sim\.step_s"):
            proc.advance_to(1.0)
        assert 0.0 < proc.world.time_s < 0.1
    finally:
        proc.close()
    assert sensors and frames
    assert all(finite(*astuple(sample)) for _, sample, _ in sensors)
    assert all(finite(*poses) for _, poses in frames)
    samples = FlightLog(tmp_path / "sitl-truth.mcap").decoded(TRUTH_TOPIC, TruthSample)
    assert samples and all(finite(s.load.position_enu_m, *(v.position_enu_m for v in s.vehicles))
                           for _, s in samples)

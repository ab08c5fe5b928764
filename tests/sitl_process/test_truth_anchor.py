"""The real-time SITL's truth log is anchored at its simulated time 0, so its records carry the
wall time at which the simulation reached them and line up with the companions' logs."""

from __future__ import annotations

import time
from pathlib import Path

from coop_fc.flightlog.reader import FlightLog
from sitl.mocap.natnet_server import NatNetConfig
from sitl.process import TRUTH_TOPIC, Ports, ProcessOptions, SitlProcess, TruthSample
from sitl.scenario import load_scenario
from tests.netutil import free_udp_port
from tests.sitl_process.conftest import free_udp_block

DELAY_S = 0.2


def test_truth_records_carry_the_wall_time_they_were_simulated_at(tmp_path: Path) -> None:
    options = ProcessOptions(
        ports=Ports(free_udp_block(2), 0, free_udp_port(), 0),
        natnet=NatNetConfig(command_port=0), out_dir=tmp_path, duration_s=0.3,
    )
    proc = SitlProcess(load_scenario("thesis-experiment"), options, time.monotonic)
    written_wall_us: list[int] = []
    write = proc._write_truth

    def stamped(t: float) -> None:
        written_wall_us.append(time.time_ns() // 1000)
        write(t)

    proc._write_truth = stamped  # type: ignore[method-assign]
    try:
        # A caller busy between set-up and serving: caught up, not shifted (an anchor taken at
        # set-up would stamp every record DELAY_S early).
        time.sleep(DELAY_S)
        proc.run()
    finally:
        proc.close()
    samples = FlightLog(tmp_path / "sitl-truth.mcap").decoded(TRUTH_TOPIC, TruthSample)
    assert len(samples) == len(written_wall_us) > 20
    # A record is written once its simulated time is due, so not before its log time, and the
    # promptest ones within a fraction of a ms of it (a few ms on a loaded machine: the limit is
    # a tenth of the shift an early anchor would show).
    late_ms = [(wall - log_us) / 1000
               for (log_us, _), wall in zip(samples, written_wall_us, strict=True)]
    assert min(late_ms) >= -1.0  # the wall clock read apart from the pacing one: jitter, slew
    assert min(late_ms) < DELAY_S * 1e3 / 10, (
        f"records stamped {min(late_ms):.1f} ms before they were simulated")

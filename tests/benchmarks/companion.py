"""Companion timing against the real SITL process: per-tick compute cost, mocap → wire latency,
loop period jitter.

One companion (the thesis leader, flying alone) runs in this process against `python -m sitl
thesis-experiment` on free ports; each figure is measured in the active phase (hovering):

- tick cost: wall time of `Companion.tick` (read ports, supervisor, force law, guard, encode,
  send, forward mocap, record) at 100 Hz, without and with the MCAP flight log;
- latency: mocap frame received by the NatNet client → SET_ATTITUDE_TARGET handed to the socket,
  with the loop triggered by mocap frames;
- jitter: deviation of the loop period from nominal at 500 Hz.
"""

from __future__ import annotations

import statistics
import tempfile
import threading
import time
from pathlib import Path

from coop_fc.adapters.mavlink_link import MavlinkLink
from coop_fc.adapters.natnet_source import NatNetSource
from coop_fc.app.companion import Companion
from coop_fc.app.config import CompanionConfig, load_config
from coop_fc.app.supervisor import Phase
from coop_fc.flightlog.writer import LogHeader, LogWriter
from tests.sitl_process.conftest import REPO, start_sitl

TARGETS = {
    "tick_median_us": 20.0,
    "tick_logged_median_us": 50.0,
    "latency_median_ms": 0.2,
    "latency_p99_ms": 1.0,
    "period_p99_error_ms": 0.2,
}
MEASURE_S = 8.0
SET_ATTITUDE_TARGET_ID = 82


def _pct(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


class _Probe:
    """Wraps `Companion.tick` to time it and to pair each new mocap frame with its setpoint."""

    def __init__(self, companion: Companion) -> None:
        self.c = companion
        self.tick_us: list[float] = []
        self.starts: list[float] = []
        self.latency_ms: list[float] = []
        self.last_send_s = 0.0
        self._last_frame_s: float | None = None
        self.measuring = False
        self._tick = companion.tick
        companion.tick = self.tick  # type: ignore[method-assign]

    def on_raw(self, direction: str, t_s: float, data: bytes) -> None:
        is_mavlink2 = direction == "out" and len(data) > 9 and data[0] == 0xFD
        if is_mavlink2 and int.from_bytes(data[7:10], "little") == SET_ATTITUDE_TARGET_ID:
            self.last_send_s = time.monotonic()

    def tick(self, now: float):  # type: ignore[no-untyped-def]
        sample = self.c.mocap.latest(self.c.cfg.vehicle.id)
        t0 = time.perf_counter()
        decision = self._tick(now)
        elapsed_us = (time.perf_counter() - t0) * 1e6
        if self.measuring and decision.phase == Phase.ACTIVE:
            self.tick_us.append(elapsed_us)
            self.starts.append(now)
            if sample is not None and sample.received_s != self._last_frame_s:
                self._last_frame_s = sample.received_s
                if self.last_send_s > sample.received_s:
                    self.latency_ms.append((self.last_send_s - sample.received_s) * 1e3)
        return decision


def _fly(tmp: Path, *, rate_hz: float, trigger: str, logged: bool) -> _Probe:
    sitl = start_sitl(tmp)
    try:
        cfg: CompanionConfig = load_config(
            REPO / "configs" / "companions" / "thesis-leader.toml",
            (
                f'link.url="udpin:127.0.0.1:{sitl.api_base}"',
                f"mocap.command_port={sitl.natnet_port}",
                "team.teammates=[]",
                f"control.rate_hz={rate_hz}",
                f'control.trigger="{trigger}"',
                "mission.takeoff_altitude_m=1.2",
                "supervisor.team_timeout_s=1.0",
            ),
        )
        probe_ref: list[_Probe] = []
        link = MavlinkLink(
            cfg.link.url, sysid=cfg.vehicle.sysid, commanding_mode=6 << 16,
            on_raw=lambda d, t, b: probe_ref[0].on_raw(d, t, b) if probe_ref else None,
        )
        mocap = NatNetSource(cfg.bodies, command_port=cfg.mocap.command_port, up_axis="y")
        writer = LogWriter(tmp / "bench.mcap", LogHeader(vehicle_id="bench")) if logged else None
        companion = Companion(cfg, link=link, mocap=mocap, team=None, log_writer=writer)
        probe = _Probe(companion)
        probe_ref.append(probe)
        stop = threading.Event()
        runner = threading.Thread(target=companion.run, args=(stop,), daemon=True)
        runner.start()
        deadline = time.monotonic() + 40.0
        while companion.state.supervisor.phase != Phase.ACTIVE:
            if time.monotonic() > deadline or not runner.is_alive():
                raise RuntimeError(f"never reached active: {companion.state.supervisor}")
            time.sleep(0.1)
        time.sleep(1.0)
        probe.measuring = True
        time.sleep(MEASURE_S)
        probe.measuring = False
        stop.set()
        runner.join(timeout=40.0)
        link.close()
        mocap.close()
        if writer is not None:
            writer.close()
        return probe
    finally:
        if sitl.proc.poll() is None:
            sitl.stop()


def main() -> None:
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        plain = _fly(tmp / "plain", rate_hz=100.0, trigger="periodic", logged=False)
        logged = _fly(tmp / "logged", rate_hz=100.0, trigger="periodic", logged=True)
        fast = _fly(tmp / "fast", rate_hz=500.0, trigger="periodic", logged=True)
        reactive = _fly(tmp / "reactive", rate_hz=100.0, trigger="mocap", logged=True)
    periods = [(b - a) * 1e3 for a, b in zip(fast.starts, fast.starts[1:], strict=False)]
    errors = [abs(p - 2.0) for p in periods]
    figures = {
        "tick_median_us": statistics.median(plain.tick_us),
        "tick_p99_us": _pct(plain.tick_us, 0.99),
        "tick_logged_median_us": statistics.median(logged.tick_us),
        "tick_logged_p99_us": _pct(logged.tick_us, 0.99),
        "latency_median_ms": statistics.median(reactive.latency_ms),
        "latency_p99_ms": _pct(reactive.latency_ms, 0.99),
        "period_median_ms": statistics.median(periods),
        "period_p99_error_ms": _pct(errors, 0.99),
        "ticks_at_500_hz": float(len(fast.starts)),
    }
    for name, value in figures.items():
        target = TARGETS.get(name)
        verdict = "" if target is None else (
            f"  target <= {target:g}: {'ok' if value <= target else 'MISSED'}"
        )
        print(f"{name:24s} {value:10.3f}{verdict}")


if __name__ == "__main__":
    main()

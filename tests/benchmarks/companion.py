"""Companion timing against the real SITL process: per-tick compute cost, mocap → wire latency,
loop period jitter.

One companion (the thesis leader, flying alone) runs in this process against `python -m sitl
thesis-experiment` on free ports; each figure is measured in the active phase (hovering):

- tick cost: the tick's work from reading the ports to the SET_ATTITUDE_TARGET bytes handed to
  the socket (supervisor, force law, guard, encode, sendto), as CPU time of the control thread
  (what the tick costs, without the time it waits for the CPU or the interpreter lock while the
  SITL and the receive threads run) and as wall time; the whole tick (plus the mocap forwarding
  and the log records) is reported too. At 100 Hz, without and with the MCAP flight log (with the
  raw MAVLink channel, as the companion verb writes it);
- latency: NatNet frame arrival at the companion's mocap socket (the kernel's receive stamp) →
  SET_ATTITUDE_TARGET handed to sendto, with the loop triggered by mocap frames;
- jitter: deviation of the loop period from nominal at 500 Hz (with the log), and the CPU share
  the whole companion process uses meanwhile;
- the platform's cold factor: a fixed piece of pure-Python work timed back to back and right
  after a sleep of one 100 Hz period. The tick runs after such a sleep; on a virtual machine whose
  core idles meanwhile, the interpreter's branch predictor and caches are cold then, and every
  piece of the tick costs this factor more than in a warm micro-benchmark.
"""

from __future__ import annotations

import fcntl
import statistics
import struct
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from coop_fc.adapters.mavlink_link import MavlinkLink
from coop_fc.adapters.natnet_source import NatNetSource
from coop_fc.app.companion import Companion
from coop_fc.app.config import CompanionConfig, load_config
from coop_fc.app.supervisor import Phase
from coop_fc.flightlog.records import TOPIC_MAVLINK, MavlinkFrame
from coop_fc.flightlog.writer import LogHeader, LogWriter
from tests.sitl_process.conftest import REPO, start_sitl

TARGETS = {
    "tick_cpu_median_us": 20.0,
    "tick_logged_cpu_median_us": 50.0,
    "latency_median_ms": 0.2,
    "latency_p99_ms": 1.0,
    "period_p99_error_ms": 0.2,
}
MEASURE_S = 8.0
SET_ATTITUDE_TARGET_ID = 82
SIOCGSTAMPNS = 0x8907  # linux/sockios.h: receive time of the last datagram read (CLOCK_REALTIME)


def _pct(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


class _Probe:
    """Wraps `Companion.tick` to time it, stamps mocap frames at their arrival in the kernel and
    pairs each new frame with the setpoint sent on it."""

    def __init__(self, companion: Companion) -> None:
        self.c = companion
        self.send_cpu_us: list[float] = []
        self.send_wall_us: list[float] = []
        self.tick_cpu_us: list[float] = []
        self.tick_wall_us: list[float] = []
        self.starts: list[float] = []
        self.latency_ms: list[float] = []
        self.measuring = False
        self._arrival_s: dict[int, float] = {}
        self._sent_at: tuple[float, float] | None = None  # (monotonic s, thread CPU s) at sendto
        self._last_frame: int | None = None
        self._tick = companion.tick
        companion.tick = self.tick  # type: ignore[method-assign]
        # First in line: the stamp must exist before the source's handler wakes the loop.
        companion.mocap._client.on_data_frame_received_event.handlers.insert(0, self._on_frame)

    def _on_frame(self, frame: Any) -> None:
        """Runs on the NatNet receive thread right after the datagram of `frame` was read."""
        # The client library keeps its sockets private; a unicast server answers the socket the
        # keep-alives come from (the command socket), multicast arrives on the data socket. The
        # datagram just read is the newest one read on either.
        client = self.c.mocap._client
        stamps = []
        for sock in (client._NatNetClient__command_socket, client._NatNetClient__data_socket):
            try:
                raw = fcntl.ioctl(sock.fileno(), SIOCGSTAMPNS, bytes(16))
            except OSError:
                continue  # nothing read yet; the first call switches the kernel's stamping on
            sec, nsec = struct.unpack("qq", raw)
            stamps.append(sec + nsec * 1e-9)
        if not stamps:
            return
        offset = time.clock_gettime(time.CLOCK_REALTIME) - time.monotonic()
        self._arrival_s[frame.prefix.frame_number] = max(stamps) - offset

    def on_raw(self, direction: str, t_s: float, data: bytes) -> None:
        is_mavlink2 = direction == "out" and len(data) > 9 and data[0] == 0xFD
        if is_mavlink2 and int.from_bytes(data[7:10], "little") == SET_ATTITUDE_TARGET_ID:
            self._sent_at = (t_s, time.thread_time())

    def tick(self, now: float):  # type: ignore[no-untyped-def]
        sample = self.c.mocap.latest(self.c.cfg.vehicle.id)
        self._sent_at = None
        c0, w0 = time.thread_time(), time.perf_counter()
        m0 = time.monotonic()
        decision = self._tick(now)
        w1, c1 = time.perf_counter(), time.thread_time()
        if self.measuring and decision.phase == Phase.ACTIVE and self._sent_at is not None:
            sent_s, sent_cpu = self._sent_at
            self.send_cpu_us.append((sent_cpu - c0) * 1e6)
            self.send_wall_us.append((sent_s - m0) * 1e6)
            self.tick_cpu_us.append((c1 - c0) * 1e6)
            self.tick_wall_us.append((w1 - w0) * 1e6)
            self.starts.append(now)
            if sample is not None and sample.frame_number != self._last_frame:
                self._last_frame = sample.frame_number
                arrival = self._arrival_s.pop(sample.frame_number, None)
                if arrival is not None:
                    self.latency_ms.append((sent_s - arrival) * 1e3)
        return decision


def _python_work() -> int:
    """A fixed piece of interpreted work (~8 µs warm): a loop of additions and comparisons."""
    total = 0
    for i in range(300):
        if i & 1:
            total += i
    return total


def _cold_factor(n: int = 200, sleep_s: float = 0.01) -> tuple[float, float]:
    """Median wall time (µs) of `_python_work` run back to back, and right after `sleep_s`."""
    clock = time.perf_counter
    warm, cold = [], []
    for _ in range(n):
        t0 = clock()
        _python_work()
        warm.append((clock() - t0) * 1e6)
    for _ in range(n):
        time.sleep(sleep_s)
        t0 = clock()
        _python_work()
        cold.append((clock() - t0) * 1e6)
    return statistics.median(warm), statistics.median(cold)


def _fly(tmp: Path, *, rate_hz: float, trigger: str, logged: bool) -> tuple[_Probe, float]:
    """Fly to the active phase, measure for MEASURE_S; the probe and the process's CPU share."""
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
        writer = LogWriter(tmp / "bench.mcap", LogHeader(vehicle_id="bench")) if logged else None
        raw = writer.channel(TOPIC_MAVLINK, MavlinkFrame) if writer is not None else None
        probe_ref: list[_Probe] = []

        def on_raw(direction: str, t_s: float, data: bytes) -> None:
            if probe_ref:
                probe_ref[0].on_raw(direction, t_s, data)
            if raw is not None:  # the companion verb's raw MAVLink channel
                raw.write(int(t_s * 1e6), MavlinkFrame("rx" if direction == "in" else "tx", data))

        link = MavlinkLink(
            cfg.link.url, sysid=cfg.vehicle.sysid, commanding_mode=6 << 16, on_raw=on_raw
        )
        mocap = NatNetSource(cfg.bodies, command_port=cfg.mocap.command_port, up_axis="y")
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
        cpu0, wall0 = time.process_time(), time.monotonic()
        probe.measuring = True
        time.sleep(MEASURE_S)
        probe.measuring = False
        cpu_share = (time.process_time() - cpu0) / (time.monotonic() - wall0)
        stop.set()
        runner.join(timeout=40.0)
        link.close()
        mocap.close()
        if writer is not None:
            writer.close()
        return probe, cpu_share
    finally:
        if sitl.proc.poll() is None:
            sitl.stop()


def main() -> None:
    work_warm_us, work_cold_us = _cold_factor()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        plain, _ = _fly(tmp / "plain", rate_hz=100.0, trigger="periodic", logged=False)
        logged, _ = _fly(tmp / "logged", rate_hz=100.0, trigger="periodic", logged=True)
        fast, fast_cpu = _fly(tmp / "fast", rate_hz=500.0, trigger="periodic", logged=True)
        reactive, _ = _fly(tmp / "reactive", rate_hz=100.0, trigger="mocap", logged=True)
    periods = [(b - a) * 1e3 for a, b in zip(fast.starts, fast.starts[1:], strict=False)]
    errors = [abs(p - 2.0) for p in periods]
    figures = {
        "tick_cpu_median_us": statistics.median(plain.send_cpu_us),
        "tick_cpu_p99_us": _pct(plain.send_cpu_us, 0.99),
        "tick_wall_median_us": statistics.median(plain.send_wall_us),
        "tick_wall_p99_us": _pct(plain.send_wall_us, 0.99),
        "whole_tick_cpu_median_us": statistics.median(plain.tick_cpu_us),
        "tick_logged_cpu_median_us": statistics.median(logged.send_cpu_us),
        "tick_logged_cpu_p99_us": _pct(logged.send_cpu_us, 0.99),
        "tick_logged_wall_median_us": statistics.median(logged.send_wall_us),
        "whole_tick_logged_cpu_median_us": statistics.median(logged.tick_cpu_us),
        "latency_median_ms": statistics.median(reactive.latency_ms),
        "latency_p99_ms": _pct(reactive.latency_ms, 0.99),
        "latency_frames": float(len(reactive.latency_ms)),
        "period_median_ms": statistics.median(periods),
        "period_p99_error_ms": _pct(errors, 0.99),
        "ticks_at_500_hz": float(len(fast.starts)),
        "tick_logged_cpu_500_hz_median_us": statistics.median(fast.send_cpu_us),
        "cpu_share_at_500_hz": fast_cpu,
        "python_work_warm_us": work_warm_us,
        "python_work_after_sleep_us": work_cold_us,
        "cold_factor": work_cold_us / work_warm_us,
    }
    for name, value in figures.items():
        target = TARGETS.get(name)
        verdict = "" if target is None else (
            f"  target <= {target:g}: {'ok' if value <= target else 'MISSED'}"
        )
        print(f"{name:32s} {value:10.3f}{verdict}")


if __name__ == "__main__":
    main()

"""Companion timing against the real SITL process: per-tick compute cost, mocap → wire latency,
loop period jitter.

One companion (the thesis leader, with its Zenoh team bus on a team of its own) runs in this
process against `python -m sitl thesis-experiment` on free ports; each figure is measured in the
active phase (hovering):

- tick compute cost: the whole tick (ports → supervisor → force law → guard → SET_ATTITUDE_TARGET
  on the socket → mocap forwarding → state publishing → log records) run back to back on the
  live flight state (every 25th tick is followed by 20 more on the same inputs; the first of
  them is dropped): what the code costs per tick, the figure the issue's "~6 µs for law +
  quaternion + thrust + pack + send" scale is measured the same way. Without and with the MCAP
  flight log (with the raw MAVLink channel, as the companion verb writes it);
- the same tick as the 100 Hz loop runs it (after sleeping ~9.9 ms), from reading the ports to the
  setpoint's `sendto`, as thread CPU time and wall time: what this machine delivers;
- latency: NatNet frame arrival at the companion's mocap socket (the kernel's receive stamp) →
  SET_ATTITUDE_TARGET handed to sendto, with the loop triggered by mocap frames (read on the
  loop's thread), blocking until each frame as by default and polling the sockets the whole
  period (`control.spin_whole_period`), each against the targets; and their parts' medians:
  arrival → parsed (wake-up and the library's parse), parsed → tick start, tick start → sendto;
- jitter: deviation of the loop period from nominal at 500 Hz (with the log), and the CPU share
  the whole companion process uses meanwhile: spinning the whole period
  (`control.spin_whole_period`, the setting for 500 Hz on a core of its own; the target's row)
  and waiting as by default (sleep, then poll the clock for `control.spin_s`);
- the platform: the issue's reference workload (a scalar force law, quaternion, thrust, pymavlink
  pack and a UDP send), timed back to back and after idle gaps of 0.1–10 ms, and back to back in
  flight right after each burst of ticks (the same conditions: the scale of the tick's figure).
  On a shared virtual machine the caches and branch predictors of the core decay while the loop
  sleeps, so any code run once per period costs several times its back-to-back figure; these rows
  say by how much here. And a bare 500 Hz loop with nothing in it, waiting as the companion
  waits (`companion.sleep_until`) and spinning the whole period: the period error the machine
  alone makes; and a bare relay of the SITL's NatNet frames (each frame's arrival → a fixed
  datagram handed to sendto, nothing in between), blocking and polling: the part of the latency
  target the machine takes before any parse or tick.
"""

from __future__ import annotations

import contextlib
import fcntl
import itertools
import math
import select
import socket
import statistics
import struct
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from coop_fc.adapters.mavlink_link import MavlinkLink
from coop_fc.adapters.natnet_source import KEEP_ALIVE_PERIOD_S, NatNetSource
from coop_fc.adapters.team_link import TeamLink
from coop_fc.app.companion import Companion, sleep_until
from coop_fc.app.config import CompanionConfig, ControlSection, load_config
from coop_fc.app.supervisor import Phase
from coop_fc.flightlog.records import TOPIC_MAVLINK, MavlinkFrame
from coop_fc.flightlog.writer import LogHeader, LogWriter
from sitl.mocap import natnet_codec
from tests.netutil import unique_team
from tests.sitl_process.conftest import REPO, start_sitl

TARGETS = {
    "tick_median_us": 20.0,
    "tick_logged_median_us": 50.0,
    "latency_median_ms": 0.2,
    "latency_p99_ms": 1.0,
    "latency_spinning_median_ms": 0.2,
    "latency_spinning_p99_ms": 1.0,
    "period_p99_error_ms": 0.2,
}
MEASURE_S = 8.0
SET_ATTITUDE_TARGET_ID = 82
ISSUE_REFERENCE_US = 6.0  # the issue's figure for the reference workload on its machine
BACK_TO_BACK_EVERY = 25  # active ticks between two back-to-back runs
BACK_TO_BACK_RUNS = 20
SIOCGSTAMPNS = 0x8907  # linux/sockios.h: receive time of the last datagram read (CLOCK_REALTIME)
FAST_RATE_HZ = 500.0
LATE_MS = 0.2  # a period this far off nominal counts as late (the jitter target)
BARE_LOOP_S = 5.0
BARE_RELAY_S = 8.0
# A SET_ATTITUDE_TARGET frame on the wire: MAVLink 2 header 10 + payload 39 (the trailing zero
# extension trimmed) + checksum 2; the bare relay sends a datagram this long.
SETPOINT_FRAME_BYTES = 51


def _pct(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


class _Probe:
    """Wraps `Companion.tick` to time it, stamps mocap frames at their arrival in the kernel and
    pairs each new frame with the setpoint sent on it."""

    def __init__(
        self, companion: Companion, *, back_to_back: bool, reference: _ReferenceWorkload
    ) -> None:
        self.c = companion
        self.back_to_back = back_to_back
        self.reference = reference
        self.reference_us: list[float] = []
        self.send_cpu_us: list[float] = []
        self.send_wall_us: list[float] = []
        self.tick_cpu_us: list[float] = []
        self.tick_wall_us: list[float] = []
        self.starts: list[float] = []
        self.latency_ms: list[float] = []
        # Each latency's parts (ms): arrival → parsed (wake-up and the library's parse), parsed →
        # tick start (the source's handler, the hand-off if any), tick start → sendto.
        self.latency_parts_ms: list[tuple[float, float, float]] = []
        self.back_to_back_us: list[float] = []
        self.measuring = False
        self._repeating = False
        self._ticks = 0
        self._arrival_s: dict[int, tuple[float, float]] = {}  # frame → (arrival, parsed) s
        # The tick's (monotonic s, thread CPU s) at each sendto of its setpoint (a list the tick
        # clears: a field set to None before the tick would stay None for the type check).
        self._sent_at: list[tuple[float, float]] = []
        self._last_frame: int | None = None
        self._tick = companion.tick
        companion.tick = self.tick  # type: ignore[method-assign]
        assert isinstance(companion.mocap, NatNetSource)  # its client's handlers and sockets
        self._natnet = companion.mocap
        # First in line: the stamp must exist before the source's handler wakes the loop.
        self._natnet._client.on_data_frame_received_event.handlers.insert(0, self._on_frame)

    def _on_frame(self, frame: Any) -> None:
        """Runs where the datagram of `frame` was read (the NatNet receive thread, or the loop
        thread with `control.trigger = "mocap"`), right after reading it."""
        # The source's sockets: a unicast server answers the socket the keep-alives come from
        # (the command socket), multicast arrives on the data socket. The datagram just read is
        # the newest one read on either.
        parsed_s = time.monotonic()
        stamps = [s for s in map(_kernel_arrival_s, self._natnet._sockets()) if s is not None]
        if stamps:
            self._arrival_s[frame.prefix.frame_number] = (max(stamps), parsed_s)

    def on_raw(self, direction: str, t_s: float, data: bytes) -> None:
        if self._repeating:
            return  # the back-to-back runs time the whole tick; no stamp needed
        is_mavlink2 = direction == "out" and len(data) > 9 and data[0] == 0xFD
        if is_mavlink2 and int.from_bytes(data[7:10], "little") == SET_ATTITUDE_TARGET_ID:
            self._sent_at.append((t_s, time.thread_time()))

    def tick(self, now: float):
        sample = self.c.mocap.latest(self.c.cfg.vehicle.id)
        self._sent_at.clear()
        c0, w0 = time.thread_time(), time.perf_counter()
        m0 = time.monotonic()
        decision = self._tick(now)
        w1, c1 = time.perf_counter(), time.thread_time()
        if self.measuring and decision.phase == Phase.ACTIVE and self._sent_at:
            sent_s, sent_cpu = self._sent_at[-1]
            self.send_cpu_us.append((sent_cpu - c0) * 1e6)
            self.send_wall_us.append((sent_s - m0) * 1e6)
            self.tick_cpu_us.append((c1 - c0) * 1e6)
            self.tick_wall_us.append((w1 - w0) * 1e6)
            self.starts.append(now)
            if sample is not None and sample.frame_number != self._last_frame:
                self._last_frame = sample.frame_number
                stamps = self._arrival_s.pop(sample.frame_number, None)
                if stamps is not None:
                    arrival, parsed = stamps
                    self.latency_ms.append((sent_s - arrival) * 1e3)
                    self.latency_parts_ms.append(
                        ((parsed - arrival) * 1e3, (m0 - parsed) * 1e3, (sent_s - m0) * 1e3)
                    )
            self._ticks += 1
            if self.back_to_back and self._ticks % BACK_TO_BACK_EVERY == 0:
                self._back_to_back(now)
        return decision

    def _back_to_back(self, now: float) -> None:
        """The same tick again, BACK_TO_BACK_RUNS times in a row on the live state (at hover
        with no new mocap sample in between it changes nothing but the counters and sends the
        same setpoint); the first run, which pays for the sleep before it, is dropped. Then the
        reference workload as many times, in the same conditions."""
        clock = time.perf_counter
        self._repeating = True
        for i in range(BACK_TO_BACK_RUNS + 1):
            t0 = clock()
            self._tick(now)
            if i:
                self.back_to_back_us.append((clock() - t0) * 1e6)
        self._repeating = False
        self.reference_us.extend(self.reference.timings_us(0.0, BACK_TO_BACK_RUNS))


class _ReferenceWorkload:
    """The issue's scale reference: a scalar-float force law, the quaternion tilting body z onto
    the force, the normalised thrust, pymavlink's SET_ATTITUDE_TARGET pack, one UDP send."""

    def __init__(self) -> None:
        self._tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._rx.bind(("127.0.0.1", 0))
        self._rx.setblocking(False)
        self._peer = self._rx.getsockname()
        self._mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=191)

    def tick(self, p: tuple[float, float, float], v: tuple[float, float, float]) -> None:
        fx = -2.0 * (p[0] - 1.0) - 2.7 * v[0]
        fy = -2.0 * p[1] - 2.7 * v[1]
        fz = -2.0 * (p[2] - 1.5) - 2.7 * v[2] + 1.5 * 9.81
        f = math.sqrt(fx * fx + fy * fy + fz * fz)
        zx, zy, zz = fx / f, fy / f, fz / f
        w = math.sqrt(0.5 * (1.0 + zz))
        q = [w, -zy / (2.0 * w), zx / (2.0 * w), 0.0]
        msg = mavlink2.MAVLink_set_attitude_target_message(0, 1, 1, 7, q, 0.0, 0.0, 0.0, f / 40.0)
        self._tx.sendto(msg.pack(self._mav), self._peer)

    def drain(self) -> None:
        with contextlib.suppress(BlockingIOError):
            while True:
                self._rx.recv(512)

    def timings_us(self, gap_s: float, n: int = 200) -> list[float]:
        """Wall time of one reference tick after `gap_s` of idle (0: back to back)."""
        clock = time.perf_counter
        out = []
        for _ in range(n):
            if gap_s:
                time.sleep(gap_s)
            t0 = clock()
            self.tick((0.1, 0.2, 1.4), (0.01, 0.02, 0.0))
            out.append((clock() - t0) * 1e6)
            self.drain()
        return out

    def close(self) -> None:
        self._tx.close()
        self._rx.close()


def _period_errors_ms(starts: list[float], rate_hz: float) -> list[float]:
    period_s = 1.0 / rate_hz
    return [abs(b - a - period_s) * 1e3 for a, b in itertools.pairwise(starts)]


def _late_share(errors_ms: list[float]) -> float:
    return sum(e > LATE_MS for e in errors_ms) / len(errors_ms)


def _bare_loop_errors_ms(spin_s: float) -> list[float]:
    """Period errors of a 500 Hz loop that does nothing but wait for its next deadline."""
    clock = time.monotonic
    period_s = 1.0 / FAST_RATE_HZ
    next_s = clock()
    end_s = next_s + BARE_LOOP_S
    starts = []
    while (now := clock()) < end_s:
        starts.append(now)
        next_s += period_s
        sleep_until(next_s, spin_s, clock)
    return _period_errors_ms(starts, FAST_RATE_HZ)


def _kernel_arrival_s(sock: socket.socket) -> float | None:
    """The kernel's receive time of the last datagram read on `sock`, on time.monotonic."""
    try:
        raw = fcntl.ioctl(sock.fileno(), SIOCGSTAMPNS, bytes(16))
    except OSError:
        return None  # nothing read yet; the first call switches the kernel's stamping on
    sec, nsec = struct.unpack("qq", raw)
    return sec + nsec * 1e-9 - (time.clock_gettime(time.CLOCK_REALTIME) - time.monotonic())


def _bare_relay_latency_ms(tmp: Path, *, spin: bool) -> list[float]:
    """NatNet frame arrival → a fixed datagram handed to sendto, with nothing in between (no
    parse, no tick): a raw unicast client of the SITL process, waiting in `select` as the
    mocap-triggered loop does (or polling, with `spin`), alone in this process while the SITL
    runs. What this machine leaves of the latency target to any Python process."""
    _progress("relaying bare NatNet frames" + (", spinning" if spin else ""))
    wait_s = 0.0 if spin else KEEP_ALIVE_PERIOD_S
    sitl = start_sitl(tmp)
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    latencies: list[float] = []
    try:
        rx.bind(("127.0.0.1", 0))
        sink.bind(("127.0.0.1", 0))
        rx.setblocking(False)
        sink.setblocking(False)
        server, sink_address = ("127.0.0.1", sitl.natnet_port), sink.getsockname()
        keep_alive = natnet_codec.packet(natnet_codec.NAT_KEEPALIVE, b"")
        payload = bytes(SETPOINT_FRAME_BYTES)
        keep_alive_s = 0.0
        end_s = time.monotonic() + 1.0 + BARE_RELAY_S
        measure_from_s = end_s - BARE_RELAY_S
        while (now := time.monotonic()) < end_s:
            if now >= keep_alive_s:
                rx.sendto(keep_alive, server)
                keep_alive_s = now + KEEP_ALIVE_PERIOD_S
            ready, _, _ = select.select([rx], [], [], wait_s)
            while ready:
                try:
                    rx.recv(65536)
                except BlockingIOError:
                    break
                arrival_s = _kernel_arrival_s(rx)
                sink.sendto(payload, sink_address)
                sent_s = time.monotonic()
                if arrival_s is not None and arrival_s >= measure_from_s:
                    latencies.append((sent_s - arrival_s) * 1e3)
            with contextlib.suppress(BlockingIOError):
                while True:
                    sink.recv(512)
    finally:
        rx.close()
        sink.close()
        sitl.stop()
    return latencies


def _platform(ref: _ReferenceWorkload) -> dict[str, float]:
    """The reference workload back to back and after idle gaps (medians, µs); the bare loop's
    period error waiting as the companion does and spinning the whole period."""
    ref.timings_us(0.0, 2000)  # warm-up
    figures = {"reference_back_to_back_us": statistics.median(ref.timings_us(0.0, 2000))}
    for gap_ms in (0.1, 1.0, 10.0):
        figures[f"reference_after_{gap_ms:g}_ms_idle_us"] = statistics.median(
            ref.timings_us(gap_ms / 1e3)
        )
    for name, spin_s in (("waiting", ControlSection.spin_s), ("spinning", 1.0 / FAST_RATE_HZ)):
        errors = _bare_loop_errors_ms(spin_s)
        figures[f"bare_loop_{name}_period_p99_error_ms"] = _pct(errors, 0.99)
        figures[f"bare_loop_{name}_late_share"] = _late_share(errors)
    return figures


def _fly(
    tmp: Path,
    ref: _ReferenceWorkload,
    *,
    rate_hz: float,
    trigger: str,
    logged: bool,
    back_to_back: bool = False,
    spin_whole_period: bool = False,
    probe_class: type[_Probe] | None = None,
    measure_s: float = MEASURE_S,
) -> tuple[_Probe, float]:
    """Fly to the active phase, measure for `measure_s`; the probe (a `probe_class`, by default
    `_Probe`) and the process's CPU share."""
    _progress(
        f"flying at {rate_hz:g} Hz, trigger {trigger}, {'with' if logged else 'without'} the log"
        + (", spinning the whole period" if spin_whole_period else "")
    )
    sitl = start_sitl(tmp)
    with contextlib.ExitStack() as stack:
        stack.callback(lambda: sitl.stop() if sitl.proc.poll() is None else None)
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
                f'bus.team="{unique_team("bench")}"',
                f"control.spin_whole_period={str(spin_whole_period).lower()}",
            ),
        )
        team = stack.enter_context(TeamLink(cfg.bus, cfg.vehicle.id))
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
        companion = Companion(cfg, link=link, mocap=mocap, team=team, log_writer=writer)
        probe = (probe_class or _Probe)(companion, back_to_back=back_to_back, reference=ref)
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
        time.sleep(measure_s)
        probe.measuring = False
        cpu_share = (time.process_time() - cpu0) / (time.monotonic() - wall0)
        stop.set()
        runner.join(timeout=40.0)
        link.close()
        mocap.close()
        if writer is not None:
            writer.close()
        return probe, cpu_share


def _progress(text: str) -> None:
    """One line per stage on stderr (the figures go to stdout): the benchmark takes minutes."""
    print(f"  {text} ...", file=sys.stderr, flush=True)


def main() -> None:
    ref = _ReferenceWorkload()
    with tempfile.TemporaryDirectory() as d, contextlib.closing(ref):
        _progress("timing the reference workload and a bare 500 Hz loop")
        platform = _platform(ref)
        tmp = Path(d)
        plain, _ = _fly(
            tmp / "plain", ref, rate_hz=100.0, trigger="periodic", logged=False, back_to_back=True
        )
        logged, _ = _fly(
            tmp / "logged", ref, rate_hz=100.0, trigger="periodic", logged=True, back_to_back=True
        )
        fast, fast_cpu = _fly(
            tmp / "fast", ref, rate_hz=FAST_RATE_HZ, trigger="periodic", logged=True,
            spin_whole_period=True,
        )
        sleeping, sleeping_cpu = _fly(
            tmp / "sleeping", ref, rate_hz=FAST_RATE_HZ, trigger="periodic", logged=True
        )
        reactive, _ = _fly(tmp / "reactive", ref, rate_hz=100.0, trigger="mocap", logged=True)
        reactive_spinning, _ = _fly(
            tmp / "reactive_spinning", ref, rate_hz=100.0, trigger="mocap", logged=True,
            spin_whole_period=True,
        )
        relay = _bare_relay_latency_ms(tmp / "relay", spin=False)
        relay_spinning = _bare_relay_latency_ms(tmp / "relay_spinning", spin=True)
    errors = _period_errors_ms(fast.starts, FAST_RATE_HZ)
    sleeping_errors = _period_errors_ms(sleeping.starts, FAST_RATE_HZ)
    figures = {
        "tick_median_us": statistics.median(plain.back_to_back_us),
        "tick_p99_us": _pct(plain.back_to_back_us, 0.99),
        "tick_logged_median_us": statistics.median(logged.back_to_back_us),
        "tick_logged_p99_us": _pct(logged.back_to_back_us, 0.99),
        "in_loop_to_send_cpu_median_us": statistics.median(plain.send_cpu_us),
        "in_loop_to_send_cpu_p99_us": _pct(plain.send_cpu_us, 0.99),
        "in_loop_to_send_wall_median_us": statistics.median(plain.send_wall_us),
        "in_loop_whole_tick_cpu_median_us": statistics.median(plain.tick_cpu_us),
        "in_loop_logged_to_send_cpu_median_us": statistics.median(logged.send_cpu_us),
        "in_loop_logged_500_hz_to_send_cpu_median_us": statistics.median(fast.send_cpu_us),
        "latency_median_ms": statistics.median(reactive.latency_ms),
        "latency_p99_ms": _pct(reactive.latency_ms, 0.99),
        "latency_frames": float(len(reactive.latency_ms)),
        "latency_spinning_median_ms": statistics.median(reactive_spinning.latency_ms),
        "latency_spinning_p99_ms": _pct(reactive_spinning.latency_ms, 0.99),
        **{
            f"latency_{mode}{part}_median_ms": statistics.median(
                p[i] for p in probe.latency_parts_ms
            )
            for mode, probe in (("", reactive), ("spinning_", reactive_spinning))
            for i, part in enumerate(("arrival_to_parsed", "parsed_to_tick", "tick_to_send"))
        },
        "bare_relay_latency_median_ms": statistics.median(relay),
        "bare_relay_latency_p99_ms": _pct(relay, 0.99),
        "bare_relay_spinning_latency_median_ms": statistics.median(relay_spinning),
        "bare_relay_spinning_latency_p99_ms": _pct(relay_spinning, 0.99),
        "period_p99_error_ms": _pct(errors, 0.99),
        "period_late_share": _late_share(errors),
        "ticks_at_500_hz": float(len(fast.starts)),
        "cpu_share_at_500_hz": fast_cpu,
        "period_p99_error_sleeping_ms": _pct(sleeping_errors, 0.99),
        "period_late_share_sleeping": _late_share(sleeping_errors),
        "cpu_share_at_500_hz_sleeping": sleeping_cpu,
        **platform,
        "reference_in_flight_us": statistics.median(plain.reference_us + logged.reference_us),
    }
    # The issue measured its reference workload at ~6 µs: the tick on that scale, from the
    # reference run in the same conditions (information, not a verdict: the targets are judged on
    # this machine's own figures above).
    scale = ISSUE_REFERENCE_US / figures["reference_in_flight_us"]
    figures["tick_median_at_issue_scale_us"] = figures["tick_median_us"] * scale
    figures["tick_logged_median_at_issue_scale_us"] = figures["tick_logged_median_us"] * scale
    for name, value in figures.items():
        target = TARGETS.get(name)
        verdict = "" if target is None else (
            f"  target <= {target:g}: {'ok' if value <= target else 'MISSED'}"
        )
        print(f"{name:44s} {value:10.3f}{verdict}")


if __name__ == "__main__":
    main()

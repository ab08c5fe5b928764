"""Companion processes against a real SITL process, an operator on Zenoh, and a lossy mocap path.

Everything runs over real sockets on free loopback ports, with a unique Zenoh team per test.
"""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from coop_fc.bus.session import BusSettings, open_session
from coop_fc.bus.team_bus import TeamBus
from coop_fc.flightlog.reader import FlightLog, open_log
from coop_fc.ops.lease import OperatorLease
from tests.netutil import free_udp_port
from tests.sitl_process.conftest import REPO, SitlRun

CONFIGS = REPO / "configs" / "companions"
RUN_CLI = "import sys; from coop_fc.cli import main; sys.exit(main())"


@dataclass
class CompanionRun:
    name: str
    proc: subprocess.Popen[bytes]
    out_path: Path
    log_path: Path
    _log: FlightLog | None = field(default=None, init=False, repr=False)

    def output(self) -> str:
        return self.out_path.read_text(errors="replace")

    def wait_for(self, text: str, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if text in self.output():
                return
            if self.proc.poll() is not None and text not in self.output():
                break
            time.sleep(0.1)
        raise AssertionError(f"{self.name}: no '{text}' within {timeout_s} s:\n{self.output()}")

    def wait_exit(self, timeout_s: float) -> int:
        try:
            return self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            raise AssertionError(f"{self.name} did not exit:\n{self.output()}") from None

    def flight_log(self) -> FlightLog:
        """Its flight log: read afresh while it runs, once when it has exited (final then)."""
        if self.proc.poll() is None:
            return open_log(self.log_path)
        if self._log is None:
            self._log = open_log(self.log_path)
        return self._log


def start_companion(
    tmp_path: Path,
    config: str,
    *,
    api_port: int | None = None,
    natnet_port: int | None,
    team: str,
    extra: tuple[str, ...] = (),
    link_url: str | None = None,
) -> CompanionRun:
    """A companion process on `config`, its link listening on `api_port` (a SITL vehicle's API
    link) or, instead, on `link_url`; its NatNet client on the server's `natnet_port` (None:
    `extra` says where the mocap is)."""
    assert (api_port is None) != (link_url is None), "an API port or a link URL"
    url = link_url or f"udpin:127.0.0.1:{api_port}"
    name = Path(config).stem
    out = tmp_path / f"{name}.out"
    log_path = tmp_path / f"{name}.mcap"
    cmd = [
        sys.executable,
        "-c",
        RUN_CLI,
        "companion",
        "--config",
        str(CONFIGS / config),
        "--set",
        f'link.url="{url}"',
        *(("--set", f"mocap.command_port={natnet_port}") if natnet_port is not None else ()),
        "--set",
        f'bus.team="{team}"',
        "--set",
        "link.identity_window_s=0.5",
        "--log-file",
        str(log_path),
        *extra,
    ]
    env = dict(os.environ, PYTHONPATH=str(REPO), PYTHONUNBUFFERED="1")
    with out.open("wb") as f:
        proc = subprocess.Popen(cmd, cwd=REPO, stdout=f, stderr=subprocess.STDOUT, env=env)
    return CompanionRun(name, proc, out, log_path)


def kill_all(*runs: CompanionRun) -> None:
    for r in runs:
        if r.proc.poll() is None:
            r.proc.send_signal(signal.SIGKILL)
            r.proc.wait()


@contextmanager
def operator(team: str) -> Iterator[TeamBus]:
    """An operator's session on the team bus (peer on loopback, as the companions), holding
    the team's lease as the operator tools do."""
    with open_session(BusSettings(team=team)) as session:
        bus = TeamBus(session, team, sender="operator")
        with OperatorLease(bus):
            yield bus


def ticks(run: CompanionRun) -> list[dict]:
    return run.flight_log().payloads("companion/tick")


def events(run: CompanionRun) -> list[str]:
    return [e["text"] for e in run.flight_log().payloads("/events")]


def assert_setpoints_sane(records: list[dict], max_tilt_rad: float) -> None:
    """Every setpoint sent is finite, unit, within the tilt limit and inside 0..1."""
    sent = [r for r in records if r["sent"]]
    assert sent, "no setpoint was sent"
    for r in sent:
        q, thrust = r["q_enu_flu"], r["thrust"]
        assert all(isinstance(c, float) and math.isfinite(c) for c in (*q, thrust)), r
        assert abs(math.sqrt(sum(c * c for c in q)) - 1.0) < 1e-6
        assert 0.0 <= thrust <= 1.0
        tilt = math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (q[1] ** 2 + q[2] ** 2))))
        assert tilt <= max_tilt_rad + 1e-6


def truth(sitl: SitlRun) -> list[dict]:
    """The SITL's ground truth (after it stopped)."""
    return open_log(sitl.out_dir / "sitl-truth.mcap").payloads("/sitl/truth")


class _UdpRelay:
    """Relays datagrams between a peer learned from what it sends (on `learned_port`, 0: any
    free one) and a fixed one (`fixed_port`), and can drop them for a while: `drop(seconds)`,
    the fixed → learned way, or both ways with `cut_both_ways`."""

    def __init__(self, learned_port: int, fixed_port: int, *, cut_both_ways: bool) -> None:
        self.learned_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.learned_side.bind(("127.0.0.1", learned_port))
        self.fixed_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.fixed_side.bind(("127.0.0.1", 0))
        for s in (self.learned_side, self.fixed_side):
            s.settimeout(0.05)
        self.fixed = ("127.0.0.1", fixed_port)
        self.learned: tuple[str, int] | None = None
        self.drop_until = 0.0
        self.dropped = 0
        self._cut_both_ways = cut_both_ways
        self._stop = threading.Event()
        self._threads = [
            threading.Thread(target=self._from_learned, daemon=True),
            threading.Thread(target=self._from_fixed, daemon=True),
        ]
        for t in self._threads:
            t.start()

    def drop(self, seconds: float) -> None:
        self.drop_until = time.monotonic() + seconds

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join()
        self.learned_side.close()
        self.fixed_side.close()

    def _passes(self, count: int) -> bool:
        """Whether the `count`-th datagram of the fixed → learned way goes on."""
        return time.monotonic() >= self.drop_until

    def _from_learned(self) -> None:
        while not self._stop.is_set():
            try:
                data, addr = self.learned_side.recvfrom(65535)
            except TimeoutError:
                continue
            self.learned = addr
            if self._cut_both_ways and time.monotonic() < self.drop_until:
                continue
            self.fixed_side.sendto(data, self.fixed)
            self._forwarded_from_learned(data)

    def _forwarded_from_learned(self, data: bytes) -> None:
        """Told of each datagram the learned peer sent, once it is forwarded."""

    def _from_fixed(self) -> None:
        count = 0
        while not self._stop.is_set():
            try:
                data, _ = self.fixed_side.recvfrom(65535)
            except TimeoutError:
                continue
            count += 1
            if not self._passes(count):
                self.dropped += 1
                continue
            if self.learned is not None:
                self.learned_side.sendto(data, self.learned)


class MocapGate(_UdpRelay):
    """A UDP relay between one NatNet client and the server that can drop the stream for a while.

    The companion talks to `port`; the relay forwards to the SITL's NatNet command port and back.
    `drop(seconds)` discards server → client datagrams for that long: the mocap stream is lost
    on the way to that one companion, as a pulled network cable would do. `thin(keep_every,
    seconds)` forwards only every `keep_every`-th datagram for that long (a slower stream).
    """

    def __init__(self, server_port: int) -> None:
        super().__init__(0, server_port, cut_both_ways=False)
        self.port = self.learned_side.getsockname()[1]
        self.thin_until = 0.0
        self.keep_every = 1

    def thin(self, keep_every: int, seconds: float) -> None:
        self.keep_every = keep_every
        self.thin_until = time.monotonic() + seconds

    def _passes(self, count: int) -> bool:
        thinned = time.monotonic() < self.thin_until and count % self.keep_every
        return super()._passes(count) and not thinned


class MavlinkGate(_UdpRelay):
    """A UDP relay between one emulated autopilot and its companion that can cut the link both
    ways for a while (a radio or network drop-out).

    It listens where the SITL sends that vehicle's traffic (`autopilot_port`, the SITL's
    `api_base + i`) and forwards to the companion on `companion_port`, and back. `drop(seconds)`
    discards every datagram, either way, for that long.
    """

    def __init__(self, autopilot_port: int) -> None:
        self.companion_port = free_udp_port()
        self._drop_after_heartbeat_s: float | None = None
        self._heartbeat_passed = threading.Event()
        super().__init__(autopilot_port, self.companion_port, cut_both_ways=True)

    def drop_after_heartbeat(self, seconds: float, timeout_s: float = 5.0) -> None:
        """`drop(seconds)` from right after the autopilot's next HEARTBEAT has passed: with its
        1 Hz heartbeats, a drop of under a second more than a period then loses exactly one of
        them (a drop started anywhere loses one or two, a gap of 2 or 3 s)."""
        self._heartbeat_passed.clear()
        self._drop_after_heartbeat_s = seconds
        if not self._heartbeat_passed.wait(timeout_s):
            raise AssertionError(f"no autopilot HEARTBEAT through the gate in {timeout_s} s")

    def _forwarded_from_learned(self, data: bytes) -> None:
        seconds = self._drop_after_heartbeat_s
        if seconds is not None and _is_heartbeat(data):
            self._drop_after_heartbeat_s = None
            self.drop(seconds)
            self._heartbeat_passed.set()


def _is_heartbeat(data: bytes) -> bool:
    """Whether a datagram starts with a MAVLink 1 or 2 HEARTBEAT (message id 0)."""
    if len(data) > 9 and data[0] == 0xFD:
        return int.from_bytes(data[7:10], "little") == 0
    return len(data) > 5 and data[0] == 0xFE and data[5] == 0


def assert_thesis_transport(samples: list[dict], goal_xy_m: tuple[float, float]) -> None:
    """The world issue's criteria on the SITL truth at the end of the cruise (before the
    landing): load within 0.10 m of its goal, spacing |Δy| within 0.05 m of 1 m, the vehicles
    apart; every vehicle disarmed at the end."""
    cruise = [s for s in samples if all(s["armed"]) and s["load"]["position_enu_m"][2] > 0.3]
    end = cruise[-1]
    load = end["load"]["position_enu_m"]
    (lx, ly, lz), (fx, fy, fz) = (v["position_enu_m"] for v in end["vehicles"])
    assert math.hypot(load[0] - goal_xy_m[0], load[1] - goal_xy_m[1]) < 0.10
    assert abs(abs(fy - ly) - 1.0) < 0.05
    assert math.dist((lx, ly, lz), (fx, fy, fz)) > 0.6
    assert all(not a for a in samples[-1]["armed"])

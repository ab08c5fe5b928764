"""A NatNet server on UDP, as OptiTrack Motive streams: command port (default 1510) answering
NAT_CONNECT, NAT_REQUEST_MODELDEF, NAT_REQUEST_FRAMEOFDATA, NAT_KEEPALIVE and NAT_REQUEST.

Transmission, as Motive's setting: unicast sends each frame to every address that connected or
sends keep-alives (the `natnet` client does both from its command socket, where its unicast
mode listens); multicast sends each frame once to 239.255.42.99:data_port on the loopback
interface (Motive's default type; an error at start if the machine does not allow it).

Frames are produced at `rate_hz` from the simulated bodies and held back by `latency_s` before
they are sent, so the stream lags the truth the way a real system's pipeline does.

Restarts (`NatNetConfig.restarts`, a fault): Motive closed and started again. The server goes
silent (no frames, no answers, its clients and its frames in flight forgotten) for `down_s`, then
streams a new numbering from `first_frame` with its frame timestamps from 0, its rigid bodies
re-numbered as `bodies` says and their poses shifted as `shifts` says (Motive re-calibrated, a
body re-created about another pivot: the stream's frame moves, the bodies do not); the
high-resolution stamps are the host's clock and go on. A unicast client gets frames again once
it keeps alive (or connects) again, as from Motive.
"""

from __future__ import annotations

import collections
import contextlib
import itertools
import math
import socket
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from coop_fc.addresses import check_port
from coop_fc.core import vec
from coop_fc.core.checks import KeyedValueError
from coop_fc.core.quat import Quat
from coop_fc.core.vec import ZERO, Vec3
from coop_fc.typed_config import did_you_mean
from sitl.mocap import natnet_codec as codec
from sitl.mocap.mocap_model import MocapNoise, sample

MULTICAST_GROUP = "239.255.42.99"
CLIENT_TIMEOUT_S = 10.0
_MAX_FRAME_NUMBER = 2**32 - 1  # NatNet's frame number is a uint32
_MAX_DOWN_S = 10.0
_MAX_SHIFT_M = 10.0  # a re-calibration's or a re-created pivot's offset, not another room
EVERY_BODY = "*"  # `PoseShift.body` for all the served bodies


@dataclass(frozen=True)
class PoseShift:
    """From a restart on, `body`'s poses (every body's: `EVERY_BODY`) are streamed `enu_m` off
    the truth (ENU m): where the restarted Motive's frame puts them."""

    body: str
    enu_m: Vec3

    def validate(self) -> None:
        if not all(math.isfinite(c) for c in self.enu_m) or math.hypot(*self.enu_m) > _MAX_SHIFT_M:
            raise KeyedValueError(
                "restart_shift_m",
                f"must be finite and at most {_MAX_SHIFT_M:g} m long, got {self.enu_m} for "
                f"{self.body!r}",
            )


@dataclass(frozen=True)
class NatNetRestart:
    """Motive restarted `at_s` after the server started (its clock: simulated s in the SITL):
    silent for `down_s`, then frames numbered from `first_frame` (above the last frame sent is a
    numbering that does not go back), its rigid bodies with ids in the order given
    (`"same"`) or in the reverse one (`"reversed"`: every id but the middle one changes), and
    from then on the poses of the bodies `shifts` names off the truth by their shift (the others
    at the truth: each restart sets the stream's frame anew)."""

    at_s: float
    down_s: float = 0.5
    first_frame: int = 1
    bodies: Literal["same", "reversed"] = "reversed"
    shifts: tuple[PoseShift, ...] = ()

    def validate(self, served: Sequence[str]) -> None:
        """Refuse values out of range and a shift of a body not among `served`."""
        if not (math.isfinite(self.at_s) and self.at_s > 0.0):
            raise KeyedValueError("restart_at_s", f"must be a time > 0, got {self.at_s}")
        if not 0.0 <= self.down_s <= _MAX_DOWN_S:
            raise KeyedValueError(
                "restart_down_s", f"must be in [0, {_MAX_DOWN_S:g}], got {self.down_s}"
            )
        if not 1 <= self.first_frame <= _MAX_FRAME_NUMBER:
            raise KeyedValueError(
                "restart_first_frame",
                f"must be in [1, {_MAX_FRAME_NUMBER}], got {self.first_frame}",
            )
        if self.bodies not in ("same", "reversed"):
            raise KeyedValueError(
                "restart_bodies", f"must be same or reversed, got {self.bodies!r}"
            )
        named = [s.body for s in self.shifts]
        for shift in self.shifts:
            shift.validate()
            if shift.body != EVERY_BODY and shift.body not in served:
                raise KeyedValueError(
                    "restart_shift_m",
                    f"no rigid body {shift.body!r} is served (bodies: {', '.join(served)})"
                    f"{did_you_mean(shift.body, served)}",
                )
        if len(set(named)) < len(named) or (EVERY_BODY in named and len(named) > 1):
            raise KeyedValueError(
                "restart_shift_m",
                f"one shift per body, either every body's or named ones, got bodies "
                f"{', '.join(b if b != EVERY_BODY else '(every)' for b in named)}",
            )

    def shift_of(self, body: str) -> Vec3:
        """The shift of `body`'s poses from this restart on (ENU m)."""
        for s in self.shifts:
            if s.body in (body, EVERY_BODY):
                return s.enu_m
        return ZERO


MAX_LATENCY_S = 1.0  # the longest a frame may be held back (`NatNetConfig.latency_s`)


@dataclass(frozen=True)
class NatNetConfig:
    """Streaming settings, as Motive's Streaming pane offers them."""

    rate_hz: float = 120.0
    latency_s: float = 0.005
    up_axis: Literal["y", "z"] = "y"
    command_port: int = 1510
    data_port: int = 1511
    multicast: bool = False
    noise: MocapNoise = field(default_factory=MocapNoise)
    seed: int = 0
    restarts: tuple[NatNetRestart, ...] = ()  # in time order, each over before the next

    def validate(self, served: Sequence[str]) -> None:
        """Refuse values out of range; `served` are the rigid bodies' names (shifts name them)."""
        if not 1.0 <= self.rate_hz <= 1000.0:
            raise KeyedValueError("rate_hz", f"must be in [1, 1000], got {self.rate_hz}")
        if not 0.0 <= self.latency_s <= MAX_LATENCY_S:
            raise KeyedValueError(
                "latency_s", f"must be in [0, {MAX_LATENCY_S:g}], got {self.latency_s}"
            )
        check_port("command_port", self.command_port, any_ok=True)
        check_port("data_port", self.data_port, any_ok=True)
        self.noise.validate()
        for r in self.restarts:
            r.validate(served)
        for before, after in itertools.pairwise(self.restarts):
            if after.at_s < before.at_s + before.down_s:
                raise KeyedValueError(
                    "restart_at_s",
                    f"must each come once the restart before is over (at {before.at_s:g} s, "
                    f"down {before.down_s:g} s), got {after.at_s:g} s",
                )


@dataclass
class NatNetCounters:
    frames_sent: int = 0
    clients: int = 0
    keep_alives: int = 0
    bad_packets: int = 0
    restarts: int = 0


class NatNetServer:
    """Serves the rigid bodies named `bodies` (id = position in the list + 1; after a restart
    with its bodies reversed, n − position), each at its pose plus its restart's shift."""

    def __init__(self, config: NatNetConfig, bodies: list[str], start_s: float) -> None:
        self.config = config
        self._names = list(bodies)  # the order `capture` takes the poses in
        self.bodies = self._numbered("same")  # (id, name) in the poses' order
        self._shifts: list[Vec3] = [ZERO] * len(self._names)  # ENU m, in the poses' order
        self.counters = NatNetCounters()
        self._rng = np.random.default_rng(config.seed)
        self._clients: dict[tuple[str, int], float] = {}
        self._pending: collections.deque[tuple[float, bytes]] = collections.deque()
        self._frame = 0
        self._last_sent: bytes | None = None
        self._host_s = start_s  # the high-resolution stamps' time 0 (the host's clock)
        self._start_s = start_s  # the frame timestamps' time 0 (Motive's, new at a restart)
        self._next_frame_s = start_s
        self._restarts = collections.deque(config.restarts)
        self._up_s = start_s  # silent before this time (down in a restart)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind(("127.0.0.1", config.command_port))
        except OSError as e:
            self.sock.close()
            port = config.command_port
            raise OSError(f"cannot bind NatNet UDP 127.0.0.1:{port}: {e.strerror}") from e

        self.sock.setblocking(False)
        self._multicast: socket.socket | None = None
        if config.multicast:
            self._open_multicast()

    @property
    def command_port(self) -> int:
        return int(self.sock.getsockname()[1])

    def _open_multicast(self) -> None:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
            s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
            s.setsockopt(
                socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton("127.0.0.1")
            )
            s.setblocking(False)
            s.sendto(b"", (MULTICAST_GROUP, self.config.data_port))
        except OSError as e:
            s.close()
            self.sock.close()
            raise OSError(f"NatNet multicast to {MULTICAST_GROUP} not possible here: {e}") from e
        self._multicast = s

    def _numbered(self, order: Literal["same", "reversed"]) -> list[tuple[int, str]]:
        """(id, name) for each body in the poses' order, ids 1..n in that order or reversed."""
        n = len(self._names)
        return [(i + 1 if order == "same" else n - i, name) for i, name in enumerate(self._names)]

    def restart_due(self, now_s: float) -> bool:
        """Whether the next configured restart is due (`restart` it then)."""
        return bool(self._restarts) and now_s >= self._host_s + self._restarts[0].at_s

    def restart(self, now_s: float) -> None:
        """Motive closed and started again (the next of `config.restarts`): silent until
        `down_s` has passed, knowing no client and no frame in flight; then a new numbering, a
        frame clock from 0, the bodies re-numbered and their poses shifted as it says."""
        r = self._restarts.popleft()
        self._clients.clear()
        self._pending.clear()
        self._last_sent = None
        self._up_s = now_s + r.down_s
        self._start_s = self._up_s
        self._next_frame_s = self._up_s
        self._frame = r.first_frame - 1
        self.bodies = self._numbered(r.bodies)
        self._shifts = [r.shift_of(name) for name in self._names]
        self.counters.restarts += 1
        self.counters.clients = 0

    def receive(self, now_s: float) -> None:
        """Answer every command waiting on the command socket (none while down: read and
        dropped)."""
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except ConnectionResetError:
                continue
            if now_s < self._up_s:
                continue
            try:
                message_id, payload = codec.split(data)
            except ValueError:
                self.counters.bad_packets += 1
                continue
            self._command(message_id, payload, addr, now_s)

    def _command(
        self, message_id: int, payload: bytes, addr: tuple[str, int], now_s: float
    ) -> None:
        if message_id == codec.NAT_CONNECT:
            self._clients[addr] = now_s
            multicast = self._multicast is not None
            self._send(codec.server_info(self.config.data_port, multicast, MULTICAST_GROUP), addr)
        elif message_id == codec.NAT_KEEPALIVE:
            # Unicast goes to every address that keeps alive (an SDK client may do so from its
            # data socket rather than the one it connected from).
            self._clients[addr] = now_s
            self.counters.keep_alives += 1
        elif message_id == codec.NAT_REQUEST_MODELDEF:
            self._send(codec.model_definitions(sorted(self.bodies)), addr)
        elif message_id == codec.NAT_REQUEST_FRAMEOFDATA:
            if self._last_sent is not None:
                self._send(self._last_sent, addr)
        elif message_id == codec.NAT_DISCONNECT:
            self._clients.pop(addr, None)
        elif message_id == codec.NAT_REQUEST:
            self._send(codec.unrecognized(), addr)
        else:
            self.counters.bad_packets += 1
            self._send(codec.unrecognized(), addr)
        self.counters.clients = len(self._clients)

    def frame_due(self, now_s: float) -> bool:
        return now_s >= self._next_frame_s

    def capture(self, now_s: float, poses: list[tuple[Vec3, Quat]]) -> None:
        """Take one frame of `poses` (ENU position, ENU←FLU attitude; same order as `bodies`)."""
        period = 1.0 / self.config.rate_hz
        self._next_frame_s += period
        if self._next_frame_s <= now_s:
            self._next_frame_s = now_s + period
        cfg = self.config
        samples = [
            sample(body_id, vec.add(p, shift), q, cfg.up_axis, cfg.noise, self._rng)
            for (body_id, _), (p, q), shift in zip(self.bodies, poses, self._shifts, strict=True)
        ]
        self._frame += 1
        exposure = self._ticks(now_s)
        transmit = self._ticks(now_s + cfg.latency_s)
        data = codec.frame_of_data(
            self._frame, samples, now_s - self._start_s, exposure, transmit, transmit
        )
        self._pending.append((now_s + cfg.latency_s, data))

    def flush(self, now_s: float) -> None:
        """Send the frames whose latency has elapsed; forget silent clients."""
        while self._pending and self._pending[0][0] <= now_s:
            _, data = self._pending.popleft()
            if self._multicast is None:
                for addr in list(self._clients):
                    self._send(data, addr)
            else:
                with contextlib.suppress(OSError):
                    self._multicast.sendto(data, (MULTICAST_GROUP, self.config.data_port))
            self.counters.frames_sent += 1
            self._last_sent = data
        stale = [a for a, t in self._clients.items() if now_s - t > CLIENT_TIMEOUT_S]
        for addr in stale:
            del self._clients[addr]
        self.counters.clients = len(self._clients)

    def next_event_s(self) -> float:
        t = self._next_frame_s
        return min(t, self._pending[0][0]) if self._pending else t

    def _ticks(self, t_s: float) -> int:
        return int((t_s - self._host_s) * codec.CLOCK_HZ)

    def _send(self, data: bytes, addr: tuple[str, int]) -> None:
        try:
            self.sock.sendto(data, addr)
        except OSError:
            self._clients.pop(addr, None)

    def close(self) -> None:
        self.sock.close()
        if self._multicast is not None:
            self._multicast.close()

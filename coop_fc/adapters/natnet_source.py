"""Mocap poses from an OptiTrack NatNet server through the `natnet` client library.

Unicast by default: the client sends keep-alives from its own ephemeral port and the server
answers every client that did, so several companions on one host each get the whole stream.
The client library makes the connection and parses the packets (with cached
arguments, `natnet_parse`); the datagrams are read here, by a receive thread of ours or by the
caller's own thread (`receive_on_caller`), so that an unreadable datagram is skipped and counted
rather than ending the stream, and the keep-alive goes out at its own period. The server's up
axis (Motive streams Y-up unless set to Z-up) is converted to ENU here (`mocap_poses.to_enu`);
body axes are converted the same way, so a body defined in Motive with its x axis forward comes
out FLU.

Each sample carries the receiver's monotonic stamp (s), the frame's own time on that clock (the
server's frame timestamp, s, plus the least delay seen: what the velocity filter integrates on, as
a frame held up on the way would otherwise be a short interval after a long one) and, when the
server sends NatNet ≥ 3 high-resolution stamps, the server-side latency (camera mid-exposure →
transmit) in the server's clock ticks and in seconds. SERVERINFO carries that clock's frequency,
but the client library does not read it; the frames do give both clocks, so the frequency is
measured: mid-exposure ticks over the frame timestamp (s) elapsed since the first frame, once a
second has passed (latency in explicit units).

A server restart is a frame numbering that starts again, or a frame time that goes back or falls
behind its numbering (a numbering that starts again above the last frame seen). A restart, and a
configured body described anew (another id, gone, back), starts a new `pose_epoch` of the
body's samples: their poses continue none before. The first sample of a new epoch is queued
with the old epoch's last ones as a `PoseBreak` (`pose_breaks`), for the companion to measure
how far the body jumped (`coop_fc.core.pose_jump`).
"""

from __future__ import annotations

import collections
import select
import socket
import threading
import time
from collections.abc import Sequence
from typing import Any

import natnet

from coop_fc.adapters.mocap import MocapError, MocapSample
from coop_fc.adapters.mocap_poses import BodyRates, UpAxis, checked_enu_pose
from coop_fc.adapters.natnet_parse import CachedBuffer, CachedVersion
from coop_fc.adapters.receive_thread import ReceiveThread
from coop_fc.core.pose_jump import PoseBreak
from coop_fc.core.records import record

# Unicast keep-alive period, s (Motive and the in-repo server drop a unicast client after
# seconds of silence).
KEEP_ALIVE_PERIOD_S = 0.1
_READER_WAIT_S = 0.1  # the receive thread's wait, s: how soon it sees `close`
_DATAGRAM_BYTES = 64 * 1024
# Frame time over which the server's clock rate is measured before latencies get seconds, s.
_CLOCK_BASELINE_S = 1.0
# A frame numbered at most this many frames before the last one is late (UDP reordered it, or
# repeated it) and dropped; one numbered farther back starts a new numbering: the server
# restarted (or a recorded take looped).
REORDER_WINDOW_FRAMES = 10
_DESCRIBE_RETRY_S = 0.2  # how often the descriptions are asked for again while awaited
# How fast (s per s of frame time) the frame clock's offset may rise without a frame that shows
# it: the server's clock running slower than ours (crystals: tens of ppm; NTP slews the
# monotonic clock by up to 500 ppm). A frame delayed on the way lies above that line.
_CLOCK_DRIFT = 1e-3
# A numbering that runs more than this many times ahead of the frame time, at the frame period
# measured, is a new numbering (frames lost on the way advance both alike).
_NUMBERING_AHEAD = 2.0
# Each body's latest samples kept for the velocity across a break of its stream (0.2 s at
# 120 Hz): a velocity over one frame's interval would carry the poses' noise times the gap.
VELOCITY_WINDOW_SAMPLES = 24


def _ids(ids: Sequence[int]) -> str:
    return ", ".join(map(str, ids))


def _twice(ids: Sequence[int]) -> str:
    return f"{len(ids)} rigid bodies of that name, ids {_ids(ids)}"


class NatNetSource:
    """Latest pose per configured body, with a receive-rate estimate per body."""

    def __init__(
        self,
        bodies: Sequence[str],
        *,
        server_ip: str = "127.0.0.1",
        local_ip: str = "127.0.0.1",
        command_port: int = 1510,
        data_port: int = 1511,
        multicast: bool = False,
        multicast_address: str = "239.255.42.99",
        up_axis: UpAxis = "z",
    ) -> None:
        if not bodies:
            raise ValueError("at least one mocap body must be configured")
        self.bodies = tuple(bodies)
        self.up_axis = up_axis
        self._client = natnet.NatNetClient(
            server_ip_address=server_ip,
            local_ip_address=local_ip,
            multicast_address=multicast_address,
            command_port=command_port,
            data_port=data_port,
            use_multicast=multicast,
        )
        self._lock = threading.Lock()
        self._names: dict[int, str] = {}
        self._described = threading.Event()
        self._latest: dict[str, MocapSample] = {}
        self._rates = BodyRates(self.bodies)
        # Each configured body's `MocapSample.pose_epoch` (receive thread only).
        self._epochs: dict[str, int] = dict.fromkeys(self.bodies, 0)
        # Each body's latest samples (`VELOCITY_WINDOW_SAMPLES`), and why its epoch last changed
        # while no sample of the new one has come (receive thread only).
        self._recent: dict[str, collections.deque[MocapSample]] = {
            b: collections.deque(maxlen=VELOCITY_WINDOW_SAMPLES) for b in self.bodies
        }
        self._break_causes: dict[str, str] = {}
        # A body's first sample of a new epoch with the old one's last, oldest first: the
        # companion pops them between ticks.
        self.pose_breaks: collections.deque[PoseBreak] = collections.deque(maxlen=32)
        self.frames_received = 0
        self._clock_origin: tuple[float, int] | None = None  # (frame timestamp s, ticks)
        self.server_clock_hz: float | None = None
        self._new_frame = threading.Event()
        self._on_caller = False
        self._reader = ReceiveThread("natnet-reader", self._read_loop)
        # The client's sockets, as `connect` made them (none before, none after `close`).
        self._socks: tuple[socket.socket, ...] = ()
        self._keep_alive_due_s = 0.0
        self._version: tuple[Any, CachedVersion | None] = (None, None)  # client's, ours
        self._body_frames = 0  # frames that brought a configured body (read by `_receive`)
        self.bad_datagrams = 0  # datagrams that could not be read, and the last reason
        self.last_bad_datagram = ""
        self.bad_samples = 0  # rigid-body samples with a pose that is none, and the last reason
        self.last_bad_sample = ""
        self.late_frames = 0  # frames numbered before the last one (reordered, repeated), dropped
        self._last_frame: tuple[int, float] | None = None  # its number, its server timestamp (s)
        # The stream's frame clock (receive thread only, reset by a restart): the offset from the
        # server's frame time to ours and the frame time it was set at; the frame period (s)
        # from the first frame's (number, timestamp) once `_CLOCK_BASELINE_S` has passed.
        self._offset: tuple[float, float] | None = None
        self._period_origin: tuple[int, float] | None = None
        self.frame_period_s: float | None = None
        self._duplicated: dict[str, tuple[int, ...]] = {}  # configured names on several ids
        self._awaiting_descriptions = False  # after a restart: no samples until described
        self._models_changed = False  # the last frame said the server's models changed
        self._describe_due_s = 0.0
        # What the loop is to say (the stream restarted, the descriptions changed), oldest first.
        self.events: collections.deque[str] = collections.deque(maxlen=32)
        self._client.on_data_description_received_event.handlers.append(self._on_descriptions)
        self._client.on_data_frame_received_event.handlers.append(self._on_frame)

    def start(self, timeout_s: float) -> None:
        """Connect, read the body descriptions and check every configured name is streamed."""
        try:
            self._client.connect(timeout=timeout_s)
        except (TimeoutError, OSError) as e:
            raise MocapError(
                f"no NatNet server answered at {self._client.server_ip_address}:"
                f"{self._client.command_port} within {timeout_s:.1f} s ({e!r})"
            ) from None
        self._socks = self._client_sockets()
        self._reader.start()
        deadline = time.monotonic() + timeout_s
        while not self._described.is_set() and time.monotonic() < deadline:
            self._client.request_modeldef()
            self._described.wait(0.2)
        if not self._described.is_set():
            raise MocapError("the NatNet server sent no rigid-body descriptions")
        self.events.clear()  # the descriptions' first reading is no change to say
        missing = self.missing_bodies()
        if missing:
            with self._lock:
                known = sorted(self._names.values())
            raise MocapError(
                f"mocap bodies not streamed: {', '.join(missing)} "
                f"(the server streams: {', '.join(known) or 'none'}); check the names in Motive"
            )

    def close(self) -> None:
        self._reader.stop()
        self._client.shutdown()
        self._socks = ()

    def receive_on_caller(self) -> None:
        """Stop the receive thread: from now on frames are read only in `wait_frame`, on the
        calling thread, so a frame starts the caller's work without a thread hand-off.

        Call it just before the caller's loop: frames that wait in the socket meanwhile all get
        the stamp of the `wait_frame` that reads them."""
        self._reader.stop()
        self._on_caller = True

    def wait_frame(self, timeout_s: float) -> bool:
        """Block until a frame with a configured body arrives (True) or `timeout_s` passes.

        After `receive_on_caller`, this reads and parses every datagram waiting, here (with
        `timeout_s` 0: what is waiting now, without blocking)."""
        if self._on_caller:
            return self._receive(timeout_s)
        arrived = self._new_frame.wait(timeout_s)
        self._new_frame.clear()
        return arrived

    def _read_loop(self) -> None:
        """The receive thread (from `start` until `receive_on_caller` or `close`)."""
        reader = self._reader
        while not reader.stopping:
            self._receive(_READER_WAIT_S)

    def _receive(self, timeout_s: float) -> bool:
        """Read and parse every datagram that arrives until one brings a configured body (True)
        or `timeout_s` passes; keep the unicast stream alive."""
        sockets = self._socks
        seen = self._body_frames
        deadline_s = time.monotonic() + timeout_s
        while True:
            wait_s = max(deadline_s - time.monotonic(), 0.0)
            ready, _, _ = select.select(sockets, (), (), wait_s)
            for sock in ready:
                self._read_waiting(sock)
            now = time.monotonic()
            if self._body_frames != seen or now >= deadline_s:
                break
        if now >= self._keep_alive_due_s and not self._client.use_multicast:
            self._client.send_request(natnet.NatNetClient.NAT_KEEPALIVE)
            self._keep_alive_due_s = now + KEEP_ALIVE_PERIOD_S
        return self._body_frames != seen

    def _sockets(self) -> tuple[socket.socket, ...]:
        """The client's command and data sockets, as `start` found them."""
        return self._socks

    def _client_sockets(self) -> tuple[socket.socket, ...]:
        """The client's command and data sockets (unicast frames come to the command socket,
        which sends the keep-alives; multicast ones to the data socket). natnet 0.3 keeps them
        private and has no other way to wait on both."""
        client = self._client
        return tuple(
            s
            for s in (client._NatNetClient__command_socket, client._NatNetClient__data_socket)
            if s is not None
        )

    def _read_waiting(self, sock: socket.socket) -> None:
        """Parse every datagram waiting on `sock` with the client's parsers and pass frames and
        descriptions to the client's handlers, as the client's own receive threads would. Not
        those threads: they send a keep-alive per datagram (each wakes the server: on a shared
        machine a ~0.2 ms stall of the reader), and an unreadable datagram ends them, and with
        them the mocap stream, for good."""
        client = self._client
        while True:
            try:
                data = sock.recv(_DATAGRAM_BYTES)
            except BlockingIOError:
                return
            except ConnectionError:
                continue  # an ICMP error of an earlier send; the next datagram may be fine
            if len(data) < 4:
                self._skip(f"{len(data)} bytes, shorter than a NatNet header")
                continue
            buffer = CachedBuffer(data)
            message_id = buffer.read_uint16()
            buffer.read_uint16()  # the payload size; the datagram's own length is what counts
            version = self._parse_version()
            try:
                if message_id == natnet.NatNetClient.NAT_FRAMEOFDATA:
                    frame = natnet.DataFrame.read_from_buffer(buffer, version)
                    client.on_data_frame_received_event.call(frame)
                elif message_id == natnet.NatNetClient.NAT_MODELDEF:
                    descriptions = natnet.DataDescriptions.read_from_buffer(buffer, version)
                    client.on_data_description_received_event.call(descriptions)
            except Exception as e:  # one datagram, counted and said: never the end of the stream
                self._skip(f"message {message_id}: {type(e).__name__}: {e}")

    def _parse_version(self) -> CachedVersion | None:
        """The protocol version the client negotiated, as the parsers' cached comparator."""
        negotiated = self._client.protocol_version
        seen, cached = self._version
        if negotiated is not seen:
            cached = CachedVersion(negotiated) if negotiated is not None else None
            self._version = (negotiated, cached)
        return cached

    def _skip(self, reason: str) -> None:
        self.bad_datagrams += 1
        self.last_bad_datagram = reason

    def missing_bodies(self) -> tuple[str, ...]:
        """The configured bodies the server does not describe, and those it describes more than
        once (whose samples are dropped: which is ours cannot be told), each with its ids."""
        with self._lock:
            known = set(self._names.values())
            duplicated = self._duplicated
        return tuple(
            b if b not in duplicated else f"{b} ({_twice(duplicated[b])})"
            for b in self.bodies if b not in known or b in duplicated
        )

    def latest(self, body: str) -> MocapSample | None:
        # Lock-free: the receive thread replaces whole immutable samples (an atomic dict store).
        return self._latest.get(body)

    def rates_hz(self, now_s: float) -> tuple[tuple[str, float], ...]:
        """Samples per second received for each body over the last second."""
        with self._lock:
            return self._rates.hz(now_s)

    def _measure_clock(self, timestamp_s: float, exposure_ticks: int) -> float | None:
        """The server's high-resolution clock rate (Hz) from the frames seen so far, or None
        while less than `_CLOCK_BASELINE_S` of frame time has passed (receive thread only)."""
        origin = self._clock_origin
        if origin is None or exposure_ticks < origin[1]:
            # The first frame (or the first since a restart), or the ticks' clock was reset.
            self._clock_origin = (timestamp_s, exposure_ticks)
            self.server_clock_hz = None
            return None
        elapsed_s = timestamp_s - origin[0]
        if elapsed_s >= _CLOCK_BASELINE_S:
            self.server_clock_hz = (exposure_ticks - origin[1]) / elapsed_s
        return self.server_clock_hz

    # -- natnet callbacks (the receive thread, or the caller's) ------------------------------------

    def _on_descriptions(self, descriptions: Any) -> None:
        """The server's rigid bodies, all of them (a NAT_MODELDEF describes every asset): they
        replace the last descriptions, so a body renamed or removed in Motive is no longer read
        by its old id."""
        names = {rb.id_num: rb.name for rb in descriptions.rigid_bodies if rb.name}
        ids: dict[str, list[int]] = {}
        for id_num, name in names.items():
            ids.setdefault(name, []).append(id_num)
        duplicated = {b: tuple(sorted(ids[b])) for b in self.bodies if len(ids.get(b, ())) > 1}
        with self._lock:
            before = self._names
            self._names = names
            self._duplicated = duplicated
        if self._described.is_set():
            self._say_changes(before, names, duplicated)
        if self._awaiting_descriptions:
            self._awaiting_descriptions = False
            self.events.append("rigid bodies described again after the restart: poses resume")
        self._described.set()

    def _say_changes(
        self, before: dict[int, str], names: dict[int, str], duplicated: dict[str, tuple[int, ...]]
    ) -> None:
        """One event naming what changed for the configured bodies (none: nothing said)."""
        changes = []
        for body in self.bodies:
            old = sorted(i for i, n in before.items() if n == body)
            new = sorted(i for i, n in names.items() if n == body)
            if old == new:
                continue
            self._epochs[body] += 1  # its next pose, if any, is of another rigid body
            self._break_causes.setdefault(body, "as the mocap server described it anew")
            if not new:
                changes.append(f"{body} no longer described (was id {_ids(old)}): no poses")
            elif body in duplicated:
                changes.append(f"{body} {_twice(duplicated[body])}: its poses dropped")
            elif not old:
                changes.append(f"{body} described again, id {_ids(new)}")
            else:
                changes.append(f"{body} now id {_ids(new)} (was {_ids(old)})")
        if changes:
            self.events.append("the mocap server's rigid bodies changed: " + "; ".join(changes))

    def _ask_descriptions(self, now: float) -> None:
        """Ask the server for its descriptions, at most every `_DESCRIBE_RETRY_S`."""
        if now >= self._describe_due_s:
            self._describe_due_s = now + _DESCRIBE_RETRY_S
            self._client.request_modeldef()

    def _sequence(
        self, now: float, frame_number: int, timestamp_s: float, models_changed: bool
    ) -> bool:
        """Whether a frame is to be read: not one numbered just before the last (late: UDP
        reordered or repeated it). A frame that starts a new stream (`_restart_reason`) is a
        restart of the server: its clocks and its rigid bodies' ids are new, so the clocks are
        measured afresh and no sample is read until the server has described its bodies
        again."""
        last = self._last_frame
        if last is not None:
            if frame_number <= last[0] and last[0] - frame_number < REORDER_WINDOW_FRAMES:
                self.late_frames += 1
                return False
            restart = self._restart_reason(last, frame_number, timestamp_s)
            if restart:
                self._restart(restart)
        self._last_frame = (frame_number, timestamp_s)
        if models_changed and not self._models_changed:
            self._describe_due_s = 0.0
            self.events.append("the mocap server says its rigid bodies changed: asking for "
                               "their descriptions")
        self._models_changed = models_changed
        if models_changed or self._awaiting_descriptions:
            self._ask_descriptions(now)
        return True

    def _restart_reason(
        self, last: tuple[int, float], frame_number: int, timestamp_s: float
    ) -> str:
        """Why a frame not late starts a new stream (empty: it goes on from the `last` frame's
        number and timestamp): its numbering starts again, or, numbered after the last, its
        frame time goes back (a new server's clock starts at 0) or falls behind the numbering
        (more than `_NUMBERING_AHEAD` times the frames its time allows at the frame period
        measured, plus the reorder window): a new numbering that starts above the last."""
        last_number, last_s = last
        if frame_number <= last_number:
            return f"the mocap frame numbers started again ({frame_number} after {last_number})"
        elapsed_s = timestamp_s - last_s
        if elapsed_s < 0.0:
            return (f"the mocap frame time went back {-elapsed_s:.3f} s (frame {frame_number} "
                    f"after {last_number})")
        period_s = self.frame_period_s
        frames = frame_number - last_number
        if period_s is not None and frames > (
            _NUMBERING_AHEAD * elapsed_s / period_s + REORDER_WINDOW_FRAMES
        ):
            return (f"the mocap frame numbers jumped {frames} ahead ({frame_number} after "
                    f"{last_number}) in {1000 * elapsed_s:.1f} ms of frame time at "
                    f"{1000 * period_s:.2f} ms a frame")
        return ""

    def _restart(self, reason: str) -> None:
        """The server restarted: its clocks measured afresh, no sample read until it has
        described its rigid bodies again (asked for at once), and said."""
        self._clock_origin = None
        self.server_clock_hz = None
        self._offset = None
        self._period_origin = None
        self.frame_period_s = None
        self._awaiting_descriptions = True
        self._describe_due_s = 0.0
        epochs = self._epochs
        for body in epochs:  # the new server's poses continue none of the old
            epochs[body] += 1
            self._break_causes.setdefault(body, "at a mocap server restart")
        self.events.append(f"{reason}: the server restarted; no poses until it describes its "
                           "rigid bodies again")

    def _queue_break(self, window: collections.deque[MocapSample], first: MocapSample) -> None:
        """The first sample of a new epoch after `window`, the old one's latest: queued with
        them as a `PoseBreak`; the window starts again from it."""
        start, last = window[0], window[-1]
        self.pose_breaks.append(PoseBreak(
            first.body, start.position_enu_m, start.frame_s, last.position_enu_m, last.frame_s,
            first.position_enu_m, first.frame_s,
            self._break_causes.pop(first.body, "at a break of its pose stream"),
        ))
        window.clear()

    def _frame_time(self, now: float, frame_number: int, timestamp_s: float) -> float:
        """The frame's time on the receive clock (receive thread only): its server timestamp
        plus the stream's offset, the least (receive − timestamp) seen, let rise by
        `_CLOCK_DRIFT` per second of frame time since it was set. A frame delayed on the way
        keeps its place in the server's time, so the interval to the next one is the server's
        (at most the receive time: the offset is at most this frame's). Also measures the
        frame period, over the stream's first `_CLOCK_BASELINE_S` and then since."""
        offset_s = now - timestamp_s
        anchor = self._offset
        if anchor is not None:
            offset_s = min(offset_s, anchor[0] + (timestamp_s - anchor[1]) * _CLOCK_DRIFT)
        self._offset = (offset_s, timestamp_s)
        origin = self._period_origin
        if origin is None:
            self._period_origin = (frame_number, timestamp_s)
        elif timestamp_s - origin[1] >= _CLOCK_BASELINE_S and frame_number > origin[0]:
            self.frame_period_s = (timestamp_s - origin[1]) / (frame_number - origin[0])
        return timestamp_s + offset_s

    def _on_frame(self, frame: Any) -> None:
        now = time.monotonic()
        suffix = frame.suffix
        frame_number = frame.prefix.frame_number
        timestamp_s = float(suffix.timestamp)
        if not self._sequence(now, frame_number, timestamp_s, suffix.tracked_models_changed):
            return
        frame_s = self._frame_time(now, frame_number, timestamp_s)
        latency: int | None = None
        latency_s: float | None = None
        if suffix.stamp_transmit is not None and suffix.stamp_camera_mid_exposure is not None:
            exposure = int(suffix.stamp_camera_mid_exposure)
            latency = int(suffix.stamp_transmit) - exposure
            clock_hz = self._measure_clock(timestamp_s, exposure)
            if clock_hz is not None:
                latency_s = latency / clock_hz
        # Samples are built outside the lock, so the control loop never waits on the parsing.
        samples = []
        names = self._names
        duplicated = self._duplicated
        epochs = self._epochs
        for rb in () if self._awaiting_descriptions else frame.rigid_bodies:
            name = names.get(rb.id_num)
            if name is None or name not in self._rates.stamps or name in duplicated:
                continue
            if rb.tracking_valid is False:
                continue  # an untracked body is a missing sample, never a zero pose
            pose = checked_enu_pose(self, name, frame_number, rb.pos, rb.rot, self.up_axis)
            if pose is None:
                continue  # a missing sample too
            position, q = pose
            # `record`: the frame → setpoint path, where the frozen __init__'s per-field
            # __setattr__ would cost more than the conversion.
            samples.append(record(MocapSample, {
                "body": name,
                "position_enu_m": position,
                "q_enu_flu": q,
                "frame_number": frame_number,
                "received_s": now,
                "frame_s": frame_s,
                "server_latency_ticks": latency,
                "tracking_valid": True,
                "server_latency_s": latency_s,
                "pose_epoch": epochs[name],
            }))
        with self._lock:
            self.frames_received += 1
            stamps = self._rates.stamps
            recent = self._recent
            for sample in samples:
                self._latest[sample.body] = sample
                stamps[sample.body].append(now)
                window = recent[sample.body]
                if window and window[-1].pose_epoch != sample.pose_epoch:
                    self._queue_break(window, sample)
                window.append(sample)
        if samples:
            self._body_frames += 1
            if not self._on_caller:  # the receive thread's frames wake `wait_frame`
                self._new_frame.set()

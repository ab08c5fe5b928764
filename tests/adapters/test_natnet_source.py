"""NatNet client adapter against the SITL's NatNet server on loopback (real `natnet` library)."""

from __future__ import annotations

import math
import socket
import struct
import threading
import time
from types import SimpleNamespace

import natnet
import numpy as np
import pytest

from coop_fc.adapters import natnet_source
from coop_fc.adapters.mocap import MocapError
from coop_fc.adapters.mocap_poses import to_enu
from coop_fc.adapters.natnet_parse import CachedBuffer
from coop_fc.adapters.natnet_source import KEEP_ALIVE_PERIOD_S, NatNetSource
from coop_fc.core import quat
from sitl.mocap import natnet_codec
from sitl.mocap.mocap_model import MocapNoise
from sitl.mocap.natnet_server import NatNetConfig, NatNetServer
from tests.netutil import free_udp_port


@pytest.mark.parametrize(
    ("pos", "rot", "up", "p_enu", "q_enu"),
    [
        ((1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0), "z", (1.0, 2.0, 3.0), (1.0, 0.0, 0.0, 0.0)),
        # Y-up: (east, up, -north).
        ((1.0, 3.0, -2.0), (0.0, 0.0, 0.0, 1.0), "y", (1.0, 2.0, 3.0), (1.0, 0.0, 0.0, 0.0)),
        # A yaw about Motive's up axis (y) is a yaw about ENU z.
        (
            (0.0, 0.0, 0.0),
            (0.0, math.sin(0.3), 0.0, math.cos(0.3)),
            "y",
            (0.0, 0.0, 0.0),
            (math.cos(0.3), 0.0, 0.0, math.sin(0.3)),
        ),
    ],
)
def test_up_axis_conversion(pos, rot, up, p_enu, q_enu):
    p, q = to_enu(pos, rot, up)
    assert p == pytest.approx(p_enu)
    assert q == pytest.approx(q_enu)


class _Serve:
    def __init__(self, bodies, poses, rate_hz=120.0, latency_s=0.0, port=None):
        cfg = NatNetConfig(
            rate_hz=rate_hz,
            latency_s=latency_s,
            up_axis="y",
            command_port=free_udp_port() if port is None else port,
            multicast=False,
            noise=MocapNoise(position_std_m=0.0, rotation_std_rad=0.0),
        )
        self.server = NatNetServer(cfg, bodies, time.monotonic())
        self.poses = poses
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        while not self.stop.is_set():
            now = time.monotonic()
            self.server.receive(now)
            if self.server.frame_due(now):
                self.server.capture(now, self.poses)
            self.server.flush(now)
            time.sleep(0.001)

    def close(self):
        self.stop.set()
        self.thread.join()
        self.server.close()


def test_two_clients_on_one_host_each_get_the_stream():
    yaw = quat.from_yaw(0.5)
    serve = _Serve(["leader", "follower"], [((1.0, 2.0, 1.5), yaw), ((1.0, 3.0, 1.5), yaw)])
    a = NatNetSource(["leader"], command_port=serve.server.command_port, up_axis="y")
    b = NatNetSource(["follower", "leader"], command_port=serve.server.command_port, up_axis="y")
    try:
        a.start(timeout_s=3.0)
        b.start(timeout_s=3.0)
        time.sleep(1.2)
        now = time.monotonic()
        s = a.latest("leader")
        assert s is not None and s.position_enu_m == pytest.approx((1.0, 2.0, 1.5), abs=1e-5)
        assert s.q_enu_flu == pytest.approx(yaw, abs=1e-5)
        assert now - s.received_s < 0.1
        f = b.latest("follower")
        assert f is not None and f.position_enu_m == pytest.approx((1.0, 3.0, 1.5), abs=1e-5)
        rates = dict(b.rates_hz(now))
        assert 90.0 < rates["follower"] < 150.0 and 90.0 < rates["leader"] < 150.0
    finally:
        a.close()
        b.close()
        serve.close()


def test_server_latency_in_seconds_once_the_server_clock_rate_is_measured():
    """The server's latency comes in its clock's ticks; the source measures that clock's rate
    (the emulated Motive's: 10 MHz, from SERVERINFO, which the client library does not read)
    against the frame timestamps and reports the latency in seconds after a second of frames."""
    serve = _Serve(["leader"], [((0.0, 0.0, 1.0), quat.IDENTITY)], latency_s=0.004)
    source = NatNetSource(["leader"], command_port=serve.server.command_port, up_axis="y")
    try:
        source.start(timeout_s=3.0)
        first = None
        while first is None:
            first = source.latest("leader")
            time.sleep(0.01)
        assert first.server_latency_ticks == pytest.approx(40_000, abs=2)
        assert first.server_latency_s is None  # no clock rate yet
        time.sleep(1.3)
        s = source.latest("leader")
        assert source.server_clock_hz == pytest.approx(natnet_codec.CLOCK_HZ, rel=1e-6)
        assert s is not None and s.server_latency_s == pytest.approx(0.004, abs=1e-6)
    finally:
        source.close()
        serve.close()


def test_frames_read_on_the_callers_thread_wake_it_and_keep_the_stream_alive():
    """After `receive_on_caller` the receive thread is gone; `wait_frame` wakes on each frame,
    updates the pose and keeps the unicast stream alive at its own period (not one keep-alive
    per datagram), and times out once the server goes quiet."""
    serve = _Serve(["leader"], [((1.0, 2.0, 1.5), quat.IDENTITY)], rate_hz=120.0)
    source = NatNetSource(["leader"], command_port=serve.server.command_port, up_axis="y")
    try:
        source.start(timeout_s=3.0)
        source.receive_on_caller()
        assert not source._reader.running
        assert not any(t.name == "natnet-reader" for t in threading.enumerate())
        keep_alives0 = serve.server.counters.keep_alives
        woken, t0 = 0, time.monotonic()
        while time.monotonic() - t0 < 2.0:
            woken += source.wait_frame(0.05)
        elapsed_s = time.monotonic() - t0
        s = source.latest("leader")
        assert s is not None and s.position_enu_m == pytest.approx((1.0, 2.0, 1.5), abs=1e-5)
        assert time.monotonic() - s.received_s < 0.05
        assert 100.0 < woken / elapsed_s < 140.0  # one wake per 120 Hz frame
        keep_alive_hz = (serve.server.counters.keep_alives - keep_alives0) / elapsed_s
        assert 0.5 / KEEP_ALIVE_PERIOD_S < keep_alive_hz < 1.5 / KEEP_ALIVE_PERIOD_S
        serve.stop.set()
        serve.thread.join()
        source.wait_frame(0.05)  # what was already on its way
        t1 = time.monotonic()
        assert source.wait_frame(0.2) is False
        assert time.monotonic() - t1 >= 0.19
    finally:
        source.close()
        serve.close()


def test_the_sockets_are_found_once_per_connection_and_again_after_a_restart():
    serve = _Serve(["leader"], [((0.0, 0.0, 1.0), quat.IDENTITY)])
    source = NatNetSource(["leader"], command_port=serve.server.command_port, up_axis="y")
    try:
        assert source._sockets() == ()
        source.start(timeout_s=3.0)
        first = source._sockets()
        assert len(first) == 2 and source._sockets() is first  # not rebuilt on every poll
        source.close()
        assert source._sockets() == ()
        source.start(timeout_s=3.0)
        again = source._sockets()
        assert len(again) == 2 and not set(again) & set(first)  # the new connection's
        restarted_s = time.monotonic()
        deadline = restarted_s + 2.0
        while time.monotonic() < deadline:
            s = source.latest("leader")
            if s is not None and s.received_s > restarted_s:
                break
            time.sleep(0.01)
        assert s is not None and s.received_s > restarted_s  # read on the new sockets
    finally:
        source.close()
        serve.close()


@pytest.mark.parametrize("reader", ["receive thread", "caller"])
def test_an_unreadable_datagram_is_counted_and_skipped_and_the_stream_goes_on(reader):
    """The client library's own receive thread would end on it, and the stream with it."""
    serve = _Serve(["leader"], [((1.0, 2.0, 1.5), quat.IDENTITY)], rate_hz=120.0)
    source = NatNetSource(["leader"], command_port=serve.server.command_port, up_axis="y")
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        source.start(timeout_s=3.0)
        if reader == "caller":
            source.receive_on_caller()
        deadline = time.monotonic() + 2.0
        while source.latest("leader") is None and time.monotonic() < deadline:
            source.wait_frame(0.05)
        truncated = natnet_codec.packet(natnet_codec.NAT_FRAMEOFDATA, b"\x01\x00")
        sender.sendto(truncated, source._sockets()[0].getsockname())
        deadline += 2.0
        while source.bad_datagrams == 0 and time.monotonic() < deadline:
            source.wait_frame(0.05)
        assert source.bad_datagrams == 1
        assert source.last_bad_datagram.startswith("message 7: error: ")  # struct.error
        before = source.latest("leader")
        assert before is not None
        # The stream goes on: a later frame comes (a wake-up may still be the frame of before).
        deadline = time.monotonic() + 2.0
        after = before
        while after.frame_number <= before.frame_number and time.monotonic() < deadline:
            assert source.wait_frame(0.5) is True
            after = source.latest("leader") or after
        assert after.frame_number > before.frame_number
        sender.sendto(b"\x07\x00", source._sockets()[0].getsockname())  # not even a header
        deadline = time.monotonic() + 2.0
        while source.bad_datagrams == 1 and time.monotonic() < deadline:
            source.wait_frame(0.05)
        assert source.bad_datagrams == 2
        assert source.last_bad_datagram == "2 bytes, shorter than a NatNet header"
    finally:
        sender.close()
        source.close()
        serve.close()


@pytest.mark.parametrize(("served", "configured", "refusal"), [
    (["leader"], ["leader", "follwer"], r"not streamed: follwer \(the server streams: leader"),
    (["leader", "leader"], ["leader"], r"leader \(2 rigid bodies of that name, ids 1, 2\)"),
], ids=["missing_body", "two_bodies_of_our_name"])
def test_a_body_the_start_cannot_read_is_named(served, configured, refusal):
    serve = _Serve(served, [((0.0, 0.0, 0.0), quat.IDENTITY)] * len(served))
    src = NatNetSource(configured, command_port=serve.server.command_port)
    try:
        with pytest.raises(MocapError, match=refusal):
            src.start(timeout_s=2.0)
    finally:
        src.close()
        serve.close()


def test_no_server_is_a_clear_error():
    src = NatNetSource(["leader"], command_port=free_udp_port())
    with pytest.raises(MocapError, match="no NatNet server answered"):
        src.start(timeout_s=0.5)


def _frame(frame_number, bodies, timestamp_s=None, models_changed=False):
    """A NAT_FRAMEOFDATA as the SITL's server lays it out, parsed by the client library: the
    frame `_on_frame` gets. `bodies`: (id, Motive position, rotation xyzw[, tracking valid])."""
    samples = [natnet_codec.RigidBodySample(b[0], b[1], b[2], b[3] if len(b) > 3 else True)
               for b in bodies]
    t = frame_number / 120.0 if timestamp_s is None else timestamp_s
    ticks = int(t * natnet_codec.CLOCK_HZ)
    data = natnet_codec.frame_of_data(frame_number, samples, t, ticks, ticks, ticks + 40_000)
    if models_changed:  # the suffix's last field, the frame parameters: bit 1
        data = data[:-2] + struct.pack("<H", 0x02)
    buffer = CachedBuffer(data[4:])
    return natnet.DataFrame.read_from_buffer(buffer, natnet.Version(4, 0, 0, 0))


def _described(names):
    """A source (never started) that has read descriptions of rigid bodies 1..n named `names`."""
    source = NatNetSource(names, up_axis="z")
    source._on_descriptions(SimpleNamespace(rigid_bodies=[
        SimpleNamespace(id_num=i + 1, name=n) for i, n in enumerate(names)
    ]))
    return source


_LEVEL = (0.0, 0.0, 0.0, 1.0)


@pytest.mark.parametrize(
    ("pos", "rot", "said"),
    [
        ((math.nan, 0.0, 1.0), _LEVEL, "not finite"),
        ((0.0, 0.0, 1.0), (0.0, 0.0, math.inf, 1.0), "not finite"),
        ((0.0, 0.0, 1.0), (0.0, 0.0, 0.0, 0.0), "quaternion of norm 0"),  # a zero pose
        ((0.0, 0.0, 1.0), (0.0, 0.0, 0.6, 1.0), "quaternion of norm 1.166"),
    ],
)
def test_a_sample_with_no_pose_is_a_missing_sample_counted_and_said(pos, rot, said):
    """A NaN once reached the velocity filter (which raised on the tick) and the autopilot."""
    source = _described(["leader", "follower"])
    try:
        source._on_frame(_frame(1, [(1, (0.5, 0.0, 1.0), _LEVEL), (2, (1.5, 0.0, 1.0), _LEVEL)]))
        good = source.latest("leader")
        source._on_frame(_frame(2, [(1, pos, rot), (2, (1.6, 0.0, 1.0), _LEVEL)]))
        assert source.latest("leader") is good  # the last pose, aging as a missing one would
        follower = source.latest("follower")
        assert follower is not None and follower.frame_number == 2  # the frame's others kept
        assert source.bad_samples == 1
        assert source.last_bad_sample.startswith("leader in frame 2: ")
        assert said in source.last_bad_sample
        # Motive's float32 rounding is no fault: a norm off 1 by 1e-7 is a pose.
        source._on_frame(_frame(3, [(1, (0.5, 0.0, 1.0), (0.0, 0.0, 0.0, 1.0000001))]))
        assert source.latest("leader").frame_number == 3 and source.bad_samples == 1
    finally:
        source.close()


def _describe(source, bodies):
    """Hand `source` the descriptions of (id, name) `bodies`, as a NAT_MODELDEF would."""
    source._on_descriptions(SimpleNamespace(rigid_bodies=[
        SimpleNamespace(id_num=i, name=n) for i, n in bodies
    ]))


def test_a_late_or_repeated_frame_is_dropped_and_a_new_numbering_is_a_restart():
    """A frame overtaken on the way (UDP) once put the pose back a frame with a newer stamp; a
    server restarted with its bodies in another order once had the old ids read as ours."""
    source = _described(["leader", "follower"])
    asks = []
    source._client.request_modeldef = lambda: asks.append(time.monotonic())
    try:
        for n in (100, 101, 103):
            source._on_frame(_frame(n, [(1, (n / 100, 0.0, 1.0), _LEVEL)]))
        for n in (102, 103, 95):  # overtaken, repeated, 8 back: all within the window
            source._on_frame(_frame(n, [(1, (9.0, 9.0, 9.0), _LEVEL)]))
        assert source.late_frames == 3
        assert source.latest("leader").frame_number == 103
        assert list(source.events) == [] and asks == []
        # The server restarts, its bodies in another order: leader is id 2 now.
        source._on_frame(_frame(1, [(1, (5.0, 0.0, 1.0), _LEVEL), (2, (1.0, 0.0, 1.0), _LEVEL)],
                                timestamp_s=0.01))
        assert source.latest("leader").frame_number == 103  # nothing read on the old ids
        assert len(asks) == 1
        assert "frame numbers started again (1 after 103): the server restarted" in source.events[0]
        assert source.server_clock_hz is None and source._clock_origin is not None
        source._on_frame(_frame(2, [(1, (5.0, 0.0, 1.0), _LEVEL)]))
        assert len(asks) == 1  # asked again only after a while without an answer
        _describe(source, [(1, "follower"), (2, "leader")])
        source._on_frame(_frame(3, [(1, (5.0, 0.0, 1.0), _LEVEL), (2, (1.0, 0.0, 1.0), _LEVEL)]))
        assert source.latest("leader").position_enu_m == (1.0, 0.0, 1.0)
        assert source.latest("follower").position_enu_m == (5.0, 0.0, 1.0)
        said = list(source.events)
        assert said[1] == ("the mocap server's rigid bodies changed: leader now id 2 (was 1); "
                           "follower now id 1 (was 2)")
        assert said[2] == "rigid bodies described again after the restart: poses resume"
    finally:
        source.close()


def test_bodies_renamed_removed_or_doubled_while_streaming_are_described_again_and_said():
    """The frames' "tracked models changed" flag (Motive's, as assets change) asks for the
    descriptions again, which replace the old: a renamed or removed body is no longer read by
    its old id, and a name on two bodies is read on neither (which is ours cannot be told)."""
    source = _described(["leader", "follower", "load"])
    asks = []
    source._client.request_modeldef = lambda: asks.append(1)
    try:
        source._on_frame(_frame(1, [(1, (0.0, 0.0, 1.0), _LEVEL), (2, (1.0, 0.0, 1.0), _LEVEL),
                                    (3, (0.5, 0.0, 0.1), _LEVEL)]))
        for n in (2, 3, 4):  # the flag stays up a few frames: asked for once, said once
            source._on_frame(_frame(n, [(1, (0.0, 0.0, 1.0), _LEVEL)], models_changed=True))
        assert len(asks) == 1
        assert list(source.events) == [
            "the mocap server says its rigid bodies changed: asking for their descriptions"
        ]
        # follower renamed, load removed, a second body named leader (id 4).
        _describe(source, [(1, "leader"), (2, "follower2"), (4, "leader")])
        assert source.events[-1] == (
            "the mocap server's rigid bodies changed: leader 2 rigid bodies of that name, ids "
            "1, 4: its poses dropped; follower no longer described (was id 2): no poses; load "
            "no longer described (was id 3): no poses"
        )
        assert source.missing_bodies() == (
            "leader (2 rigid bodies of that name, ids 1, 4)", "follower", "load"
        )
        before = source.latest("leader")
        source._on_frame(_frame(5, [(1, (0.0, 0.0, 1.0), _LEVEL), (2, (1.0, 0.0, 1.0), _LEVEL),
                                    (4, (3.0, 0.0, 1.0), _LEVEL)]))
        assert source.latest("leader") is before and source.latest("follower").frame_number == 1
        _describe(source, [(1, "leader"), (2, "follower"), (3, "load")])
        assert source.missing_bodies() == ()
        assert source.events[-1] == (
            "the mocap server's rigid bodies changed: leader now id 1 (was 1, 4); follower "
            "described again, id 2; load described again, id 3"
        )
    finally:
        source.close()


def test_a_server_restarted_on_its_port_is_read_again_with_its_new_ids():
    """Over loopback: Motive restarted with its bodies in another order. The keep-alives bring
    the stream back from the new server, and the poses come by the new descriptions."""
    port = free_udp_port()
    first = _Serve(["leader", "follower"], [((1.0, 2.0, 1.5), quat.IDENTITY),
                                            ((1.0, 3.0, 1.5), quat.IDENTITY)], port=port)
    source = NatNetSource(["leader", "follower"], command_port=port, up_axis="y")
    try:
        source.start(timeout_s=3.0)
        source.receive_on_caller()
        t_end = time.monotonic() + 1.0
        while time.monotonic() < t_end:
            source.wait_frame(0.05)
        latest = source.latest("leader")
        assert latest is not None
        assert latest.position_enu_m == pytest.approx((1.0, 2.0, 1.5), abs=1e-5)
        first.close()
        for _ in range(10):  # 0.5 s down
            source.wait_frame(0.05)
        second = _Serve(["follower", "leader"], [((1.0, 3.0, 1.5), quat.IDENTITY),
                                                 ((1.0, 2.0, 1.5), quat.IDENTITY)], port=port)
        try:
            restarted_s = time.monotonic()
            t_end = restarted_s + 2.0
            while time.monotonic() < t_end:
                source.wait_frame(0.05)
            leader, follower = source.latest("leader"), source.latest("follower")
            assert leader is not None and follower is not None
            assert leader.received_s > restarted_s + 1.0  # streamed again, to the end
            assert leader.position_enu_m == pytest.approx((1.0, 2.0, 1.5), abs=1e-5)
            assert follower.position_enu_m == pytest.approx((1.0, 3.0, 1.5), abs=1e-5)
            said = "\n".join(source.events)
            assert "the server restarted" in said and "poses resume" in said
        finally:
            second.close()
    finally:
        source.close()


class _Clock:
    """The receive clock `_on_frame` reads (monotonic s), set by the test."""

    def __init__(self) -> None:
        self.now_s = 100.0

    def monotonic(self) -> float:
        return self.now_s


@pytest.fixture
def receive_clock(monkeypatch):
    clock = _Clock()
    monkeypatch.setattr(natnet_source, "time", clock)
    return clock


def test_a_frame_delayed_on_the_way_keeps_its_frame_time(receive_clock):
    """120 Hz frames, 2 ms on the way, every 10th held up 6 ms more (the network, the receive
    thread): their frame times keep the server's 1/120 s spacing, on the receive clock (the
    least delay taken off), where their receive times gave a 14 ms interval and then a 2 ms one."""
    source = _described(["leader"])
    try:
        frame_times, received = [], []
        for n in range(1, 61):
            receive_clock.now_s = 100.0 + n / 120.0 + 0.002 + (0.006 if n % 10 == 0 else 0.0)
            source._on_frame(_frame(n, [(1, (n / 120.0, 0.0, 1.0), _LEVEL)]))
            s = source.latest("leader")
            assert s is not None and s.frame_number == n
            frame_times.append(s.frame_s)
            received.append(s.received_s)
        # To the drift the frame clock allows (1e-3 of the interval since the last least delay).
        assert np.diff(frame_times) == pytest.approx(1 / 120.0, abs=1e-5)
        assert frame_times[0] == pytest.approx(100.0 + 1 / 120.0 + 0.002, abs=1e-9)
        assert max(np.diff(received)) == pytest.approx(1 / 120.0 + 0.006, abs=1e-9)
    finally:
        source.close()


def test_the_frame_clock_follows_a_server_clock_slower_than_ours(receive_clock):
    """A server clock 500 ppm slow (NTP slewing ours): the frame times stay within a
    millisecond of the receive times over a minute, by `_CLOCK_DRIFT`."""
    source = _described(["leader"])
    try:
        for n in range(1, 120 * 60):
            receive_clock.now_s = 100.0 + n / 120.0 * (1 + 5e-4) + 0.002
            source._on_frame(_frame(n, [(1, (0.0, 0.0, 1.0), _LEVEL)]))
        s = source.latest("leader")
        assert 0.0 <= s.received_s - s.frame_s < 1e-3
    finally:
        source.close()


@pytest.mark.parametrize(
    ("frame", "timestamp_s", "said"),
    [
        # A new server's clock starts at 0: its frame time goes back.
        (5000, 0.05, "the mocap frame time went back 1.192 s (frame 5000 after 149): the "
                     "server restarted"),
        # Its clock goes on (another machine's): the numbering runs ahead of it.
        (5000, 150 / 120.0, "the mocap frame numbers jumped 4851 ahead (5000 after 149) in 8.3 "
                            "ms of frame time at 8.33 ms a frame: the server restarted"),
    ],
)
def test_a_restart_numbered_above_the_last_frame_is_a_restart(frame, timestamp_s, said):
    """A restart whose numbering starts above the last frame seen was noticed only by the
    "tracked models changed" flag, which a server need not raise: the old ids were read as
    ours. Its frame time gives it away."""
    source = _described(["leader", "follower"])
    asks = []
    source._client.request_modeldef = lambda: asks.append(1)
    two = [(1, (5.0, 0.0, 1.0), _LEVEL), (2, (1.0, 0.0, 1.0), _LEVEL)]
    try:
        for n in range(1, 150):  # 1.24 s of frames: the frame period is measured
            source._on_frame(_frame(n, two))
        assert source.frame_period_s == pytest.approx(1 / 120.0)
        assert source.latest("leader").position_enu_m == (5.0, 0.0, 1.0)
        # The server restarts with leader as id 2.
        source._on_frame(_frame(frame, two, timestamp_s=timestamp_s))
        assert said in source.events[-1]
        assert source.latest("leader").frame_number == 149  # nothing read on the old ids
        assert source.frame_period_s is None and asks == [1]
        _describe(source, [(1, "follower"), (2, "leader")])
        source._on_frame(_frame(frame + 1, two, timestamp_s=timestamp_s + 1 / 120.0))
        assert source.latest("leader").position_enu_m == (1.0, 0.0, 1.0)
        assert source.latest("follower").position_enu_m == (5.0, 0.0, 1.0)
        assert source.events[-1] == "rigid bodies described again after the restart: poses resume"
    finally:
        source.close()


@pytest.mark.parametrize(
    ("frame", "timestamp_s"),
    [
        (210, 210 / 120.0),  # 0.5 s of frames lost on the way: number and time advance alike
        (150, 1.5),  # the server late with one frame: its time jumps, its numbering does not
        (150, 149 / 120.0),  # a frame time repeated (a float32 timestamp's rounding)
    ],
)
def test_frames_lost_or_late_from_the_server_are_no_restart(frame, timestamp_s):
    source = _described(["leader"])
    try:
        for n in range(1, 150):
            source._on_frame(_frame(n, [(1, (0.0, 0.0, 1.0), _LEVEL)]))
        assert source.frame_period_s is not None
        source._on_frame(_frame(frame, [(1, (1.0, 0.0, 1.0), _LEVEL)], timestamp_s=timestamp_s))
        assert list(source.events) == []
        assert source.latest("leader").frame_number == frame
    finally:
        source.close()


def test_a_restart_and_a_body_described_anew_start_a_new_pose_epoch():
    """The poses after either continue none before (another server's frame, another rigid
    body's pivot): the companion tells the autopilot's estimator by them (reset_counter)."""
    source = _described(["leader", "follower"])
    source._client.request_modeldef = lambda: None

    def epochs():
        return source.latest("leader").pose_epoch, source.latest("follower").pose_epoch

    def both(leader_id):
        return [(leader_id, (5.0, 0.0, 1.0), _LEVEL), (2, (1.0, 0.0, 1.0), _LEVEL)]

    try:
        for n in (100, 101):
            source._on_frame(_frame(n, both(1)))
        assert epochs() == (0, 0)
        _describe(source, [(3, "leader"), (2, "follower")])  # leader re-created in Motive
        source._on_frame(_frame(102, both(3)))
        assert epochs() == (1, 0)
        # The server restarts; its bodies keep their ids.
        source._on_frame(_frame(1, both(3), timestamp_s=0.01))
        _describe(source, [(3, "leader"), (2, "follower")])
        source._on_frame(_frame(2, both(3)))
        assert epochs() == (2, 1)
        for n in (3, 4):  # an epoch lasts until the next break
            source._on_frame(_frame(n, both(3)))
        assert epochs() == (2, 1)
    finally:
        source.close()


def test_the_first_pose_of_a_new_epoch_is_queued_with_the_old_epochs_last_ones():
    """What the companion measures a body's jump across a restart by: the old epoch's recent
    window (its velocity) and last pose, the new epoch's first, and the cause."""
    source = _described(["leader", "follower"])
    source._client.request_modeldef = lambda: None
    try:
        for n in range(100, 140):  # the leader moves 1.2 m/s east; frames at 120 Hz
            leader = (1, (0.01 * (n - 100), 0.0, 1.0), _LEVEL)
            source._on_frame(_frame(n, [leader, (2, (1.0, 0.0, 1.0), _LEVEL)]))
        assert not source.pose_breaks  # no break: nothing queued, frame after frame
        source._on_frame(_frame(1, [(1, (5.0, 0.0, 1.0), _LEVEL)], timestamp_s=0.01))  # restart
        _describe(source, [(1, "leader"), (2, "follower")])
        source._on_frame(_frame(2, [(1, (5.0, -0.6, 1.0), _LEVEL)]))
        (brk,) = source.pose_breaks
        first_window = 140 - natnet_source.VELOCITY_WINDOW_SAMPLES
        assert brk.body == "leader" and brk.cause == "at a mocap server restart"
        assert brk.window_start_enu_m == pytest.approx((0.01 * (first_window - 100), 0.0, 1.0))
        assert brk.last_enu_m == pytest.approx((0.39, 0.0, 1.0))
        assert brk.first_new_enu_m == pytest.approx((5.0, -0.6, 1.0))
        assert brk.window_start_s <= brk.last_s <= brk.first_new_s  # frame times (s)
        source._on_frame(_frame(3, [(1, (5.0, -0.6, 1.0), _LEVEL)]))
        assert len(source.pose_breaks) == 1  # the new epoch goes on: one break only
        _describe(source, [(3, "leader"), (2, "follower")])  # the leader re-created in Motive
        source._on_frame(_frame(4, [(3, (5.0, -0.6, 1.0), _LEVEL)]))
        assert source.pose_breaks[-1].cause == "as the mocap server described it anew"
    finally:
        source.close()

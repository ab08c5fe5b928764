"""The emulated Motive's restart (`--natnet-restart`, `NatNetRestart`) over real sockets: the
server alone on a driven clock, and the companion's mocap adapter (`NatNetSource`) against the
SITL process whose Motive restarts mid-run with a numbering that starts above the last frame and
its rigid bodies re-numbered in reverse: the restart is told, the bodies described again, and
every pose after it is the body's own (shifted where the restart shifts it)."""

from __future__ import annotations

import socket
import time
from pathlib import Path

import natnet
import numpy as np
import pytest

from coop_fc.adapters.natnet_source import NatNetSource
from coop_fc.core import quat
from sitl.mocap import natnet_codec as codec
from sitl.mocap.mocap_model import MocapNoise
from sitl.mocap.natnet_server import NatNetConfig, NatNetRestart, NatNetServer, PoseShift
from tests.netutil import free_udp_port
from tests.sitl_process.conftest import start_sitl
from tests.sitl_process.test_natnet_clients import truth_positions

pytestmark = pytest.mark.process

BODIES = ("leader", "follower", "load")
RESTART_AT_S = 2.5
DOWN_S = 0.5
FIRST_FRAME = 1_000_000  # above any frame sent before: the numbering does not go back


def _received(sock: socket.socket) -> list[tuple[int, bytes]]:
    """(message id, payload) of every packet waiting on `sock`."""
    out = []
    while True:
        try:
            out.append(codec.split(sock.recv(65535)))
        except BlockingIOError:
            return out


def _frames(packets: list[tuple[int, bytes]]) -> list[natnet.DataFrame]:
    return [natnet.DataFrame.read_from_buffer(natnet.packet_buffer.PacketBuffer(payload),
                                              natnet.Version(4, 0, 0, 0))
            for mid, payload in packets if mid == codec.NAT_FRAMEOFDATA]


def test_the_server_restarts_silent_then_numbered_anew_with_its_bodies_reversed() -> None:
    restart = NatNetRestart(at_s=1.0, down_s=0.5, first_frame=7000, bodies="reversed",
                            shifts=(PoseShift("follower", (0.6, 0.0, 0.0)),))
    cfg = NatNetConfig(rate_hz=100.0, latency_s=0.0, command_port=free_udp_port(),
                       noise=MocapNoise(0.0, 0.0), restarts=(restart,))
    server = NatNetServer(cfg, ["leader", "follower", "load"], start_s=10.0)
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.bind(("127.0.0.1", 0))
    client.setblocking(False)
    poses = [((float(i), 0.0, 1.0), quat.IDENTITY) for i in range(3)]

    def run(t0_s: float, t1_s: float, ask: int | None = None) -> list[tuple[int, bytes]]:
        if ask is not None:
            client.sendto(codec.packet(ask, b""), ("127.0.0.1", server.command_port))
            time.sleep(0.01)
        for k in range(round((t1_s - t0_s) * 1000)):  # a 1 ms step, as the SITL's physics
            t = t0_s + k / 1000
            server.receive(t)
            if server.restart_due(t):
                server.restart(t)
            if server.frame_due(t):
                server.capture(t, poses)
            server.flush(t)
        time.sleep(0.01)
        return _received(client)

    try:
        before = _frames(run(10.0, 11.0, codec.NAT_CONNECT))
        assert [f.prefix.frame_number for f in before] == list(range(1, 101))
        assert {rb.id_num: rb.pos[0] for rb in before[-1].rigid_bodies} == {1: 0.0, 2: 1.0, 3: 2.0}
        # Down: the keep-alive is not heard, nothing is sent, the client is forgotten.
        assert run(11.0, 11.5, codec.NAT_KEEPALIVE) == []
        assert server.counters.restarts == 1 and server.counters.clients == 0
        # Up again: silent to a client that does not keep alive, streaming to one that does.
        assert run(11.5, 11.6) == []
        after = _frames(run(11.6, 11.7, codec.NAT_KEEPALIVE))
        models_pkt = [p for p in run(11.7, 11.701, codec.NAT_REQUEST_MODELDEF)
                      if p[0] == codec.NAT_MODELDEF]
    finally:
        client.close()
        server.close()
    numbers = [f.prefix.frame_number for f in after]
    assert len(numbers) == 10 and numbers == list(range(numbers[0], numbers[0] + 10))
    assert 7009 <= numbers[0] <= 7011  # 7000 at the restart's end, 100 Hz, streamed from 11.6 s
    # The frame clock starts at the restart's end; the high-resolution host clock goes on.
    for f in after:
        assert f.suffix.timestamp == pytest.approx((f.prefix.frame_number - 7000) / 100.0)
        host_s = 1.5 + f.suffix.timestamp  # since the server started at 10 s
        assert f.suffix.stamp_camera_mid_exposure == pytest.approx(host_s * codec.CLOCK_HZ)
    ((_, payload),) = models_pkt
    models = natnet.DataDescriptions.read_from_buffer(
        natnet.packet_buffer.PacketBuffer(payload), natnet.Version(4, 0, 0, 0))
    assert [(d.id_num, d.name) for d in models.rigid_bodies] == [
        (1, "load"), (2, "follower"), (3, "leader")]
    # Each pose under its body's new id, the follower's 0.6 m east (Y-up: x is east) from then on.
    for f in after:
        by_id = {rb.id_num: rb.pos[0] for rb in f.rigid_bodies}
        assert by_id == {3: 0.0, 2: pytest.approx(1.6), 1: 2.0}


def test_a_restart_numbered_above_with_the_bodies_reversed_is_recovered(tmp_path: Path) -> None:
    run = start_sitl(
        tmp_path, "--mocap-noise-m", "0", "--mocap-rot-noise-rad", "0",
        "--natnet-restart", str(RESTART_AT_S), "--natnet-restart-down-s", str(DOWN_S),
        "--natnet-restart-first-frame", str(FIRST_FRAME),
    )
    source = NatNetSource(BODIES, command_port=run.natnet_port, up_axis="y")
    poses: dict[str, list[tuple[int, np.ndarray, float, float]]] = {b: [] for b in BODIES}
    epochs: dict[str, list[tuple[int, int]]] = {b: [] for b in BODIES}  # (frame, pose epoch)
    try:
        source.start(timeout_s=5.0)
        source.receive_on_caller()
        t_end = time.monotonic() + RESTART_AT_S + DOWN_S + 2.0
        while time.monotonic() < t_end:
            if not source.wait_frame(0.05):
                continue
            for body in BODIES:
                s = source.latest(body)
                assert s is not None
                if not poses[body] or poses[body][-1][0] != s.frame_number:
                    poses[body].append(
                        (s.frame_number, np.array(s.position_enu_m), s.frame_s, s.received_s)
                    )
                    epochs[body].append((s.frame_number, s.pose_epoch))
        said = "\n".join(source.events)
    finally:
        source.close()
        printed = run.stop()
    assert f"NatNet restarts at {RESTART_AT_S:g} s: silent {DOWN_S:g} s, then frames from " \
           f"{FIRST_FRAME}, rigid bodies re-numbered in reverse" in printed
    assert run.counter("natnet", "", "restarts") == 1
    truth = truth_positions(run)
    for body in BODIES:
        before = [p for n, p, _, _ in poses[body] if n < FIRST_FRAME]
        after = [p for n, p, _, _ in poses[body] if n >= FIRST_FRAME]
        assert len(before) > 100 and len(after) > 100, (body, len(before), len(after))
        # One epoch before, another after: the poses after continue none before (the
        # companion's reset_counter steps on it).
        assert {e for n, e in epochs[body] if n < FIRST_FRAME} == {0}
        (epoch_after,) = {e for n, e in epochs[body] if n >= FIRST_FRAME}
        assert epoch_after >= 1
        # Resting bodies, no noise: each pose, before and after, is that body's truth.
        np.testing.assert_allclose(before, [truth[body]] * len(before), atol=1e-5)
        np.testing.assert_allclose(after, [truth[body]] * len(after), atol=1e-5)
    assert "the mocap frame time went back" in said and "the server restarted" in said
    assert "leader now id 3 (was 1); load now id 1 (was 3)" in said
    assert "poses resume" in said
    # The poses came back within a few keep-alives and a description's round trip of the
    # server's return; the frame times never went back across the restart.
    leader = poses["leader"]
    k = next(i for i, (n, *_) in enumerate(leader) if n >= FIRST_FRAME)
    assert leader[k][3] - leader[k - 1][3] < DOWN_S + 0.3
    frame_s = [f for _, _, f, _ in leader]
    assert (np.diff(frame_s) > 0).all()
    assert all(f <= r for _, _, f, r in leader)

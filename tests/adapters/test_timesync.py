"""TIMESYNC: the pure offset filter, then the pymavlink link against the emulated PX4's replies
over real UDP (the emulator's clock booted at a known monotonic time)."""

from __future__ import annotations

import random
import struct
import threading
import time
from collections.abc import Iterable
from typing import Any

import pytest

from coop_fc.adapters import timesync
from coop_fc.adapters.mavlink_link import MavlinkLink
from coop_fc.core import quat
from sitl.autopilot.mavlink_endpoint import LINK_API, LINK_GCS, MavlinkEndpoint
from sitl.autopilot.px4_emulator import Px4Emulator
from sitl.autopilot.px4_estimator import InertialSample
from sitl.autopilot.px4_params import ParamTable
from tests.netutil import free_udp_port

PARAMS = timesync.TimesyncParams()
MS = 1_000_000
LOCAL_T0_NS = 500 * 10**9  # the companion's monotonic clock at the first sample


def round_trip(
    offset_ns: int, send_ns: int, out_ns: int, back_ns: int
) -> tuple[int, int, int]:
    """(local_send, remote, local_recv) for a request sent `send_ns` after LOCAL_T0_NS, taking
    `out_ns` to the autopilot and `back_ns` back."""
    send_ns += LOCAL_T0_NS
    return send_ns, send_ns + out_ns + offset_ns, send_ns + out_ns + back_ns


def feed(state, samples: Iterable[tuple[int, int, int]], params=PARAMS):
    verdicts = []
    for s in samples:
        state, v = timesync.update(state, *s, params)
        verdicts.append(v)
    return state, verdicts


def test_known_offset_recovered_from_noisy_asymmetric_samples():
    rng = random.Random(4)
    offset = -123_456_789_012  # the autopilot booted long after the companion's clock started
    samples = [
        round_trip(offset, k * 500 * MS, rng.randint(200_000, 4 * MS), rng.randint(200_000, 4 * MS))
        for k in range(40)
    ]
    state, verdicts = feed(timesync.TimesyncState(), samples)
    assert set(verdicts) == {timesync.ACCEPTED}
    assert state.converged and state.accepted == 40
    # The shortest round trip in the window bounds the error by half of it.
    assert abs(state.offset_ns - offset) <= state.rtt_ns // 2
    assert state.rtt_ns < 2 * MS
    assert timesync.to_remote_ns(state, 10**12) == 10**12 + state.offset_ns


def test_not_converged_before_enough_samples():
    samples = [round_trip(5 * MS, k * MS * 500, 1 * MS, 1 * MS) for k in range(3)]
    state, _ = feed(timesync.TimesyncState(), samples)
    assert state.offset_ns == 5 * MS and not state.converged
    assert timesync.to_remote_ns(state, 0) is None
    state, _ = feed(state, [round_trip(5 * MS, 2 * 10**9, 1 * MS, 1 * MS)])
    assert state.converged


def test_high_rtt_samples_rejected():
    offset = 7 * MS
    good = [round_trip(offset, k * 500 * MS, MS // 2, MS // 2) for k in range(5)]
    # 30 ms out, 1 ms back: its midpoint guess would be 14.5 ms off.
    slow = [round_trip(offset, 3 * 10**9 + k * 500 * MS, 30 * MS, 1 * MS) for k in range(10)]
    state, verdicts = feed(timesync.TimesyncState(), good + slow)
    assert verdicts[5:] == [timesync.HIGH_RTT] * 10
    assert state.rejected_rtt == 10 and state.accepted == 5
    assert state.offset_ns == offset and state.rtt_ns == MS


def test_shortest_round_trip_wins_over_the_window():
    offset = 0
    # Asymmetric slow samples err by (out - back) / 2; the 0.2 ms one is nearly exact.
    samples = [round_trip(offset, 0, 6 * MS, 1 * MS),
               round_trip(offset, MS * 500, 100_000, 100_000),
               round_trip(offset, MS * 1000, 5 * MS, 1 * MS)]
    state, _ = feed(timesync.TimesyncState(), samples)
    assert state.offset_ns == 0 and state.rtt_ns == 200_000
    # Once that sample leaves the window, the best of the rest is used.
    params = timesync.TimesyncParams(window=2, converge_samples=2)
    state, _ = feed(timesync.TimesyncState(), [*samples, round_trip(offset, MS * 1500, 3 * MS, MS)],
                    params)
    assert state.rtt_ns == 4 * MS and state.offset_ns == MS


def test_time_jump_resets_after_consecutive_far_samples():
    before, after = 2 * 10**9, -40 * 10**9  # the autopilot rebooted: its clock restarted
    state, _ = feed(timesync.TimesyncState(),
                    [round_trip(before, k * 500 * MS, MS, MS) for k in range(8)])
    assert state.converged and state.offset_ns == before
    far = [round_trip(after, 5 * 10**9 + k * 500 * MS, MS, MS) for k in range(5)]
    state, verdicts = feed(state, far)
    assert verdicts == [timesync.FAR] * 4 + [timesync.JUMP]
    assert state.jumps == 1 and state.offset_ns == after and not state.converged
    state, _ = feed(state, [round_trip(after, 8 * 10**9 + k * 500 * MS, MS, MS) for k in range(3)])
    assert state.converged and state.offset_ns == after


def test_isolated_far_samples_do_not_reset():
    offset = 3 * MS
    good = [round_trip(offset, k * 500 * MS, MS, MS) for k in range(6)]
    state, _ = feed(timesync.TimesyncState(), good)
    for k in range(10):
        # Four far ones, then a good one: the run is broken and the estimate stays.
        t = 4 * 10**9 + k * 500 * MS
        sample = round_trip(offset if k % 5 == 4 else offset + 10**9, t, MS, MS)
        state, _ = timesync.update(state, *sample, PARAMS)
    assert state.jumps == 0 and state.offset_ns == offset and state.converged


def test_invalid_samples_are_ignored():
    state, verdicts = feed(timesync.TimesyncState(), [(10, 0, 20), (20, 5, 10)])
    assert verdicts == [timesync.INVALID, timesync.INVALID]
    assert state == timesync.TimesyncState()


@pytest.mark.parametrize(
    ("kwargs", "text"),
    [({"max_rtt_ns": 0}, "max_rtt_ns"), ({"window": 4, "converge_samples": 5}, "converge_samples"),
     ({"jump_threshold_ns": 5 * MS}, "must exceed max_rtt_ns"), ({"jump_samples": 0}, "jump")],
)
def test_bad_params_are_refused(kwargs, text):
    with pytest.raises(ValueError, match=text):
        timesync.TimesyncParams(**kwargs)


# -- the link against the emulated PX4 over UDP ------------------------------------------------

LEVEL = InertialSample((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)


class EmulatedPx4:
    """The emulated PX4 on real UDP, served from a thread on the monotonic clock; it records
    every VISION_POSITION_ESTIMATE's usec with its own clock at reception (µs since boot)."""

    def __init__(self, companion_port: int, boot_s: float) -> None:
        self.ap = Px4Emulator(ParamTable({"MAV_SYS_ID": 1}), boot_s=boot_s)
        self.boot_s = boot_s
        self.ep = MavlinkEndpoint(1, 0, companion_port, 0, free_udp_port())
        self.vision: list[tuple[int, float]] = []  # (usec on the wire, own clock µs at receipt)
        self.requests_seen: list[Any] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        while not self._stop.is_set():
            now = time.monotonic()
            self.ep.send(self.ap.update(now, LEVEL, on_ground=True))
            for link in (LINK_API, LINK_GCS):
                self.ep.send_on(link, self.ap.telemetry(now, link))
                for msg in self.ep.receive(link):
                    now = time.monotonic()
                    if msg.get_type() == "VISION_POSITION_ESTIMATE":
                        self.vision.append((int(msg.usec), (now - self.boot_s) * 1e6))
                    if msg.get_type() == "TIMESYNC":
                        self.requests_seen.append(msg)
                    self.ep.send(self.ap.handle(msg, now, link))
            time.sleep(0.001)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.ep.close()


def test_link_offset_matches_the_emulated_boot_clock_and_stamps_mocap_in_it():
    port = free_udp_port()
    boot_s = time.monotonic() - 37.25  # the autopilot's clock reads 37.25 s now
    link = MavlinkLink(f"udpin:127.0.0.1:{port}", sysid=1, identity_window_s=0.1,
                       timesync_rate_hz=10.0)
    ap = EmulatedPx4(port, boot_s)
    try:
        link.connect(timeout_s=3.0)
        local_us = time.monotonic_ns() // 1000
        link.send_mocap((1.0, 2.0, 0.5), quat.IDENTITY, (0.0, 0.0, 0.0), local_us, 0)
        deadline = time.monotonic() + 5.0
        while not link.telemetry().timesync_converged and time.monotonic() < deadline:
            time.sleep(0.05)
        tel = link.telemetry()
        assert tel.timesync_converged, tel
        assert tel.timesync_offset_ns is not None and tel.timesync_rtt_ns is not None
        expected_ns = -boot_s * 1e9  # remote = local − boot_s
        assert abs(tel.timesync_offset_ns - expected_ns) < 3 * MS, (tel.timesync_offset_ns,
                                                                   expected_ns)
        assert 0 < tel.timesync_rtt_ns < PARAMS.max_rtt_ns
        link.send_mocap((1.0, 2.0, 0.5), quat.IDENTITY, (0.0, 0.0, 0.0),
                        time.monotonic_ns() // 1000, 0)
        deadline = time.monotonic() + 2.0
        while len(ap.vision) < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        link.close()
        ap.close()
    (before_usec, _), (usec, remote_now_us) = ap.vision[:2]
    assert before_usec == local_us  # before convergence: the companion's own clock
    assert abs(usec - remote_now_us) < 3_000  # then the autopilot's (µs since its boot)
    # The requests carried tc1 = 0, our monotonic ts1 and the autopilot as their target.
    ours = [m for m in ap.requests_seen if m.get_srcComponent() == 191]
    assert ours and all(m.tc1 == 0 for m in ours)
    payload = bytes(ours[-1].get_msgbuf())[10:-2]
    assert struct.unpack("<qqBB", payload) == (0, ours[-1].ts1, 1, 1)
    assert abs(ours[-1].ts1 - time.monotonic_ns()) < 5 * 10**9


def test_rate_out_of_range_is_refused():
    with pytest.raises(ValueError, match="timesync_rate_hz"):
        MavlinkLink("udpin:127.0.0.1:14540", sysid=1, timesync_rate_hz=-1.0)

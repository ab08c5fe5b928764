"""The companion's velocity filter on the mocap samples: on the frames' own time, not their
receive time; while it has no estimate (its first sample, and the first after a gap that
restarts it) no velocity goes to the autopilot, and the damping takes the autopilot's; a jump of
the pose (a server restart, a body re-created, the filter restarted) steps the reset_counter the
poses go with."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from coop_fc.adapters import natnet_source
from coop_fc.adapters.link import Telemetry
from coop_fc.adapters.mocap import MocapSample
from coop_fc.adapters.natnet_source import NatNetSource
from coop_fc.app import supervisor
from coop_fc.app.companion import Companion, next_due
from coop_fc.app.config import load_config
from coop_fc.app.supervisor import Phase, SupervisorState
from coop_fc.core import quat
from coop_fc.core.vec import Vec3
from tests.adapters.fake_autopilot import connected
from tests.adapters.test_natnet_source import _LEVEL, _Clock, _describe, _frame
from tests.app.test_companion_loop import ScriptedAutopilot

LEADER = Path(__file__).resolve().parents[2] / "configs" / "companions" / "thesis-leader.toml"


class _MocapSink(ScriptedAutopilot):
    """The scripted link, recording the velocity and the stamp each pose goes with."""

    def __init__(self) -> None:
        super().__init__()
        self.velocities: list[Vec3 | None] = []
        self.stamps_us: list[int] = []

    def send_mocap(
        self, position_enu_m: Vec3, q_enu_flu: quat.Quat, velocity_enu_mps: Vec3 | None,
        time_usec: int, reset_counter: int,
    ) -> None:
        super().send_mocap(position_enu_m, q_enu_flu, velocity_enu_mps, time_usec, reset_counter)
        self.velocities.append(velocity_enu_mps)
        self.stamps_us.append(time_usec)


def test_no_velocity_is_forwarded_until_the_filter_has_an_estimate_again():
    cfg = load_config(LEADER)
    sink = _MocapSink()
    mocap = NatNetSource(cfg.bodies)  # never started: the samples are handed in below
    companion = Companion(cfg, link=sink, mocap=mocap, team=None, log_writer=None)
    # Moving east at 1 m/s, a sample every 25 ms (each forwarded), with a 0.3 s gap after 0.5 s.
    stamps_s = [i * 0.025 for i in range(21)] + [0.8 + i * 0.025 for i in range(4)]
    try:
        for t in stamps_s:
            sample = MocapSample(cfg.vehicle.id, (t, 0.0, 1.0), quat.IDENTITY, 0, t, t, None,
                                 True)
            companion._update_velocity(sample)
            companion._forward_mocap(t, sample)
    finally:
        mocap.close()
    v = sink.velocities
    assert len(v) == len(stamps_s)
    assert v[0] is None and v[21] is None  # the first sample, the first after the gap
    for k in [*range(1, 21), *range(22, 25)]:
        assert v[k] == pytest.approx((1.0, 0.0, 0.0), abs=0.05)


def test_the_velocity_is_integrated_on_the_frame_time_not_the_receive_time():
    """Moving east at 1 m/s, 120 Hz frames, every 10th received 6 ms late: the estimate stays
    the vehicle's. On the receive times it dipped to 0.79 m/s at each late frame and rose to
    1.05 m/s at the next."""
    cfg = load_config(LEADER)
    mocap = NatNetSource(cfg.bodies)  # never started: the samples are handed in below
    companion = Companion(cfg, link=_MocapSink(), mocap=mocap, team=None, log_writer=None)
    speeds = []
    try:
        for n in range(240):
            frame_s = n / 120.0
            received_s = frame_s + (0.006 if n % 10 == 5 else 0.0)
            sample = MocapSample(cfg.vehicle.id, (frame_s, 0.0, 1.0), quat.IDENTITY, n,
                                 received_s, frame_s, None, True)
            companion._update_velocity(sample)
            speeds.append(companion.state.filter.velocity_enu_m_s[0])
    finally:
        mocap.close()
    assert speeds[60:] == pytest.approx([1.0] * 180, abs=0.01)


def test_a_forwarded_pose_is_stamped_with_its_frame_time_not_its_receive_time():
    """A frame received 6 ms late goes to the autopilot stamped when it was taken: the
    estimator places a sample by its stamp (PX4's `timestamp_sample`, ArduPilot's jitter
    correction), so a late one stamped on arrival would read as newer than it is."""
    cfg = load_config(LEADER)
    sink = _MocapSink()
    mocap = NatNetSource(cfg.bodies)  # never started: the samples are handed in below
    companion = Companion(cfg, link=sink, mocap=mocap, team=None, log_writer=None)
    try:
        for n in range(4):
            frame_s = 1.0 + n * 0.025
            received_s = frame_s + (0.006 if n == 2 else 0.0005)
            sample = MocapSample(cfg.vehicle.id, (frame_s, 0.0, 1.0), quat.IDENTITY, n,
                                 received_s, frame_s, None, True)
            companion._update_velocity(sample)
            companion._forward_mocap(received_s, sample)
    finally:
        mocap.close()
    assert sink.stamps_us == pytest.approx([1_000_000, 1_025_000, 1_050_000, 1_075_000], abs=1)


def test_the_tick_after_a_restart_damps_on_the_autopilot_velocity():
    cfg = load_config(LEADER)
    mocap = NatNetSource(cfg.bodies)  # never started
    companion = Companion(cfg, link=_MocapSink(), mocap=mocap, team=None, log_writer=None)
    state = SupervisorState(phase=Phase.ACTIVE, since_s=0.0)
    ap_velocity = (0.9, 0.1, 0.0)
    try:
        sources = []
        for t in (0.0, 0.01, 0.02, 0.5, 0.51):  # a 0.48 s gap restarts the filter
            sample = MocapSample(cfg.vehicle.id, (t, 0.0, 1.0), quat.IDENTITY, 0, t, t, None,
                                 True)
            companion._update_velocity(sample)
            tel = Telemetry(heartbeat_s=t, local_position_s=t, velocity_enu_mps=ap_velocity)
            obs = companion._observation(t, tel, sample, ())
            state, decision = supervisor.step(state, obs, cfg.supervisor)  # the tick's decision
            sources.append(companion._damping_velocity(decision, ap_velocity))
    finally:
        mocap.close()
    assert [s for _, s in sources] == ["autopilot", "mocap", "mocap", "autopilot", "mocap"]
    assert sources[0][0] == ap_velocity and sources[3][0] == ap_velocity
    assert sources[4][0][0] == pytest.approx(1.0, abs=0.05)


def test_mocap_is_forwarded_at_the_configured_rate_from_jittering_ticks():
    """100 Hz ticks jittering by ±0.3 ms and 120 Hz mocap: 50 Hz forwarded (the default), not
    the ~37 Hz a "a period since the last one" test gave when a tick came a little early."""
    cfg = load_config(LEADER)
    sink = _MocapSink()
    mocap = NatNetSource(cfg.bodies)  # never started: the samples are handed in below
    companion = Companion(cfg, link=sink, mocap=mocap, team=None, log_writer=None)
    try:
        for k in range(1000):  # 10 s
            now = k * 0.01 + (0.0003 if k % 2 else -0.0003)
            received = int(now * 120.0) / 120.0  # the latest 120 Hz sample
            sample = MocapSample(cfg.vehicle.id, (0.0, 0.0, 1.0), quat.IDENTITY, 0, received,
                                 received, None, True)
            companion._forward_mocap(now, sample)
    finally:
        mocap.close()
    assert cfg.link.mocap_forward_rate_hz == 50.0
    assert 495 <= len(sink.velocities) <= 501


def test_next_due_keeps_the_rate_and_starts_afresh_after_a_gap():
    assert next_due(1.00, 1.001, 0.02) == pytest.approx(1.02)  # a period after the last
    assert next_due(1.00, 0.995 + 0.006, 0.02) == pytest.approx(1.02)
    assert next_due(1.00, 1.50, 0.02) == pytest.approx(1.52)  # a gap: no burst


class _PoseSink(_MocapSink):
    def __init__(self) -> None:
        super().__init__()
        self.positions: list[Vec3] = []

    def send_mocap(
        self, position_enu_m: Vec3, q_enu_flu: quat.Quat, velocity_enu_mps: Vec3 | None,
        time_usec: int, reset_counter: int,
    ) -> None:
        super().send_mocap(position_enu_m, q_enu_flu, velocity_enu_mps, time_usec, reset_counter)
        self.positions.append(position_enu_m)


def test_a_mocap_glitch_of_metres_is_neither_forwarded_nor_flown_nor_fenced():
    """One frame 3 m off (a body mislabelled for a frame): the autopilot is not sent it, the
    damping's velocity stays the vehicle's, and the supervisor sees no position outside the
    geofence."""
    cfg = load_config(LEADER)
    sink = _PoseSink()
    mocap = NatNetSource(cfg.bodies)  # never started: the samples are handed in below
    companion = Companion(cfg, link=sink, mocap=mocap, team=None, log_writer=None)
    state = SupervisorState(phase=Phase.ACTIVE, since_s=0.0)
    events: list[str] = []
    speeds = []
    try:
        for k in range(60):  # 40 ms apart: every sample is due for forwarding
            t = k * 0.04
            x = 0.3 * t + (3.0 if k == 40 else 0.0)
            sample = MocapSample(cfg.vehicle.id, (x, 0.0, 1.0), quat.IDENTITY, k, t, t, None,
                                 True)
            companion._update_velocity(sample)
            companion._forward_mocap(t, sample)
            tel = Telemetry(heartbeat_s=t, local_position_s=t, velocity_enu_mps=(0.3, 0.0, 0.0),
                            armed=True)
            obs = companion._observation(t, tel, sample, ())
            assert obs.own_position_enu_m is not None and obs.own_position_enu_m[0] < 1.0
            state, decision = supervisor.step(state, obs, cfg.supervisor)
            events.extend(decision.events)
            speeds.append(abs(companion._damping_velocity(decision, (0.3, 0.0, 0.0))[0][0]))
    finally:
        mocap.close()
    assert len(sink.positions) == 59 and max(p[0] for p in sink.positions) < 1.0
    assert max(speeds) < 0.5
    assert companion.state.filter.rejected_samples == 1
    assert not any("geofence" in e for e in events)


class FrameFeed:
    """Hands a never-started NatNet source frames of one body on the test clock (120 Hz), the
    companion forwarding each pose as its loop would; `restart`: the first frame is frame 1 of a
    server that restarted, which then describes its bodies again (the leader re-created, id 3)."""

    def __init__(self, mocap: NatNetSource, clock: _Clock, companion: Companion) -> None:
        self.mocap, self.clock, self.companion = mocap, clock, companion
        self.number = 0

    def __call__(self, count: int, x_m: float, body_id: int, *, restart: bool = False) -> None:
        for k in range(count):
            self.number = 1 if restart and k == 0 else self.number + 1
            self.clock.now_s += 1 / 120.0
            self.mocap._on_frame(_frame(self.number, [(body_id, (x_m, 0.0, 1.0), _LEVEL)],
                                        timestamp_s=self.clock.now_s - 100.0))
            if restart and k == 0:
                _describe(self.mocap, [(3, "leader"), (2, "load")])
            own = self.mocap.latest("leader")
            self.companion._update_velocity(own)
            self.companion._forward_mocap(self.clock.now_s, own)


def test_the_reset_counter_forwarded_steps_at_each_jump_of_the_own_pose(monkeypatch, caplog):
    """Over the pymavlink link's socket, read back as the autopilot reads it: the poses of a
    120 Hz stream go with reset_counter 0; Motive restarted with the body re-created 0.3 m off
    (its pivot moved): the first pose after it goes at once with 1 (a velocity filter's gate
    held it back, 5 samples, before it restarted on it); 0.4 s without poses restarts the
    filter: 2. No other pose changes it: the estimator resets (PX4 EKF2, ArduPilot EKF3) on
    a change only."""
    clock = _Clock()
    monkeypatch.setattr(natnet_source, "time", clock)  # the frames' receive clock
    cfg = load_config(LEADER)
    mocap = NatNetSource(cfg.bodies, up_axis="z")  # never started: frames handed in below
    mocap._client.request_modeldef = lambda: None
    _describe(mocap, [(1, "leader"), (2, "load")])
    with connected(timesync_rate_hz=0.0) as (link, ap):
        companion = Companion(cfg, link=link, mocap=mocap, team=None, log_writer=None)

        frames = FrameFeed(mocap, clock, companion)

        try:
            with caplog.at_level("INFO", logger="coop_fc.companion"):
                frames(60, 0.5, 1)
                frames(60, 0.8, 3, restart=True)
                clock.now_s += 0.4  # no poses
                frames(60, 0.8, 3)
            time.sleep(0.2)  # the last datagrams on their way
        finally:
            mocap.close()
        sent = [(m.reset_counter, m.y) for m in ap.of_type("VISION_POSITION_ESTIMATE")]
    counters = [c for c, _ in sent]
    assert len(sent) >= 70  # 50 Hz of 3 × 0.5 s of poses
    first_1, first_2 = counters.index(1), counters.index(2)
    assert counters == [0] * first_1 + [1] * (first_2 - first_1) + [2] * (len(sent) - first_2)
    assert all(y == pytest.approx(0.5) for _, y in sent[:first_1])  # NED y: east
    assert sent[first_1][1] == pytest.approx(0.8)  # the jumped pose, at once
    assert first_2 - first_1 >= 23  # the poses after the restart forwarded, none held back
    said = [r.getMessage() for r in caplog.records if "pose jumped" in r.getMessage()]
    assert len(said) == 2
    assert "mocap server restarted or described the body anew" in said[0]
    assert "reset_counter 1" in said[0] and "reset_counter 2" in said[1]

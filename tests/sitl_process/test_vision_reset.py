"""The emulated estimators' innovation gate and reset_counter: a vision pose far from the estimate
is gated out (the estimate goes on propagating) until the fusion times out, unless its
reset_counter changed, which resets the position to it at once; and the companion's forwarding
over its pymavlink link, a body re-created 1.5 m off, moves both emulated autopilots' estimate at
once because the counter stepped."""

from __future__ import annotations

import math
import time
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mav

from coop_fc.adapters import natnet_source
from coop_fc.adapters.natnet_source import NatNetSource
from coop_fc.app.companion import Companion
from coop_fc.app.config import load_config
from sitl.autopilot.ardu_emulator import ArduCopterEmulator
from sitl.autopilot.ardu_params import SPECS as ARDU_SPECS
from sitl.autopilot.emulated_autopilot import EmulatedAutopilot
from sitl.autopilot.mavlink_endpoint import LINK_API
from sitl.autopilot.px4_emulator import Px4Emulator
from sitl.autopilot.px4_estimator import Estimator, InertialSample, VisionCounts
from sitl.autopilot.px4_params import ParamTable
from tests.adapters.fake_autopilot import connected
from tests.adapters.test_natnet_source import _Clock, _describe
from tests.app.test_mocap_forwarding import LEADER, FrameFeed
from tests.sitl_process.test_px4_emulator import LEVEL, decoded

HPOS_VPOS = 3
GATE_M = 0.5
MOVING_NORTH = InertialSample((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0), 0.0)


def _tracking(at_s: float = 0.0) -> Estimator:
    """An estimator that fused a pose at the origin at `at_s`, moving north at 1 m/s."""
    est = Estimator(aid_timeout_s=1.0)
    est.update(at_s, MOVING_NORTH)
    assert est.fuse_position(at_s, (0.0, 0.0, -1.0), HPOS_VPOS, 0, GATE_M)
    return est


def test_a_pose_within_the_gate_is_fused_one_beyond_it_is_gated_out_and_counted() -> None:
    est = _tracking()
    est.update(0.1, MOVING_NORTH)
    assert est.fuse_position(0.1, (0.1, 0.45, -1.0), HPOS_VPOS, 0, GATE_M)  # 0.45 m east
    assert est.position_ned_m == pytest.approx((0.1, 0.45, -1.0))
    est.update(0.2, MOVING_NORTH)
    assert not est.fuse_position(0.2, (0.2, 0.45, -0.45), HPOS_VPOS, 0, GATE_M)  # 0.55 m up
    # Not fused: the estimate goes on with the velocity, and stays valid for now.
    est.update(0.5, MOVING_NORTH)
    assert est.position_ned_m == pytest.approx((0.5, 0.45, -1.0))
    assert est.position_valid(0.5)
    assert est.vision == VisionCounts(fused=2, gated=1, resets=0)


def test_only_the_fused_axes_are_gated() -> None:
    est = _tracking()
    assert est.fuse_position(0.0, (0.0, 0.0, -3.0), 1, 0, GATE_M)  # height not fused
    assert est.position_ned_m == (0.0, 0.0, -1.0)


def test_a_changed_reset_counter_resets_to_the_pose_at_once() -> None:
    est = _tracking()
    est.update(0.1, MOVING_NORTH)
    assert not est.fuse_position(0.1, (0.1, 1.5, -1.0), HPOS_VPOS, 0, GATE_M)
    assert est.fuse_position(0.11, (0.11, 1.5, -1.0), HPOS_VPOS, 1, GATE_M)
    assert est.position_ned_m == (0.11, 1.5, -1.0)
    # The new counter is the one compared from now on: the same jump again is gated.
    assert not est.fuse_position(0.12, (0.12, 3.0, -1.0), HPOS_VPOS, 1, GATE_M)
    assert est.vision == VisionCounts(fused=2, gated=2, resets=1)


def test_poses_gated_out_until_the_fusion_times_out_then_the_estimate_resets_to_one() -> None:
    """Every 20 ms a pose 1.5 m east of the estimate with the counter unchanged: none is fused
    while the position is valid (1 s after the last fused pose), the first after that is."""
    est = _tracking()
    fused_at = []
    for k in range(1, 61):
        t = k * 0.02
        est.update(t, MOVING_NORTH)
        if est.fuse_position(t, (t, 1.5, -1.0), HPOS_VPOS, 0, GATE_M):
            fused_at.append(t)
    assert fused_at[0] == pytest.approx(1.02)  # the first pose once 1 s went by
    assert len(fused_at) == 60 - 50  # and every one after it, within the gate of the reset
    assert est.vision == VisionCounts(fused=11, gated=50, resets=1)
    assert est.position_ned_m == pytest.approx((1.2, 1.5, -1.0))


def _vision(n: float, reset_counter: int) -> Any:
    return decoded(mav.MAVLink_vision_position_estimate_message(
        0, n, 0.0, -1.0, 0.0, 0.0, 0.0, [math.nan] + [0.0] * 20, reset_counter))


@pytest.mark.parametrize(("params", "fused_m", "gated_m"), [
    ({}, 0.49, 0.51),  # EKF2_EVP_GATE 5 SD of EKF2_EVP_NOISE 0.1 m
    ({"EKF2_EVP_NOISE": 0.2}, 0.99, 1.01),  # the noise read from the parameter
])
def test_px4s_gate_is_ekf2s_position_gate_of_its_vision_noise(
    params: dict[str, float], fused_m: float, gated_m: float
) -> None:
    ap = Px4Emulator(ParamTable(params), boot_s=0.0)
    ap.update(0.0, LEVEL, on_ground=True)
    ap.handle(_vision(0.0, 0), 0.0, LINK_API)
    ap.handle(_vision(fused_m, 0), 0.01, LINK_API)
    ap.handle(_vision(fused_m + gated_m, 0), 0.02, LINK_API)
    assert ap.estimator.position_ned_m[0] == pytest.approx(fused_m)
    ap.handle(_vision(fused_m + gated_m, 7), 0.03, LINK_API)
    assert ap.estimator.position_ned_m[0] == pytest.approx(fused_m + gated_m)
    assert ap.estimator.vision == VisionCounts(fused=3, gated=1, resets=1)


def test_arducopters_gate_is_ek3s_position_gate_of_the_visual_odometry_noise() -> None:
    """1 m (EK3_POS_I_GATE 5 SD of VISO_POS_M_NSE 0.2 m); ATT_POS_MOCAP goes with counter 0
    (ArduPilot passes it no reset), ODOMETRY's changed one resets."""
    ap = ArduCopterEmulator(ParamTable(specs=ARDU_SPECS, bytewise=False), boot_s=0.0)
    ap.update(0.0, LEVEL, on_ground=True)
    ap.handle(_vision(0.0, 0), 0.0, LINK_API)
    ap.handle(_vision(0.99, 0), 0.01, LINK_API)
    ap.handle(_vision(2.0, 0), 0.02, LINK_API)
    nan21 = [math.nan] * 21
    mocap = decoded(mav.MAVLink_att_pos_mocap_message(0, [1, 0, 0, 0], 2.0, 0.0, -1.0, nan21))
    ap.handle(mocap, 0.03, LINK_API)
    assert ap.estimator.position_ned_m[0] == pytest.approx(0.99)
    odometry = decoded(mav.MAVLink_odometry_message(
        0, mav.MAV_FRAME_LOCAL_FRD, mav.MAV_FRAME_BODY_FRD, 2.0, 0.0, -1.0, [1, 0, 0, 0],
        0, 0, 0, 0, 0, 0, nan21, nan21, 1, mav.MAV_ESTIMATOR_TYPE_VISION, 0))
    ap.handle(odometry, 0.04, LINK_API)
    assert ap.estimator.position_ned_m[0] == 2.0
    assert ap.estimator.vision == VisionCounts(fused=3, gated=2, resets=1)


def _forwarded(autopilot: str, monkeypatch: pytest.MonkeyPatch) -> list[Any]:
    """The leader's poses as the companion forwards them over its `autopilot`-flavoured
    pymavlink link: 0.5 s at x 0.5 m (Motive's y up: NED y 0.5), then Motive restarted with the
    body re-created 1.5 m off (its pivot moved) and numbered anew, 0.5 s more."""
    clock = _Clock()
    monkeypatch.setattr(natnet_source, "time", clock)
    cfg = load_config(LEADER)
    mocap = NatNetSource(cfg.bodies, up_axis="z")  # never started: frames handed in below
    mocap._client.request_modeldef = lambda: None
    _describe(mocap, [(1, "leader"), (2, "load")])
    with connected(autopilot, timesync_rate_hz=0.0) as (link, ap):
        companion = Companion(cfg, link=link, mocap=mocap, team=None, log_writer=None)

        frames = FrameFeed(mocap, clock, companion)

        try:
            frames(60, 0.5, 1)
            frames(60, 2.0, 3, restart=True)
            time.sleep(0.2)  # the last datagrams on their way
        finally:
            mocap.close()
        kind = "ODOMETRY" if autopilot == "ardupilot" else "VISION_POSITION_ESTIMATE"
        return ap.of_type(kind)


def _emulator(autopilot: str) -> EmulatedAutopilot:
    if autopilot == "ardupilot":
        return ArduCopterEmulator(ParamTable(specs=ARDU_SPECS, bytewise=False), boot_s=0.0)
    return Px4Emulator(ParamTable({}), boot_s=0.0)


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_the_estimate_follows_a_re_created_body_at_once_by_the_companions_reset_counter(
    autopilot: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The poses fed to the emulated autopilot at 50 Hz as they came: the first pose after the
    jump moves its estimate (and LOCAL_POSITION_NED) 1.5 m. The same poses with the counter
    held at 0 are gated out: the estimate stays where it was."""
    sent = _forwarded(autopilot, monkeypatch)
    jump = next(i for i, m in enumerate(sent) if m.y > 1.0)
    assert {m.reset_counter for m in sent[:jump]} == {0}
    assert {m.reset_counter for m in sent[jump:]} == {1}
    assert len(sent) - jump >= 20
    with_counter, without = _emulator(autopilot), _emulator(autopilot)
    for k, m in enumerate(sent):
        t = k / 50.0
        with_counter.update(t, LEVEL, on_ground=True)
        without.update(t, LEVEL, on_ground=True)
        with_counter.handle(m, t, LINK_API)
        m.reset_counter = 0
        without.handle(m, t, LINK_API)
        if k == jump:
            local = with_counter._build("LOCAL_POSITION_NED")
            assert (local.x, local.y) == pytest.approx((0.0, 2.0))
    assert with_counter.estimator.vision == VisionCounts(fused=len(sent), gated=0, resets=1)
    assert without.estimator.position_ned_m[1] == pytest.approx(0.5)
    assert without.estimator.vision.gated == len(sent) - jump

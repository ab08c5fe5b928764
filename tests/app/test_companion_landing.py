"""The companion's landing objective, tick by tick against an in-process link and mocap: a
formation follower lands on a reference of its own, seeded from its own height, whatever its
leader does, and goes down with a leader that descends faster, at most at
`mission.land_follow_max_speed_mps` (`coop_fc.core.landing`)."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import pytest

from coop_fc.adapters.mocap import MocapSample
from coop_fc.app.companion import LAND_REFERENCE_DEPTH_M, Companion
from coop_fc.app.config import load_config
from coop_fc.app.supervisor import Decision, Phase
from coop_fc.core import vec
from coop_fc.core.agent_controller import AgentParams, TickInputs, TickOutputs
from coop_fc.core.objectives import AltitudeHold, HorizontalOffsetFrom, OffsetFrom
from coop_fc.core.vec import Vec3
from coop_fc.flightlog.records import LogEvent
from tests.app import test_companion_loop as loop
from tests.app.test_companion_loop import PX4_OFFBOARD, ScriptedAutopilot

CONFIGS = Path(__file__).resolve().parents[2] / "configs" / "companions"
HOME = {"leader": (1.5773502691896258, 0.5, 0.08), "left": (0.7113, 1.0, 0.08),
        "right": (0.7113, 0.0, 0.08)}
# In flight, the leader 0.25 m below the take-off altitude (its reference: a goto's altitude);
# the followers beside it, at its height, as their offsets (no height) put them.
FLYING_Z = 1.35


class Mocap(loop.Mocap):
    """Every body fresh, where `positions` says (ENU m), but those in `gone` (never seen)."""

    def __init__(self, bodies: tuple[str, ...], positions: dict[str, Vec3]) -> None:
        self.bodies = bodies
        self.positions = positions
        self.gone: set[str] = set()

    def position_of(self, body: str) -> Vec3:
        return self.positions[body]

    def latest(self, body: str) -> MocapSample | None:
        return None if body in self.gone else self.sample(body)


class Params:
    """The flight log's channels, keeping the AgentParams, the ticks' inputs and outputs and
    the events' texts written."""

    def __init__(self) -> None:
        self.params: list[AgentParams] = []
        self.inputs: list[TickInputs] = []
        self.outputs: list[TickOutputs] = []
        self.events: list[str] = []

    def channel(self, topic: str, _type: type) -> Params:
        return self

    def write(self, _stamp_us: int, rec: object) -> None:
        if isinstance(rec, AgentParams):
            self.params.append(rec)
        elif isinstance(rec, TickInputs):
            self.inputs.append(rec)
        elif isinstance(rec, TickOutputs):
            self.outputs.append(rec)
        elif isinstance(rec, LogEvent):
            self.events.append(rec.text)


def flying(agent: str) -> tuple[Companion, Params]:
    """The plate team's `agent` in `active` at FLYING_Z, its reference at the take-off altitude
    (a formation follower's reference does not follow the leader's goto)."""
    cfg = load_config(CONFIGS / f"plate-{agent}.toml", ())
    ap = ScriptedAutopilot()
    positions = {n: (x, y, FLYING_Z) for n, (x, y, _) in HOME.items()}
    positions["load"] = (1.0, 0.5, FLYING_Z - 1.0)
    ap.position_enu_m, ap.armed, ap.mode = positions[agent], True, PX4_OFFBOARD
    log = Params()
    # Params stands in for the log writer by the channels the tick writes on
    c = loop.on_fakes(cfg, ap, Mocap(cfg.bodies, positions), log_writer=log)  # type: ignore[arg-type]
    st = c.state
    st.supervisor = dataclasses.replace(st.supervisor, phase=Phase.ACTIVE)
    st.home_enu_m = HOME[agent]
    st.load_rest_z_m = 0.005
    st.reference_enu_m = (*HOME[agent][:2], cfg.mission.takeoff_altitude_m)
    return c, log


def tick(c: Companion, n: int = 1) -> Decision:
    """`n` ticks, one period apart, the teammates flying beside us: the last one's decision."""
    st = c.state
    for _ in range(n):
        now = time.monotonic()
        st.teammate_phases = dict.fromkeys(c.cfg.team.teammates, str(st.supervisor.phase))
        st.teammate_state_s = dict.fromkeys(c.cfg.team.teammates, now)
        decision = c.tick(now)
        assert decision.control == "fly", decision.events
    return decision


def test_a_formation_follower_lands_on_its_own_ramp_from_its_own_height():
    c, log = flying("left")
    offset = c.cfg.control.objective.offsets_enu_m["left"]
    k = c.cfg.control.objective.follower_gain_n_per_m
    assert tick(c, 3).phase == Phase.ACTIVE
    # Flying: the offset from the leader in all three axes, no altitude of its own.
    assert c.params.terms[0] == OffsetFrom("leader", offset, k)
    assert not any(isinstance(t, AltitudeHold) for t in c.params.terms)
    assert c.state.reference_enu_m is not None
    assert c.state.reference_enu_m[2] == 1.6
    barriers = c.params.terms[1:]
    c.state.land_requested, c.state.land_reason = True, "operator land"
    tick(c)
    assert c.state.supervisor.phase == Phase.LANDING
    # Landing: the offset horizontal only, and its altitude on its own reference, which starts
    # from its own height (not the 1.6 m take-off altitude it had) down at land_speed_mps.
    assert c.params.terms[:2] == (HorizontalOffsetFrom("leader", offset[:2], k), AltitudeHold(k))
    assert c.params.terms[2:] == barriers
    step = c.cfg.mission.land_speed_mps / c.cfg.control.rate_hz
    assert c.state.reference_enu_m[2] == pytest.approx(FLYING_Z - step, abs=1e-12)
    tick(c, 10)  # the leader stays where it is: the reference goes on down
    assert c.state.reference_enu_m[2] == pytest.approx(FLYING_Z - 11 * step, abs=1e-9)
    # The flight log has the landing params from the first landing tick (replay flies them).
    assert log.params[-1] is c.params and log.params[0].terms[0] == OffsetFrom("leader", offset, k)


def test_the_formations_leader_lands_on_the_params_and_reference_it_flew_with():
    c, _ = flying("leader")
    tick(c)
    before = c.params
    c.state.land_requested, c.state.land_reason = True, "operator land"
    tick(c)
    assert c.state.supervisor.phase == Phase.LANDING
    assert c.params is before
    step = c.cfg.mission.land_speed_mps / c.cfg.control.rate_hz
    assert c.state.reference_enu_m is not None
    assert c.state.reference_enu_m[2] == pytest.approx(1.6 - step, abs=1e-12)


def reference_z(c: Companion) -> float:
    assert c.state.reference_enu_m is not None
    return c.state.reference_enu_m[2]


def test_a_formation_follower_follows_a_faster_leader_down_at_most_at_the_cap():
    c, log = flying("left")
    mocap = c.mocap
    assert isinstance(mocap, Mocap)
    mission, rate_hz = c.cfg.mission, c.cfg.control.rate_hz
    assert mission.land_follow_max_speed_mps == 0.7  # the default, PX4's MPC_LAND_SPEED
    tick(c)
    c.state.land_requested, c.state.land_reason = True, "operator land"
    tick(c)
    assert c.state.supervisor.phase == Phase.LANDING
    assert "landing on a reference of its own from 1.35 m at 0.3 m/s, faster with leader up to " \
        "0.7 m/s: the offset from leader held horizontally only" in log.events
    z = reference_z(c)
    assert z == pytest.approx(FLYING_Z - mission.land_speed_mps / rate_hz, abs=1e-12)
    x, y, _ = mocap.positions["leader"]
    # The leader going down at 0.5 m/s in mocap (its offset has no height): followed exactly,
    # faster than the own ramp.
    for k in range(1, 11):
        mocap.positions["leader"] = (x, y, z - 0.5 * k / rate_hz)
        tick(c)
        assert reference_z(c) == pytest.approx(z - 0.5 * k / rate_hz, abs=1e-12)
    # Its pose a metre lower at once (a glitch, or a fall): followed at the cap, no faster.
    z = reference_z(c)
    mocap.positions["leader"] = (x, y, z - 1.0)
    tick(c, 5)
    cap_step = mission.land_follow_max_speed_mps / rate_hz
    assert reference_z(c) == pytest.approx(z - 5 * cap_step, abs=1e-12)
    # Its pose gone: the own ramp again.
    z = reference_z(c)
    mocap.gone.add("leader")
    tick(c, 5)
    own_step = mission.land_speed_mps / rate_hz
    assert reference_z(c) == pytest.approx(z - 5 * own_step, abs=1e-12)


def test_the_law_damps_about_the_landing_references_rate_and_the_log_has_it():
    """Each landing tick's reference carries its rate (`reference.ramp_velocity`), in the
    logged inputs for replay: the own ramp's speed, a leader's followed down, zero once the
    floor target is reached; in flight none. The damping acts on the velocity relative to it."""
    c, log = flying("left")
    mocap = c.mocap
    assert isinstance(mocap, Mocap)
    mission, k_v = c.cfg.mission, c.cfg.control.damping_n_s_per_m

    def logged_rate() -> float:
        inputs, out = log.inputs[-1], log.outputs[-1]
        v, v_ref = inputs.velocity_enu_m_s, inputs.reference.velocity_enu_m_s
        assert out.damping_n == pytest.approx(vec.scale(k_v, vec.sub(v, v_ref)))
        assert v_ref[:2] == (0.0, 0.0)
        return v_ref[2]

    tick(c)
    assert log.inputs[-1].reference.velocity_enu_m_s == (0.0, 0.0, 0.0)
    c.state.land_requested, c.state.land_reason = True, "operator land"
    tick(c)
    assert c.state.supervisor.phase == Phase.LANDING
    assert logged_rate() == pytest.approx(-mission.land_speed_mps)
    x, y, _ = mocap.positions["leader"]
    z = reference_z(c)
    for k in range(1, 6):  # the leader going down at 0.5 m/s
        mocap.positions["leader"] = (x, y, z - 0.5 * k / c.cfg.control.rate_hz)
        tick(c)
        assert logged_rate() == pytest.approx(-0.5)
    floor_z = HOME["left"][2] - LAND_REFERENCE_DEPTH_M
    mocap.gone.add("leader")
    x, y, _ = c.state.reference_enu_m or HOME["left"]
    c.state.reference_enu_m = (x, y, floor_z + 0.001)
    tick(c)
    assert reference_z(c) == floor_z
    assert logged_rate() == pytest.approx(-0.001 * c.cfg.control.rate_hz)
    tick(c)
    assert logged_rate() == 0.0

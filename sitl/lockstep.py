"""Lockstep runner: the companion's control core flies every vehicle of a scenario in the 3D world.

One loop, one clock, no sockets, deterministic for a seed. Per physics step (default 1 ms):

- mocap: the true positions sampled at the mocap rate, optionally delayed and noisy (seeded);
- control (default 100 Hz): each agent folds its newest own mocap sample into the core's velocity
  filter, then `coop_fc.core.agent_controller.step` (via `sitl.flight`) turns the filtered state,
  the neighbours' mocap and the ramped reference into q_enu_flu + normalised thrust, and
  `coop_fc.core.frames` into the NED←FRD quaternion that SET_ATTITUDE_TARGET would carry;
- inner loop (default 500 Hz): `sitl.autopilot.attitude_control` on the vehicle's attitude and
  rates converted by the autopilot's own `sitl.autopilot.ned`, giving motor commands;
- physics: `World.step`.

No autopilot is emulated: the setpoints go straight to the inner loop, so a vehicle's `autopilot`
and `autopilot_params`, which the real-time SITL applies, do not change a lockstep run
(`autopilot_settings_not_applied` names them; `coop-fc sim` says so).

The mission is a sequence of phases driven only by references: take-off (the reference climbs;
the cables tighten; the load lifts off), transport (the leader's reference moves through the
waypoints at the operator's speed), landing (the reference descends below the floor: the load
touches down first, the cables go slack, then the vehicles land and their motors stop).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, fields

import numpy as np

from coop_fc.core import frames
from coop_fc.core.landing import load_is_down
from coop_fc.core.quat import tilt_rad
from coop_fc.core.reference import RampLimits, ramp_toward, ramp_velocity
from coop_fc.core.vec import ZERO, Vec3
from sitl.autopilot import ned
from sitl.autopilot.attitude_control import AttitudeController
from sitl.flight import AgentSetup, CompanionAgent
from sitl.physics.world import BodyState, CableJerk, World
from sitl.scenario import LoadedScenario, Scenario, VehicleEntry

PHASES = ("takeoff", "transport", "land", "landed")
# What flies every vehicle, whichever autopilot its scenario entry names.
INNER_LOOP = "sitl.autopilot.attitude_control"

# Vehicles count as landed after resting on the floor this long with the reference below it.
LANDED_HOLD_S = 0.5
# A vehicle within this of its resting height counts as on the floor, in contact or not: one
# that tracks a landed neighbour's noisy height balances a millimetre or two above the floor
# (the companion's own rule, height under `supervisor.landed_height_m`, takes that as touched
# down too), m.
LANDED_CLEARANCE_M = 0.005
# How far below the vehicles' resting height the landing reference goes, m.
LAND_REFERENCE_DEPTH_M = 1.0
# Motors stay off this long after landing before the run ends.
AFTER_LANDING_S = 1.0


@dataclass
class Trace:
    """Samples at the control rate: time, phase, truth, references and cable state."""

    names: tuple[str, ...]
    t_s: list[float] = field(default_factory=list)
    phase: list[str] = field(default_factory=list)
    vehicle_p: list[list[Vec3]] = field(default_factory=list)
    vehicle_v: list[list[Vec3]] = field(default_factory=list)
    vehicle_tilt_rad: list[list[float]] = field(default_factory=list)
    reference_p: list[list[Vec3]] = field(default_factory=list)
    load_p: list[Vec3] = field(default_factory=list)
    load_v: list[Vec3] = field(default_factory=list)
    load_q: list[tuple[float, float, float, float]] = field(default_factory=list)
    tension_n: list[tuple[float, ...]] = field(default_factory=list)
    slack: list[tuple[bool, ...]] = field(default_factory=list)
    load_on_ground: list[bool] = field(default_factory=list)
    dropped_terms: list[list[tuple[str, ...]]] = field(default_factory=list)
    thrust_sp: list[list[float]] = field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        """The trace as numpy arrays (vehicle axes: [sample, vehicle, xyz])."""
        return {
            "t_s": np.array(self.t_s),
            "vehicle_p": np.array(self.vehicle_p),
            "vehicle_v": np.array(self.vehicle_v),
            "vehicle_tilt_rad": np.array(self.vehicle_tilt_rad),
            "reference_p": np.array(self.reference_p),
            "load_p": np.array(self.load_p),
            "load_v": np.array(self.load_v),
            "tension_n": np.array(self.tension_n),
            "slack": np.array(self.slack, dtype=bool),
            "load_on_ground": np.array(self.load_on_ground, dtype=bool),
            "phase": np.array(self.phase),
        }


class Mission:
    """The operator/mission script: the leader's reference and the phase, as a function of time.

    Every move of the reference goes through the core's rate limiter (`reference.ramp_toward`),
    with the limits a companion uses: the operator's horizontal speed, and the climb speed (take-off
    and transport) or the landing speed (landing) vertically, or under `leader_lands_fast` that
    fault's speed in the landing."""

    def __init__(self, loaded: LoadedScenario) -> None:
        sc = loaded.scenario
        self._m = sc.mission
        speed = sc.controller.reference_speed_m_s
        self._ramp = RampLimits(speed, self._m.climb_speed_m_s)
        self.land_ramp = RampLimits(speed, self._m.land_speed_m_s)
        """The landing's limits."""
        self._ramp.validate()
        self.land_ramp.validate()
        self._fast_landings = tuple(
            (f.start_s, RampLimits(speed, f.speed_m_s))
            for f in self._m.faults if f.kind == "leader_lands_fast"
        )
        self._transport_start_s = math.inf
        self._leader_land_ramp = self.land_ramp
        names = [v.name for v in sc.vehicles]
        leader = names.index(sc.controller.objective.leader)
        x, y, z = loaded.world.start_enu_m[leader]
        self._ground_z = z
        self.reference: Vec3 = (x, y, z)
        self.velocity_enu_m_s: Vec3 = ZERO
        """The reference's rate over the last update (`reference.ramp_velocity`)."""
        self.phase = "takeoff"
        self.phase_start_s = 0.0
        self._waypoint = 0
        self._hold_until_s: float | None = None

    def update(self, t_s: float, dt_s: float, all_landed: bool) -> None:
        m = self._m
        before = x, y, _ = self.reference
        if self.phase == "takeoff":
            arrived = self._ramp_to((x, y, m.takeoff_altitude_m), self._ramp, dt_s)
            if arrived and self._hold(t_s, m.hover_s):
                self._enter("transport", t_s)
        elif self.phase == "transport":
            wp = m.waypoints[self._waypoint]
            if self._ramp_to(wp.position_enu_m, self._ramp, dt_s) and self._hold(t_s, wp.hold_s):
                self._waypoint += 1
                if self._waypoint == len(m.waypoints):
                    self._enter("land" if m.land else "done", t_s)
        elif self.phase == "land":
            # Aim below the floor: once the load rests, the objective must outweigh the load
            # share still in the gravity compensation for the vehicles to settle onto it.
            floor = self._ground_z - LAND_REFERENCE_DEPTH_M
            self._ramp_to((x, y, floor), self._leader_land_ramp, dt_s)
            if all_landed:
                self._enter("landed", t_s)
        self.velocity_enu_m_s = ramp_velocity(before, self.reference, dt_s)

    def _ramp_to(self, target: Vec3, limits: RampLimits, dt_s: float) -> bool:
        self.reference, arrived = ramp_toward(self.reference, target, limits, dt_s)
        return arrived

    def _hold(self, t_s: float, hold_s: float) -> bool:
        if self._hold_until_s is None:
            self._hold_until_s = t_s + hold_s
        if t_s >= self._hold_until_s:
            self._hold_until_s = None
            return True
        return False

    def _enter(self, phase: str, t_s: float) -> None:
        self.phase = phase
        self.phase_start_s = t_s
        if phase == "transport":
            self._transport_start_s = t_s
        elif phase == "land":  # a `leader_lands_fast` fault's ramp from its start on
            into_transport_s = t_s - self._transport_start_s
            self._leader_land_ramp = next(
                (ramp for start_s, ramp in self._fast_landings if start_s <= into_transport_s),
                self.land_ramp,
            )


class Mocap:
    """Truth → what the companions see: positions sampled at the mocap rate (on the physics
    step), delayed by the latency, with white position noise (seeded). Velocity is not part of
    mocap: each companion estimates its own with the core's velocity filter."""

    def __init__(self, rate_hz: float, latency_s: float, noise_m: float, seed: int) -> None:
        self._period = 1.0 / rate_hz
        self._latency = latency_s
        self._noise = noise_m
        self._rng = np.random.default_rng([seed, 7])
        self.next_sample_s = 0.0
        """Time of the next capture: the runner calls `capture` once the clock reaches it."""
        self._queue: deque[tuple[float, float, list[Vec3]]] = deque()
        self.frame: tuple[float, list[Vec3]] | None = None
        """The latest delivered frame (None before the first): its capture time and the body
        positions (vehicles, then the load), ENU, m."""

    def capture(self, t_s: float, positions: list[Vec3]) -> None:
        self.next_sample_s += self._period
        if self._noise > 0.0:
            noise = self._rng.normal(0.0, self._noise, size=(len(positions), 3)).tolist()
            positions = [(p[0] + a, p[1] + b, p[2] + c)
                         for p, (a, b, c) in zip(positions, noise, strict=True)]
        self._queue.append((t_s + self._latency, t_s, positions))

    def deliver(self, t_s: float) -> None:
        """Make the newest frame whose latency has elapsed by t_s the latest one (called when the
        companions read mocap: frames superseded in between are never seen, as on a real link)."""
        q = self._queue
        while q and q[0][0] <= t_s + 1e-9:
            _, stamp_s, positions = q.popleft()
            self.frame = stamp_s, positions


_ENTRY_DEFAULTS = {f.name: f.default for f in fields(VehicleEntry)}


def autopilot_settings_not_applied(scenario: Scenario) -> list[str]:
    """The scenario's autopilot settings that only the real-time SITL applies (an autopilot other
    than the PX4 default, a parameter file, its battery, a fault of its estimate, a signing
    key), as the keys
    that set them."""
    out = []
    for i, v in enumerate(scenario.vehicles):
        if v.autopilot != "px4":
            out.append(f'vehicles[{i}].autopilot = "{v.autopilot}"')
        if v.autopilot_params:
            out.append(f"vehicles[{i}].autopilot_params")
        for key in ("battery_start_pct", "battery_drain_pct_per_min",
                    "autopilot_estimate_offset_m", "autopilot_heading_offset_rad",
                    "autopilot_signing_key_file"):
            if getattr(v, key) != _ENTRY_DEFAULTS[key]:
                out.append(f"vehicles[{i}].{key}")
    return out


@dataclass
class RunResult:
    scenario: LoadedScenario
    trace: Trace
    duration_s: float
    phase_times_s: dict[str, float]
    # The inelastic cables' jerks (`World.cable_jerks`), every one of the run.
    cable_jerks: tuple[CableJerk, ...] = ()

    @property
    def completed(self) -> bool:
        """The mission reached its end (landed, or its last hold without landing) before
        `max_duration_s` cut the run off."""
        return "landed" in self.phase_times_s or "done" in self.phase_times_s


def run(
    loaded: LoadedScenario,
    *,
    max_duration_s: float = 300.0,
    progress: Callable[[float], None] | None = None,
) -> RunResult:
    """Fly the scenario to the end of its mission (or `max_duration_s`, then the result is not
    `completed`); `progress(t_s)` is called about once per simulated second.
    SimulationDivergedError when the world's state stops being finite."""
    sc = loaded.scenario
    world = World(loaded.world)
    n = world.n_vehicles
    names = tuple(v.name for v in sc.vehicles)
    dt = sc.sim.step_s
    control_every = max(1, round(1.0 / (sc.sim.control_rate_hz * dt)))
    inner_every = max(1, round(1.0 / (sc.sim.inner_loop.rate_hz * dt)))
    agents = [
        CompanionAgent(AgentSetup.from_scenario(loaded, i)) for i in range(n)
    ]
    inner = [
        AttitudeController(
            loaded.vehicle_specs[i],
            sc.sim.inner_loop,
            v.autopilot_thr_mdl_fac
            if v.autopilot_thr_mdl_fac is not None
            else loaded.vehicle_specs[i].thrust_curve_factor,
        )
        for i, v in enumerate(sc.vehicles)
    ]
    mocap = Mocap(sc.sim.mocap_rate_hz, sc.sim.mocap_latency_s, sc.sim.mocap_noise_m, sc.seed)
    mission = Mission(loaded)
    load_rest_z = loaded.world.load_start_enu_m[2]
    down_below_z = [z + LANDED_CLEARANCE_M for _, _, z in loaded.world.start_enu_m]
    floor_z = [z - LAND_REFERENCE_DEPTH_M for _, _, z in loaded.world.start_enu_m]
    # The landing references of the agents that land on their own (`CompanionAgent.
    # own_landing_reference`), from the landing's start; and the leader's, once held by its fault.
    own_refs: list[Vec3 | None] = [None] * n
    held_ref: Vec3 | None = None
    faults = sc.mission.faults
    trace = Trace(names)
    setpoints: list[tuple[tuple[float, float, float, float], float]] = [
        ((1.0, 0.0, 0.0, 0.0), 0.0)
    ] * n
    motors: list[tuple[float, float, float, float]] = [(0.0, 0.0, 0.0, 0.0)] * n
    armed = True
    landed_since: float | None = None
    phase_times = {"takeoff": 0.0}
    step = 0
    next_progress = 1.0
    observed_stamp_s: float | None = None
    # Per-step work hoisted into locals: this loop runs at the physics rate.
    world_step = world.step
    inner_updates = [c.update for c in inner]
    to_ned_frd = ned.q_ned_frd_from_enu_flu
    to_frd = ned.flu_to_frd
    stopped = [(0.0, 0.0, 0.0, 0.0)] * n
    while True:
        t = world.time_s
        control_tick = step % control_every == 0
        inner_tick = step % inner_every == 0
        capture = t + 1e-9 >= mocap.next_sample_s
        if control_tick or capture:  # the truth is read only when used
            truth = world.vehicles()
        if capture:
            world.check_finite(dt)
            mocap.capture(t, [s.position_enu_m for s in truth] + [world.load().position_enu_m])
        if control_tick:
            mocap.deliver(t)
            seen_p = None
            if mocap.frame is not None:
                stamp_s, seen_p = mocap.frame
                if stamp_s != observed_stamp_s:
                    observed_stamp_s = stamp_s
                    for i, agent in enumerate(agents):
                        agent.observe(stamp_s, seen_p[i])
            mission.update(t, control_every * dt, landed_since is not None
                           and t - landed_since >= LANDED_HOLD_S)
            if mission.phase not in phase_times:
                phase_times[mission.phase] = t
                if mission.phase == "land":
                    own_refs = [a.landing_reference(mission.reference)
                                if a.own_landing_reference else None for a in agents]
            # Landed: every vehicle on the floor and the leader's reference below the leader's
            # height, wherever it is listed (with other leg heights or reference offsets,
            # another vehicle's height says nothing).
            lead = agents[0].leader_index
            if (
                mission.phase == "land"
                and all(world.vehicle_on_ground(i) or truth[i].position_enu_m[2] < down_below_z[i]
                        for i in range(n))
                and agents[lead].reference_for(mission.reference)[2]
                < truth[lead].position_enu_m[2]
            ):
                landed_since = t if landed_since is None else landed_since
            else:
                landed_since = None
            if mission.phase in ("landed", "done"):
                armed = mission.phase == "done"
            transport_t = t - phase_times.get("transport", math.inf)
            lost = any(f.kind == "leader_pose_lost" and f.start_s <= transport_t
                       < f.start_s + f.duration_s for f in faults)
            failsafe = any(f.kind == "all_failsafe" and f.start_s <= transport_t for f in faults)
            held = any(f.kind == "leader_reference_held" and f.start_s <= transport_t
                       for f in faults)
            landing = mission.phase == "land"
            dropped_now = []
            thrusts = []
            refs = []
            # The landing sequence sees the load back at its resting height.
            load_landed = (landing and seen_p is not None
                           and load_is_down(seen_p[n][2], load_rest_z))
            for i, agent in enumerate(agents):
                bodies: dict[str, Vec3 | None] = {
                    names[j]: None if seen_p is None else seen_p[j] for j in range(n) if j != i
                }
                if lost and i != agent.leader_index:
                    bodies[names[agent.leader_index]] = None
                own = own_refs[i]
                # While landing the law damps about the landing reference's rate, as its
                # companion's does; every other phase flies the thesis' law.
                ref_v = ZERO
                if held and i == agent.leader_index:
                    if held_ref is None:
                        held_ref = agent.reference_for(mission.reference)
                    ref = held_ref
                elif landing and own is not None:
                    ref = agent.landing_reference_after(
                        own, floor_z[i], bodies, sc.mission.land_speed_m_s,
                        sc.mission.land_follow_max_speed_m_s, control_every * dt)
                    ref_v = ramp_velocity(own, ref, control_every * dt)
                    own_refs[i] = ref
                else:
                    ref = agent.reference_for(mission.reference)
                    if landing:
                        ref_v = mission.velocity_enu_m_s
                refs.append(ref)
                out = agent.step(t, bodies, ref, ref_v, failsafe=failsafe, landing=landing,
                                 load_landed=load_landed)
                q_ned_frd = frames.q_enu_flu_to_ned_frd(out.tick.q_enu_flu)
                thrust = out.tick.thrust_norm if armed else 0.0
                setpoints[i] = (q_ned_frd, thrust)
                dropped_now.append(out.dropped_terms)
                thrusts.append(thrust)
            _record(trace, world, truth, t, mission.phase, refs, dropped_now, thrusts)
            if mission.phase in ("landed", "done"):
                wait = AFTER_LANDING_S if mission.phase == "landed" else 0.0
                if t >= phase_times[mission.phase] + wait:
                    break
            if t >= max_duration_s:
                break
        if inner_tick:
            if armed:
                motors = [
                    update(q_sp, thrust, to_ned_frd(q_enu_flu), to_frd(omega_flu))
                    for update, (q_sp, thrust), (q_enu_flu, omega_flu)
                    in zip(inner_updates, setpoints, world.vehicle_attitudes(), strict=True)
                ]
            else:
                motors = stopped
        world_step(dt, motors)
        step += 1
        if progress is not None and world.time_s >= next_progress:
            progress(world.time_s)
            next_progress += 1.0
    return RunResult(loaded, trace, world.time_s, phase_times, world.cable_jerks)


def _record(
    trace: Trace,
    world: World,
    truth: list[BodyState],
    t: float,
    phase: str,
    refs: list[Vec3],
    dropped: list[tuple[str, ...]],
    thrusts: list[float],
) -> None:
    load = world.load()
    trace.t_s.append(t)
    trace.phase.append(phase)
    trace.vehicle_p.append([s.position_enu_m for s in truth])
    trace.vehicle_v.append([s.velocity_enu_m_s for s in truth])
    trace.vehicle_tilt_rad.append([tilt_rad(s.q_enu_flu) for s in truth])
    trace.reference_p.append(refs)
    trace.load_p.append(load.position_enu_m)
    trace.load_v.append(load.velocity_enu_m_s)
    trace.load_q.append(load.q_enu_flu)
    trace.tension_n.append(world.cable_tensions_n)
    trace.slack.append(world.cable_slack)
    trace.load_on_ground.append(world.load_on_ground)
    trace.dropped_terms.append(dropped)
    trace.thrust_sp.append(thrusts)

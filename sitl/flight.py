"""One companion's control core in lockstep: `agent_controller.step` on a mocap-filtered state.

The simulator flies each vehicle with exactly the function the companion process and log replay
call (`coop_fc.core.agent_controller.step`); this module only builds its `AgentParams` from a
scenario and feeds it what a companion would have: its own position and velocity from the core's
velocity filter (`coop_fc.core.velocity_filter`) on the sampled mocap positions, the neighbours'
mocap positions, and the ramped reference.

Three mission situations change parameters, as a companion would change them (and log them):
while landing the agent runs its landing params (`coop_fc.core.landing.landing_params`: a
formation follower holds its offset from the leader horizontally only and its altitude on a
landing reference of its own, `landing_reference`, ramped as its companion ramps it,
`landing_reference_after`), once the load rests on the floor the load
share of the gravity term is dropped (`load_share_kg = 0`), and the `all_failsafe` fault runs no
objective terms (ψ = 0, §4.2.4).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace

from coop_fc.core import agent_controller, controller_settings, velocity_filter
from coop_fc.core.landing import (
    landing_altitude_m,
    landing_leader,
    landing_params,
    landing_start_reference,
    own_landing_axes,
    without_load_share,
)
from coop_fc.core.load_share import load_shares
from coop_fc.core.objective_catalogue import build_terms
from coop_fc.core.thrust_model import ThrustModel
from coop_fc.core.vec import ZERO, Vec3
from sitl.scenario import LoadedScenario, companion_quadratic_factor


@dataclass(frozen=True)
class AgentSetup:
    """What one companion is configured with (its own view, not the simulator's truth)."""

    leader_index: int
    reference_offset_m: Vec3
    yaw_rad: float
    params: agent_controller.AgentParams
    filter: velocity_filter.VelocityFilterParams

    @classmethod
    def from_scenario(cls, loaded: LoadedScenario, i: int) -> AgentSetup:
        sc = loaded.scenario
        vehicle = sc.vehicles[i]
        spec = loaded.vehicle_specs[i]
        ctl = sc.controller
        anchors = sc.load.spec.anchors
        shares = load_shares([anchors[c.anchor] for c in sc.cables], sc.load.spec.mass_kg)
        share = sum(w for c, w in zip(sc.cables, shares, strict=True) if c.vehicle == i)
        names = [v.name for v in sc.vehicles]
        fac = companion_quadratic_factor(vehicle, spec)
        params = agent_controller.AgentParams(
            agent=vehicle.name,
            force_law=controller_settings.force_law_params(
                ctl, spec.mass_kg, share, loaded.world.gravity_m_s2
            ),
            terms=build_terms(ctl.objective, vehicle.name),
            limits=controller_settings.thrust_limits(ctl, spec.max_thrust_n),
            thrust_model=ThrustModel(spec.max_thrust_n, fac),
        )
        return cls(
            leader_index=names.index(ctl.objective.leader),
            reference_offset_m=vehicle.reference_offset_m,
            yaw_rad=vehicle.yaw_rad,
            params=params,
            filter=velocity_filter.VelocityFilterParams(),
        )


@dataclass(frozen=True)
class AgentOutput:
    tick: agent_controller.TickOutputs
    """What `agent_controller.step` returned."""
    dropped_terms: tuple[str, ...]
    """Objective terms not run this tick: those the core dropped, or all of them in fail-safe."""


class CompanionAgent:
    """The control core of one companion: `observe` each new mocap sample of its own body, then
    `step` once per control tick."""

    def __init__(self, setup: AgentSetup) -> None:
        setup.params.validate()
        setup.filter.validate()
        self.setup = setup
        self.leader_index = setup.leader_index
        self.state = agent_controller.ControllerState()
        self.filter = velocity_filter.VelocityFilterState()
        # After touch-down the load's weight is on the floor: compensating it would hold the
        # vehicles up, w g / k above their landing references.
        loaded = setup.params
        self._params = {
            (failsafe, landing, load_landed): replace(p, terms=()) if failsafe else p
            for failsafe in (False, True)
            for landing in (False, True)
            for load_landed, p in _load_variants(landing_params(loaded) if landing else loaded)
        }
        self._all_terms = tuple(t.name for t in loaded.terms)
        self.own_landing_reference = bool(own_landing_axes(loaded))
        """Whether it lands on a reference of its own (`landing_reference`), not the mission's."""
        self._landing_leader = landing_leader(loaded)

    def reference_for(self, mission_reference: Vec3) -> Vec3:
        o = self.setup.reference_offset_m
        return (mission_reference[0] + o[0], mission_reference[1] + o[1],
                mission_reference[2] + o[2])

    def landing_reference(self, mission_reference: Vec3) -> Vec3:
        """Where its landing reference starts as the landing begins, the mission's then being
        `mission_reference`: as its companion's (`landing_start_reference`, on the filtered
        own position)."""
        return landing_start_reference(
            self.reference_for(mission_reference), self.filter.position_enu_m, self.setup.params
        )

    def landing_reference_after(
        self,
        reference_enu_m: Vec3,
        floor_z_m: float,
        bodies: Mapping[str, Vec3 | None],
        land_speed_m_s: float,
        follow_max_speed_m_s: float,
        dt_s: float,
    ) -> Vec3:
        """Its own landing reference dt_s on, as its companion ramps it
        (`landing_altitude_m`): down to floor_z_m at land_speed_m_s, lower where the leader's
        mocap height in `bodies` (None: not seen) plus its offset z is, at most at
        follow_max_speed_m_s."""
        lead = self._landing_leader
        leader_p = None if lead is None else bodies.get(lead.body)
        target_z = None if lead is None or leader_p is None else leader_p[2] + lead.offset_z_m
        z = landing_altitude_m(reference_enu_m[2], floor_z_m, land_speed_m_s, dt_s, target_z,
                               follow_max_speed_m_s)
        return reference_enu_m[0], reference_enu_m[1], z

    def observe(self, stamp_s: float, position_enu_m: Vec3) -> None:
        """Fold one new mocap sample of the own body (capture stamp, s; ENU, m)."""
        self.filter = velocity_filter.update(self.filter, stamp_s, position_enu_m,
                                             self.setup.filter)

    def step(
        self,
        t_s: float,
        bodies: Mapping[str, Vec3 | None],
        reference_enu_m: Vec3,
        reference_velocity_enu_m_s: Vec3 = ZERO,
        *,
        failsafe: bool = False,
        landing: bool = False,
        load_landed: bool = False,
    ) -> AgentOutput:
        """One control tick at time t_s on the filtered own state and the neighbours' mocap,
        toward `reference_enu_m` moving at `reference_velocity_enu_m_s` (`reference.
        ramp_velocity`; zero but while landing, as on its companion)."""
        f = self.filter
        seen = f.stamp_s is not None
        inputs = agent_controller.TickInputs(
            time_s=t_s,
            position_enu_m=f.position_enu_m if seen else None,
            velocity_enu_m_s=f.velocity_enu_m_s,
            pose_age_s=t_s - f.stamp_s if f.stamp_s is not None else float("inf"),
            reference=agent_controller.Reference(reference_enu_m, self.setup.yaw_rad,
                                                 reference_velocity_enu_m_s),
            bodies=bodies,
        )
        params = self._params[failsafe, landing, load_landed]
        self.state, out = agent_controller.step(self.state, inputs, params)
        return AgentOutput(out, self._all_terms if failsafe else out.dropped_terms)


def _load_variants(
    params: agent_controller.AgentParams,
) -> tuple[tuple[bool, agent_controller.AgentParams], ...]:
    """(load landed, params) for the load hanging and back on the floor."""
    return (False, params), (True, without_load_share(params))

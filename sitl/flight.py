"""One companion's control tick in lockstep, built from the companion's own `coop_fc.core` parts.

Per tick: objective gradient (`objectives.evaluate_objective`, dropping terms whose bodies are
stale) → force law (4.37) with the agent's load share → physical limits (`thrust_limits`) →
attitude + thrust (Theorem D.1.1, `attitude.force_to_attitude`) → normalised thrust through the
companion's configured thrust model. This module only wires those functions to a scenario.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace

from coop_fc.core.attitude import force_to_attitude
from coop_fc.core.force_law import ForceLawParams, force_law
from coop_fc.core.load_share import load_shares
from coop_fc.core.objective_catalogue import build_terms
from coop_fc.core.objectives import Term, evaluate_objective
from coop_fc.core.quat import Quat
from coop_fc.core.thrust_limits import ThrustLimits, limit_thrust_vector
from coop_fc.core.thrust_model import ThrustModel, thrust_n_to_normalized
from coop_fc.core.vec import Vec3
from sitl.scenario import LoadedScenario


@dataclass(frozen=True)
class AgentSetup:
    """What one companion is configured with (its own view, not the simulator's truth)."""

    name: str
    leader_index: int
    reference_offset_m: Vec3
    yaw_rad: float
    terms: tuple[Term, ...]
    force_law: ForceLawParams
    limits: ThrustLimits
    thrust_model: ThrustModel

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
        fac = (vehicle.companion_quadratic_factor if vehicle.companion_quadratic_factor is not None
               else _calibrated_factor(loaded, i))
        return cls(
            name=vehicle.name,
            leader_index=names.index(ctl.objective.leader),
            reference_offset_m=vehicle.reference_offset_m,
            yaw_rad=vehicle.yaw_rad,
            terms=build_terms(ctl.objective, vehicle.name),
            force_law=ForceLawParams(
                mass_kg=spec.mass_kg,
                load_share_kg=share,
                damping_n_s_per_m=ctl.damping_n_s_per_m,
                damping_limit_n=ctl.damping_limit_n,
                gravity_m_s2=loaded.world.gravity_m_s2,
            ),
            limits=ThrustLimits(
                min_thrust_n=ctl.min_thrust_fraction * spec.max_thrust_n,
                max_thrust_n=ctl.max_thrust_fraction * spec.max_thrust_n,
                max_tilt_rad=ctl.max_tilt_rad,
            ),
            thrust_model=ThrustModel(spec.max_thrust_n, fac),
        )


def _calibrated_factor(loaded: LoadedScenario, i: int) -> float:
    """The companion model that matches motors + autopilot: linear when the autopilot knows the
    motors' curve, the motors' own curve when the autopilot assumes linear motors."""
    vehicle = loaded.scenario.vehicles[i]
    truth = loaded.vehicle_specs[i].thrust_curve_factor
    belief = vehicle.autopilot_thr_mdl_fac if vehicle.autopilot_thr_mdl_fac is not None else truth
    if belief == truth:
        return 0.0
    if belief == 0.0:
        return truth
    raise ValueError(
        f"vehicle {vehicle.name}: no calibrated companion model for motors with THR_MDL_FAC "
        f"{truth} flown with {belief}; set companion_quadratic_factor explicitly"
    )


@dataclass(frozen=True)
class AgentOutput:
    q_enu_flu: Quat
    thrust_normalized: float
    force_enu_n: Vec3
    dropped_terms: tuple[str, ...]
    limits_active: tuple[str, ...]


class CompanionAgent:
    """The control core of one companion, called once per control tick."""

    def __init__(self, setup: AgentSetup) -> None:
        self.setup = setup
        self.leader_index = setup.leader_index
        # After touch-down the load's weight is on the floor: compensating it would hold the
        # vehicles up (a formation follower tracks the landed leader only up to w g / k).
        self._unloaded = replace(setup.force_law, load_share_kg=0.0)

    def reference_for(self, mission_reference: Vec3) -> Vec3:
        o = self.setup.reference_offset_m
        return (mission_reference[0] + o[0], mission_reference[1] + o[1],
                mission_reference[2] + o[2])

    def step(
        self,
        position_enu_m: Vec3,
        velocity_enu_m_s: Vec3,
        bodies: Mapping[str, Vec3 | None],
        reference_enu_m: Vec3,
        *,
        failsafe: bool = False,
        load_landed: bool = False,
    ) -> AgentOutput:
        s = self.setup
        terms = () if failsafe else s.terms
        objective = evaluate_objective(terms, position_enu_m, bodies, reference_enu_m)
        params = self._unloaded if load_landed else s.force_law
        law = force_law(velocity_enu_m_s, objective.gradient_n, params)
        force, flags = limit_thrust_vector(law.force_enu_n, s.limits)
        att = force_to_attitude(force, s.yaw_rad)
        thrust = thrust_n_to_normalized(att.thrust_n, s.thrust_model)
        dropped = objective.dropped + (tuple(t.name for t in s.terms) if failsafe else ())
        return AgentOutput(att.q_enu_flu, thrust, force, dropped, flags.names())

"""The companion's controller set-up and the last check before the wire.

The control tick itself is `coop_fc.core.agent_controller.step`, the one every part shares (the
lockstep simulator and log replay call it too). This module builds its `AgentParams` from the
companion's configuration, the fail-safe variant the supervisor switches to (no objective terms:
ψ = 0, damping and gravity compensation only, §4.2.4), the idle setpoint sent on the ground and
the model's hover thrust (what the take-off's timeout compares the commanded thrust with).

`final_guard` checks the values actually put on the wire, for both the idle and the flying path:
`step` guarantees finite outputs within the configured limits by construction; the guard checks
them at run time, independently of the core's implementation, so that a regression there
withholds a setpoint (and says so) instead of reaching the autopilot or raising in the link.
"""

from __future__ import annotations

import dataclasses
from math import isfinite, sqrt

from coop_fc.app.config import CompanionConfig
from coop_fc.core import controller_settings, quat
from coop_fc.core.agent_controller import AgentParams
from coop_fc.core.force_law import ForceLaw
from coop_fc.core.objective_catalogue import build_terms
from coop_fc.core.quat import Quat
from coop_fc.core.thrust_model import thrust_n_to_normalized


def agent_params(cfg: CompanionConfig, spacing_m: float) -> AgentParams:
    """This vehicle's controller parameters; `spacing_m` is the objective's current spacing d
    (a leader `spacing` command changes it in flight). Validated."""
    v = cfg.vehicle
    c = cfg.control
    params = AgentParams(
        agent=v.id,
        force_law=controller_settings.force_law_params(c, v.mass_kg, v.load_share_kg),
        terms=build_terms(dataclasses.replace(c.objective, spacing_m=spacing_m), v.id),
        limits=controller_settings.thrust_limits(c, v.thrust_model.max_thrust_n),
        thrust_model=v.thrust_model,
        # The core's own-pose staleness gate and the supervisor's agree on when mocap is old.
        max_own_pose_age_s=cfg.supervisor.own_mocap_stale_s,
    )
    params.validate()
    return params


def failsafe_params(params: AgentParams) -> AgentParams:
    """The same agent with no objective terms: ψ = 0, the fail-safe law (own mocap lost)."""
    return dataclasses.replace(params, terms=())


def hover_thrust(params: AgentParams) -> float:
    """The collective thrust command (0..1) that holds the vehicle and its load share up, by the
    params' thrust model: what a take-off that stalls is commanding against."""
    return thrust_n_to_normalized(ForceLaw(params.force_law).lift_n, params.thrust_model)


def idle_setpoint(yaw_rad: float) -> tuple[Quat, float]:
    """Level at the configured heading, zero thrust: proof of life on the ground."""
    return quat.canonical(quat.from_yaw(yaw_rad)), 0.0


def final_guard(q_enu_flu: Quat, thrust: float, max_tilt_rad: float) -> tuple[Quat, float] | None:
    """The setpoint if it is safe to send (finite, unit, tilt within the limit, thrust in 0..1),
    else None (the caller sends nothing and says so)."""
    w, x, y, z = q_enu_flu
    # A sum of squares is finite exactly when every component is (NaN and inf propagate); a
    # finite thrust outside 0..1 is refused below, so the one sum checks both in range.
    norm_sq = w * w + x * x + y * y + z * z
    if not (isfinite(norm_sq + thrust) and 0.0 <= thrust <= 1.0):
        return None
    if abs(sqrt(norm_sq) - 1.0) > 1e-6:
        return None
    if quat.tilt_rad(q_enu_flu) > max_tilt_rad + 1e-6:
        return None
    return q_enu_flu, thrust

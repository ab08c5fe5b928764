"""Score a run against its scenario's success criteria → the `summary.json` content.

`summarize` scores a lockstep run; `flight_criteria` is the same scoring on plain arrays, so the
real-time SITL's truth log (`coop-fc demo`) is judged by the same rules.

Judged at the end of the cruise (the transport phase, once its last hold is over): the load's
horizontal position error and its speed, the spacing |Δy| of each configured pair and, when the
objective is a `formation`, each follower's distance from its place (the leader's position plus
the follower's offset); over the whole flight: the minimum distance between vehicles, the maximum
tilt and cable tension; during the cruise: how long any cable was slack. After a landing, the
load must rest on the floor.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from coop_fc.core.objective_catalogue import ObjectiveSpec
from sitl.lockstep import INNER_LOOP, RunResult, autopilot_settings_not_applied
from sitl.scenario import SuccessSection


def summarize(result: RunResult) -> dict[str, Any]:
    sc = result.scenario.scenario
    ok = sc.success
    a = result.trace.arrays()
    t, phase = a["t_s"], a["phase"]
    names = list(result.trace.names)
    cruise = phase == "transport"
    # A run cut off before the transport is judged at its last sample (and is not completed).
    end = int(np.flatnonzero(cruise)[-1]) if cruise.any() else len(t) - 1
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    criteria, spacing, formation = flight_criteria(ok, sc.controller.objective, names, a, end,
                                                   cruise, dt)
    criteria["mission_completed"] = {"value": result.completed, "limit": True, "op": "==",
                                     "ok": result.completed}
    landed = "landed" in result.phase_times_s
    if sc.mission.land:
        criteria["landed"] = {"value": landed, "limit": True, "op": "==", "ok": landed}
        rest = bool(a["load_on_ground"][-1])
        criteria["load_on_floor_at_end"] = {"value": rest, "limit": True, "op": "==", "ok": rest}
    success = all(c["ok"] for c in criteria.values())
    jerks = result.cable_jerks
    return {
        "scenario": sc.name,
        "success": success,
        "criteria": criteria,
        "spacing": spacing,
        "formation": formation,
        "load_final_enu_m": a["load_p"][-1].tolist(),
        "load_at_cruise_end_enu_m": a["load_p"][end].tolist(),
        "phase_start_s": result.phase_times_s,
        "duration_s": result.duration_s,
        "seed": sc.seed,
        "inner_loop": INNER_LOOP,
        "autopilot_settings_not_applied": autopilot_settings_not_applied(sc),
        "cable_models": [c.model for c in sc.cables],
        "cable_jerks": {
            "count": len(jerks),
            "max_impulse_n_s": max((j.impulse_n_s for j in jerks), default=0.0),
            "energy_lost_j": sum(j.energy_lost_j for j in jerks),
        },
    }


def flight_criteria(
    ok: SuccessSection, objective: ObjectiveSpec, names: Sequence[str],
    a: Mapping[str, np.ndarray], end: int, cruise: np.ndarray, dt_s: float,
) -> tuple[dict[str, dict[str, Any]], dict[str, dict[str, float]], dict[str, dict[str, Any]]]:
    """The flight-quality criteria, the spacing per pair and the formation's offsets per
    follower, from time series of any source.

    `objective` is the team's (the scenario's `controller.objective`): a `formation`'s followers
    are judged on their offsets (its `offsets_enu_m` must name vehicles of `names`). `a` holds
    `vehicle_p` [sample, vehicle, xyz] (ENU, m), `vehicle_tilt_rad` [sample, vehicle], `load_p`,
    `load_v` [sample, xyz] and, when the source has the cables' state, `slack` [sample, cable]
    and `tension_n` [sample, cable]; without them those two criteria are left out. `end` is the
    sample judged as the end of the cruise, `cruise` the cruise's sample mask, `dt_s` the sample
    period.
    """
    load_err = float(np.hypot(*(a["load_p"][end, :2] - np.array(ok.load_target_xy_m))))
    load_speed = float(np.linalg.norm(a["load_v"][end]))
    spacing = {}
    for lead, follow in ok.spacing_pairs:
        i, j = names.index(lead), names.index(follow)
        dy = abs(float(a["vehicle_p"][end, j, 1] - a["vehicle_p"][end, i, 1]))
        spacing[f"{lead}-{follow}"] = {"abs_dy_m": dy, "error_m": abs(dy - ok.spacing_m)}
    p = a["vehicle_p"]
    min_dist = math.inf
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            min_dist = min(min_dist, float(np.min(np.linalg.norm(p[:, i] - p[:, j], axis=1))))
    criteria: dict[str, dict[str, Any]] = {
        "load_position_error_m": _crit(load_err, ok.load_position_tol_m, "<="),
        "load_speed_at_end_m_s": _crit(load_speed, ok.rest_speed_m_s, "<="),
        "min_vehicle_distance_m": _crit(min_dist, ok.safety_distance_m, ">="),
    }
    if "slack" in a:
        slack_time = float(np.count_nonzero(a["slack"][cruise].any(axis=1)) * dt_s)
        criteria["cruise_slack_time_s"] = _crit(slack_time, ok.max_slack_time_s, "<=")
    criteria["max_tilt_rad"] = _crit(float(np.max(a["vehicle_tilt_rad"])), ok.max_tilt_rad, "<=")
    if "tension_n" in a:
        max_tension = float(np.max(a["tension_n"])) if a["tension_n"].size else 0.0
        criteria["max_tension_n"] = _crit(max_tension, ok.max_tension_n, "<=")
    for pair, value in spacing.items():
        criteria[f"spacing_error_m[{pair}]"] = _crit(value["error_m"], ok.spacing_tol_m, "<=")
    formation = _formation_offsets(objective, names, p[end])
    for pair, held in formation.items():
        criteria[f"offset_error_m[{pair}]"] = _crit(held["error_m"], ok.offset_tol_m, "<=")
    return criteria, spacing, formation


def _formation_offsets(
    objective: ObjectiveSpec, names: Sequence[str], p: np.ndarray
) -> dict[str, dict[str, Any]]:
    """Each formation follower's position relative to the leader, `p` [vehicle, xyz] (ENU, m),
    against its offset: per "leader-follower" the `offset_enu_m`, the `relative_enu_m` flown and
    `error_m`, the distance between the two (what the follower's OffsetFrom term drives to 0).
    Empty unless the objective is a `formation`: no other kind gives its followers an offset."""
    if objective.kind != "formation":
        return {}
    lead = p[names.index(objective.leader)]
    held = {}
    for follower, offset in sorted(objective.offsets_enu_m.items()):
        relative = p[names.index(follower)] - lead
        held[f"{objective.leader}-{follower}"] = {
            "offset_enu_m": list(offset), "relative_enu_m": relative.tolist(),
            "error_m": float(np.linalg.norm(relative - np.array(offset)))}
    return held


def criterion_text(crit: Mapping[str, Any]) -> str:
    """A criterion as `coop-fc sim` and `coop-fc demo` print it: its detail, or its value
    against its limit."""
    if "detail" in crit:
        return str(crit["detail"])
    value, limit = crit["value"], crit["limit"]
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in (value, limit)):
        return f"{value:.3f} (limit {crit['op']} {limit:g})"
    return f"{value} (limit {crit['op']} {limit})"


def _crit(value: float, limit: float, op: str) -> dict[str, Any]:
    ok = value <= limit if op == "<=" else value >= limit
    return {"value": value, "limit": limit, "op": op, "ok": bool(ok)}

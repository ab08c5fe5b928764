"""Score a run against its scenario's success criteria → the `summary.json` content.

`summarize` scores a lockstep run; `flight_criteria` is the same scoring on plain arrays, so the
real-time SITL's truth log (`coop-fc demo`) is judged by the same rules.

Judged at the end of the cruise (the transport phase, once its last hold is over): the load's
horizontal position error and its speed, and the spacing |Δy| of each configured pair; over the
whole flight: the minimum distance between vehicles, the maximum tilt and cable tension; during
the cruise: how long any cable was slack. After a landing, the load must rest on the floor.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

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
    criteria, spacing = flight_criteria(ok, names, a, end, cruise, dt)
    criteria["mission_completed"] = {"value": result.completed, "limit": True, "op": "==",
                                     "ok": result.completed}
    landed = "landed" in result.phase_times_s
    if sc.mission.land:
        criteria["landed"] = {"value": landed, "limit": True, "op": "==", "ok": landed}
        rest = bool(a["load_on_ground"][-1])
        criteria["load_on_floor_at_end"] = {"value": rest, "limit": True, "op": "==", "ok": rest}
    success = all(c["ok"] for c in criteria.values())
    return {
        "scenario": sc.name,
        "success": success,
        "criteria": criteria,
        "spacing": spacing,
        "load_final_enu_m": a["load_p"][-1].tolist(),
        "load_at_cruise_end_enu_m": a["load_p"][end].tolist(),
        "phase_start_s": result.phase_times_s,
        "duration_s": result.duration_s,
        "seed": sc.seed,
        "inner_loop": INNER_LOOP,
        "autopilot_settings_not_applied": autopilot_settings_not_applied(sc),
    }


def flight_criteria(
    ok: SuccessSection, names: Sequence[str], a: Mapping[str, np.ndarray], end: int,
    cruise: np.ndarray, dt_s: float,
) -> tuple[dict[str, dict[str, Any]], dict[str, dict[str, float]]]:
    """The flight-quality criteria and the spacing per pair, from time series of any source.

    `a` holds `vehicle_p` [sample, vehicle, xyz], `vehicle_tilt_rad` [sample, vehicle],
    `load_p`, `load_v` [sample, xyz] and, when the source has the cables' state, `slack`
    [sample, cable] and `tension_n` [sample, cable]; without them those two criteria are left
    out. `end` is the sample judged as the end of the cruise, `cruise` the cruise's sample mask,
    `dt_s` the sample period.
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
    return criteria, spacing


def _crit(value: float, limit: float, op: str) -> dict[str, Any]:
    ok = value <= limit if op == "<=" else value >= limit
    return {"value": value, "limit": limit, "op": op, "ok": bool(ok)}

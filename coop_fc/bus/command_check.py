"""Companion-side check of leader commands against the vehicle's limits (pure: values in, out).

A command is accepted only if it decodes with a known schema version, carries only finite numbers,
has a sequence number above the last one accepted from its sender, is fresh, and its targets lie
inside the geofence (an ENU box) within the step, speed and spacing limits. Anything else gives a
rejection with a code and a readable reason; a rejected command changes nothing, so nothing
rejected moves a vehicle.

Hold, land and abort are exempt from the age and the future-stamp checks: a delayed stop, or
one from a sender whose clock runs ahead, is still a stop (an operator whose clock is off must
still be able to land the team).

A goto, spacing or altitude is taken only from the operator holding the team's current lease
(`current_lease`: the first in order of the operators' leases that count, `lease_book`), so that
two operators cannot give the agents references that each applies in its own order; hold, land
and abort are taken from anyone (a safety pilot's second terminal must always be able to stop
the team).
"""

from __future__ import annotations

import math
from collections.abc import Collection, Iterable
from dataclasses import dataclass, field, replace
from typing import NamedTuple

from coop_fc.bus.schema import LeaderCommand, SchemaError, StatusEvent, decode_as
from coop_fc.bus.text import named, point
from coop_fc.core.checks import KeyedValueError, require_positive
from coop_fc.core.vec import Vec3, norm, sub

ACCEPTED = "accepted"
REJECTION_CODES: tuple[str, ...] = (
    "malformed", "unknown_version", "non_finite", "out_of_order", "stale", "future_stamp",
    "outside_geofence", "step_too_large", "speed_too_high", "out_of_range", "no_reference",
    "not_applicable", "unknown_agent", "not_flying", "teammate_absent", "another_operator",
    "no_lease",
)
# The objectives a `spacing` command changes (its d); the others have no spacing to set.
SPACING_OBJECTIVES = frozenset({"leader_follower"})
# The objectives whose followers have no altitude of their own: a formation's hold an offset
# from the leader, a passive formation's run ψ = 0.
NO_FOLLOWER_ALTITUDE_OBJECTIVES = {
    "formation": "a follower holds its offset from the leader",
    "passive_formation": "a follower has no objective (ψ = 0)",
}
SAFETY_KINDS = frozenset({"hold", "land", "abort"})
# The commands that set a reference for the flight; the others are stops.
REFERENCE_KINDS = frozenset({"goto", "spacing", "altitude"})
# The companion's phases from the landing on: no reference is flown any more (a landing is
# latched, and the terminal phases end the flight).
PAST_FLYING_PHASES = frozenset(
    {"landing", "disarming", "landed", "refused", "link_lost", "handed_back"}
)


class Lease(NamedTuple):
    """An operator's lease token: `sender`'s, at its place `taken_ns` in the team's order (ns:
    the UNIX time by its clock, or one past the latest lease it heard up when it joined, so
    that it ranks after every one of them: `ops.lease.place_after`). Leases order by that
    place, then by sender: the order of the fields."""

    taken_ns: int
    sender: str


def current_lease(leases: Iterable[Lease]) -> Lease | None:
    """The team's current lease: the first in order (a tie goes to the lower sender), None
    when no operator holds one. Every agent computes it alike from the tokens it sees, and an
    operator started later, placed after every lease up, never displaces it: an agent that has
    not yet heard a newcomer's token names the same holder as one that has."""
    return min(leases, default=None)


@dataclass(frozen=True)
class Geofence:
    """Axis-aligned box in the world frame (ENU, m) that every target must lie inside."""

    min_enu_m: Vec3
    max_enu_m: Vec3

    def validate(self) -> None:
        for i, (lo, hi) in enumerate(zip(self.min_enu_m, self.max_enu_m, strict=True)):
            if not lo < hi:
                raise KeyedValueError(f"max_enu_m[{i}]", f"{hi} must be above min_enu_m[{i}] "
                                      f"({lo}), the box's {'xyz'[i]} side")

    def contains(self, p: Vec3) -> bool:
        return all(lo <= v <= hi for v, lo, hi in zip(p, self.min_enu_m, self.max_enu_m,
                                                        strict=True))


@dataclass(frozen=True)
class CommandLimits:
    """What a companion accepts from the leader.

    `max_step_m` bounds the jump of a position, altitude or spacing reference in one command;
    `max_speed_mps` bounds a goto's requested transit speed; commands older than `max_age_s` (or
    stamped more than `max_future_s` ahead of the companion's clock) are refused.
    """

    geofence: Geofence
    max_step_m: float = 3.0
    max_speed_mps: float = 1.0
    min_spacing_m: float = 0.3
    max_spacing_m: float = 3.0
    max_age_s: float = 1.0
    max_future_s: float = 0.5

    def validate(self) -> None:
        require_positive(self, "max_step_m", "max_speed_mps", "min_spacing_m", "max_age_s")
        if self.max_future_s < 0.0:
            raise KeyedValueError("max_future_s", f"must be >= 0, got {self.max_future_s}")
        if not self.min_spacing_m < self.max_spacing_m:
            raise KeyedValueError("max_spacing_m", f"{self.max_spacing_m} must be above "
                                  f"min_spacing_m ({self.min_spacing_m})")


@dataclass(frozen=True)
class GateState:
    """What the check remembers: last accepted seq per sender and the references in force.

    `altitudes_m` maps agent id (or "*", every agent without an entry) to its altitude reference
    (ENU z, m); an accepted goto sets the leader's. A companion seeds the spacing and the "*"
    altitude with the team's configured spacing and take-off altitude, so every agent's gate
    starts from the same state.
    """

    last_seq: dict[str, int] = field(default_factory=dict)
    target_enu_m: Vec3 | None = None
    spacing_m: float | None = None
    altitudes_m: dict[str, float] = field(default_factory=dict)


def altitude_in_force(state: GateState, agent: str) -> float | None:
    """`agent`'s altitude reference (ENU z, m): its own entry, else the "*" one, else None."""
    return state.altitudes_m.get(agent, state.altitudes_m.get("*"))


@dataclass(frozen=True)
class Verdict:
    """Outcome of a check. `state` is the new gate state (unchanged when rejected)."""

    accepted: bool
    code: str
    reason: str
    command: LeaderCommand | None
    state: GateState
    seq: int | None = None
    sender: str | None = None


def check_payload(raw: bytes, state: GateState, limits: CommandLimits, *, now_s: float,
                  current_enu_m: Vec3 | None, leader_id: str,
                  objective_kind: str = "leader_follower",
                  members: Collection[str] | None = None,
                  phase: str | None = None,
                  absent_teammates: Collection[str] = (),
                  leases: Collection[Lease] | None = None) -> Verdict:
    """Decode a received payload and check it; a decoding fault is a rejection, not an error."""
    try:
        cmd = decode_as(LeaderCommand, raw)
    except SchemaError as e:
        return Verdict(False, e.code, str(e), None, state, e.seq, e.sender)
    return check_command(cmd, state, limits, now_s=now_s, current_enu_m=current_enu_m,
                         leader_id=leader_id, objective_kind=objective_kind, members=members,
                         phase=phase, absent_teammates=absent_teammates, leases=leases)


def check_command(cmd: LeaderCommand, state: GateState, limits: CommandLimits, *,
                  now_s: float, current_enu_m: Vec3 | None, leader_id: str,
                  objective_kind: str = "leader_follower",
                  members: Collection[str] | None = None,
                  phase: str | None = None,
                  absent_teammates: Collection[str] = (),
                  leases: Collection[Lease] | None = None) -> Verdict:
    """Accept or reject `cmd` at companion time `now_s` (s, same clock base as `stamp_s`).

    `leader_id` is the leader agent, whose position a goto commands; `current_enu_m` is where it
    is now (ENU m). A goto's step is measured from the previous accepted target (the first one
    from `current_enu_m`), with the leader's altitude in force as z when one is set.
    `objective_kind` is the team's objective: a spacing command for one without a spacing
    (`SPACING_OBJECTIVES`), or an altitude for a follower with no altitude of its own
    (`NO_FOLLOWER_ALTITUDE_OBJECTIVES`), would change nothing whatever its values, and is
    rejected as such before they are checked. `members` are the team's agent ids (None: not
    known): an altitude for any other agent (a misspelt id) would be taken by no one, and is
    rejected first. `phase` is the checking agent's (None: not known): from the landing on
    (`PAST_FLYING_PHASES`) a goto, spacing or altitude would not be flown, and is rejected as
    such; a stop is still taken. `absent_teammates` are the teammates not on the bus: they
    would not take a goto, spacing or altitude, which would then split the team (a companion
    started later flies from its configured references), and it is rejected as such.
    `leases` are the operators' lease tokens up (None: not known, no operator is checked): a
    goto, spacing or altitude from any sender but the current lease's holder is rejected first
    (whatever its values, that sender may not move the team).
    """
    fault = _not_holder(cmd, leases) or _unknown_agent(cmd, members) or _not_applicable(
        cmd, objective_kind, leader_id) or _past_flying(cmd, phase) or _team_absent(
        cmd, absent_teammates) or _first_fault(
        cmd, state, limits, now_s, current_enu_m, leader_id
    )
    if fault is not None:
        code, reason = fault
        return Verdict(False, code, reason, cmd, state, cmd.seq, cmd.sender)
    return Verdict(True, ACCEPTED, f"{cmd.kind} accepted", cmd, _apply(cmd, state, leader_id),
                   cmd.seq, cmd.sender)


def _not_holder(cmd: LeaderCommand,
                leases: Collection[Lease] | None) -> tuple[str, str] | None:
    if leases is None or cmd.kind not in REFERENCE_KINDS:
        return None
    holder = current_lease(leases)
    if holder is None:
        return "no_lease", (
            "no operator holds the team's lease: goto, spacing and altitude are taken only from "
            "the one that does (coop-fc leader and the mission runner hold it while they run): "
            f"send this {cmd.kind} from one; hold, land and abort are still taken"
        )
    if holder.sender == cmd.sender:
        return None
    return "another_operator", (
        f"operator {holder.sender!r} holds the team's lease: goto, spacing and altitude are "
        "taken from it alone, so that two operators' references never reach the agents in "
        f"different orders; send this {cmd.kind} from {holder.sender!r}, or once that operator "
        "has exited (the lease then passes to the earliest operator still running); hold, "
        "land and abort are still taken"
    )


def _unknown_agent(cmd: LeaderCommand,
                   members: Collection[str] | None) -> tuple[str, str] | None:
    if members is None:
        return None
    unknown = sorted(set(cmd.altitudes_m) - {*members, "*"})
    if not unknown:
        return None
    return "unknown_agent", (
        f"altitude for {', '.join(map(repr, unknown))}, not an agent of the team "
        f"({', '.join(map(repr, sorted(members)))}): no one would take it; nothing is changed"
    )


def _past_flying(cmd: LeaderCommand, phase: str | None) -> tuple[str, str] | None:
    if phase not in PAST_FLYING_PHASES or cmd.kind not in REFERENCE_KINDS:
        return None
    return "not_flying", (
        f"in phase {phase}, past flying: this {cmd.kind} would not be flown (hold, land and "
        "abort are still taken)"
    )


def _team_absent(cmd: LeaderCommand, absent: Collection[str]) -> tuple[str, str] | None:
    if not absent or cmd.kind not in REFERENCE_KINDS:
        return None
    return "teammate_absent", (
        f"{named('teammate', [repr(n) for n in sorted(absent)])} not on the bus: this {cmd.kind}, "
        "taken by only part of the team, would split it (start every companion first; hold, "
        "land and abort are still taken)"
    )


def _not_applicable(cmd: LeaderCommand, objective_kind: str,
                    leader_id: str) -> tuple[str, str] | None:
    if cmd.kind == "spacing" and objective_kind not in SPACING_OBJECTIVES:
        return "not_applicable", (
            f"the team flies the {objective_kind} objective, which has no spacing to set "
            "(spacing commands change leader_follower's d): nothing would change"
        )
    why = NO_FOLLOWER_ALTITUDE_OBJECTIVES.get(objective_kind)
    followers = sorted(set(cmd.altitudes_m) - {leader_id, "*"})
    if cmd.kind == "altitude" and why is not None and followers:
        return "not_applicable", (
            f"altitude for {', '.join(map(repr, followers))}: in the {objective_kind} objective "
            f"{why}, not an altitude of its own (set the leader's, {leader_id!r}, or every "
            "agent's, '*')"
        )
    return None


def verdict_event(verdict: Verdict, *, source: str, seq: int, stamp_s: float) -> StatusEvent:
    """The status event a companion publishes for a verdict."""
    return StatusEvent(
        source=source, seq=seq, stamp_s=stamp_s,
        kind="command_accepted" if verdict.accepted else "command_rejected",
        code=verdict.code, reason=verdict.reason,
        command_seq=verdict.seq, command_sender=verdict.sender,
    )


def _first_fault(cmd: LeaderCommand, state: GateState, limits: CommandLimits, now_s: float,
                 current_enu_m: Vec3 | None, leader_id: str) -> tuple[str, str] | None:
    numbers = [cmd.stamp_s, *(cmd.target_enu_m or ()), *cmd.altitudes_m.values()]
    numbers += [v for v in (cmd.speed_mps, cmd.spacing_m) if v is not None]
    if not all(math.isfinite(v) for v in numbers):
        return "non_finite", f"{cmd.kind} command has a non-finite value"
    last = state.last_seq.get(cmd.sender)
    if last is not None and cmd.seq <= last:
        return "out_of_order", (f"seq {cmd.seq} from '{cmd.sender}' is not after the last "
                                f"accepted seq {last}")
    age_s = now_s - cmd.stamp_s
    if age_s > limits.max_age_s and cmd.kind not in SAFETY_KINDS:
        return "stale", (f"command is {age_s:.3f} s old (limit {limits.max_age_s} s): a sender's "
                         "clock behind ours or a slow network; check clock sync")
    if -age_s > limits.max_future_s and cmd.kind not in SAFETY_KINDS:
        return "future_stamp", (f"command is stamped {-age_s:.3f} s in the future "
                                f"(limit {limits.max_future_s} s): check clock sync")
    if cmd.kind == "goto":
        return _goto_fault(cmd, state, limits, current_enu_m, leader_id)
    if cmd.kind == "spacing":
        return _spacing_fault(cmd, state, limits)
    if cmd.kind == "altitude":
        return _altitude_fault(cmd, state, limits, current_enu_m)
    return None


def _goto_fault(cmd: LeaderCommand, state: GateState, limits: CommandLimits,
                current_enu_m: Vec3 | None, leader_id: str) -> tuple[str, str] | None:
    target = cmd.target_enu_m
    assert target is not None  # LeaderCommand.validate guarantees it for goto
    fence = limits.geofence
    if not fence.contains(target):
        return "outside_geofence", (f"target {point(target)} m is outside the geofence "
                                    f"{point(fence.min_enu_m)}..{point(fence.max_enu_m)} m")
    origin = state.target_enu_m or current_enu_m
    if origin is None:
        return "no_reference", "no current position or previous target to measure the step from"
    z = altitude_in_force(state, leader_id)
    step_m = norm(sub(target, origin if z is None else (origin[0], origin[1], z)))
    if step_m > limits.max_step_m:
        return "step_too_large", (f"target is {step_m:.2f} m from the current reference "
                                  f"(limit {limits.max_step_m} m)")
    if cmd.speed_mps is not None and not 0.0 < cmd.speed_mps <= limits.max_speed_mps:
        return "speed_too_high", (f"speed {cmd.speed_mps} m/s is outside (0, "
                                  f"{limits.max_speed_mps}] m/s")
    return None


def _spacing_fault(cmd: LeaderCommand, state: GateState,
                   limits: CommandLimits) -> tuple[str, str] | None:
    d = cmd.spacing_m
    assert d is not None
    if not limits.min_spacing_m <= d <= limits.max_spacing_m:
        return "out_of_range", (f"spacing {d} m is outside [{limits.min_spacing_m}, "
                                f"{limits.max_spacing_m}] m")
    if state.spacing_m is not None and abs(d - state.spacing_m) > limits.max_step_m:
        return "step_too_large", (f"spacing changes by {abs(d - state.spacing_m):.2f} m "
                                  f"(limit {limits.max_step_m} m)")
    return None


def _altitude_fault(cmd: LeaderCommand, state: GateState, limits: CommandLimits,
                    current_enu_m: Vec3 | None) -> tuple[str, str] | None:
    z_lo, z_hi = limits.geofence.min_enu_m[2], limits.geofence.max_enu_m[2]
    origin = state.target_enu_m or current_enu_m
    fallback = () if origin is None else (origin[2],)
    for agent, z in cmd.altitudes_m.items():
        if not z_lo <= z <= z_hi:
            return "outside_geofence", (f"altitude {z} m for '{agent}' is outside the geofence "
                                        f"[{z_lo}, {z_hi}] m")
        if agent == "*":  # every agent's: measured from each altitude in force
            previous = tuple(state.altitudes_m.values()) or fallback
        else:
            own = altitude_in_force(state, agent)
            previous = fallback if own is None else (own,)
        if not previous:
            return "no_reference", f"no current altitude to measure the step for '{agent}' from"
        change = max(abs(z - p) for p in previous)
        if change > limits.max_step_m:
            return "step_too_large", (f"altitude for '{agent}' changes by {change:.2f}"
                                      f" m (limit {limits.max_step_m} m)")
    return None


def _apply(cmd: LeaderCommand, state: GateState, leader_id: str) -> GateState:
    last_seq = {**state.last_seq, cmd.sender: cmd.seq}
    if cmd.kind == "goto" and cmd.target_enu_m is not None:
        altitudes = {**state.altitudes_m, leader_id: cmd.target_enu_m[2]}
        return replace(state, last_seq=last_seq, target_enu_m=cmd.target_enu_m,
                       altitudes_m=altitudes)
    if cmd.kind == "spacing":
        return replace(state, last_seq=last_seq, spacing_m=cmd.spacing_m)
    if cmd.kind == "altitude":
        merged = {**state.altitudes_m, **cmd.altitudes_m}
        if "*" in cmd.altitudes_m:
            merged = dict(cmd.altitudes_m)
        return replace(state, last_seq=last_seq, altitudes_m=merged)
    if cmd.kind == "hold":  # the goto ends where the reference is: the next step counts from there
        return replace(state, last_seq=last_seq, target_enu_m=None)
    return replace(state, last_seq=last_seq)

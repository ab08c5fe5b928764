"""Each rejection class of the companion's command check, and what acceptance changes."""

from __future__ import annotations

import contextlib
import json
from dataclasses import fields, replace
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coop_fc.bus.command_check import (
    REJECTION_CODES,
    CommandLimits,
    GateState,
    Geofence,
    Lease,
    Verdict,
    check_command,
    check_payload,
    current_lease,
    verdict_event,
)
from coop_fc.bus.schema import (
    AgentState,
    CommandKind,
    LeaderCommand,
    SchemaError,
    StatusEvent,
    decode,
    encode,
)
from coop_fc.core.vec import Vec3

LIMITS = CommandLimits(
    geofence=Geofence(min_enu_m=(-3.0, -3.0, 0.0), max_enu_m=(3.0, 3.0, 2.5)),
    max_step_m=1.4, max_speed_mps=0.8, min_spacing_m=0.5, max_spacing_m=2.0,
    max_age_s=1.0, max_future_s=0.2,
)
NOW = 1000.0
HERE = (0.0, 0.0, 1.0)
LEADER = "leader"


def goto(target: tuple[float, float, float], seq: int = 1, stamp: float = NOW, **kw: Any,
         ) -> LeaderCommand:
    return LeaderCommand("goto", seq, stamp, "op", target_enu_m=target, **kw)


def check(cmd: LeaderCommand, state: GateState | None = None,
          here: Vec3 | None = HERE) -> Verdict:
    return check_command(cmd, state or GateState(), LIMITS, now_s=NOW,
                         current_enu_m=here, leader_id=LEADER)


def check_raw(raw: bytes) -> Verdict:
    return check_payload(raw, GateState(), LIMITS, now_s=NOW, current_enu_m=HERE,
                         leader_id=LEADER)


def test_a_valid_goto_is_accepted_and_becomes_the_reference() -> None:
    v = check(goto((1.0, 0.5, 1.2), speed_mps=0.5))
    assert v.accepted and v.code == "accepted"
    assert v.state.target_enu_m == (1.0, 0.5, 1.2)
    assert v.state.altitudes_m == {LEADER: 1.2}
    assert v.state.last_seq == {"op": 1}


@pytest.mark.parametrize(
    ("cmd", "code", "text"),
    [
        (goto((float("nan"), 0.0, 1.0)), "non_finite", "non-finite"),
        (LeaderCommand("spacing", 1, NOW, "op", spacing_m=float("inf")), "non_finite",
         "non-finite"),
        (goto((0.0, 4.0, 1.0)), "outside_geofence", "outside the geofence"),
        (goto((0.0, 0.0, -0.1)), "outside_geofence", "outside the geofence"),
        (LeaderCommand("altitude", 1, NOW, "op", altitudes_m={"2": 3.0}), "outside_geofence",
         "altitude 3.0 m for '2'"),
        (goto((1.5, 1.5, 1.0)), "step_too_large", "2.12 m from the current reference"),
        (LeaderCommand("altitude", 1, NOW, "op", altitudes_m={"*": 2.5}), "step_too_large",
         "changes by 1.50"),
        (goto((0.5, 0.0, 1.0), speed_mps=2.0), "speed_too_high", "speed 2.0 m/s"),
        (goto((0.5, 0.0, 1.0), speed_mps=0.0), "speed_too_high", "outside (0, 0.8]"),
        (LeaderCommand("spacing", 1, NOW, "op", spacing_m=0.2), "out_of_range",
         "spacing 0.2 m is outside [0.5, 2.0] m"),
        (LeaderCommand("spacing", 1, NOW, "op", spacing_m=0.0), "out_of_range",
         "spacing 0.0 m is outside [0.5, 2.0] m"),
        (goto((0.5, 0.0, 1.0), stamp=NOW - 1.5), "stale",
         "1.500 s old (limit 1.0 s): a sender's clock behind ours or a slow network; check clock "
         "sync"),
        (goto((0.5, 0.0, 1.0), stamp=NOW + 0.5), "future_stamp", "in the future"),
    ],
)
def test_each_fault_is_rejected_with_its_code(cmd: LeaderCommand, code: str, text: str) -> None:
    v = check(cmd)
    assert code in REJECTION_CODES
    assert not v.accepted and v.code == code
    assert text in v.reason
    assert v.state == GateState()


@pytest.mark.parametrize("kind", ["hold", "land", "abort"])
@pytest.mark.parametrize("stamp", [NOW - 30.0, NOW + 30.0], ids=["delayed", "clock_ahead"])
def test_a_stop_is_taken_whatever_its_stamp(kind: CommandKind, stamp: float) -> None:
    v = check(LeaderCommand(kind, 1, stamp, "op"))
    assert v.accepted, v.reason
    # its sequence number still counts: a replayed stop is no new command
    again = check(LeaderCommand(kind, 1, stamp, "op"), v.state)
    assert again.code == "out_of_order"


def test_out_of_order_and_repeated_sequence_numbers_are_rejected() -> None:
    state = check(goto((0.5, 0.0, 1.0), seq=5)).state
    for seq in (5, 4):
        v = check(goto((0.6, 0.0, 1.0), seq=seq), state)
        assert v.code == "out_of_order"
        assert "is not after the last accepted seq 5" in v.reason
    # another sender has its own sequence
    other = LeaderCommand("goto", 1, NOW, "mission", target_enu_m=(0.6, 0.0, 1.0))
    assert check(other, state).accepted


def test_step_is_measured_from_the_previous_target() -> None:
    state = check(goto((1.0, 0.0, 1.0))).state
    assert check(goto((2.4, 0.0, 1.0), seq=2), state).accepted
    v = check(goto((-1.0, 0.0, 1.0), seq=2), state)
    assert v.code == "step_too_large"


def test_after_a_hold_the_next_step_is_measured_from_where_the_reference_stopped() -> None:
    """A hold stops the leader's reference on its way to the goto's target: a step measured from
    that target could take the team twice `max_step_m` from where it holds."""
    state = check(goto((1.4, 0.0, 1.0))).state
    held_at = (0.5, 0.0, 1.0)  # the reference when the hold came
    hold = check(LeaderCommand("hold", 2, NOW, "op"), state, held_at)
    state = hold.state
    assert state.target_enu_m is None
    far = check(goto((0.5, 1.5, 1.0), seq=3), state, held_at)  # 1.75 m from the old target
    assert far.code == "step_too_large"
    assert "1.50 m from the current reference" in far.reason
    near = check(goto((-0.5, 0.0, 1.0), seq=3), state, held_at)  # 1.9 m from the old target
    assert near.accepted


@pytest.mark.parametrize(
    ("in_force", "z", "accepted"),
    [
        ({"leader": 1.0, "2": 2.5}, 1.0, False),  # 2 would drop 1.5 m
        ({"leader": 1.0, "2": 2.5}, 1.8, True),
        ({"*": 1.0, "2": 2.5}, 1.0, False),  # an earlier "*" and an agent's own
        ({"*": 2.5}, 1.0, False),
    ],
)
def test_an_altitude_for_all_is_measured_from_every_altitude_in_force(
    in_force: dict[str, float], z: float, accepted: bool,
) -> None:
    cmd = LeaderCommand("altitude", 1, NOW, "op", altitudes_m={"*": z})
    v = check(cmd, GateState(altitudes_m=in_force))
    assert v.accepted == accepted
    if not accepted:
        assert "altitude for '*' changes by 1.50 m" in v.reason


def test_a_goto_is_measured_from_the_leaders_altitude_in_force() -> None:
    state = check(goto((1.0, 0.0, 1.0))).state
    raised = check(LeaderCommand("altitude", 2, NOW, "op", altitudes_m={LEADER: 2.4}), state)
    state = raised.state
    v = check(goto((1.0, 0.0, 0.9), seq=3), state)  # 0.1 m from the target, 1.5 m below 2.4
    assert v.code == "step_too_large"
    assert "1.50 m from the current reference" in v.reason
    assert check(goto((1.0, 0.0, 1.6), seq=3), state).accepted
    # another agent's altitude, or one for all overridden by the leader's, does not count
    for in_force in ({"2": 2.4}, {"*": 2.4, LEADER: 1.0}):
        v = check(goto((1.0, 0.0, 0.9), seq=3), replace(state, altitudes_m=in_force))
        assert v.accepted, in_force


def test_an_altitude_for_the_leader_is_measured_from_the_last_goto() -> None:
    state = GateState(altitudes_m={LEADER: 1.0})
    state = check(goto((0.0, 0.0, 2.2)), state).state
    assert state.altitudes_m == {LEADER: 2.2}
    v = check(LeaderCommand("altitude", 2, NOW, "op", altitudes_m={LEADER: 0.7}), state)
    assert v.code == "step_too_large"
    assert "changes by 1.50 m" in v.reason
    v = check(LeaderCommand("altitude", 2, NOW, "op", altitudes_m={"*": 0.7}), state)
    assert v.code == "step_too_large"


def test_without_any_reference_a_goto_is_rejected() -> None:
    v = check(goto((0.5, 0.0, 1.0)), here=None)
    assert v.code == "no_reference"


def test_safety_commands_are_never_refused_for_age() -> None:
    for kind in ("hold", "land", "abort"):
        v = check(LeaderCommand(kind, 1, NOW - 30.0, "op"))
        assert v.accepted, kind


def test_unknown_version_and_malformed_payloads_are_rejections() -> None:
    data = json.loads(encode(goto((0.5, 0.0, 1.0), seq=3)))
    data["schema_version"] = 9
    v = check_raw(json.dumps(data).encode())
    assert v.code == "unknown_version" and v.seq == 3 and v.sender == "op"
    v = check_raw(b"{}")
    assert v.code == "unknown_version"
    v = check_raw(b"not json")
    assert v.code == "malformed" and not v.accepted


def test_verdict_event_carries_the_reason() -> None:
    v = check(goto((0.0, 9.0, 1.0), seq=12))
    e = verdict_event(v, source="1", seq=3, stamp_s=NOW)
    assert (e.kind, e.code, e.command_seq, e.command_sender) == (
        "command_rejected", "outside_geofence", 12, "op")
    assert "outside the geofence" in e.reason


def test_limits_validate() -> None:
    with pytest.raises(ValueError,
                       match=r"max_enu_m\[1\]: 1\.0 must be above min_enu_m\[1\] \(1\.0\)"):
        Geofence((0.0, 1.0, 0.0), (1.0, 1.0, 1.0)).validate()
    with pytest.raises(ValueError, match="max_step_m: must be positive and finite"):
        CommandLimits(LIMITS.geofence, max_step_m=0.0).validate()


def _json_values() -> st.SearchStrategy[object]:
    scalars = (
        st.none() | st.booleans() | st.integers() | st.integers(2**1020, 2**1100) | st.floats()
        | st.text(max_size=8)
    )
    return st.recursive(
        scalars,
        lambda inner: st.lists(inner, max_size=4)
        | st.dictionaries(st.text(max_size=8), inner, max_size=4),
        max_leaves=12,
    )


_FIELDS = st.sampled_from([
    "type", "schema_version", "kind", "seq", "stamp_s", "sender", "target_enu_m", "speed_mps",
    "spacing_m", "altitudes_m",
])


def _command_like(fields: dict[str, object]) -> bytes:
    base: dict[str, object] = {
        "type": "leader_command", "schema_version": 1, "kind": "goto", "seq": 1,
        "stamp_s": NOW, "sender": "op", "target_enu_m": [1.0, 0.0, 1.0],
    }
    return json.dumps({**base, **fields}, allow_nan=True).encode()


@pytest.mark.parametrize(
    ("raw", "code"),
    [
        (_command_like({}).replace(b"[1.0,", b"[1" + b"0" * 400 + b","), "non_finite"),
        (b"1" * 5000, "malformed"),  # more digits than Python converts
        (b"[" * 5000 + b"]" * 5000, "malformed"),  # nested beyond the parser's recursion
        (_command_like({"sender": "x" * 9000}), "malformed"),  # beyond MAX_PAYLOAD_BYTES
    ],
    ids=["integer-beyond-float", "long-integer", "deep-nesting", "oversized"],
)
def test_a_hostile_payload_is_a_rejection_not_an_exception(raw: bytes, code: str) -> None:
    v = check_raw(raw)
    assert not v.accepted and v.code == code and v.command is None


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(["agent_state", "status_event"]),
       st.dictionaries(
           st.sampled_from([f.name for c in (AgentState, StatusEvent) for f in fields(c)]),
           _json_values(), max_size=8,
       ))
def test_no_state_or_status_payload_makes_decoding_raise(kind: str, values: dict[str, object]):
    raw = json.dumps({"type": kind, "schema_version": 1, **values}, allow_nan=True).encode()
    with contextlib.suppress(SchemaError):
        decode(raw)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=64) | st.dictionaries(_FIELDS | st.text(max_size=6), _json_values(),
                                                max_size=4).map(_command_like))
def test_no_payload_makes_the_check_raise(raw: bytes) -> None:
    v = check_raw(raw)
    assert v.accepted == (v.code == "accepted")


def test_a_spacing_for_an_objective_without_one_is_rejected_not_accepted() -> None:
    spacing = LeaderCommand("spacing", 1, NOW, "op", spacing_m=1.2)
    assert check(spacing).accepted
    v = check_command(spacing, GateState(spacing_m=1.0), LIMITS, now_s=NOW, current_enu_m=HERE,
                      leader_id=LEADER, objective_kind="formation")
    assert not v.accepted and v.code == "not_applicable"
    assert "formation objective, which has no spacing to set" in v.reason
    assert v.state == GateState(spacing_m=1.0)  # left as it was


def test_a_formation_follower_altitude_is_rejected_the_leaders_and_every_agents_accepted(
) -> None:
    def formation(altitudes: dict[str, float]) -> Verdict:
        return check_command(LeaderCommand("altitude", 1, NOW, "op", altitudes_m=altitudes),
                             GateState(), LIMITS, now_s=NOW, current_enu_m=HERE,
                             leader_id=LEADER, objective_kind="formation")

    v = formation({"left": 1.2, LEADER: 1.2})
    assert not v.accepted and v.code == "not_applicable"
    assert "altitude for 'left': in the formation objective a follower holds its offset" in (
        v.reason)
    assert formation({LEADER: 1.2}).accepted
    assert formation({"*": 1.2}).accepted


def test_a_command_that_would_change_nothing_is_rejected_so_whatever_its_values() -> None:
    # A spacing outside its limits to a formation, a passive formation's follower altitude.
    def verdict(cmd: LeaderCommand, kind: str) -> Verdict:
        return check_command(cmd, GateState(), LIMITS, now_s=NOW, current_enu_m=HERE,
                             leader_id=LEADER, objective_kind=kind)

    v = verdict(LeaderCommand("spacing", 1, NOW, "op", spacing_m=0.1), "formation")
    assert not v.accepted and v.code == "not_applicable"
    v = verdict(LeaderCommand("altitude", 1, NOW, "op", altitudes_m={"2": 1.2}),
                "passive_formation")
    assert not v.accepted and v.code == "not_applicable"
    assert "in the passive_formation objective a follower has no objective (ψ = 0)" in v.reason


def test_an_altitude_for_an_agent_not_in_the_team_is_rejected_not_taken_by_no_one() -> None:
    def verdict(altitudes: dict[str, float]) -> Verdict:
        return check_command(LeaderCommand("altitude", 1, NOW, "op", altitudes_m=altitudes),
                             GateState(altitudes_m={"*": 1.0}), LIMITS, now_s=NOW,
                             current_enu_m=HERE, leader_id=LEADER,
                             members=(LEADER, "follower"))

    v = verdict({LEADER: 1.2, "folower": 1.1})  # misspelt: accepted, it changed nothing
    assert not v.accepted and v.code == "unknown_agent"
    assert v.reason == ("altitude for 'folower', not an agent of the team ('follower', "
                        "'leader'): no one would take it; nothing is changed")
    assert v.state == GateState(altitudes_m={"*": 1.0})  # the leader's part not taken either
    assert verdict({LEADER: 1.2, "follower": 1.1}).accepted
    assert verdict({"*": 1.2}).accepted


@pytest.mark.parametrize("phase", ["landing", "disarming", "landed", "handed_back"])
def test_from_the_landing_on_a_reference_is_rejected_and_a_stop_still_taken(phase: str) -> None:
    def verdict(cmd: LeaderCommand, phase: str | None) -> Verdict:
        return check_command(cmd, GateState(spacing_m=1.0, altitudes_m={"*": 1.0}), LIMITS,
                             now_s=NOW, current_enu_m=HERE, leader_id=LEADER, phase=phase)

    for ref in (goto((0.5, 0.0, 1.0)), LeaderCommand("spacing", 1, NOW, "op", spacing_m=1.2),
                LeaderCommand("altitude", 1, NOW, "op", altitudes_m={"*": 1.2})):
        v = verdict(ref, phase)
        assert not v.accepted and v.code == "not_flying", ref.kind
        assert v.reason == (f"in phase {phase}, past flying: this {ref.kind} would not be flown "
                            "(hold, land and abort are still taken)")
        assert v.state == GateState(spacing_m=1.0, altitudes_m={"*": 1.0})
        assert verdict(ref, "active").accepted and verdict(ref, "streaming").accepted
    for kind in ("hold", "land", "abort"):
        assert verdict(LeaderCommand(kind, 1, NOW, "op"), phase).accepted


def test_a_reference_while_a_teammate_is_off_the_bus_is_rejected_and_a_stop_taken() -> None:
    def verdict(cmd: LeaderCommand, absent: tuple[str, ...]) -> Verdict:
        return check_command(cmd, GateState(spacing_m=1.0, altitudes_m={"*": 1.0}), LIMITS,
                             now_s=NOW, current_enu_m=HERE, leader_id=LEADER,
                             absent_teammates=absent)

    v = verdict(LeaderCommand("altitude", 1, NOW, "op", altitudes_m={"*": 1.2}), ("follower",))
    assert not v.accepted and v.code == "teammate_absent"
    assert v.reason == ("teammate 'follower' not on the bus: this altitude, taken by only part "
                        "of the team, would split it (start every companion first; hold, land "
                        "and abort are still taken)")
    assert v.state == GateState(spacing_m=1.0, altitudes_m={"*": 1.0})
    assert not verdict(goto((0.5, 0.0, 1.0)), ("follower",)).accepted
    assert verdict(goto((0.5, 0.0, 1.0)), ()).accepted
    for kind in ("hold", "land", "abort"):
        assert verdict(LeaderCommand(kind, 1, NOW, "op"), ("follower",)).accepted
    v = verdict(goto((0.5, 0.0, 1.0)), ("right", "follower"))
    assert v.reason.startswith("teammates 'follower', 'right' not on the bus: this goto, ")


def test_the_phases_past_flying_are_the_supervisors_landing_and_after() -> None:
    """The bus names the companion's phases as strings: they must stay the supervisor's."""
    from coop_fc.app.supervisor import TERMINAL, Phase
    from coop_fc.bus.command_check import PAST_FLYING_PHASES

    assert {str(p) for p in (Phase.LANDING, Phase.DISARMING, *TERMINAL)} == PAST_FLYING_PHASES


MOTIONS = (goto((0.5, 0.0, 1.0)), LeaderCommand("spacing", 1, NOW, "op", spacing_m=1.2),
           LeaderCommand("altitude", 1, NOW, "op", altitudes_m={"*": 1.2}))


def by_lease(cmd: LeaderCommand, leases: tuple[Lease, ...]) -> Verdict:
    return check_command(cmd, GateState(spacing_m=1.0, altitudes_m={"*": 1.0}), LIMITS,
                         now_s=NOW, current_enu_m=HERE, leader_id=LEADER, leases=leases)


def test_the_current_lease_is_the_earliest_taken_a_tie_to_the_lower_sender() -> None:
    a, b = Lease(100, "b-host"), Lease(200, "a-host")
    assert current_lease([b, a]) == a and current_lease([a, b]) == a
    assert current_lease([Lease(100, "z"), Lease(100, "y")]) == Lease(100, "y")
    assert current_lease([]) is None


def test_a_reference_from_an_operator_not_holding_the_lease_is_rejected_naming_the_holder(
) -> None:
    # two operators' references once reached the agents in different orders: one applied the
    # altitude of A then B's, another B's then A's, and they flew apart under one load
    leases = (Lease(100, "op"), Lease(200, "other"))
    for ref in MOTIONS:
        mine = by_lease(ref, leases)
        assert mine.accepted, mine.reason
        theirs = by_lease(replace(ref, sender="other"), leases)
        assert not theirs.accepted and theirs.code == "another_operator", ref.kind
        assert theirs.reason == (
            "operator 'op' holds the team's lease: goto, spacing and altitude are taken from it "
            "alone, so that two operators' references never reach the agents in different "
            f"orders; send this {ref.kind} from 'op', or once that operator has exited (the "
            "lease then passes to the earliest operator still running); hold, land and abort "
            "are still taken")
        assert theirs.state == GateState(spacing_m=1.0, altitudes_m={"*": 1.0})
        assert by_lease(replace(ref, sender="other"), leases[1:]).accepted  # "op" has exited
    assert "another_operator" in REJECTION_CODES and "no_lease" in REJECTION_CODES


def test_the_lease_is_checked_before_the_commands_values() -> None:
    # whatever it says, a non-holder's reference would not be taken
    far = replace(goto((0.0, 9.0, 1.0)), sender="other")
    assert by_lease(far, (Lease(100, "op"), Lease(200, "other"))).code == "another_operator"


def test_a_reference_when_no_operator_holds_a_lease_is_rejected() -> None:
    v = by_lease(MOTIONS[2], ())
    assert not v.accepted and v.code == "no_lease"
    assert v.reason == (
        "no operator holds the team's lease: goto, spacing and altitude are taken only from the "
        "one that does (coop-fc leader and the mission runner hold it while they run): send "
        "this altitude from one; hold, land and abort are still taken")


@pytest.mark.parametrize("kind", ["hold", "land", "abort"])
def test_a_stop_is_taken_from_any_operator_lease_or_none(kind: CommandKind) -> None:
    stop = LeaderCommand(kind, 1, NOW, "other")
    for leases in ((Lease(100, "op"), Lease(200, "other")), (Lease(100, "op"),), ()):
        assert by_lease(stop, leases).accepted, leases

"""Step completion rules (pure) and the operator's command grammar."""

from __future__ import annotations

import pytest

from coop_fc.bus.schema import AgentState
from coop_fc.ops.leader import parse_command
from coop_fc.ops.mission import MissionStep
from coop_fc.ops.step_watch import StepWatch


def state(agent: str, pos: tuple[float, float, float], mode: str = "active") -> AgentState:
    return AgentState(agent, 1, 0.0, "leader", mode, "ok", pos, (0.0, 0.0, 0.0), (0.0, 0.0, 9.8))


def watch(step: MissionStep) -> StepWatch:
    return StepWatch(step, leader_id="1", agents=("1", "2"), started_s=0.0)


def test_goto_needs_the_leader_inside_tolerance_for_the_hold_time() -> None:
    w = watch(MissionStep("goto", target_enu_m=(0.0, 1.0, 1.5), tolerance_m=0.1, hold_s=1.0,
                          timeout_s=5.0))
    far = {"1": state("1", (0.0, 0.5, 1.5))}
    near = {"1": state("1", (0.0, 0.95, 1.5))}
    s = w.update(far, 0.1)
    assert s.outcome == "pending" and s.error_m == pytest.approx(0.5)
    assert w.update(near, 0.5).outcome == "pending"
    assert w.update(far, 0.9).outcome == "pending"      # left the tolerance: timer restarts
    assert w.update(near, 1.0).outcome == "pending"
    assert w.update(near, 1.9).outcome == "pending"
    assert w.update(near, 2.0).outcome == "done"


def test_goto_times_out_with_the_distance_in_the_reason() -> None:
    w = watch(MissionStep("goto", target_enu_m=(0.0, 1.0, 1.5), timeout_s=3.0, hold_s=1.0))
    s = w.update({"1": state("1", (0.0, -1.0, 1.5))}, 3.5)
    assert s.outcome == "timeout"
    assert "goto not complete within 3.0 s: leader '1' 2.00 m from the target" in s.detail


def test_a_timeout_inside_the_tolerance_says_the_hold_was_not_met() -> None:
    # Inside the tolerance when the time is up, only not for hold_s yet: the reason says so,
    # not just a distance within the tolerance, which reads as a goto that arrived.
    w = watch(MissionStep("goto", target_enu_m=(0.0, 1.0, 1.5), tolerance_m=0.1, hold_s=1.0,
                          timeout_s=3.0))
    near = {"1": state("1", (0.0, 0.98, 1.5))}
    assert w.update({"1": state("1", (0.0, 0.5, 1.5))}, 2.0).outcome == "pending"
    assert w.update(near, 2.6).outcome == "pending"
    s = w.update(near, 3.1)
    assert s.outcome == "timeout"
    assert s.detail == (
        "goto not complete within 3.0 s: leader '1' 0.02 m from the target (tolerance 0.1 m), "
        "inside it for 0.5 s of the step's hold_s 1.0 s"
    )
    a = watch(MissionStep("altitude", altitudes_m={"*": 1.5}, tolerance_m=0.1, hold_s=2.0,
                          timeout_s=3.0))
    level = {"1": state("1", (0, 0, 1.5)), "2": state("2", (0, 1, 1.45))}
    assert a.update(level, 2.0).outcome == "pending"
    assert a.update(level, 3.5).detail.endswith(
        "(tolerance 0.1 m), inside it for 1.5 s of the step's hold_s 2.0 s")


def test_a_timeout_outside_the_tolerance_says_the_distance_alone() -> None:
    w = watch(MissionStep("goto", target_enu_m=(0.0, 1.0, 1.5), tolerance_m=0.1, hold_s=1.0,
                          timeout_s=3.0))
    assert w.update({"1": state("1", (0.0, 0.98, 1.5))}, 2.5).outcome == "pending"
    s = w.update({"1": state("1", (0.0, 0.5, 1.5))}, 3.1)
    assert s.detail == ("goto not complete within 3.0 s: leader '1' 0.50 m from the target "
                        "(tolerance 0.1 m)")


def test_altitude_checks_every_named_agent() -> None:
    w = watch(MissionStep("altitude", altitudes_m={"1": 1.5, "2": 1.3}, hold_s=0.0,
                          tolerance_m=0.1))
    s = w.update({"1": state("1", (0, 0, 1.5)), "2": state("2", (0, 1, 1.0))}, 0.1)
    assert s.outcome == "pending" and "agent '2' 0.30 m off" in s.detail
    s = w.update({"1": state("1", (0, 0, 1.5)), "2": state("2", (0, 1, 1.25))}, 0.2)
    assert s.outcome == "done"


def test_land_waits_for_every_agent_landed() -> None:
    w = watch(MissionStep("land", hold_s=0.0))
    assert w.update({"1": state("1", (0, 0, 0), "landed"),
                     "2": state("2", (0, 1, 0.3), "landing")}, 1.0).detail == \
        "waiting for 2 to land"
    assert w.update({"1": state("1", (0, 0, 0), "landed"),
                     "2": state("2", (0, 1, 0), "landed")}, 2.0).outcome == "done"


@pytest.mark.parametrize(
    ("line", "kind", "fields"),
    [
        ("goto 0 1 1.5", "goto", {"target_enu_m": (0.0, 1.0, 1.5)}),
        ("GOTO 0 1 1.5 0.3", "goto", {"target_enu_m": (0.0, 1.0, 1.5), "speed_mps": 0.3}),
        ("spacing 1.2", "spacing", {"spacing_m": 1.2}),
        ("altitude 1.4", "altitude", {"altitudes_m": {"*": 1.4}}),
        ("altitude 1=1.5 2=1.3", "altitude", {"altitudes_m": {"1": 1.5, "2": 1.3}}),
        ("abort", "abort", {}),
    ],
)
def test_parse_command(line: str, kind: str, fields: dict[str, object]) -> None:
    assert parse_command(line.split()) == (kind, fields)


@pytest.mark.parametrize(
    ("line", "reason"),
    [
        ("goto 0 1", "goto takes X Y Z"),
        ("goto 0 1 nan", "must be finite"),
        ("spacing far", "spacing must be a number, got 'far'"),
        ("altitude 1=1.5 2:1.3", "expected ID=Z"),
        ("land now", "land takes no arguments"),
        ("jump", "unknown command 'jump'"),
        ("spacing 0", "spacing must be > 0, got '0'"),
        ("spacing -1", "spacing must be > 0"),
        ("goto 0 0 1 -3", "goto speed must be > 0, got '-3'"),
    ],
)
def test_parse_command_refuses(line: str, reason: str) -> None:
    with pytest.raises(ValueError, match=reason):
        parse_command(line.split())

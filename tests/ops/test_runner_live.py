"""The mission runner and the leader verbs against a stand-in team over real zenoh."""

from __future__ import annotations

import signal
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from coop_fc.bus.session import BusSettings, open_session
from coop_fc.bus.team_bus import TeamBus
from coop_fc.cli import main
from coop_fc.ops.mission import load_mission
from coop_fc.ops.process_group import COOP_FC
from coop_fc.ops.runner import MissionResult, MissionRunner, Progress
from tests.netutil import unique_team
from tests.ops.fake_team import FakeTeam

pytestmark = pytest.mark.process

MISSION = """
schema_version = 1
name = "short"
agents = ["1", "2"]
leader_id = "1"
start_timeout_s = 10.0
[[steps]]
action = "altitude"
altitudes_m = {{ "1" = 1.2, "2" = 1.1 }}
hold_s = 0.2
timeout_s = 5.0
[[steps]]
action = "goto"
target_enu_m = {target}
tolerance_m = 0.05
hold_s = 0.3
timeout_s = {timeout}
[[steps]]
action = "land"
timeout_s = 5.0
"""

START = {"1": (0.0, 0.0, 1.0), "2": (0.0, 1.0, 1.0)}


def _run(tmp_path: Path, target: str, timeout: float = 5.0,
         on_goto: Callable[[FakeTeam], None] | None = None,
         ) -> tuple[MissionResult, list[Progress], FakeTeam]:
    path = tmp_path / "m.toml"
    path.write_text(MISSION.format(target=target, timeout=timeout))
    mission = load_mission(path)
    team = unique_team("mission")
    seen: list[Progress] = []
    with FakeTeam(team, START) as fake, open_session(BusSettings(team=team)) as session:

        def show(progress: Progress) -> None:
            seen.append(progress)
            if on_goto is not None and "goto" in progress.phase:
                on_goto(fake)

        result = MissionRunner(mission, TeamBus(session, team), on_progress=show).run()
    return result, seen, fake


def test_mission_flies_step_by_step_on_the_teams_state(tmp_path: Path) -> None:
    result, seen, fake = _run(tmp_path, "[0.5, 0.5, 1.2]")
    assert result.success, result.reason
    assert result.steps_done == 3
    assert fake.positions["1"] == pytest.approx((0.5, 0.5, 1.2), abs=1e-6)
    assert fake.modes == {"1": "landed", "2": "landed"}
    # every agent heard every step, in order, once accepted
    assert [r for r in fake.received if r.startswith("1:")] == ["1:altitude", "1:goto", "1:land"]
    phases = {p.phase for p in seen}
    assert {"step 1/3 altitude", "step 2/3 goto", "step 3/3 land"} <= phases
    assert any(p.error_m is not None and p.error_m > 0.3 for p in seen if "goto" in p.phase)


def test_a_target_outside_the_geofence_fails_with_the_companions_reason(tmp_path: Path) -> None:
    result, _seen, fake = _run(tmp_path, "[0.0, 9.0, 1.2]")
    assert not result.success
    assert "agent '1' rejected goto" in result.reason
    assert "outside the geofence" in result.reason
    assert result.steps_done == 1
    assert fake.modes == {"1": "landed", "2": "landed"}  # the runner sent abort
    assert "1:goto" not in fake.received


def test_a_failed_leader_mission_says_what_came_of_its_abort(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # the abort lands the team: the verdict line once said only the failure, as if the team
    # were left flying
    path = tmp_path / "m.toml"
    path.write_text(MISSION.format(target="[0.0, 9.0, 1.2]", timeout=5.0))
    team = unique_team("failed")
    with FakeTeam(team, START) as fake:
        assert main(["leader", "--team", team, "mission", str(path)]) == 1
    out = capsys.readouterr().out.strip()
    assert out.startswith("mission short: FAILED after "), out
    assert "rejected goto" in out
    assert out.endswith("[outside_geofence], and so did agent '2'; "
                        "abort acknowledged by every agent"), out
    assert fake.modes == {"1": "landed", "2": "landed"}


def test_an_unreachable_target_times_out_with_the_distance(tmp_path: Path) -> None:
    # inside the fence but too far to reach in the step's time at the team's speed
    result, _seen, _fake = _run(tmp_path, "[2.4, 0.0, 1.2]", timeout=1.0)
    assert not result.success
    assert "goto not complete within 1.0 s: leader '1'" in result.reason


def test_an_agent_leaving_the_flying_mode_fails_the_mission_with_its_own_reason(
        tmp_path: Path) -> None:
    told: list[str] = []

    def leave(fake: FakeTeam) -> None:
        if not told:  # once: the abort that follows lands the agent for good
            told.append("2")
            fake.leave("2", "landing", "active → landing: teammate 1 gone")

    result, _seen, fake = _run(tmp_path, "[1.5, 0.0, 1.2]", on_goto=leave)
    assert not result.success
    assert result.reason == (
        "agent '2' left mode 'active' (now 'landing') during goto: "
        "active → landing: teammate 1 gone")
    assert fake.modes == {"1": "landed", "2": "landed"}  # the runner sent abort


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_stopped_leader_mission_sends_abort_before_it_exits(
        tmp_path: Path, sig: signal.Signals) -> None:
    path = tmp_path / "m.toml"
    path.write_text(MISSION.format(target="[2.4, 0.0, 1.2]", timeout=30.0))
    team = unique_team("stopped")
    with FakeTeam(team, START, speed_mps=0.2) as fake:
        # SIGINT ignored, as a shell's background job has it: the verb must still stop on it
        leader = subprocess.Popen([*COOP_FC, "leader", "--team", team, "mission", str(path)],
                                  stderr=subprocess.PIPE, text=True,
                                  preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
        deadline = time.monotonic() + 15.0
        while "1:goto" not in fake.received and time.monotonic() < deadline:
            time.sleep(0.05)
        assert "1:goto" in fake.received
        leader.send_signal(sig)
        _out, err = leader.communicate(timeout=15.0)
        assert leader.returncode == 130, err
        # what came of the abort, once only "coop-fc: interrupted"
        assert "mission short: interrupted; abort acknowledged by every agent" in err
        assert "1:abort" in fake.received and "2:abort" in fake.received
        assert fake.modes == {"1": "landed", "2": "landed"}


def test_a_team_that_never_answers_fails_the_start_naming_the_team(tmp_path: Path) -> None:
    # the likeliest cause is a leader on another team than the companions (a forgotten --team)
    path = tmp_path / "m.toml"
    path.write_text(MISSION.format(target="[0.5, 0.5, 1.2]", timeout=5.0).replace(
        "start_timeout_s = 10.0", "start_timeout_s = 0.5"))
    team = unique_team("nobody")
    seen: list[Progress] = []
    with open_session(BusSettings(team=team)) as session:
        result = MissionRunner(load_mission(path), TeamBus(session, team),
                               on_progress=seen.append).run()
    assert not result.success
    assert (seen[0].phase, seen[0].detail) == ("waiting for the team", "1 (silent), 2 (silent)")
    assert result.reason == (
        f"agents not in mode 'active' within 0.5 s on team '{team}': 1 (silent), 2 (silent)")


def _start_ended_by(tmp_path: Path, act: Callable[[FakeTeam], None]) -> tuple[
        MissionRunner, MissionResult, float, FakeTeam]:
    """A mission whose team waits in waiting_team, and `act` done to it once the runner has
    heard every agent; the runner, its result and its time from start to end (s)."""
    path = tmp_path / "m.toml"
    path.write_text(MISSION.format(target="[0.5, 0.5, 1.2]", timeout=5.0))
    team = unique_team("ended")
    acted: list[bool] = []
    with FakeTeam(team, START, mode="waiting_team") as fake, \
            open_session(BusSettings(team=team)) as session:

        def show(progress: Progress) -> None:
            if progress.detail == "1 (waiting_team), 2 (waiting_team)" and not acted:
                acted.append(True)
                act(fake)

        runner = MissionRunner(load_mission(path), TeamBus(session, team), on_progress=show)
        t0 = time.monotonic()
        result = runner.run()
        return runner, result, time.monotonic() - t0, fake


REFUSAL = "preflight → refused: pre-flight checks failed: COM_OF_LOSS_T is 5 s"


def test_an_agent_that_refuses_before_the_start_fails_it_at_once_with_its_reason(
        tmp_path: Path) -> None:
    # once waited out the whole start timeout (10 s here), shown as "waiting for the team"
    runner, result, took_s, fake = _start_ended_by(
        tmp_path, lambda fake: fake.leave("1", "refused", REFUSAL))
    assert not result.success
    assert result.reason == (
        f"agent '1' ended before the start on team '{fake.team}': 1 (refused: {REFUSAL}), "
        "2 (waiting_team)")
    assert took_s < 2.0
    assert runner.abort_outcome == (
        "abort acknowledged by 2 (not awaited from 1: ended or off the bus)")
    assert "2:abort" in fake.received


@pytest.mark.parametrize("how", ["refuses and exits", "is killed"])
def test_an_agent_gone_before_the_start_fails_it_at_once(tmp_path: Path, how: str) -> None:
    # once shown as still waiting ("2 (waiting_team)") from its last state until the timeout
    def end(fake: FakeTeam) -> None:
        if how == "is killed":
            fake.kill("2")
        else:  # its refused state never goes out: the companion exits first
            fake.leave("2", "refused", REFUSAL, then_exit=True)

    runner, result, took_s, fake = _start_ended_by(tmp_path, end)
    said = {"refuses and exits": f"2 (refused: {REFUSAL})",
            "is killed": "2 gone (last: waiting_team)"}[how]
    assert result.reason == (
        f"agent '2' ended before the start on team '{fake.team}': 1 (waiting_team), {said}")
    # no wait for a verdict that cannot come (once 3 attempts of 1 s)
    assert took_s < 2.0
    assert runner.abort_outcome == (
        "abort acknowledged by 1 (not awaited from 2: ended or off the bus)")


def test_leader_one_shot_verbs_report_verdicts(capsys: pytest.CaptureFixture[str]) -> None:
    team = unique_team("oneshot")
    with FakeTeam(team, START) as fake:
        assert main(["leader", "--team", team, "goto", "0.5", "0", "1"]) == 0
        out = capsys.readouterr().out
        assert "agent 1: goto accepted" in out and "agent 2: goto accepted" in out
        assert main(["leader", "--team", team, "spacing", "9"]) == 1
        out = capsys.readouterr().out
        assert "refused: agent '" in out and "spacing 9.0 m is outside [0.3, 3.0] m" in out
        assert main(["leader", "--team", team, "land"]) == 0
    assert fake.modes == {"1": "landed", "2": "landed"}


def test_leader_without_a_team_says_so(capsys: pytest.CaptureFixture[str]) -> None:
    team = unique_team("nobody")
    assert main(["leader", "--team", team, "--wait-s", "0.5", "hold"]) == 1
    assert f"no agent of team '{team}' is alive" in capsys.readouterr().out


class _Typed:
    """A terminal's input: each line is read after its action has run and `pause_s` passed.
    It stands in for the TextIO `interactive` reads by its `readline` alone."""

    def __init__(self, lines: list[tuple[str, Callable[[], None]]], pause_s: float) -> None:
        self._lines = list(lines)
        self._pause_s = pause_s

    def readline(self) -> str:
        if not self._lines:
            return ""
        line, act = self._lines.pop(0)
        act()
        time.sleep(self._pause_s)
        return line + "\n"


def test_interactive_status_says_which_agent_left_the_bus() -> None:
    """`status` shows the last state of each agent, its battery's charge or that none is
    reported (once not shown at all), and of one whose companion is gone, that it is gone (once
    shown as if it still flew)."""
    from coop_fc.ops.leader import interactive

    team = unique_team("status")
    said: list[str] = []
    with (
        FakeTeam(team, START, batteries={"1": 57}) as fake,
        open_session(BusSettings(team=team)) as session,
    ):
        bus = TeamBus(session, team, sender="operator")
        typed = _Typed([("status", lambda: None), ("status", lambda: fake.kill("2")),
                        ("quit", lambda: None)], pause_s=1.5)
        assert interactive(bus, stdin=typed, out=said.append, ack_timeout_s=0.5) == 0  # type: ignore[arg-type]
    first, second = (text for text in said if text.startswith("agent"))
    assert first.splitlines() == [
        "agent 1 (leader) active/ok at (0.00, 0.00, 1.00) m, battery 57 %",
        "agent 2 (follower) active/ok at (0.00, 1.00, 1.00) m, battery not reported",
    ]
    assert second.splitlines() == [
        "agent 1 (leader) active/ok at (0.00, 0.00, 1.00) m, battery 57 %",
        "agent 2: gone from the bus (last: (follower) active/ok at (0.00, 1.00, 1.00) m, "
        "battery not reported)",
    ]


def test_interactive_status_says_who_holds_the_lease() -> None:
    """`status` names the operator holding the team's lease, another one while it runs and this
    one once it has exited: the prompt once showed states only, so an operator refused a goto
    could not see whose lease stood in the way, nor when it had passed to it."""
    from coop_fc.ops.leader import interactive
    from coop_fc.ops.lease import OperatorLease

    team = unique_team("status-lease")
    said: list[str] = []
    with (
        open_session(BusSettings(team=team)) as first_s,
        open_session(BusSettings(team=team)) as second_s,
    ):
        first = OperatorLease(TeamBus(first_s, team, sender="first"))
        time.sleep(0.2)  # the second starts after it
        typed = _Typed([("status", lambda: None), ("status", first.close),
                        ("quit", lambda: None)], pause_s=1.0)
        bus = TeamBus(second_s, team, sender="second")
        assert interactive(bus, stdin=typed, out=said.append, ack_timeout_s=0.5) == 0  # type: ignore[arg-type]
    assert [text for text in said if text.startswith("lease")] == [
        f"lease of team '{team}': held by operator 'first', not this one ('second'): no goto, "
        "spacing or altitude is sent from here until every operator started before this one "
        "has exited; hold, land and abort are",
        f"lease of team '{team}': held by this operator ('second'): the companions take its "
        "goto, spacing and altitude",
    ]


class _Inbox:
    def __init__(self, batches: list[list[object]]) -> None:
        self._batches = batches

    def drain(self) -> list[object]:
        return self._batches.pop(0) if self._batches else []

    def close(self) -> None:
        pass


class _NoLeases:
    """No other operator's lease in view; this one's token is held until `undeclare`."""

    def leases(self) -> frozenset[object]:
        return frozenset()

    def close(self) -> None:
        pass

    def undeclare(self) -> None:
        pass


class _LateStatesBus:
    """A team in view whose first state arrives while `status` waits on the liveliness query,
    as it does for a session that has just found its peers; no other operator on it."""

    team = "late"
    sender = "operator"
    lease_timeout_s = 2.5

    def __init__(self, state: object) -> None:
        self.states = _Inbox([[], [state]])

    def lease_watch(self, lag_s: float) -> _NoLeases:
        return _NoLeases()

    def declare_lease(self, _taken_ns: int) -> _NoLeases:
        return _NoLeases()

    def renew_lease(self, _taken_ns: int) -> None:
        pass

    def state_inbox(self) -> _Inbox:
        return self.states

    def status_inbox(self) -> _Inbox:
        return _Inbox([])

    def alive_agents(self, timeout_s: float) -> list[str]:
        return ["1"]


def test_interactive_status_shows_a_state_that_came_during_its_liveliness_query() -> None:
    # once "agent 1: alive, no state received yet" for an agent flying and in view: the states
    # were read before the liveliness query and not after it
    from coop_fc.bus.schema import AgentState
    from coop_fc.ops.leader import interactive

    state = AgentState("1", 1, time.time(), "leader", "active", "ok", (0.0, 0.0, 1.0),
                       (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    said: list[str] = []
    typed = _Typed([("status", lambda: None), ("quit", lambda: None)], pause_s=0.0)
    bus = _LateStatesBus(state)
    # the bus stands in for a TeamBus by the methods interactive calls, as `typed` for a TextIO
    assert interactive(bus, stdin=typed, out=said.append, ack_timeout_s=0.5) == 0  # type: ignore[arg-type]
    assert [text for text in said if text.startswith("agent")] == [
        "agent 1 (leader) active/ok at (0.00, 0.00, 1.00) m, battery not reported"]


def test_a_take_off_that_timed_out_is_named_by_its_own_reason(tmp_path: Path) -> None:
    """The companion lands, disarms and ends refused: the runner once gave only "touched
    down; disarmed" and dropped why the take-off ended."""
    timed_out = ("takeoff → landing: take-off timed out after 20 s at 1.05 m of 1.60 m, "
                 "commanding 0.54 of full thrust against the model's hover 0.48")

    def take_off_times_out(fake: FakeTeam) -> None:
        fake.leave("1", "landing", timed_out)
        time.sleep(0.3)
        fake.leave("1", "refused", "disarming → refused: disarmed")

    _runner, result, _took_s, fake = _start_ended_by(tmp_path, take_off_times_out)
    assert not result.success
    assert result.reason == (
        f"agent '1' ended before the start on team '{fake.team}': 1 (refused: {timed_out}; "
        "disarming → refused: disarmed), 2 (waiting_team)")


class _Terminal:
    """A terminal's screen as the prompt loop leaves it: the prompt as written, each typed line
    as its echo shows it, the lines said; the end of the input (Ctrl-D) echoes nothing."""

    def __init__(self, typed: list[str]) -> None:
        self.screen = ""
        self._typed = list(typed)

    def prompt(self, text: str) -> None:
        self.screen += text

    def say(self, text: str) -> None:
        self.screen += text + "\n"

    def readline(self) -> str:
        if not self._typed:
            return ""
        line = self._typed.pop(0) + "\n"
        self.screen += line
        return line


class _EventsBus(_LateStatesBus):
    """The team of `_LateStatesBus`, whose agent's mode event comes while the prompt waits."""

    def __init__(self, state: object, event: object) -> None:
        super().__init__(state)
        self.events = _Inbox([[event]])

    def status_inbox(self) -> _Inbox:
        return self.events


def test_interactive_commands_are_typed_on_the_prompts_line_and_events_follow_them() -> None:
    # the prompt was said as a line, "leader> " and a newline: each command was typed on the
    # line below it
    from coop_fc.bus.schema import AgentState, StatusEvent
    from coop_fc.ops.leader import USAGE, interactive

    state = AgentState("1", 1, time.time(), "leader", "active", "ok", (0.0, 0.0, 1.0),
                       (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    event = StatusEvent("1", 1, time.time(), "mode", "landing", "active → landing: stop signal")
    term = _Terminal(["status"])  # then the end of the input
    bus = _EventsBus(state, event)
    assert interactive(bus, stdin=term, out=term.say, ack_timeout_s=0.5,  # type: ignore[arg-type]
                       prompt=term.prompt) == 0
    assert term.screen == (
        f"{USAGE}\n"
        "leader> status\n"
        "agent 1: mode landing: active → landing: stop signal\n"
        "agent 1 (leader) active/ok at (0.00, 0.00, 1.00) m, battery not reported\n"
        "lease of team 'late': held by this operator ('operator'): the companions take its "
        "goto, spacing and altitude\n"
        "leader> \n")  # the line the end of the input left open is ended

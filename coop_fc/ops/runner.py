"""The mission runner: sends a mission's steps to the team and waits on the team's state.

Before the first step every agent must report the start mode; one that ends first (a terminal
mode: refused, landed, link_lost, handed_back) or leaves the bus (its liveliness token goes)
fails the start at once, as no wait will bring it back. Each command is sent with its own
sequence number and acknowledged by every agent's verdict on its status key (resent if no
verdict arrives; a rejection fails the mission with the agent's reason). A step completes when
its condition holds (`step_watch`); a timeout, a rejection, an agent whose state stops arriving,
or an agent leaving the flying mode fails the mission, and the runner then sends `abort` so that
every companion lands (awaiting the verdicts of the agents still on the bus and not ended).
The runner holds the operator's lease on the team (`ops.lease`) while it runs; when another
operator holds the team's lease at the start, the mission is not flown (and no abort is sent:
the team is that operator's), and when the runner has lost its lease (its process stopped for
longer than the lease lasts), no step is sent after, and no abort either.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

from coop_fc.app.supervisor import TERMINAL, Phase
from coop_fc.bus.schema import ON_GROUND_MODES, AgentState, StatusEvent
from coop_fc.bus.team_bus import TeamBus
from coop_fc.bus.text import named
from coop_fc.ops.commander import Commander, CommandError
from coop_fc.ops.lease import OperatorLease
from coop_fc.ops.mission import Mission, MissionStep
from coop_fc.ops.process_group import stop_signals
from coop_fc.ops.step_watch import StepWatch

WHY_SHOWN = 3  # an agent's latest reasons shown: a cause, then the steps it ended by


class MissionError(RuntimeError):
    """The mission cannot continue; the message is the readable reason."""


class LeaseError(MissionError):
    """Another operator holds the team's lease at the start, or this one lost its lease: the
    mission is not flown (on), and no abort is sent."""


@dataclass(frozen=True)
class Progress:
    """What the runner shows while it flies (`phase` e.g. "step 3/5 goto")."""

    phase: str
    step_index: int
    detail: str
    error_m: float | None
    states: dict[str, AgentState]
    events: tuple[StatusEvent, ...] = ()


@dataclass
class MissionResult:
    success: bool
    reason: str
    steps_done: int
    duration_s: float
    rejections: list[StatusEvent] = field(default_factory=list)
    failsafes: list[StatusEvent] = field(default_factory=list)


class MissionRunner:
    """Runs one mission over a TeamBus. `on_progress` is called every `period_s`; `check`
    (e.g. "are my child processes alive?") returns a reason to stop the mission, or None."""

    def __init__(
        self,
        mission: Mission,
        bus: TeamBus,
        *,
        on_progress: Callable[[Progress], None] | None = None,
        period_s: float = 0.05,
        state_timeout_s: float = 2.0,
        check: Callable[[], str | None] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.mission = mission
        self.bus = bus
        self.period_s = period_s
        self.state_timeout_s = state_timeout_s
        self._on_progress = on_progress
        self._clock = clock
        self._check = check
        self._aborting = False
        self.abort_outcome: str | None = None  # what came of the abort, once one was sent
        self._states: dict[str, AgentState] = {}
        self._state_seen_s: dict[str, float] = {}
        self._state_inbox = bus.state_inbox()
        self._alive = bus.alive_watch()
        self._lease = OperatorLease(bus, clock=clock)
        self._commander = Commander(
            bus,
            ack_timeout_s=mission.ack_timeout_s,
            retries=mission.ack_retries,
            on_wait=self._on_ack_wait,
            clock=clock,
            lease=self._lease,
        )
        self._phase = "waiting for the team"
        self._step_index = -1

    def run(self) -> MissionResult:
        """Fly the mission; never raises for a mission fault (see `MissionResult.reason`).
        On Ctrl-C the team is sent `abort` before the interrupt propagates."""
        t0 = self._clock()
        done = 0
        try:
            self._wait_for_start()
            self._check_lease()  # when the start came before the lease's settling
            for i, step in enumerate(self.mission.steps):
                self._step_index = i
                self._phase = f"step {i + 1}/{len(self.mission.steps)} {step.action}"
                self._send_acknowledged(step)
                self._watch(step)
                done = i + 1
        except LeaseError as e:  # no abort: the team is the other operator's
            return self._result(False, str(e), done, t0)
        except MissionError as e:
            self._abort()
            return self._result(False, str(e), done, t0)
        except KeyboardInterrupt:
            self._abort()
            raise
        finally:
            self._state_inbox.close()
            self._alive.close()
            self._commander.close()
            self._lease.close()
        return self._result(True, f"mission '{self.mission.name}' complete", done, t0)

    # --- phases -----------------------------------------------------------------------------

    def _wait_for_start(self) -> None:
        """Until every agent reports the start mode; fails at once when one has ended or left
        the bus (it will never report it), else after the mission's start timeout."""
        m = self.mission
        deadline = self._clock() + m.start_timeout_s
        while True:
            self._pump()
            if self._lease.settled():
                self._check_lease()
            waiting = [a for a in m.agents if self._alive.gone(a) or self._mode(a) != m.start_mode]
            if not waiting:
                return
            detail = ", ".join(map(self._describe, waiting))
            ended = [a for a in waiting if self._alive.gone(a) or self._ended_mode(a)]
            if ended:
                who = named("agent", [f"'{a}'" for a in ended])
                raise MissionError(
                    f"{who} ended before the start on team "
                    f"'{self.bus.team}': {detail}"
                )
            if self._clock() > deadline:
                raise MissionError(
                    f"agents not in mode '{m.start_mode}' within {m.start_timeout_s} s on team "
                    f"'{self.bus.team}': {detail}"
                )
            self._show(detail, None)  # the phase says "waiting for the team"
            time.sleep(self.period_s)

    def _check_lease(self) -> None:
        """Raise LeaseError, saying who holds it, when another operator holds the
        team's lease (waits for the lease's settling first)."""
        refusal = self._lease.not_run(f"mission '{self.mission.name}' not flown")
        if refusal is not None:
            raise LeaseError(refusal)

    def _send_acknowledged(self, step: MissionStep) -> None:
        lost = self._lease.lost()
        if lost is not None:  # no step of it, and no abort: the team may be another's now
            raise LeaseError(
                f"mission '{self.mission.name}' stopped before its {step.action}: {lost}; no "
                "abort is sent, as the team may be another operator's now (land it from the "
                "operator that holds the lease, or from here: land and abort are taken from "
                "any operator)")
        try:
            self._commander.send(step.action, _command_fields(step), self.mission.agents)
        except CommandError as e:
            raise MissionError(str(e)) from None

    def _watch(self, step: MissionStep) -> None:
        m = self.mission
        watch = StepWatch(step, leader_id=m.leader_id, agents=m.agents, started_s=self._clock())
        while True:
            self._pump()
            now = self._clock()
            for a in m.agents:
                age_s = now - self._state_seen_s.get(a, -1e9)
                down = step.action == "land" and self._states[a].mode in ON_GROUND_MODES
                if age_s > self.state_timeout_s and not down:
                    raise MissionError(f"no state from agent '{a}' for {min(age_s, 1e3):.1f} s")
                mode = self._states[a].mode
                if step.action != "land" and mode != m.start_mode:
                    raise MissionError(
                        f"agent '{a}' left mode '{m.start_mode}' (now '{mode}') "
                        f"during {step.action}{self._why(a, {mode})}"
                    )
            status = watch.update(self._states, now)
            if status.outcome == "done":
                return
            if status.outcome == "timeout":
                raise MissionError(status.detail)
            self._show(status.detail, status.error_m)
            time.sleep(self.period_s)

    def _abort(self) -> None:
        """Send abort (to the whole team) and wait for the verdicts of the agents that can
        give one (reported in `abort_outcome`, never raised). An agent that has left the bus or
        ended (a terminal mode: its companion no longer commands the vehicle) cannot answer,
        and waiting for it would only hold the mission's end back."""
        self._aborting = True
        self._pump_states()
        self._commander.poll()
        agents = self.mission.agents
        answering = [
            a for a in agents
            if (a in self._alive.alive or a in self._states)
            and not self._alive.gone(a) and not self._ended_mode(a)
        ]
        others = ", ".join(a for a in agents if a not in answering)
        try:
            if not answering:
                self.bus.command("abort")
                self.abort_outcome = (
                    "abort sent, no agent to acknowledge it (every one has ended or is off the "
                    "bus)"
                )
            else:
                self._commander.send("abort", {}, answering)
                self.abort_outcome = (
                    f"abort acknowledged by {', '.join(answering)} (not awaited from {others}: "
                    "ended or off the bus)" if others else "abort acknowledged by every agent"
                )
        except Exception as e:  # the bus may be the fault; the mission's reason still stands
            self.abort_outcome = f"abort not acknowledged: {e}"
        self._show(self.abort_outcome, None)

    # --- plumbing ---------------------------------------------------------------------------

    def _pump(self) -> None:
        self._pump_states()
        self._commander.poll()
        self._run_check()

    def _events_of(self, kind: str) -> list[StatusEvent]:
        return [e for e in self._commander.events if e.kind == kind]

    def _pump_states(self) -> None:
        now = self._clock()
        for state in self._state_inbox.drain():
            if isinstance(state, AgentState) and state.agent_id in self.mission.agents:
                self._states[state.agent_id] = state
                self._state_seen_s[state.agent_id] = now
        self._alive.poll()

    def _mode(self, agent: str) -> str | None:
        """The mode of the agent's latest state; None before its first."""
        state = self._states.get(agent)
        return state.mode if state is not None else None

    def _ended_mode(self, agent: str) -> str | None:
        """The terminal mode the agent has entered, by its latest state or by its mode events
        (a companion may exit before its state shows the mode); None while it has not."""
        mode = self._mode(agent)
        if mode in TERMINAL:
            return mode
        said = [e.code for e in self._mode_events(agent) if e.code in TERMINAL]
        return said[-1] if said else None

    def _describe(self, agent: str) -> str:
        """An agent as the start waits on it: "a (mode)", "a (silent)" before any state, "a
        (refused: <its reasons>)" once ended, "a gone (last: mode)" once it left the bus
        otherwise (its last state no longer says what it does)."""
        mode = self._mode(agent)
        ended = self._ended_mode(agent)
        if ended is not None:
            # A refusal of an armed vehicle goes through disarming, whose event says why; one
            # after a take-off that timed out, through landing too.
            why = self._why(agent, {ended, Phase.DISARMING, Phase.LANDING})
            return f"{agent} ({ended}{why})"
        if self._alive.gone(agent):
            return f"{agent} gone (last: {mode})" if mode is not None else f"{agent} gone"
        return f"{agent} ({mode})" if mode is not None else f"{agent} (silent)"

    def _mode_events(self, agent: str) -> list[StatusEvent]:
        """The agent's mode and fail-safe events received so far, oldest first; each one's
        code is the mode it entered."""
        return [e for e in self._commander.events
                if e.source == agent and e.kind in ("mode", "failsafe")]

    def _why(self, agent: str, modes: set[str]) -> str:
        """": <the agent's own reasons>" for entering `modes`, from its mode and fail-safe
        events with those codes, when any has arrived (each is published before the state that
        shows the mode)."""
        said = [e.reason for e in self._mode_events(agent) if e.code in modes]
        return f": {'; '.join(said[-WHY_SHOWN:])}" if said else ""

    def _on_ack_wait(self, detail: str) -> None:
        self._pump_states()
        self._run_check()
        self._show(detail, None)

    def _run_check(self) -> None:
        if self._check is not None and not self._aborting:
            reason = self._check()
            if reason:
                raise MissionError(reason)

    def _show(self, detail: str, error_m: float | None) -> None:
        if self._on_progress is not None:
            self._on_progress(
                Progress(
                    self._phase,
                    self._step_index,
                    detail,
                    error_m,
                    dict(self._states),
                    tuple(self._events_of("failsafe")),
                )
            )

    def _result(self, ok: bool, reason: str, done: int, t0: float) -> MissionResult:
        return MissionResult(
            ok,
            reason,
            done,
            self._clock() - t0,
            self._events_of("command_rejected"),
            self._events_of("failsafe"),
        )


def stop_signals_interrupt() -> contextlib.AbstractContextManager[None]:
    """SIGTERM, and SIGINT even where the parent left it ignored (a shell's background job),
    interrupt as Ctrl-C does, so that a running mission sends the team abort before exiting."""
    return stop_signals(signal.default_int_handler)


@contextlib.contextmanager
def stop_signal_wakeup() -> Iterator[int]:
    """A file descriptor that turns readable once a stop signal comes, for the block: a wait
    that `select`s on it with what it waits for also ends for a signal that came just before
    the wait began, or that another thread took (zenoh's), where the interrupt is raised only
    once the wait has returned. Outside the main thread, where no signal is handled, it never
    turns readable."""
    woken, wake = os.pipe()
    os.set_blocking(wake, False)  # the signal's handler never waits on it
    main = threading.current_thread() is threading.main_thread()
    before = signal.set_wakeup_fd(wake) if main else None
    try:
        yield woken
    finally:
        if before is not None:
            signal.set_wakeup_fd(before)
        os.close(woken)
        os.close(wake)


def _command_fields(step: MissionStep) -> dict[str, Any]:
    if step.action == "goto":
        return {"target_enu_m": step.target_enu_m, "speed_mps": step.speed_mps}
    if step.action == "spacing":
        return {"spacing_m": step.spacing_m}
    if step.action == "altitude":
        return {"altitudes_m": dict(step.altitudes_m)}
    return {}

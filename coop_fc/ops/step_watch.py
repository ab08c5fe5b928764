"""When is a mission step complete? Pure: the step, the agents' latest states and the time.

Used by the mission runner; kept free of I/O so that the completion rules are tested directly.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

from coop_fc.bus.schema import ON_GROUND_MODES, AgentState
from coop_fc.core.vec import norm, sub
from coop_fc.ops.mission import MissionStep

Outcome = Literal["pending", "done", "timeout"]


@dataclass(frozen=True)
class StepStatus:
    outcome: Outcome
    error_m: float | None  # distance still to go (goto, altitude), else None
    detail: str


class StepWatch:
    """Tracks one step from `started_s` (s, monotonic): inside-tolerance timer and timeout."""

    def __init__(
        self, step: MissionStep, *, leader_id: str, agents: tuple[str, ...], started_s: float
    ) -> None:
        self.step = step
        self.leader_id = leader_id
        self.agents = agents
        self.started_s = started_s
        self._inside_since_s: float | None = None

    def update(self, states: Mapping[str, AgentState], now_s: float) -> StepStatus:
        error_m, inside, detail = self._measure(states)
        if inside:
            if self._inside_since_s is None:
                self._inside_since_s = now_s
            if now_s - self._inside_since_s >= self.step.hold_s:
                return StepStatus("done", error_m, detail)
        else:
            self._inside_since_s = None
        if now_s - self.started_s > self.step.timeout_s:
            # Inside the tolerance, only not yet for hold_s: a distance within the tolerance
            # alone would read as a step that was reached.
            held = (f", inside it for {now_s - self._inside_since_s:.1f} s of the step's hold_s "
                    f"{self.step.hold_s} s"
                    if self._inside_since_s is not None and error_m is not None else "")
            return StepStatus(
                "timeout",
                error_m,
                f"{self.step.action} not complete within {self.step.timeout_s} s: {detail}{held}",
            )
        return StepStatus("pending", error_m, detail)

    def _measure(self, states: Mapping[str, AgentState]) -> tuple[float | None, bool, str]:
        step = self.step
        if step.action == "goto":
            assert step.target_enu_m is not None
            leader = states.get(self.leader_id)
            if leader is None:
                return None, False, f"no state from leader '{self.leader_id}'"
            error_m = norm(sub(leader.position_enu_m, step.target_enu_m))
            return (
                error_m,
                error_m <= step.tolerance_m,
                (
                    f"leader '{self.leader_id}' {error_m:.2f} m from the target "
                    f"(tolerance {step.tolerance_m} m)"
                ),
            )
        if step.action == "altitude":
            worst_m, worst_id = 0.0, ""
            for agent in self.agents:
                z_d = step.altitudes_m.get(agent, step.altitudes_m.get("*"))
                if z_d is None:
                    continue
                state = states.get(agent)
                if state is None:
                    return None, False, f"no state from agent '{agent}'"
                err = abs(state.position_enu_m[2] - z_d)
                if err >= worst_m:
                    worst_m, worst_id = err, agent
            return (
                worst_m,
                worst_m <= step.tolerance_m,
                (
                    f"agent '{worst_id}' {worst_m:.2f} m off its altitude "
                    f"(tolerance {step.tolerance_m} m)"
                ),
            )
        if step.action == "land":
            flying = [
                a for a in self.agents
                if a not in states or states[a].mode not in ON_GROUND_MODES
            ]
            return (
                None,
                not flying,
                (f"waiting for {', '.join(flying)} to land" if flying else "all landed"),
            )
        return None, True, f"{step.action}: settling for {step.hold_s} s"

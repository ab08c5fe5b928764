"""Mission files (configs/missions/*.toml): the leader's references, step by step.

A mission names its agents and its leader, and lists `[[steps]]`. Each step is one leader
command plus the condition the runner waits for before the next:

- goto: the leader's published position within `tolerance_m` of `target_enu_m` for `hold_s`;
- altitude: every named agent ("*" = all) within `tolerance_m` of its altitude for `hold_s`;
- spacing, hold: a dwell of `hold_s` (the formation settles under the force law);
- land: every agent reports a touched-down mode ("disarming" or "landed").

Each step fails after `timeout_s`. A file with an error is refused at load, naming the file, the
key (e.g. `steps[2].tolerance_m`) or the TOML line, and the reason.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from coop_fc.app.supervisor import Phase
from coop_fc.bus.keys import check_chunk
from coop_fc.bus.schema import is_given
from coop_fc.core.vec import Vec3
from coop_fc.typed_config import KeyedValueError, load_file

MISSION_SCHEMA_VERSION = 1
StepAction = Literal["goto", "spacing", "altitude", "hold", "land"]


@dataclass(frozen=True)
class MissionStep:
    """One step: a command and what completes it. Distances m (ENU), times s, speeds m/s."""

    action: StepAction
    target_enu_m: Vec3 | None = None
    speed_mps: float | None = None
    spacing_m: float | None = None
    altitudes_m: dict[str, float] = field(default_factory=dict)
    tolerance_m: float = 0.15
    hold_s: float = 2.0
    timeout_s: float = 60.0

    def validate(self) -> None:
        """Each refusal names the key to change (below the step's own `steps[i]`)."""
        bad = KeyedValueError
        needs = {"goto": "target_enu_m", "spacing": "spacing_m", "altitude": "altitudes_m"}
        need = needs.get(self.action)
        if need is not None and not is_given(getattr(self, need)):
            raise bad(need, f"{self.action} steps need '{need}'")
        for name in needs.values():
            if name != need and is_given(getattr(self, name)):
                raise bad(name, f"{self.action} steps take no '{name}'")
        if self.speed_mps is not None and (self.action != "goto" or not self.speed_mps > 0.0):
            raise bad("speed_mps", "belongs to goto steps and must be > 0")
        if not self.tolerance_m > 0.0:
            raise bad("tolerance_m", f"must be > 0, got {self.tolerance_m}")
        if self.hold_s < 0.0:
            raise bad("hold_s", f"must be >= 0, got {self.hold_s}")
        if not self.timeout_s > self.hold_s:
            raise bad("timeout_s", f"{self.timeout_s} must exceed hold_s ({self.hold_s})")
        if self.spacing_m is not None and not self.spacing_m > 0.0:
            raise bad("spacing_m", f"must be > 0, got {self.spacing_m}")
        # Heights above the floor (ENU z up): the gates would refuse the rest at the step.
        target = self.target_enu_m
        if target is not None and not target[2] > 0.0:
            raise bad("target_enu_m[2]", f"the height must be > 0, got {target[2]}")
        for agent, z in self.altitudes_m.items():
            if not z > 0.0:
                raise bad("altitudes_m", f"the height for {agent!r} must be > 0, got {z}")


@dataclass(frozen=True)
class Mission:
    """A whole mission: who flies it, when it may start, and its steps in order."""

    schema_version: int
    name: str
    agents: tuple[str, ...]
    leader_id: str
    steps: tuple[MissionStep, ...]
    start_mode: str = "active"
    start_timeout_s: float = 60.0
    ack_timeout_s: float = 1.0
    ack_retries: int = 3

    def validate(self) -> None:
        """Each refusal names the key to change."""
        bad = KeyedValueError
        if self.schema_version != MISSION_SCHEMA_VERSION:
            raise bad("schema_version", f"{self.schema_version} is not supported (this coop-fc "
                      f"reads {MISSION_SCHEMA_VERSION})")
        if not self.agents:
            raise bad("agents", "must name at least one agent")
        for i, agent in enumerate(self.agents):
            check_chunk(f"agents[{i}]", agent)
        if len(set(self.agents)) != len(self.agents):
            raise bad("agents", f"has duplicates: {list(self.agents)}")
        if self.leader_id not in self.agents:
            raise bad("leader_id", f"'{self.leader_id}' is not in agents {list(self.agents)}")
        if not self.steps:
            raise bad("steps", "a mission needs at least one step")
        if self.start_mode not in set(Phase):
            raise bad("start_mode", f"{self.start_mode!r} is not a mode a companion reports "
                      f"(one of: {', '.join(Phase)})")
        for i, step in enumerate(self.steps):
            unknown = set(step.altitudes_m) - {"*", *self.agents}
            if unknown:
                raise bad(f"steps[{i}].altitudes_m", f"names unknown agent "
                          f"'{sorted(unknown)[0]}'")
        for name in ("start_timeout_s", "ack_timeout_s"):
            if not getattr(self, name) > 0.0:
                raise bad(name, f"must be > 0, got {getattr(self, name)}")
        if self.ack_retries < 1:
            raise bad("ack_retries", f"must be >= 1, got {self.ack_retries}")


def load_mission(path: str | Path, overrides: tuple[str, ...] = (), *,
                 name: str | None = None) -> Mission:
    """Load and check a mission file; ConfigError names the file (`name` when given, a shipped
    file's `shipped_name`), key or line and the reason."""
    return load_file(Mission, path, overrides, name=name)

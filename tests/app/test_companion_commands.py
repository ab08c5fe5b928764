"""Leader commands as the companion applies them (`_poll_team`), with no bus: what its gate
measures the first commands from."""

from __future__ import annotations

import time
from pathlib import Path

from coop_fc.adapters.natnet_source import MocapSample
from coop_fc.app.companion import Companion
from coop_fc.app.config import load_config
from coop_fc.bus.schema import LeaderCommand, StatusEvent, encode

CONFIGS = Path(__file__).resolve().parents[2] / "configs" / "companions"


class _Team:
    """The team link's command side: hands over the payloads sent, keeps the verdicts."""

    def __init__(self) -> None:
        self._payloads: list[tuple[str, bytes]] = []
        self.verdicts: list[StatusEvent] = []

    def send(self, kind: str, **fields: object) -> None:
        seq = len(self._payloads) + len(self.verdicts) + 1
        cmd = LeaderCommand(kind, seq, time.time(), "op", **fields)  # type: ignore[arg-type]
        self._payloads.append(("leader/cmd", encode(cmd)))

    def poll_states(self) -> list[object]:
        return []

    def poll_commands(self) -> list[tuple[str, bytes]]:
        payloads, self._payloads = self._payloads, []
        return payloads

    def next_seq(self, _topic: str) -> int:
        return len(self.verdicts)

    def publish_status(self, event: StatusEvent) -> None:
        self.verdicts.append(event)


class _Mocap:
    """No bodies seen (the companion is only asked where the leader is)."""

    def latest(self, _body: str) -> MocapSample | None:
        return None


def companion(agent: str, *overrides: str) -> tuple[Companion, _Team]:
    cfg = load_config(CONFIGS / f"thesis-{agent}.toml", overrides)
    team = _Team()
    c = Companion(cfg, link=None, mocap=_Mocap(), team=team, log_writer=None)  # type: ignore[arg-type]
    return c, team


def codes(c: Companion, team: _Team) -> list[str]:
    c._poll_team(0.0, None)
    got = [e.code for e in team.verdicts]
    team.verdicts.clear()
    return got


def test_the_first_spacing_is_measured_from_the_configured_one():
    c, team = companion("leader", "commands.max_step_m=0.5")  # configured spacing 1.0 m
    team.send("spacing", spacing_m=1.6)
    assert codes(c, team) == ["step_too_large"]
    team.send("spacing", spacing_m=1.4)
    assert codes(c, team) == ["accepted"]
    assert c.state.gate.spacing_m == 1.4


def test_the_first_altitude_is_measured_from_the_take_off_altitude():
    for agent in ("leader", "follower"):  # both take off to 1.6 m
        c, team = companion(agent, "commands.max_step_m=0.5")
        team.send("altitude", altitudes_m={agent: 2.2})
        team.send("altitude", altitudes_m={"*": 0.9})
        assert codes(c, team) == ["step_too_large", "step_too_large"], agent
        team.send("altitude", altitudes_m={"*": 1.9})
        assert codes(c, team) == ["accepted"], agent
        assert c.state.mission_altitude_m == 1.9

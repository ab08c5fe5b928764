"""Every Zenoh key expression of a team, built in one place.

Layout under the team prefix `coop/<team>`:

- `coop/<team>/leader/cmd`            leader / operator commands (LeaderCommand)
- `coop/<team>/agent/<id>/state`      each agent's published state (AgentState)
- `coop/<team>/agent/<id>/status`     each agent's events: rejections, fail-safe transitions
- `coop/<team>/alive/<id>`            liveliness token held by each running companion
- `coop/<team>/claim/<id>/<session>`  liveliness token of each companion's claim on its id, held
                                      from its team link's opening (the duplicate check)
- `coop/<team>/operator/<sender>/<ns>` liveliness token of each running operator tool's lease,
                                      at its place <ns> in the team's order
                                      (`ops.lease.place_after`), and its renewals (empty
                                      samples); the first in that order of those renewed in
                                      time is the team's current lease
                                      (`command_check.current_lease`, `lease_book`)
- `coop/<team>/mission/status`        mission runner progress (StatusEvent from the leader side)
"""

from __future__ import annotations

import re

from coop_fc.core.checks import KeyedValueError

ROOT = "coop"

# One key chunk: no '/', no wildcard or reserved characters ('*', '$', '?', '#').
_CHUNK = re.compile(r"^[A-Za-z0-9_.\-]+$")


def check_chunk(what: str, value: str) -> str:
    """Return `value` if it is usable as one key chunk, else refuse it naming `what` (the
    configuration's key, where it comes from one)."""
    if not isinstance(value, str) or not _CHUNK.match(value):
        raise KeyedValueError(
            what, f"{value!r} is not a valid key chunk (letters, digits, '_', '-', '.' only)"
        )
    return value


def team_prefix(team: str) -> str:
    return f"{ROOT}/{check_chunk('team', team)}"


def leader_command(team: str) -> str:
    return f"{team_prefix(team)}/leader/cmd"


def agent_state(team: str, agent_id: str) -> str:
    return f"{team_prefix(team)}/agent/{check_chunk('agent id', agent_id)}/state"


def agent_status(team: str, agent_id: str) -> str:
    return f"{team_prefix(team)}/agent/{check_chunk('agent id', agent_id)}/status"


def all_agent_states(team: str) -> str:
    return f"{team_prefix(team)}/agent/*/state"


def all_agent_status(team: str) -> str:
    return f"{team_prefix(team)}/agent/*/status"


def alive(team: str, agent_id: str) -> str:
    return f"{team_prefix(team)}/alive/{check_chunk('agent id', agent_id)}"


def all_alive(team: str) -> str:
    return f"{team_prefix(team)}/alive/*"


def claim(team: str, agent_id: str, session_id: str) -> str:
    """The key of the token by which one zenoh session claims `agent_id`; outside `alive/*`, so
    no one takes a claim for an agent alive."""
    agent = check_chunk("agent id", agent_id)
    return f"{team_prefix(team)}/claim/{agent}/{check_chunk('session id', session_id)}"


def claims(team: str, agent_id: str) -> str:
    return f"{team_prefix(team)}/claim/{check_chunk('agent id', agent_id)}/*"


def operator_lease(team: str, sender: str, taken_ns: int) -> str:
    """The key of the token by which operator `sender` holds (or waits for) the team's lease,
    at its place `taken_ns` in the team's order (ns, `ops.lease.place_after`): the place is in
    the key, so that every companion orders the leases alike from the tokens alone."""
    return f"{team_prefix(team)}/operator/{check_chunk('sender', sender)}/{taken_ns:d}"


def all_operator_leases(team: str) -> str:
    return f"{team_prefix(team)}/operator/*/*"


def operator_lease_of(key: str) -> tuple[str, int]:
    """(sender, taken_ns) of an `.../operator/<sender>/<ns>` key; ValueError otherwise."""
    parts = key.split("/")
    if len(parts) < 3 or parts[-3] != "operator" or not parts[-1].isdigit():
        raise ValueError(f"key {key!r} names no operator lease")
    return parts[-2], int(parts[-1])


def mission_status(team: str) -> str:
    return f"{team_prefix(team)}/mission/status"


def agent_id_of(key: str) -> str:
    """The agent id in an `.../agent/<id>/...` or `.../alive/<id>` key; ValueError otherwise."""
    parts = key.split("/")
    for marker in ("agent", "alive"):
        if marker in parts:
            i = parts.index(marker)
            if i + 1 < len(parts):
                return parts[i + 1]
    raise ValueError(f"key {key!r} names no agent")

"""Operator commands: one-shot, typed interactively, or a whole mission file.

`parse_command` turns the words an operator types (`goto 0 1 1.5 0.3`, `spacing 1.0`,
`altitude 1=1.5 2=1.4`, `hold`, `land`, `abort`) into a command kind and its fields; the same
grammar serves the command line and the interactive prompt. Both hold the operator's lease on
the team while they run (`ops.lease`), and say at the start when another operator holds it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from typing import Any, TextIO

from coop_fc.bus.schema import AgentState, StatusEvent
from coop_fc.bus.team_bus import TeamBus
from coop_fc.bus.text import point
from coop_fc.ops.commander import Commander, CommandError
from coop_fc.ops.lease import OperatorLease

USAGE = """commands:
  goto X Y Z [SPEED]      leader target, ENU metres (optional transit speed, m/s)
  spacing D               formation spacing d, metres
  altitude Z | ID=Z ...   altitude of every agent, or per agent, metres
  hold | land | abort
  status                  latest state of every agent, and who holds the lease
  help | quit"""


def parse_command(words: list[str]) -> tuple[str, dict[str, Any]]:
    """Words → (kind, fields); ValueError with a readable reason on anything else."""
    if not words:
        raise ValueError("empty command")
    kind, args = words[0].lower(), words[1:]
    if kind == "goto":
        if len(args) not in (3, 4):
            raise ValueError("goto takes X Y Z [SPEED]")
        x, y, z = (_number(a, "goto coordinate") for a in args[:3])
        fields: dict[str, Any] = {"target_enu_m": (x, y, z)}
        if len(args) == 4:
            fields["speed_mps"] = _positive(args[3], "goto speed")
        return kind, fields
    if kind == "spacing":
        if len(args) != 1:
            raise ValueError("spacing takes one distance D")
        return kind, {"spacing_m": _positive(args[0], "spacing")}
    if kind == "altitude":
        if not args:
            raise ValueError("altitude takes Z or ID=Z ...")
        if len(args) == 1 and "=" not in args[0]:
            return kind, {"altitudes_m": {"*": _number(args[0], "altitude")}}
        altitudes = {}
        for a in args:
            agent, sep, value = a.partition("=")
            if not sep or not agent:
                raise ValueError(f"expected ID=Z, got {a!r}")
            altitudes[agent] = _number(value, f"altitude of {agent}")
        return kind, {"altitudes_m": altitudes}
    if kind in ("hold", "land", "abort"):
        if args:
            raise ValueError(f"{kind} takes no arguments")
        return kind, {}
    raise ValueError(f"unknown command {kind!r}")


def _number(text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{what} must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"{what} must be finite, got {text!r}")
    return value


def _positive(text: str, what: str) -> float:
    value = _number(text, what)
    if not value > 0.0:
        raise ValueError(f"{what} must be > 0, got {text!r}")
    return value


# A session finds its peers one by one, so a team's liveliness tokens come into view over a few
# hundred milliseconds: the first agent seen is not yet the team. Agents are taken once none has
# joined for this long.
AGENTS_SETTLE_S = 1.0


def wait_for_agents(
    bus: TeamBus, timeout_s: float, settle_s: float = AGENTS_SETTLE_S
) -> list[str]:
    """Ids of the team's live agents: waits up to `timeout_s` for the first, then until no
    other has joined for `settle_s`."""
    deadline = time.monotonic() + timeout_s
    query_s = min(1.0, timeout_s)
    agents = bus.alive_agents(timeout_s=query_s)
    while not agents:
        if time.monotonic() > deadline:
            return []
        time.sleep(0.1)
        agents = bus.alive_agents(timeout_s=query_s)
    settled_s = time.monotonic() + settle_s
    while time.monotonic() < settled_s:
        time.sleep(0.1)
        joined = set(bus.alive_agents(timeout_s=query_s)) - set(agents)
        if joined:
            agents = sorted({*agents, *joined})
            settled_s = time.monotonic() + settle_s
    return agents


def send_once(
    bus: TeamBus,
    words: list[str],
    *,
    wait_s: float,
    ack_timeout_s: float,
    out: Callable[[str], None],
) -> int:
    """Send one command to every live agent and report the verdicts; 0 when all accepted and
    no agent came on the bus meanwhile. A goto, spacing or altitude is not sent while another
    operator holds the team's lease (said, with who holds it and what to do, and 1)."""
    kind, fields = parse_command(words)
    with OperatorLease(bus) as lease:
        agents = wait_for_agents(bus, wait_s)
        if not agents:
            out(f"no agent of team '{bus.team}' is alive on the bus (waited {wait_s} s)")
            return 1
        lease.settle()
        refusal = lease.one_shot_refusal(kind)
        if refusal is not None:
            out(f"refused: {refusal}")
            return 1
        return _send_and_report(Commander(bus, ack_timeout_s=ack_timeout_s, lease=lease),
                                kind, fields, agents, wait_s=wait_s, out=out)


def _send_and_report(commander: Commander, kind: str, fields: dict[str, Any],
                     agents: list[str], *, wait_s: float, out: Callable[[str], None]) -> int:
    """`send_once`'s sending: the verdicts of `agents` and of any agent seen after the command
    went out, said one by one; the exit code."""
    bus = commander.bus
    try:
        cmd, verdicts = commander.send(kind, fields, agents)
        # An agent found after the wait may have been reached all the same: its verdict is
        # awaited as the others' were.
        late = set(bus.alive_agents(timeout_s=min(1.0, wait_s))) - set(agents) - set(verdicts)
        if late:
            verdicts.update(commander.await_verdicts(cmd, late))
    except CommandError as e:
        out(f"refused: {e}")
        return 1
    finally:
        commander.close()
    for agent in sorted(verdicts):
        out(f"agent {agent}: {verdicts[agent].reason} (seq {cmd.seq})")
    unanswered = sorted(late - set(verdicts))
    for agent in unanswered:
        out(f"agent {agent}: came into view after the command went out, and no verdict came "
            "from it (send the command again)")
    rejected = any(v.kind == "command_rejected" for v in verdicts.values())
    return 1 if unanswered or rejected else 0


PROMPT = "leader> "
# Back to the start of the prompt's line, and that line erased: the events said at a terminal
# while the prompt waits take its place, and the prompt is written again below them.
ERASE_LINE = "\r\x1b[K"
# How long the prompt waits for a line at a terminal before it says the events that came.
IDLE_S = 0.2


def interactive(
    bus: TeamBus, *, stdin: TextIO, out: Callable[[str], None], ack_timeout_s: float,
    prompt: Callable[[str], None] | None = None,
    typed: Callable[[float], bool] | None = None,
) -> int:
    """A small prompt loop: each line is a command for the live agents (see USAGE). A goto,
    spacing or altitude is not sent while another operator holds the team's lease, nor once
    this one has lost its own (said once, as the events are, once it is found out); `status`
    says who holds it.

    `out` says one line (or several, joined by newlines); `prompt`, when given (a terminal to
    type at), writes `PROMPT` with no line end, the typed line's echo ending that line. The
    agents' events, and a lost lease, are said as they come while the prompt waits where
    `typed` is given with it (it waits up to its seconds for a line, or a stop signal, and says
    whether one came): every `IDLE_S` that none has, those that came are said over the
    prompt's line (`ERASE_LINE`; what is typed of the line stays the terminal's to give) and
    the prompt is written again below them. Those that came since are said once the line is
    read, after its echo (all of them without `typed`: commands from a pipe or a file), and
    those left at the end of the input before the prompt ends. At the end of the input or an
    interrupt, where no echo ends the prompt's line, `prompt` gets the newline that does."""
    lease = OperatorLease(bus)
    states = bus.state_inbox()
    latest: dict[str, AgentState] = {}
    commander = Commander(bus, ack_timeout_s=ack_timeout_s, lease=lease)
    told_lost = False
    told_events = 0  # of the commander's events: a command's wait for its verdicts keeps all

    def take_states() -> None:
        for s in states.drain():
            if isinstance(s, AgentState):
                latest[s.agent_id] = s

    def news() -> str:
        """What came since it was last said: the team's events (those a command's wait took
        too) and, once, that this operator lost its lease."""
        nonlocal told_events, told_lost
        commander.poll()
        events, told_events = commander.events[told_events:], len(commander.events)
        said = [_event_lines(events)]
        if not told_lost and lease.lost() is not None:  # said once, as it is found out
            said.append(lease.lost_line())
            told_lost = True
        return "\n".join(line for line in said if line)

    try:
        notice = lease.notice()
        if notice is not None:
            out(notice)
            # a lease lost, or never declared, by the start is said by the notice, not again
            told_lost = notice == lease.lost_line()
        out(USAGE)
        while True:
            try:
                # An interrupt that comes while the prompt is written, its text out already,
                # leaves its line open as one in the read does.
                if prompt is not None:
                    prompt(PROMPT)
                    while typed is not None and not typed(IDLE_S):
                        said = news()
                        if said:
                            prompt(ERASE_LINE)
                            out(said)
                            prompt(PROMPT)
                line = stdin.readline()
            except KeyboardInterrupt:
                if prompt is not None:
                    prompt("\n")
                raise
            if not line and prompt is not None:
                prompt("\n")
            take_states()
            said = news()  # at the end of the input too: the events left are said before it
            if said:
                out(said)
            if not line:
                return 0
            words = line.split()
            if not words:
                continue
            if words[0] in ("quit", "exit"):
                return 0
            if words[0] == "help":
                out(USAGE)
                continue
            if words[0] == "status":
                alive = set(bus.alive_agents(timeout_s=0.5))
                take_states()  # those that came while the liveliness query waited, too
                out(_status_lines(latest.values(), alive) or "no state received yet")
                out(lease.holder_line())
                continue
            try:
                kind, fields = parse_command(words)
                agents = bus.alive_agents(timeout_s=0.5)
                cmd, _ = commander.send(kind, fields, agents)
                out(f"{kind} accepted by {', '.join(agents)} (seq {cmd.seq})")
            except (ValueError, CommandError) as e:
                out(f"refused: {e}")
    finally:
        commander.close()
        states.close()
        lease.close()


def _event_lines(events: Iterable[StatusEvent]) -> str:
    """The agents' fail-safes and mode changes among `events`, a line each ("" for none)."""
    return "\n".join(f"agent {e.source}: {e.kind} {e.code}: {e.reason}"
                     for e in events if e.kind in ("failsafe", "mode"))


def _status_lines(states: Iterable[AgentState], alive: set[str]) -> str:
    """One line per agent: its last state (with its battery's charge, "not reported" where its
    autopilot reports none or an older companion sends none), said to be the last of a companion
    gone from the bus (its liveliness token went) where it is; agents alive with no state yet
    too."""
    by_id = {s.agent_id: s for s in states}
    lines = []
    for agent in sorted(by_id.keys() | alive):
        s = by_id.get(agent)
        if s is None:
            lines.append(f"agent {agent}: alive, no state received yet")
            continue
        b = s.battery_remaining_pct
        battery = "not reported" if b is None else f"{b} %"
        last = f"({s.role}) {s.mode}/{s.health} at {point(s.position_enu_m)} m, battery {battery}"
        lines.append(f"agent {agent} {last}" if agent in alive
                     else f"agent {agent}: gone from the bus (last: {last})")
    return "\n".join(lines)

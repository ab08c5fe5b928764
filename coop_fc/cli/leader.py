"""`coop-fc leader`: send references to the team over Zenoh (one-shot, interactive, mission)."""

from __future__ import annotations

import argparse
import select
import sys
import textwrap
from functools import partial
from typing import NoReturn

from coop_fc.bus.session import BusError, BusSettings, check_files, open_session
from coop_fc.bus.team_bus import TeamBus
from coop_fc.cli.options import add_overrides, seconds
from coop_fc.typed_config import apply_overrides, load, read_toml, to_dict

Exits = tuple[tuple[int, str], ...]

_ONE_SHOT = ("goto", "spacing", "altitude", "hold", "land", "abort")
# Every verb's: its bus settings, checked before the session is opened, and the session's opening.
_BUS_EXITS: Exits = (
    (1, "the bus session cannot be opened (an endpoint unreachable, or in use)"),
    (2, "a bad option or argument, or bus settings refused (the file, --set, --team)"),
)
# Every verb takes SIGTERM, and SIGINT where its parent left it ignored (a shell's background
# job), as Ctrl-C (`runner.stop_signals_interrupt`).
_INTERRUPTED = "interrupted by Ctrl-C, SIGINT or SIGTERM"
_ONE_SHOT_EXITS: Exits = (
    (0, "every agent accepted the command"),
    (1, "an agent rejected it, did not answer after three attempts, or came into view after it "
        "went out and gave no verdict, no agent was alive within --wait-s, or, for goto, "
        "spacing and altitude, another operator holds the team's lease or this operator "
        "holds none (lost, or not declared on the bus)"),
    (2, "a value of the command refused (a coordinate, a distance or an altitude that is not "
        "a number)"),
    (130, _INTERRUPTED),
)
#: What each verb's exit codes mean, besides the bus's: its --help says them, `leader --help`
#: every verb's (docs/operator.md, `coop-fc leader`, too).
EXITS: dict[str, Exits] = {
    **dict.fromkeys(_ONE_SHOT, _ONE_SHOT_EXITS),
    "mission": (
        (0, "the mission completed"),
        (1, "it failed (abort sent, and what came of it said; none once this operator's "
            "lease was lost), or was not flown: another operator holds the team's lease, or "
            "this operator's could not be declared on the bus"),
        (2, "the mission file refused at load"),
        (130, "interrupted by Ctrl-C, SIGINT or SIGTERM (abort sent, and what came of it said)"),
    ),
    "interactive": (
        (0, "quit, exit or the end of its input, whatever the verdicts on its commands"),
        (130, _INTERRUPTED),
    ),
    "router": (
        (2, 'bus settings whose mode is not "router"'),
        (130, "stopped by Ctrl-C, SIGINT or SIGTERM, the only way it ends"),
    ),
}
_WIDTH = 78


def exit_codes(verb: str) -> dict[int, str]:
    """What each exit code of `verb` means, the bus's included."""
    said: dict[int, list[str]] = {}
    for code, what in (*EXITS[verb], *_BUS_EXITS):
        said.setdefault(code, []).append(what)
    return {code: "; ".join(said[code]) for code in sorted(said)}


def _exit_lines(verb: str) -> str:
    return "\n".join(textwrap.fill(what, _WIDTH, initial_indent=f"  {code:<5}",
                                   subsequent_indent=" " * 7, break_on_hyphens=False)
                     for code, what in exit_codes(verb).items())


def _all_exits() -> str:
    """Every verb's exit codes, the verbs alike said together, for `leader --help`."""
    alike: dict[Exits, list[str]] = {}
    for verb, exits in EXITS.items():
        alike.setdefault(exits, []).append(verb)
    return "\n\n".join(f"exit codes of {', '.join(verbs)}:\n{_exit_lines(verbs[0])}"
                       for verbs in alike.values())


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "leader",
        help="send operator commands or a mission to the team over Zenoh",
        description=textwrap.fill(
            "Publish leader references to the team: one command, a mission file, or an "
            "interactive prompt. While it runs, it holds an operator lease on the team (a "
            "liveliness token naming it): the companions take goto, spacing and altitude only "
            "from the operator holding the team's lease, the first of those running to have "
            "joined the team (in the order the team saw them start, whatever their computers' "
            "clocks), and hold, land and abort from any. Started while another operator holds "
            "it, it says so and sends no goto, spacing or altitude: a one-shot one is refused "
            "(exit 1), a mission is not flown (exit 1), and the interactive prompt holds the "
            "lease once every operator started before it has exited. Bus defaults: peer mode on "
            "loopback, no router.", _WIDTH),
        epilog=_all_exits(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--bus", metavar="FILE", help="bus settings TOML (see configs/zenoh/)")
    p.add_argument("--team", help="team name (overrides the bus file)")
    add_overrides(p, "a bus setting, e.g. --set mode=client")
    p.add_argument(
        "--wait-s",
        type=seconds,
        default=5.0,
        help="one command: how long to wait for live agents before sending (s; a mission "
        "waits its file's start_timeout_s)",
    )
    p.add_argument(
        "--ack-timeout-s",
        type=seconds,
        default=1.0,
        help="one command or interactive: how long to wait for every agent's verdict per "
        "attempt (s; a mission uses its file's ack_timeout_s)",
    )
    sub = p.add_subparsers(dest="leader_verb", metavar="COMMAND", required=True)

    def verb(name: str, about: str) -> argparse.ArgumentParser:
        return sub.add_parser(name, help=about, description=textwrap.fill(about, _WIDTH),
                              epilog=f"exit codes:\n{_exit_lines(name)}",
                              formatter_class=argparse.RawDescriptionHelpFormatter)

    motion = "; taken only from the operator holding the team's lease"
    goto = verb("goto", "move the leader's target to X Y Z (ENU, m)" + motion)
    for axis in "XYZ":
        goto.add_argument(axis.lower(), metavar=axis, help=f"target {axis}, ENU metres")
    goto.add_argument("--speed-mps", help="transit speed of the reference (m/s; default: the "
                                          "companions' configured reference speed)")
    verb("spacing", "set the formation spacing d" + motion).add_argument("d", help="metres")
    verb("altitude", "set every agent's altitude, or some agents' each" + motion).add_argument(
        "values", nargs="+", metavar="Z | ID=Z", help="metres: one Z for all, or ID=Z per agent"
    )
    anyone = "; taken from any operator, lease or not"
    verb("hold", "stop the leader's horizontal target where its reference is now: the team "
                 "hovers there" + anyone)
    verb("land", "land the team: every agent descends together, touches down and disarms"
         + anyone)
    verb("abort", "land the team, as land does: what a failed or interrupted mission sends"
         + anyone)
    verb("mission", "fly a mission file step by step (see configs/missions/); not flown while "
                    "another operator holds the team's lease").add_argument(
        "file", help="mission TOML"
    )
    verb("interactive", "a prompt: one command per line, 'help' lists them")
    verb("router", "run a zenoh router in this process until Ctrl-C "
                   "(use with --bus configs/zenoh/router.toml)")
    p.set_defaults(func=run)


def bus_settings(path: str | None, team: str | None, overrides: list[str]) -> BusSettings:
    """Bus settings from a file (or the embedded defaults), with overrides, then the team as
    given (an empty one is refused, not replaced by the file's)."""
    # The embedded defaults as data, so that `--set listen[0]=…` has an array to index.
    defaults = {k: v for k, v in to_dict(BusSettings()).items() if v is not None}
    data = apply_overrides(read_toml(path) if path else defaults, overrides)
    given = [*(["--set"] if overrides else []), *(["--team"] if team is not None else [])]
    if team is not None:
        data["team"] = team
    source = path or "bus defaults"
    if given:
        source += f" (with {' and '.join(given)})"
    settings = load(BusSettings, data, source=source)
    check_files(settings, source=source)
    return settings


def run(args: argparse.Namespace) -> int:
    settings = bus_settings(args.bus, args.team, args.overrides)
    if args.leader_verb == "router" and settings.mode != "router":
        print("coop-fc leader router: the bus settings must have mode = \"router\"",
              file=sys.stderr)
        return 2
    try:
        with open_session(settings) as session:
            bus = TeamBus(session, settings.team, lease_timeout_s=settings.lease_timeout_s)
            return _dispatch(args, bus, settings)
    except BusError as e:
        print(f"coop-fc leader: {e}", file=sys.stderr)
        return 1


def _dispatch(args: argparse.Namespace, bus: TeamBus, settings: BusSettings) -> int:
    from coop_fc.ops import leader as ops
    from coop_fc.ops.runner import stop_signal_wakeup, stop_signals_interrupt

    verb = args.leader_verb
    if verb == "router":
        _route(bus, settings)
    if verb == "mission":
        return _mission(args, bus)
    if verb == "interactive":
        at_terminal = sys.stdin.isatty()
        with stop_signals_interrupt(), stop_signal_wakeup() as stopped:
            return ops.interactive(bus, stdin=sys.stdin, out=print,
                                   ack_timeout_s=args.ack_timeout_s,
                                   prompt=_prompt if at_terminal else None,
                                   typed=partial(_typed, stopped) if at_terminal else None)
    words = [verb]
    if verb == "goto":
        words += [args.x, args.y, args.z, *([args.speed_mps] if args.speed_mps else [])]
    elif verb == "spacing":
        words.append(args.d)
    elif verb == "altitude":
        words += args.values
    try:
        with stop_signals_interrupt():
            return ops.send_once(
                bus, words, wait_s=args.wait_s, ack_timeout_s=args.ack_timeout_s, out=print
            )
    except ValueError as e:
        print(f"coop-fc leader: {e}", file=sys.stderr)
        return 2


def _prompt(text: str) -> None:
    """The interactive prompt, on stderr as a shell's is: stdout keeps the answers alone (also
    when it is a file or a pipe), said before the prompt is."""
    sys.stdout.flush()
    sys.stderr.write(text)
    sys.stderr.flush()


def _typed(stopped: int, timeout_s: float) -> bool:
    """Whether a line was typed at the terminal, or a stop signal came (`stopped` readable),
    within `timeout_s`: so that the signal's interrupt is raised at once also where it came
    just before the read would begin. A terminal gives its input line by line: none is
    buffered."""
    return bool(select.select([sys.stdin, stopped], [], [], timeout_s)[0])


def _route(bus: TeamBus, settings: BusSettings) -> NoReturn:
    """Run the zenoh router of `bus`'s session until a stop signal ends it (Ctrl-C or SIGTERM,
    raised as KeyboardInterrupt)."""
    from coop_fc.ops.runner import stop_signal_wakeup, stop_signals_interrupt

    where = ", ".join(settings.listen) or "no endpoint (listen is empty)"
    # SIGTERM too, and SIGINT in a shell's background job
    with stop_signals_interrupt(), stop_signal_wakeup() as stopped:
        # Said once the stop signals are taken: a Ctrl-C right after the line stops it.
        print(f"zenoh router {bus.session.info.zid()} running, listening on {where}; "
              "Ctrl-C stops it", flush=True)
        while True:  # only a stop signal ends the wait, its interrupt raised as it ends
            select.select([stopped], [], [])


def _mission(args: argparse.Namespace, bus: TeamBus) -> int:
    from coop_fc.ops.mission import load_mission
    from coop_fc.ops.progress_line import ProgressLine
    from coop_fc.ops.runner import MissionRunner, stop_signals_interrupt

    mission = load_mission(args.file)
    runner: MissionRunner | None = None
    try:
        with stop_signals_interrupt(), ProgressLine(mission) as display:
            runner = MissionRunner(mission, bus, on_progress=display.update)
            result = runner.run()
    except KeyboardInterrupt:  # the runner has sent abort: say what came of it
        outcome = runner.abort_outcome if runner is not None else None
        print(f"mission {mission.name}: interrupted; {outcome or 'no abort sent'}",
              file=sys.stderr)
        return 130
    verdict = "complete" if result.success else "FAILED"
    # A failed mission has sent abort (not one another operator's lease kept from flying):
    # what came of it, as for an interrupted one, since it lands the team.
    aborted = f"; {runner.abort_outcome}" if runner.abort_outcome else ""
    print(
        f"mission {mission.name}: {verdict} after {result.duration_s:.1f} s "
        f"({result.steps_done}/{len(mission.steps)} steps): {result.reason}{aborted}"
    )
    return 0 if result.success else 1

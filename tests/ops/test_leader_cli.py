"""The leader verb's refusals of its own arguments, before any bus session is opened."""

from __future__ import annotations

import contextlib
import io
import os
import pty
import select
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from coop_fc.bus.team_bus import TeamBus
from coop_fc.cli import build_parser, main
from coop_fc.cli.leader import EXITS, exit_codes

CONFIGS = Path(__file__).parents[2] / "configs"


@pytest.mark.parametrize("option", ["--wait-s", "--ack-timeout-s"])
@pytest.mark.parametrize("value", ["nan", "inf", "-1", "0"])
def test_a_duration_that_is_not_finite_and_positive_is_refused(
    option: str, value: str, capsys: pytest.CaptureFixture[str]
) -> None:
    # NaN or inf would make `--wait-s` wait forever, and a NaN, 0 or negative verdict timeout
    # would not wait at all
    with pytest.raises(SystemExit) as exit_:
        build_parser().parse_args(["leader", option, value, "hold"])
    assert exit_.value.code == 2
    assert (f"argument {option}: must be a finite number of seconds > 0, got '{value}'"
            in capsys.readouterr().err)


@pytest.mark.parametrize("team", ["", 'a"b', "a/b"])
def test_a_team_name_is_checked_as_given(team: str, capsys: pytest.CaptureFixture[str]) -> None:
    # an empty --team once fell back to the file's team, and a quote was read as TOML syntax
    assert main(["leader", "--team", team, "--wait-s", "0.5", "hold"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("coop-fc: configuration error: bus defaults (with --team): ")
    assert f"team: {team!r} is not a valid key chunk" in err


def test_set_indexes_the_embedded_defaults_when_no_bus_file_is_given() -> None:
    # once "'listen' is not set, so it has no [0]": the defaults were not data to index
    from coop_fc.cli.leader import bus_settings

    settings = bus_settings(None, "t", ["listen[0]=tcp/127.0.0.1:7999"])
    assert settings.listen == ("tcp/127.0.0.1:7999",) and settings.mode == "peer"


@pytest.mark.parametrize(("verb", "says"), [
    ("hold", "the team hovers there"),
    ("land", "every agent descends together, touches down and disarms"),
    ("abort", "land the team, as land does"),
])
def test_the_help_of_a_stop_says_what_the_team_does(
    verb: str, says: str, capsys: pytest.CaptureFixture[str]
) -> None:
    # once "hold the team", "abort the team": nothing on what the companions do
    with pytest.raises(SystemExit):
        build_parser().parse_args(["leader", verb, "--help"])
    assert says in " ".join(capsys.readouterr().out.split())
    with pytest.raises(SystemExit):
        build_parser().parse_args(["leader", "--help"])
    assert says in " ".join(capsys.readouterr().out.split())


def test_the_help_says_who_moves_the_team_and_who_can_stop_it(
    capsys: pytest.CaptureFixture[str],
) -> None:
    with pytest.raises(SystemExit):
        build_parser().parse_args(["leader", "--help"])
    said = " ".join(capsys.readouterr().out.split())
    assert ("the companions take goto, spacing and altitude only from the operator holding the "
            "team's lease, the first of those running to have joined the team (in the order the "
            "team saw them start, whatever their computers' clocks), and hold, land and abort "
            "from any") in said
    assert "Started while another operator holds it, it says so and sends no goto" in said
    for verb, says in [("goto", "taken only from the operator holding the team's lease"),
                       ("altitude", "taken only from the operator holding the team's lease"),
                       ("land", "taken from any operator, lease or not"),
                       ("mission", "not flown while another operator holds the team's lease")]:
        with pytest.raises(SystemExit):
            build_parser().parse_args(["leader", verb, "--help"])
        assert says in " ".join(capsys.readouterr().out.split()), verb


def _router(endpoint: str, *, sigint_ignored: bool) -> subprocess.Popen[str]:
    from coop_fc.ops.process_group import COOP_FC

    def ignore_sigint() -> None:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # as in a shell's background job

    return subprocess.Popen(
        [*COOP_FC, "leader", "--bus", str(Path(__file__).parents[2] / "configs/zenoh/router.toml"),
         "--set", f'listen=["{endpoint}"]', "router"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=ignore_sigint if sigint_ignored else None)


def test_the_router_says_where_it_listens() -> None:
    # once only "zenoh router <id> running": where clients connect was left to the settings file
    from tests.netutil import free_tcp_port

    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    proc = _router(endpoint, sigint_ignored=False)
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline()
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=10)
    assert first.startswith("zenoh router ")
    assert first.endswith(f" running, listening on {endpoint}; Ctrl-C stops it\n")


@pytest.mark.parametrize("stop", [signal.SIGINT, signal.SIGTERM])
def test_the_router_stops_on_sigint_or_sigterm_also_started_with_sigint_ignored(
    stop: signal.Signals,
) -> None:
    # a router started as a shell's background job once ignored SIGINT, and ran on
    from tests.netutil import free_tcp_port

    proc = _router(f"tcp/127.0.0.1:{free_tcp_port()}", sigint_ignored=True)
    try:
        assert proc.stdout is not None
        assert "running" in proc.stdout.readline()
        proc.send_signal(stop)
        assert proc.wait(timeout=10) == 130
        assert stop.name in exit_codes("router")[130]  # as its --help says
    finally:
        proc.kill()
        proc.wait()


def _read_until(fd: int, marker: bytes, timeout_s: float = 20.0) -> bytes:
    """What a terminal's other end `fd` shows until `marker` (or its closing)."""
    seen = b""
    deadline = time.monotonic() + timeout_s
    while marker not in seen:
        assert time.monotonic() < deadline, seen
        if select.select([fd], [], [], 0.1)[0]:
            try:
                chunk = os.read(fd, 1024)
            except OSError:  # every end of the terminal closed: the process has exited
                chunk = b""
            if not chunk:
                break
            seen += chunk
    return seen


def _interactive_stdout_lines(team: str) -> list[str]:
    """What the prompt says on stdout to `status` and the end of its input, its agents none."""
    from coop_fc.ops.leader import USAGE

    return [*USAGE.splitlines(), "no state received yet",
            f"lease of team '{team}': held by this operator ("]


def _interactive_on_a_terminal(
    team: str, *, sigint_ignored: bool = False, answers_shown: bool = False
) -> tuple[subprocess.Popen[str], int]:
    """`coop-fc leader interactive` typed at a terminal, which also shows its stderr; the
    process and the terminal's other end (stdout a pipe, or with `answers_shown` the terminal
    too, as an operator's is). `sigint_ignored`: started with SIGINT ignored, as a shell starts
    a background job (and a test runner started as one passes on)."""
    from coop_fc.ops.process_group import COOP_FC

    terminal, typed_at = pty.openpty()
    disposition = signal.SIG_IGN if sigint_ignored else signal.SIG_DFL
    proc = subprocess.Popen([*COOP_FC, "leader", "--team", team, "interactive"],
                            stdin=typed_at, stdout=typed_at if answers_shown else subprocess.PIPE,
                            stderr=typed_at, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, disposition))
    os.close(typed_at)
    return proc, terminal


@pytest.mark.process
def test_the_prompt_waits_on_its_line_on_a_terminal_and_the_end_of_the_input_ends_it() -> None:
    # "leader> " was said as a line of its own: each command was typed on the line below it
    from tests.netutil import unique_team

    team = unique_team("prompt")
    proc, terminal = _interactive_on_a_terminal(team)
    try:
        screen = _read_until(terminal, b"leader> ")
        os.write(terminal, b"status\n")
        screen += _read_until(terminal, b"leader> ")
        os.write(terminal, b"\x04")  # Ctrl-D: the end of the input, which echoes nothing
        screen += _read_until(terminal, b"\0")
        assert proc.wait(timeout=10) == 0
        assert "the end of its input" in exit_codes("interactive")[0]  # as its --help says
        assert proc.stdout is not None
        said = proc.stdout.read().splitlines()
    finally:
        proc.kill()
        proc.wait()
        os.close(terminal)
    # the prompt on stderr, as a shell's: the answers on stdout are lines alone
    assert screen == b"leader> status\r\nleader> \r\n"
    expected = _interactive_stdout_lines(team)
    assert said[:-1] == expected[:-1] and said[-1].startswith(expected[-1]), said


@pytest.mark.process
def test_the_prompt_is_not_shown_when_the_commands_come_from_a_pipe() -> None:
    # a script's commands: its transcript was "leader> " lines between the answers
    from coop_fc.ops.process_group import COOP_FC
    from tests.netutil import unique_team

    team = unique_team("prompt")
    done = subprocess.run([*COOP_FC, "leader", "--team", team, "interactive"],
                          input="status\n", capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done
    assert "leader>" not in done.stdout + done.stderr
    said, expected = done.stdout.splitlines(), _interactive_stdout_lines(team)
    assert said[:-1] == expected[:-1] and said[-1].startswith(expected[-1]), said


@pytest.mark.process
@pytest.mark.parametrize(("stop", "sigint_ignored"), [
    (signal.SIGINT, False),  # Ctrl-C
    # started where SIGINT is ignored (a background job): it went on waiting for its input
    (signal.SIGINT, True),
    (signal.SIGTERM, False),  # it was killed by the signal, exit 143, its line left open
], ids=["sigint", "sigint_ignored_by_the_parent", "sigterm"])
def test_the_prompt_interrupted_ends_its_line_before_saying_so_and_exits_130(
    stop: signal.Signals, sigint_ignored: bool
) -> None:
    from tests.netutil import unique_team

    proc, terminal = _interactive_on_a_terminal(unique_team("prompt"),
                                                sigint_ignored=sigint_ignored)
    try:
        screen = _read_until(terminal, b"leader> ")
        proc.send_signal(stop)
        screen += _read_until(terminal, b"\0")
        assert proc.wait(timeout=10) == 130
        assert stop.name in exit_codes("interactive")[130]  # as its --help says
    finally:
        proc.kill()
        proc.wait()
        os.close(terminal)
    assert screen == b"leader> \r\ncoop-fc: interrupted\r\n"


def test_an_interrupt_as_the_prompt_is_written_ends_its_line() -> None:
    # a stop signal taken as the prompt's text went out interrupted its writing, before the
    # read: "leader> coop-fc: interrupted" on one line
    from coop_fc.bus.session import BusSettings, open_session
    from coop_fc.ops.leader import PROMPT, interactive
    from tests.netutil import unique_team

    screen: list[str] = []

    def prompt(text: str) -> None:
        screen.append(text)
        if text == PROMPT:  # its text out, the signal's handler runs as the write returns
            raise KeyboardInterrupt

    team = unique_team("prompt")
    with open_session(BusSettings(team=team)) as session, pytest.raises(KeyboardInterrupt):
        interactive(TeamBus(session, team), stdin=io.StringIO("status\n"), out=lambda _: None,
                    ack_timeout_s=0.2, prompt=prompt)
    assert screen == [PROMPT, "\n"]


# An agent's fail-safe as its companion publishes it (its code the phase entered), and as the
# prompt says it.
_FAILSAFE = "active → landing: own mocap stale for 0.50 s (supervisor.mocap_timeout_s 0.5 s)"
_FAILSAFE_LINE = f"agent leader: failsafe landing: {_FAILSAFE}"


def _publish_failsafe(agent: TeamBus) -> None:
    from coop_fc.bus.schema import StatusEvent

    agent.publish_status(StatusEvent("leader", agent.next_seq("status"), time.time(),
                                     "failsafe", "landing", _FAILSAFE))


def _prompt_loop(screen: list[str], *, interrupt_on: str | None = None) -> list[float]:
    """`interactive` at a terminal: what it writes onto `screen`, the prompt's texts and the
    lines said in their order; the waits it asked of `typed`. The agent's fail-safe is
    published as the prompt first waits, and a line is typed ("status", then the end of the
    input) only once the event and the prompt after it are written. With `interrupt_on`, the
    interrupt comes as that line is said."""
    from coop_fc.bus.session import BusSettings, open_session
    from coop_fc.ops.leader import PROMPT, interactive
    from tests.netutil import unique_team

    waits: list[float] = []

    def out(text: str) -> None:
        screen.append(text)
        if text == interrupt_on:  # its text out, the signal's handler runs as the write returns
            raise KeyboardInterrupt

    team = unique_team("prompt")
    with open_session(BusSettings(team=team)) as session:
        agent = TeamBus(session, team, sender="leader")
        deadline = time.monotonic() + 10.0

        def typed(timeout_s: float) -> bool:
            if not waits:
                _publish_failsafe(agent)
            waits.append(timeout_s)
            time.sleep(0.01)
            shown = _FAILSAFE_LINE in screen and screen[-1] == PROMPT
            return shown or time.monotonic() > deadline

        interactive(TeamBus(session, team), stdin=io.StringIO("status\n"), out=out,
                    ack_timeout_s=0.2, prompt=screen.append, typed=typed)
    return waits


def test_an_event_that_comes_while_the_prompt_waits_is_said_over_its_line_at_once() -> None:
    # an agent's fail-safe was said only once the operator's next line was read: a team landing
    # on one went unseen at the prompt until Enter was pressed
    from coop_fc.ops.leader import ERASE_LINE, IDLE_S, PROMPT, USAGE

    screen: list[str] = []
    waits = _prompt_loop(screen)
    assert screen[:5] == [USAGE, PROMPT, ERASE_LINE, _FAILSAFE_LINE, PROMPT]
    assert screen.count(_FAILSAFE_LINE) == 1  # not said again once the line is read
    assert screen[5] == "no state received yet" and screen[-2:] == [PROMPT, "\n"]
    assert set(waits) == {IDLE_S}


def test_an_interrupt_as_an_event_is_said_at_the_prompt_ends_its_line() -> None:
    from coop_fc.ops.leader import ERASE_LINE, PROMPT

    screen: list[str] = []
    with pytest.raises(KeyboardInterrupt):
        _prompt_loop(screen, interrupt_on=_FAILSAFE_LINE)
    assert screen[-4:] == [PROMPT, ERASE_LINE, _FAILSAFE_LINE, "\n"]


def test_an_event_that_comes_while_a_command_is_answered_is_said_too() -> None:
    # the command's wait for its verdicts took the events that came meanwhile, and they were
    # said nowhere: a fail-safe that came as the team answered a hold went unseen
    from coop_fc.bus.schema import LeaderCommand, StatusEvent
    from coop_fc.bus.session import BusSettings, open_session
    from coop_fc.ops.leader import interactive
    from tests.bus.polling import wait_for
    from tests.netutil import unique_team

    team = unique_team("prompt")
    said: list[str] = []
    with open_session(BusSettings(team=team)) as session:
        agent = TeamBus(session, team, sender="leader")
        token = agent.declare_alive("leader")
        commands = agent.command_inbox()

        def answer() -> None:  # the fail-safe first, then the verdict the command waits for
            cmd = wait_for(commands.drain, timeout_s=10.0)[0]
            assert isinstance(cmd, LeaderCommand)
            _publish_failsafe(agent)
            agent.publish_status(StatusEvent(
                "leader", agent.next_seq("status"), time.time(), "command_accepted", "ok",
                "accepted", command_seq=cmd.seq, command_sender=cmd.sender))

        answering = threading.Thread(target=answer, daemon=True)
        answering.start()
        try:
            assert interactive(TeamBus(session, team), stdin=io.StringIO("hold\nstatus\n"),
                               out=said.append, ack_timeout_s=5.0) == 0
        finally:
            answering.join(timeout=10.0)
            commands.close()
            token.undeclare()
    answered = next(i for i, text in enumerate(said) if text.startswith("hold accepted by"))
    assert said[answered + 1] == _FAILSAFE_LINE, said  # after the line read next
    assert said.count(_FAILSAFE_LINE) == 1


def test_an_event_left_at_the_end_of_the_input_is_said_before_the_prompt_ends() -> None:
    # commands from a pipe: an event that came after the last line was read was said nowhere,
    # the script's transcript ending without the fail-safe that came as it ended
    from coop_fc.bus.session import BusSettings, open_session
    from coop_fc.ops.leader import interactive
    from tests.bus.polling import wait_for
    from tests.netutil import unique_team

    team = unique_team("prompt")
    said: list[str] = []
    with open_session(BusSettings(team=team)) as session:
        agent = TeamBus(session, team, sender="leader")
        heard = agent.status_inbox()

        class Piped:
            """`status`, then the end of the input once the agent's fail-safe has reached
            the session."""

            def __init__(self) -> None:
                self.lines = ["status\n"]

            def readline(self) -> str:
                if self.lines:
                    return self.lines.pop(0)
                _publish_failsafe(agent)
                wait_for(heard.drain, timeout_s=5.0)
                return ""

        try:
            assert interactive(TeamBus(session, team), stdin=Piped(),  # type: ignore[arg-type]
                               out=said.append, ack_timeout_s=0.2) == 0
        finally:
            heard.close()
    assert said[-1] == _FAILSAFE_LINE and said.count(_FAILSAFE_LINE) == 1, said


@contextlib.contextmanager
def _agent_in_view_of_the_prompt(team: str) -> Iterator[TeamBus]:
    """An agent's bus on team `team`, once its session hears the prompt's operator lease: the
    two sessions have found each other, and what the agent publishes reaches the prompt."""
    from coop_fc.bus.session import BusSettings, open_session
    from tests.bus.polling import wait_for

    with open_session(BusSettings(team=team)) as session:
        agent = TeamBus(session, team, sender="leader")
        watch = agent.lease_watch()
        try:
            wait_for(watch.leases, timeout_s=20.0)
        finally:
            watch.close()
        yield agent


@pytest.mark.process
@pytest.mark.parametrize("typed", ["", "stat"], ids=["nothing_typed", "a_line_partly_typed"])
def test_an_event_is_shown_at_the_prompt_as_it_comes_and_the_typed_line_still_taken(
    typed: str,
) -> None:
    # an agent's fail-safe was shown only once Enter was pressed: a team landing on one went
    # unseen by the operator watching the prompt
    from coop_fc.ops.leader import PROMPT
    from tests.netutil import unique_team

    team = unique_team("prompt")
    proc, terminal = _interactive_on_a_terminal(team, answers_shown=True)
    try:
        screen = _read_until(terminal, PROMPT.encode())
        with _agent_in_view_of_the_prompt(team) as agent:
            os.write(terminal, typed.encode())
            _read_until(terminal, typed.encode())  # its echo
            _publish_failsafe(agent)
            shown = _read_until(terminal, f"{_FAILSAFE_LINE}\r\n{PROMPT}".encode(), 5.0)
            os.write(terminal, f"{'status'[len(typed):]}\n".encode())
            answered = _read_until(terminal, PROMPT.encode())
            os.write(terminal, b"\x04")
            answered += _read_until(terminal, b"\0")
        assert proc.wait(timeout=10) == 0
    finally:
        proc.kill()
        proc.wait()
        os.close(terminal)
    # before any line is entered, over the prompt's line (and what is typed of it: back to its
    # start, the line erased), the prompt below
    assert shown.decode() == f"\r\x1b[K{_FAILSAFE_LINE}\r\n{PROMPT}"
    said = answered.decode().splitlines()
    assert said[1] == "no state received yet", said  # the line taken as typed, its first part too
    assert _FAILSAFE_LINE not in answered.decode()  # said once
    assert screen.endswith(PROMPT.encode())


@pytest.mark.process
def test_an_event_is_said_after_the_next_line_when_the_commands_come_from_a_pipe() -> None:
    # a script's transcript keeps the events in their place among the answers, said after the
    # line read next, as at a terminal they were before they were shown as they came
    from coop_fc.ops.leader import USAGE
    from coop_fc.ops.process_group import COOP_FC
    from tests.netutil import unique_team

    team = unique_team("prompt")
    terminal, shown_at = pty.openpty()  # the answers on a terminal: shown at once when said
    proc = subprocess.Popen([*COOP_FC, "leader", "--team", team, "interactive"],
                            stdin=subprocess.PIPE, stdout=shown_at, stderr=shown_at, text=True)
    os.close(shown_at)
    try:
        _read_until(terminal, USAGE.splitlines()[-1].encode() + b"\r\n")
        with _agent_in_view_of_the_prompt(team) as agent:
            _publish_failsafe(agent)
            time.sleep(1.0)  # five of a terminal's waits
            assert not select.select([terminal], [], [], 0.0)[0]  # nothing said meanwhile
            assert proc.stdin is not None
            proc.stdin.write("status\n")
            proc.stdin.close()
            said = _read_until(terminal, b"\0").decode().splitlines()
        assert proc.wait(timeout=10) == 0
    finally:
        proc.kill()
        proc.wait()
        os.close(terminal)
    assert said[:2] == [_FAILSAFE_LINE, "no state received yet"], said


def _asleep(tid: int) -> bool:
    """Whether thread `tid` of this process sleeps in the kernel (Linux: its state), in its wait
    and not only for the interpreter's lock: so still once the others have let it go."""
    def state() -> str:
        return Path(f"/proc/self/task/{tid}/stat").read_text().rsplit(")", 1)[1].split()[0]

    if state() != "S":
        return False
    time.sleep(0.05)  # this thread let the interpreter's lock go meanwhile
    return state() == "S"


def _interrupted_from_another_thread(argv: list[str], ready: Callable[[], object]) -> bool:
    """`coop-fc ARGV` run here, and SIGINT taken by another thread once `ready()` has returned
    and this one waits: as zenoh's threads may take it, or as where it comes just before the
    wait begins (its handler run, the wait not interrupted). Whether this thread's wait ended
    on it (exit 130), not only once it was sent SIGINT of its own."""
    waiting, tid = threading.get_ident(), threading.get_native_id()
    ended, forced = threading.Event(), threading.Event()

    def interrupt() -> None:
        ready()
        deadline = time.monotonic() + 20.0
        while not _asleep(tid) and time.monotonic() < deadline:
            pass
        signal.pthread_kill(threading.get_ident(), signal.SIGINT)
        if not ended.wait(5.0):
            forced.set()
            signal.pthread_kill(waiting, signal.SIGINT)  # its own: it interrupts the wait

    other = threading.Thread(target=interrupt, daemon=True)
    other.start()
    try:
        code = main(argv)
    finally:
        ended.set()
        other.join()
    assert code == 130
    return not forced.is_set()


def test_the_prompt_ends_on_a_stop_signal_that_did_not_interrupt_its_read(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # the interrupt was raised only once a line was typed: a Ctrl-C came to nothing till Enter
    from tests.netutil import unique_team

    terminal, typed_at = pty.openpty()
    with open(typed_at, encoding="utf-8") as typed, \
            open(typed_at, "w", encoding="utf-8", closefd=False) as shown:
        monkeypatch.setattr(sys, "stdin", typed)
        monkeypatch.setattr(sys, "stderr", shown)
        try:
            assert _interrupted_from_another_thread(
                ["leader", "--team", unique_team("prompt"), "interactive"],
                lambda: _read_until(terminal, b"leader> "))
        finally:
            os.close(terminal)


def test_the_router_ends_on_a_stop_signal_that_did_not_interrupt_its_wait(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # it ran on until a second signal
    from tests.netutil import free_tcp_port

    said, out = os.pipe()
    with open(out, "w", encoding="utf-8") as shown:
        monkeypatch.setattr(sys, "stdout", shown)
        try:
            assert _interrupted_from_another_thread(
                ["leader", "--bus", str(CONFIGS / "zenoh/router.toml"), "--set",
                 f'listen=["tcp/127.0.0.1:{free_tcp_port()}"]', "router"],
                lambda: _read_until(said, b"running"))
        finally:
            os.close(said)



def _help_of(verb: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    """`coop-fc leader [VERB] --help`, its whitespace made single spaces."""
    with pytest.raises(SystemExit):
        build_parser().parse_args(["leader", *verb, "--help"])
    return " ".join(capsys.readouterr().out.split())


def test_every_verb_s_help_says_its_exit_codes_and_the_leader_s_help_every_verb_s(
        capsys: pytest.CaptureFixture[str]) -> None:
    # the router's 130 on Ctrl-C, every verb's 2 and 1 were said nowhere
    every = _help_of([], capsys)
    for verb in EXITS:
        own = _help_of([verb], capsys)
        for code, what in exit_codes(verb).items():
            said = f"{code} {' '.join(what.split())}"
            assert said in own and said in every, (verb, said)
    assert exit_codes("router") == {
        1: "the bus session cannot be opened (an endpoint unreachable, or in use)",
        2: 'bus settings whose mode is not "router"; a bad option or argument, or bus settings '
           "refused (the file, --set, --team)",
        130: "stopped by Ctrl-C, SIGINT or SIGTERM, the only way it ends"}


def _unreachable_router() -> list[str]:
    from tests.netutil import free_tcp_port

    return ["--bus", str(CONFIGS / "zenoh/client.toml"), "--set",
            f'connect=["tcp/127.0.0.1:{free_tcp_port()}"]', "--set", "connect_timeout_s=0.2"]


@pytest.mark.parametrize(("argv", "code", "says"), [
    pytest.param(["--wait-s", "0.5", "hold"], 1, "no agent was alive within --wait-s",
                 marks=pytest.mark.process),
    (["goto", "a", "0", "1"], 2, "a value of the command refused (a coordinate"),
    (["mission", "no-such-mission.toml"], 2, "the mission file refused at load"),
    (["router"], 2, 'bus settings whose mode is not "router"'),
    (["--set", "mode=nope", "interactive"], 2, "bus settings refused"),
    (["--ack-timeout-s", "0", "spacing", "1"], 2, "a bad option"),
    (["land", "now"], 2, "a bad option or argument"),
    ([*_unreachable_router(), "abort"], 1, "the bus session cannot be opened"),
])
def test_a_verb_exits_with_the_code_its_help_says(
        argv: list[str], code: int, says: str, capsys: pytest.CaptureFixture[str]) -> None:
    from tests.netutil import unique_team

    try:
        done = main(["leader", "--team", unique_team("exits"), *argv])
    except SystemExit as refused:  # argparse's refusal of an option or argument
        assert isinstance(refused.code, int)
        done = refused.code
    assert done == code, capsys.readouterr()
    verb = next(word for word in argv if word in EXITS)
    assert says in exit_codes(verb)[code]


def _wait_until_caught(pid: int, signum: signal.Signals, timeout_s: float = 30.0) -> None:
    """Until process `pid` has a handler of its own for `signum` (Linux: its SigCgt mask)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        status = Path(f"/proc/{pid}/status").read_text()
        caught = int(next(line for line in status.splitlines()
                          if line.startswith("SigCgt:")).split()[1], 16)
        if caught >> (signum - 1) & 1:
            return
        time.sleep(0.05)
    raise AssertionError(f"process {pid} never caught {signum.name}")


@pytest.mark.process
@pytest.mark.parametrize("stop", [signal.SIGTERM, signal.SIGINT], ids=["sigterm", "sigint"])
def test_a_one_shot_command_stopped_while_it_waits_for_the_team_exits_130(
    stop: signal.Signals,
) -> None:
    # SIGTERM killed it (143); SIGINT, where its parent left it ignored, was not taken at all
    from coop_fc.ops.process_group import COOP_FC
    from tests.netutil import unique_team

    proc = subprocess.Popen(
        [*COOP_FC, "leader", "--team", unique_team("stop"), "--wait-s", "30", "hold"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),  # a background job
    )
    try:
        _wait_until_caught(proc.pid, signal.SIGTERM)  # its handlers in place: the wait begun
        proc.send_signal(stop)
        assert proc.wait(timeout=10) == 130
    finally:
        proc.kill()
        proc.wait()
    assert stop.name in exit_codes("hold")[130]

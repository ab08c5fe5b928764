"""`coop-fc companion`'s ending, in process with its ports replaced: the flight log is closed
whatever comes (a disk error, a second signal), and the flight's exit code is kept."""

from __future__ import annotations

import errno
import os
import signal
import threading
from pathlib import Path

import pytest

from coop_fc.app.companion import EXIT_LANDED
from coop_fc.app.config import load_config
from coop_fc.cli import companion as cli
from coop_fc.flightlog.reader import open_log
from coop_fc.flightlog.records import TOPIC_EVENTS, LogEvent
from coop_fc.flightlog.writer import LogWriter

CONFIG = Path(__file__).parents[2] / "configs" / "companions" / "thesis-leader.toml"


class Port:
    def __init__(self, *_: object, **__: object) -> None:
        pass

    def close(self) -> None:
        pass

    def __enter__(self) -> Port:
        return self

    def __exit__(self, *_: object) -> None:
        pass


class Flight:
    """A companion that logs ten events and lands when `fly` returns; `fly` is set per test."""

    fly = staticmethod(lambda writer, stop: None)
    connecting = False  # in the air: a signal lands it

    def __init__(self, _cfg: object, *, log_writer: LogWriter, **_: object) -> None:
        self.writer = log_writer
        self.events = log_writer.channel(TOPIC_EVENTS, LogEvent)
        self.state = type("State", (), {"supervisor": type("S", (), {"phase": "landed"})})

    def run(self, stop: threading.Event) -> int:
        for i in range(10):
            self.events.write(i, LogEvent("note", f"tick {i}", ""))
        self.fly(self.writer, stop)
        return EXIT_LANDED

    def event(self, text: str) -> None:
        self.events.write(10, LogEvent("note", text, ""))


@pytest.fixture
def companion(monkeypatch: pytest.MonkeyPatch):
    """`cli.run` on the thesis leader's config with fake ports; the signal handlers it installs
    are put back afterwards."""
    monkeypatch.setattr(cli, "make_link", lambda *_: Port())
    monkeypatch.setattr(cli, "NatNetSource", Port)
    monkeypatch.setattr(cli, "TeamLink", Port)
    monkeypatch.setattr(cli, "Companion", Flight)
    handlers = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT)}
    yield lambda log_file: cli.run(load_config(CONFIG, ()), log_file=log_file)
    for s, handler in handlers.items():
        signal.signal(s, handler)


def test_a_log_that_lost_records_is_one_line_on_stderr_and_the_exit_code_stays(
    companion, monkeypatch, tmp_path, capsys
):
    def fill_the_disk(writer: LogWriter, _stop: threading.Event) -> None:
        def full(_data: object) -> int:
            raise OSError(errno.ENOSPC, "No space left on device")

        monkeypatch.setattr(writer._file, "write", full)

    monkeypatch.setattr(Flight, "fly", staticmethod(fill_the_disk))
    path = tmp_path / "f.mcap"
    assert companion(path) == EXIT_LANDED
    err = capsys.readouterr().err.splitlines()
    assert err == [
        f"coop-fc companion: flight log: {path}: 11 record(s) not written, no summary: the "
        f"file ends at byte {path.stat().st_size} (closing failed: [Errno 28] No space left on "
        "device)"
    ]
    assert open_log(path).truncated


def test_a_second_signal_while_the_log_closes_does_not_stop_it_closing(
    companion, monkeypatch, tmp_path
):
    def land_on_signal(_writer: LogWriter, stop: threading.Event) -> None:
        os.kill(os.getpid(), signal.SIGTERM)  # the operator: land
        assert stop.wait(5.0)

    close = LogWriter.close

    def impatient_close(self: LogWriter) -> object:
        os.kill(os.getpid(), signal.SIGTERM)  # the operator again, as the log closes
        return close(self)

    monkeypatch.setattr(Flight, "fly", staticmethod(land_on_signal))
    monkeypatch.setattr(LogWriter, "close", impatient_close)
    path = tmp_path / "f.mcap"
    try:
        code = companion(path)
    except KeyboardInterrupt:
        pytest.fail("the second signal interrupted the closing of the flight log")
    assert code == EXIT_LANDED
    log = open_log(path)
    assert not log.truncated and log.channels[TOPIC_EVENTS].count == 11


def test_a_stop_signal_while_the_ports_open_exits_before_connecting(companion, monkeypatch,
                                                                     tmp_path):
    # the bus open cannot be interrupted: the signal is taken once it returns, never as an
    # exception in the middle of opening (a log or a session left open)
    flew: list[bool] = []

    class SlowBus(Port):
        def __enter__(self) -> SlowBus:
            os.kill(os.getpid(), signal.SIGTERM)  # the operator, while the session opens
            return self

    monkeypatch.setattr(cli, "TeamLink", SlowBus)
    monkeypatch.setattr(Flight, "fly", staticmethod(lambda *_: flew.append(True)))
    path = tmp_path / "f.mcap"
    assert companion(path) == 130
    assert not flew
    log = open_log(path)
    assert not log.truncated
    assert [e["text"] for e in log.payloads(TOPIC_EVENTS)] == [
        "stop signal before connecting: exiting, nothing engaged"]

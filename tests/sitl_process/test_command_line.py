"""`coop-fc sitl --help` (and `python -m sitl --help`) say what every option does and its
default, and which autopilots the process emulates."""

from __future__ import annotations

import argparse
import errno

import pytest

from coop_fc.cli import sitl as sitl_verb
from coop_fc.cli.sitl import parser


def options(p: argparse.ArgumentParser) -> list[argparse.Action]:
    return [a for a in p._actions if a.option_strings and a.dest != "help"]


def test_every_option_says_what_it_does_and_its_default() -> None:
    p = parser()
    help_text = p.format_help()
    for action in options(p):
        assert action.help, f"{action.option_strings[0]} has no help"
        if action.default not in (None, False, []):
            assert "(default" in action.help or "the default" in action.help, (
                f"{action.option_strings[0]} does not say its default"
            )
    assert "(default 14540, PX4's)" in help_text and "(default 1510, Motive's" in help_text


def test_the_description_names_both_emulated_autopilots() -> None:
    description = parser().description or ""
    assert "PX4" in description and "ArduCopter" in description and "NatNet" in description


@pytest.mark.parametrize(("cause", "hinted"), [(errno.EADDRINUSE, True), (errno.ENODEV, False)])
def test_only_a_port_in_use_gets_the_hint_about_another_sitl(monkeypatch, cause, hinted):
    def serve(*_args: object) -> None:
        try:
            raise OSError(cause, "the socket's error")
        except OSError as e:
            raise OSError("cannot do it: the socket's error") from e

    monkeypatch.setattr(sitl_verb, "serve", serve)
    with pytest.raises(SystemExit) as stopped:
        sitl_verb.run(parser().parse_args(["thesis-experiment"]))
    text = str(stopped.value.code)
    assert text.startswith("sitl: cannot do it: the socket's error")
    assert ("another SITL running?" in text) is hinted


@pytest.mark.parametrize(("argv", "message"), [
    (["--speed", "0"], "sitl: argument --speed: must be in [0.05, 20], got 0.0"),
    (["--mavlink-base-port", "70000"],
     "sitl: argument --mavlink-base-port: must be a UDP port in [1, 65519], "
     "got 70000"),
    (["--natnet-rate-hz", "0"], "sitl: argument --natnet-rate-hz: must be in [1, 1000]"),
    (["--natnet-latency-ms", "-5"],  # once "must be in [0, 1], got -0.005": in seconds
     "sitl: argument --natnet-latency-ms: must be in [0, 1000] ms, got -5\n"),
    (["--natnet-latency-ms", "1500"],
     "sitl: argument --natnet-latency-ms: must be in [0, 1000] ms, got 1500\n"),
    (["--natnet-data-port", "70000"], "sitl: argument --natnet-data-port: must be"),
    (["--mocap-dropout", "2"],
     "sitl: argument --mocap-dropout: must be in [0, 1), got 2.0"),
    (["--natnet-restart", "2", "--natnet-restart-down-s", "-1"],
     "sitl: argument --natnet-restart-down-s: must be in [0, 10], got -1.0"),
    (["--natnet-restart", "2", "--natnet-restart-first-frame", "0"],
     "sitl: argument --natnet-restart-first-frame: must be in [1, "),
    (["--natnet-restart", "2", "--natnet-restart", "2.2"],  # the default 0.5 s down overlaps
     "sitl: argument --natnet-restart: must each come once the restart before is "
     "over (at 2 s, down 0.5 s), got 2.2 s"),
    (["--natnet-restart", "2", "--natnet-restart-shift-m", "leadr=0.6,0,0"],
     "sitl: argument --natnet-restart-shift-m: no rigid body 'leadr' is served (bodies: leader, "
     "follower, load); did you mean 'leader'?\n"),
    (["--natnet-restart", "2", "--natnet-restart-shift-m", "0.6,0,0",
      "--natnet-restart-shift-m", "load=0,0,1"],
     "sitl: argument --natnet-restart-shift-m: one shift per body, either every body's or named "
     "ones, got bodies (every), load\n"),
    (["--natnet-restart", "2", "--natnet-restart-shift-m", "leader=11,0,0"],
     "sitl: argument --natnet-restart-shift-m: must be finite and at most 10 m long, got "
     "(11.0, 0.0, 0.0) for 'leader'\n"),
    (["--natnet-restart-shift-m", "0.6,0,0"],  # no restart: it would shift nothing
     "sitl: argument --natnet-restart-shift-m: shifts the poses from a restart on: give "
     "--natnet-restart too\n"),
    (["--mocap-noise-m", "-1"],
     "sitl: argument --mocap-noise-m: must be >= 0 and finite, got -1.0"),
])
def test_a_bad_option_is_refused_naming_the_option_exit_2(argv, message, capsys) -> None:
    # once exit 1 naming the internal field only
    assert sitl_verb.run(parser().parse_args(["thesis-experiment", *argv])) == 2
    assert capsys.readouterr().err.startswith(message)


@pytest.mark.parametrize("value", ["nan", "-1", "0"])
def test_a_duration_that_is_not_a_positive_time_is_refused(value, capsys) -> None:
    # nan once ran forever and -1 exited at once with 0
    with pytest.raises(SystemExit) as stopped:
        parser().parse_args(["thesis-experiment", "--duration-s", value])
    assert stopped.value.code == 2
    assert (f"argument --duration-s: must be a finite number of seconds > 0, got '{value}'"
            in capsys.readouterr().err)


@pytest.mark.parametrize("value", ["leader=0.6,0", "0.6;0;0", "leader=east,0,0"])
def test_a_shift_that_is_not_three_numbers_is_refused(value, capsys) -> None:
    with pytest.raises(SystemExit) as stopped:
        parser().parse_args(["thesis-experiment", "--natnet-restart-shift-m", value])
    assert stopped.value.code == 2
    assert (f"argument --natnet-restart-shift-m: must be [BODY=]E,N,U (three numbers, m ENU), "
            f"got '{value}'" in capsys.readouterr().err)

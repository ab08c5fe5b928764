"""`coop-fc companion --help` says what a lab user needs at the terminal: what the process
waits for, what a signal does and every exit code the companion returns."""

from __future__ import annotations

import contextlib
import io

import pytest

from coop_fc.app import companion
from coop_fc.app.config import LinkSection
from coop_fc.cli import build_parser


def companion_help() -> str:
    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.raises(SystemExit):
        build_parser().parse_args(["companion", "--help"])
    return " ".join(out.getvalue().split())


def test_help_names_every_exit_code() -> None:
    text = companion_help()
    codes = {
        companion.EXIT_LANDED: "landed",
        2: "configuration error",
        companion.EXIT_REFUSED: "refused to fly",
        companion.EXIT_LINK_LOST: "autopilot link lost",
        companion.EXIT_HANDED_BACK: "handed back in the air",
        companion.EXIT_CUT_SHORT: "landed cut short",
        130: "interrupted twice",
    }
    for code, meaning in codes.items():
        assert f"{code} {meaning}" in text, code


def test_help_says_what_a_signal_does_and_how_long_it_waits_for_the_autopilot() -> None:
    text = companion_help()
    assert "SIGINT (Ctrl-C) or SIGTERM: land if airborne" in text
    # once "...; while the ports open, once they are": which was taken when, unsaid
    assert ("one that comes while the ports open is taken once they are open (the team bus's "
            "open, up to bus.connect_timeout_s, cannot be interrupted)") in text
    assert f"link.connect_timeout_s ({LinkSection.connect_timeout_s:g} s by default)" in text
    assert "--config FILE.toml the companion's configuration" in text

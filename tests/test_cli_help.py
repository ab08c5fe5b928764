"""The verbs' help spells their arguments as README.md and the docs write them."""

from __future__ import annotations

import pytest

from coop_fc.cli import build_parser


def help_of(verb: str, capsys: pytest.CaptureFixture[str]) -> str:
    with pytest.raises(SystemExit) as shown:
        build_parser().parse_args([verb, "--help"])
    assert shown.value.code == 0
    return " ".join(capsys.readouterr().out.split())


@pytest.mark.parametrize(("verb", "spelled"), [
    # once "--out OUT" and a lowercase "scenario", where README writes `--out DIR`, SCENARIO
    ("sim", ["--out DIR", "SCENARIO"]),
    ("reproduce", ["[--out DIR]"]),
    ("demo", ["[--out DIR]", "[--scenario SCENARIO]"]),
    ("sitl", ["[--out DIR]", "SCENARIO"]),
])
def test_an_output_folder_is_dir_and_a_scenario_scenario(verb, spelled, capsys):
    usage = help_of(verb, capsys).split(" options: ")[0]
    for text in spelled:
        assert text in usage, usage


def test_sim_says_a_diverged_world_exits_1(capsys):
    assert "1 when one fails or the world diverges (one line on stderr)" in help_of("sim", capsys)


VERBS = [["companion"], ["sitl"], ["sim"], ["reproduce"], ["demo"], ["leader"],
         ["leader", "goto"], ["leader", "altitude"], ["leader", "mission"], ["log"],
         ["log", "info"], ["log", "export"], ["log", "plot"], ["log", "replay"], ["config"],
         ["config", "show"]]


@pytest.mark.parametrize("verb", VERBS, ids=" ".join)
def test_every_help_fits_an_80_column_terminal(verb, capsys, monkeypatch):
    # reproduce's once came out as its source's 100-column lines, broken again by the terminal
    monkeypatch.setenv("COLUMNS", "80")
    with pytest.raises(SystemExit):
        build_parser().parse_args([*verb, "--help"])
    too_long = [line for line in capsys.readouterr().out.splitlines() if len(line) > 80]
    assert too_long == []


def test_reproduce_says_each_exit_code(capsys):
    text = help_of("reproduce", capsys)
    assert ("Exit 0 when every done-criterion holds, 1 when one fails (each failure is printed "
            "with its numbers) or a run diverges (one line on stderr), 2 on a configuration "
            "error") in text


def test_log_says_its_exit_codes(capsys):
    text = help_of("log", capsys)
    assert "Each exits 0 when done, 2 with one line naming the file and the reason" in text
    assert "replay also 1 when a setpoint differs from the log's" in text

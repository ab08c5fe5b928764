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

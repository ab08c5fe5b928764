"""`coop-fc config show`: the effective configuration, overrides applied, errors as at start."""

from __future__ import annotations

import json

from coop_fc.cli import main


def test_show_prints_defaults_and_overrides(capsys):
    code = main(["config", "show", "companion", "configs/companions/thesis-leader.toml",
                 "--set", "control.rate_hz=250.0"])
    assert code == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["control"]["rate_hz"] == 250.0
    assert shown["vehicle"]["id"] == "leader"
    # A value the file leaves to its default is shown too.
    assert shown["link"]["timesync_rate_hz"] == 2.0


def test_show_resolves_a_scenario_by_name_with_its_vehicle_types(capsys):
    assert main(["config", "show", "scenario", "thesis-experiment", "--set", "seed=7"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["scenario"]["seed"] == 7
    assert len(shown["vehicle_types"]) == len(shown["scenario"]["vehicles"])


def test_bad_value_is_refused_with_file_key_and_reason(capsys):
    code = main(["config", "show", "companion", "configs/companions/thesis-leader.toml",
                 "--set", "control.rate_hz=5.0"])
    assert code == 2
    err = capsys.readouterr().err
    assert "thesis-leader.toml" in err and "control" in err and "rate_hz must be in" in err

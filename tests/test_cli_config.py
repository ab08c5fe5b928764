"""`coop-fc config show`: the effective configuration, overrides applied, errors as at start; and
the one line any verb prints for an output path it cannot make."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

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


def test_a_controller_limit_the_core_refuses_stops_show_and_start_alike(capsys):
    for verb in (["config", "show", "companion"], ["companion", "--config"]):
        code = main([*verb, "configs/companions/thesis-leader.toml",
                     "--set", "control.max_tilt_rad=3.0"])
        assert code == 2
        assert capsys.readouterr().err == (
            "coop-fc: configuration error: configs/companions/thesis-leader.toml (with --set): "
            "control: max_tilt_rad must be in (0, π/2), got 3.0\n")


def test_an_output_path_that_cannot_be_made_is_one_line_and_exit_2(tmp_path, capsys):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    for args, path in (
        (["sim", "thesis-experiment", "--out", str(blocker / "run")], blocker / "run"),
        (["reproduce", "pvtol", "--out", str(blocker / "repro")], blocker / "repro" / "pvtol"),
        (["companion", "--config", "configs/companions/thesis-leader.toml",
          "--log-file", str(blocker / "log" / "leader.mcap")], blocker / "log"),
    ):
        assert main(args) == 2, args
        err = capsys.readouterr().err
        assert err.endswith(f"coop-fc: cannot write {path}: Not a directory\n"), err


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full (a disk always full)")
def test_a_flight_log_the_disk_refuses_at_open_is_one_line_and_exit_2(capsys):
    args = ["companion", "--config", "configs/companions/thesis-leader.toml",
            "--log-file", "/dev/full"]
    assert main(args) == 2
    assert capsys.readouterr().err == "coop-fc: cannot write /dev/full: No space left on device\n"


def test_a_config_path_that_cannot_be_read_is_a_configuration_error(tmp_path, capsys):
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\x00\xff\xfe garbage")
    for path, reason in ((binary, "not UTF-8 text (byte 1: invalid start byte)"),
                         (tmp_path, "cannot read: is a directory")):
        for args in (["config", "show", "companion", str(path)],
                     ["companion", "--config", str(path)]):
            assert main(args) == 2, args
            err = capsys.readouterr().err
            assert err == f"coop-fc: configuration error: {path}: {reason}\n", args


def test_demo_refuses_a_bad_scenario_or_mission_before_starting_anything(tmp_path, capsys):
    bad_mission = tmp_path / "m.toml"
    bad_mission.write_text("schema_version = 1\n")
    for args, reason in ((["--scenario", "nope"], "nope: no such scenario"),
                         (["--mission", str(bad_mission)], f"{bad_mission}: name: missing")):
        assert main(["demo", *args, "--out", str(tmp_path / "runs")]) == 2
        assert reason in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()

"""`coop-fc reproduce`: parameter errors name file and key; failures exit non-zero with reasons."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from coop_fc.cli import main
from coop_fc.typed_config import ConfigError
from sitl.thesis.params import load_params


def test_unknown_key_names_file_and_key(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[load]\nmas_kg = 1.0\n")
    with pytest.raises(ConfigError) as info:
        load_params("cooperative", bad)
    assert str(bad) in str(info.value) and "load.mas_kg" in str(info.value)


def test_initial_state_off_the_cables_is_rejected(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[initial]\np_1_m = [-1.0, 0.0]\n")
    with pytest.raises(ConfigError, match="violates cable 1"):
        load_params("cooperative", bad)


def test_cli_reports_config_error_with_exit_2(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[gains]\nk_p_1 = -1.0\n")
    code = main(["reproduce", "cooperative", "--params", str(bad), "--out", str(tmp_path)])
    assert code == 2
    assert capsys.readouterr().err == (f"coop-fc: configuration error: {bad}: gains.k_p_1: must "
                                       "be positive and finite, got -1.0\n")


def test_a_refusal_names_the_shipped_table_as_in_the_project_and_a_params_file_as_given(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    # the shipped table was named by its absolute path, the install's, wherever it was run
    monkeypatch.chdir(tmp_path)
    assert main(["reproduce", "pvtol", "--set", "nope=1", "--no-progress"]) == 2
    assert capsys.readouterr().err.startswith(
        "coop-fc: configuration error: configs/reproduce/pvtol.toml (with --set): nope: "
        "unknown key (known: ")
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "bad.toml").write_text("[gains]\nk_p_1 = -1.0\n")
    assert main(["reproduce", "cooperative", "--params", "mine/bad.toml", "--no-progress"]) == 2
    assert capsys.readouterr().err == ("coop-fc: configuration error: mine/bad.toml: gains.k_p_1: "
                                       "must be positive and finite, got -1.0\n")
    assert not (tmp_path / "runs").exists()


def test_short_horizon_fails_convergence_with_reason(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["reproduce", "cooperative", "--out", str(tmp_path), "--no-progress",
                 "--set", "sim.t_final_s=3.0"])
    out = capsys.readouterr().out
    assert code == 1
    assert "FAIL proposed: final state at the exact equilibrium" in out
    summary = json.loads((tmp_path / "cooperative" / "summary.json").read_text())
    assert summary["passed"] is False
    assert set(summary["laws"]["impedance"]["final"]) == {
        "x_1", "y_1", "x_2", "y_2", "x_l", "y_l", "theta_l"}
    assert summary["thesis_reported"]["x_2"] == 0.9177
    assert (tmp_path / "cooperative" / "cooperative_fig4-3_lateral_position.png").stat().st_size


def test_pushing_with_hanging_cables_is_said_so(tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    # the FAIL once said "pushes only at the horizontal-cable start" for a whole run of it
    code = main(["reproduce", "cooperative-pvtol", "--out", str(tmp_path), "--no-progress",
                 "--set", "pvtol_agents.k_13=3.755", "--set", "pvtol_agents.k_14=2.742",
                 "--set", "sim.t_final_s=5.0"])
    out = capsys.readouterr().out
    assert code == 1
    assert "FAIL proposed: no cable pushing once the cables hang: pushes with hanging cables" in out

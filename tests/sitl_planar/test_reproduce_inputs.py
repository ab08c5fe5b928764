"""`coop-fc reproduce` on bad tables and diverging runs: a named key or one line, no traceback."""

from __future__ import annotations

from pathlib import Path

import pytest

from coop_fc.cli import main
from coop_fc.typed_config import ConfigError
from sitl.thesis.params import load_params


def test_log_step_not_a_whole_number_of_integration_steps_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match=r"sim\.log_step_s: must be a whole number"):
        load_params("pvtol", overrides=("sim.log_step_s=0.0015",))


def test_horizon_not_a_whole_number_of_log_steps_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match=r"sim\.t_final_s: must be a whole number"):
        load_params("pvtol", overrides=("sim.t_final_s=0.015",))


@pytest.mark.parametrize("target", ["pvtol", "cooperative", "cooperative-pvtol"])
def test_unsupported_schema_version_is_rejected(target: str) -> None:
    with pytest.raises(ConfigError, match="schema_version: 2 is not supported"):
        load_params(target, overrides=("schema_version=2",))


def test_a_negative_crosswind_seed_is_a_config_error_naming_the_key(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["reproduce", "pvtol", "--out", str(tmp_path), "--no-progress",
                 "--set", "crosswind.seed=-1"])
    err = capsys.readouterr().err
    assert code == 2
    assert "crosswind.seed: must be >= 0, got -1" in err and "Traceback" not in err


def test_positive_gains_that_make_an_unstable_chain_are_rejected() -> None:
    # s⁴ + s³ + s² + s + 10 has roots in the right half-plane although every gain is positive.
    with pytest.raises(ConfigError, match=r"gains\.k_tra: .* not Hurwitz"):
        load_params("pvtol", overrides=("gains.k_tra=[10.0, 1.0, 1.0, 1.0]",))


def test_the_shipped_gains_make_hurwitz_chains_by_routh() -> None:
    # Routh for s⁴ + a3 s³ + a2 s² + a1 s + a0: every a > 0, a3 a2 > a1, a3 a2 a1 > a1² + a3² a0;
    # an independent check of what the loader accepts with its roots.
    gains = load_params("pvtol").gains
    for a0, a1, a2, a3 in (gains.k_tra, gains.k_alt):
        assert min(a0, a1, a2, a3) > 0.0
        assert a3 * a2 > a1
        assert a3 * a2 * a1 > a1 * a1 + a3 * a3 * a0


def test_a_run_that_diverges_is_one_line_and_exit_1(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    # A stable chain whose poles (-3000 1/s, four times) are too fast for the 1 ms RK4 step.
    code = main(["reproduce", "pvtol", "--out", str(tmp_path), "--no-progress",
                 "--set", "gains.k_alt=[8.1e13, 1.08e11, 5.4e7, 12000.0]",
                 "--set", "crosswind.enabled=false", "--set", "sim.t_final_s=0.5"])
    err = capsys.readouterr().err
    assert code == 1
    assert "pvtol: the simulation diverged" in err and "non-finite state" in err


def test_params_with_all_is_refused_on_stderr(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["reproduce", "all", "--set", "sim.t_final_s=1"])
    captured = capsys.readouterr()
    assert code == 2
    assert "name the target instead of 'all'" in captured.err and captured.out == ""

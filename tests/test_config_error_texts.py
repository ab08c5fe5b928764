"""Every configuration error names the file, the full dotted key the user writes in the file or
after `--set`, and the reason, in one form: whether a value's type, an unknown key, a section's
own check or one across sections refused it, for companion configs, scenarios, missions and the
thesis' parameter tables."""

from __future__ import annotations

from pathlib import Path

import pytest

from coop_fc.cli import main
from sitl.thesis.params import CONFIG_DIR, TABLE_FILES

COMPANION = "configs/companions/thesis-leader.toml"
SCENARIO = "configs/scenarios/thesis-experiment.toml"
MISSION = "configs/missions/thesis_transport.toml"
PREFIX = "coop-fc: configuration error: "


def _variant(tmp_path: Path, shipped: str, old: str, new: str) -> Path:
    """A copy of the shipped file `shipped` with its first `old` made `new`."""
    text = Path(shipped).read_text()
    assert old in text
    path = tmp_path / Path(shipped).name
    path.write_text(text.replace(old, new, 1))
    return path


def _refusal(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    """The one line a verb refused `argv` with (exit 2), without the common prefix."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(PREFIX) and err.count("\n") == 1, err
    return err.removeprefix(PREFIX).rstrip("\n")


@pytest.mark.parametrize(("overrides", "message"), [
    # a section's own check (once "control: rate_hz must be in 20..1000, got 5.0")
    (["control.rate_hz=5"], f"{COMPANION} (with --set): control.rate_hz: must be in 20..1000, "
     "got 5.0"),
    (["mocap.data_port=0"], f"{COMPANION} (with --set): mocap.data_port: must be in 1..65535, "
     "got 0"),
    (['link.url="udpin:127.0.0.1:99999"'], f"{COMPANION} (with --set): link.url: the port must "
     "be in 1..65535, got 99999"),
    # the whole URL quoted (once "must be HOST:PORT, got '127.0.0.1'"), whatever is wrong in it
    (['link.url="udpin:127.0.0.1"'], f"{COMPANION} (with --set): link.url: must be "
     "udpin:HOST:PORT or udpout:HOST:PORT, got 'udpin:127.0.0.1'"),
    (['link.url="udpout:10.0.0.1:abc"'], f"{COMPANION} (with --set): link.url: must be "
     "udpin:HOST:PORT or udpout:HOST:PORT, got 'udpout:10.0.0.1:abc'"),
    (['link.url="udpin"'], f"{COMPANION} (with --set): link.url: must be udpin:HOST:PORT or "
     "udpout:HOST:PORT, got 'udpin'"),
    (['link.url="serial:/dev/ttyACM0:57600"'], f"{COMPANION} (with --set): link.url: must be "
     "udpin:HOST:PORT or udpout:HOST:PORT, got 'serial:/dev/ttyACM0:57600'"),
    (['link.url="tcp:127.0.0.1:5760"'], f"{COMPANION} (with --set): link.url: must be "
     "udpin:HOST:PORT or udpout:HOST:PORT, got 'tcp:127.0.0.1:5760'"),
    (['team.teammates=["follower", "a/b"]'], f"{COMPANION} (with --set): team.teammates[1]: "
     "'a/b' is not a valid key chunk (letters, digits, '_', '-', '.' only)"),
    (["commands.geofence.max_enu_m=[3.0, -4.0, 2.5]"], f"{COMPANION} (with --set): "
     "commands.geofence.max_enu_m[1]: -4.0 must be above min_enu_m[1] (-3.0), the box's y side"),
    # a check across two keys of a section, naming the one refused
    (["mission.land_follow_max_speed_mps=0.3"], f"{COMPANION} (with --set): "
     "mission.land_follow_max_speed_mps: must exceed land_speed_mps (0.3 m/s), got 0.3: a "
     "follower lands no slower than its own ramp"),
    # a type error
    (['control.rate_hz="fast"'], f"{COMPANION} (with --set): control.rate_hz: expected a number, "
     "got str 'fast'"),
    # an unknown key
    (["control.rate=100"], f"{COMPANION} (with --set): control.rate: unknown key (known: "
     "damping_limit_n, damping_n_s_per_m, max_thrust_fraction, max_tilt_rad, "
     "min_thrust_fraction, objective, rate_hz, reference_speed_mps, spin_s, spin_whole_period, "
     "trigger); did you mean 'rate_hz'?"),
    # an unknown key like none of those there are: no guess
    (["control.xyz=1"], f"{COMPANION} (with --set): control.xyz: unknown key (known: "
     "damping_limit_n, damping_n_s_per_m, max_thrust_fraction, max_tilt_rad, "
     "min_thrust_fraction, objective, rate_hz, reference_speed_mps, spin_s, spin_whole_period, "
     "trigger)"),
    # a --set override that cannot be applied
    (["control.rate_hz=100", "control.rate_hz=200"], "--set: control.rate_hz: given twice "
     "(control.rate_hz=100, then control.rate_hz=200): give each key once"),
])
def test_a_companion_config_error_names_the_dotted_key(overrides, message, capsys) -> None:
    sets = [arg for o in overrides for arg in ("--set", o)]
    assert _refusal(["companion", "--config", COMPANION, *sets], capsys) == message


def test_a_companion_file_error_names_the_file_and_the_dotted_key(tmp_path, capsys) -> None:
    path = _variant(tmp_path, COMPANION, "rate_hz = 100.0", "rate_hz = 5000.0")
    assert _refusal(["companion", "--config", str(path)], capsys) == (
        f"{path}: control.rate_hz: must be in 20..1000, got 5000.0")


@pytest.mark.parametrize(("old", "new", "message"), [
    ("step_s = 0.001", "step_s = 0.01", "sim.step_s: must be in (0, 0.002], got 0.01"),
    ("step_s = 0.001", "step_s = 0.001\nmocap_latency_s = -0.1",
     "sim.mocap_latency_s: must be >= 0 and finite, got -0.1"),
    ("step_s = 0.001", 'step_s = "short"', "sim.step_s: expected a number, got str 'short'"),
    ("step_s = 0.001", "step_s = 0.001\nsteps = 3", "sim.steps: unknown key (known: "
     "control_rate_hz, inner_loop, mocap_latency_s, mocap_noise_m, mocap_rate_hz, step_s); did "
     "you mean 'step_s'?"),
])
def test_a_scenario_file_error_names_the_dotted_key(old, new, message, tmp_path, capsys) -> None:
    path = _variant(tmp_path, SCENARIO, old, new)
    assert _refusal(["sitl", str(path)], capsys) == f"{path}: {message}"
    assert _refusal(["sim", str(path), "--out", str(tmp_path / "out")], capsys) == (
        f"{path}: {message}")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(("override", "message"), [
    ("sim.inner_loop.rate_hz=20", "sim.inner_loop.rate_hz: must be in [50, 2000], got 20.0"),
    ("cables[1].vehicle=5", "cables[1].vehicle: must be below 2 (there are 2 vehicles, indexed "
     "from 0), got 5"),
    ("load.spec.mass_kg=-1", "load.spec.mass_kg: must be > 0, got -1.0"),
    ('vehicles[0].autopilot="ardupilt"', "vehicles[0].autopilot: must be one of 'px4', "
     "'ardupilot', got 'ardupilt'; did you mean 'ardupilot'?"),
    ("vehicles[1].battery_start_pct=120",
     "vehicles[1].battery_start_pct: must be in 0..100, got 120.0"),
    ("mission.land_follow_max_speed_m_s=0.2", "mission.land_follow_max_speed_m_s: must exceed "
     "land_speed_m_s (0.25 m/s), got 0.2: a follower lands no slower than its own ramp"),
    ("mission.faults=[{kind='leader_lands_fast', start_s=0.0}]", "mission.faults[0].speed_m_s: "
     "must be positive and finite, got 0.0"),
])
def test_a_scenario_override_error_names_the_dotted_key(override, message, tmp_path,
                                                        capsys) -> None:
    assert _refusal(["sim", SCENARIO, "--out", str(tmp_path / "out"),
                     "--set", override], capsys) == f"{SCENARIO} (with --set): {message}"


def test_a_shipped_scenario_is_named_from_the_project_in_any_working_folder(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    # once by its absolute path: "/…/configs/scenarios/thesis-experiment.toml (with --set): …"
    monkeypatch.chdir(tmp_path)
    said = f"{SCENARIO} (with --set): seed: expected an integer, got str 'x'"
    for argv in (["sim", "thesis-experiment", "--out", str(tmp_path / "out")],
                 ["sitl", "thesis-experiment"],
                 ["config", "show", "scenario", "thesis-experiment"]):
        assert _refusal([*argv, "--set", "seed=x"], capsys) == said, argv
    assert _refusal(["reproduce", "pvtol", "--out", str(tmp_path / "out"), "--set",
                     "sim.log_step_s=0"], capsys) == (
        "configs/reproduce/pvtol.toml (with --set): sim.log_step_s: must be positive and "
        "finite, got 0.0")
    # the demo's default mission, for a scenario without its agents
    assert _refusal(["demo", "--scenario", "three-agents-plate", "--out",
                     str(tmp_path / "runs")], capsys) == (
        f"{MISSION}: agents: follower: not a vehicle of scenario 'three-agents-plate' (its "
        "vehicles: leader, left, right)")
    assert not (tmp_path / "out").exists() and not (tmp_path / "runs").exists()


@pytest.mark.parametrize(("old", "new", "message"), [
    ("tolerance_m = 0.15", "tolerance_m = 0.0", "steps[1].tolerance_m: must be > 0, got 0.0"),
    ("hold_s = 1.0", 'hold_s = "long"', "steps[0].hold_s: expected a number, got str 'long'"),
    ('agents = ["leader", "follower"]', 'agents = ["leader", "fol/lower"]',
     "agents[1]: 'fol/lower' is not a valid key chunk (letters, digits, '_', '-', '.' only)"),
])
def test_a_mission_file_error_names_the_dotted_key(old, new, message, tmp_path, capsys) -> None:
    path = _variant(tmp_path, MISSION, old, new)
    assert _refusal(["config", "show", "mission", str(path)], capsys) == f"{path}: {message}"
    assert _refusal(["demo", "--mission", str(path), "--out", str(tmp_path / "runs")], capsys) == (
        f"{path}: {message}")
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize(("target", "override", "message"), [
    # a section's own check (once "sim: sim.rtol must be positive, got 0.0")
    ("cooperative", "sim.rtol=0", "sim.rtol: must be positive and finite, got 0.0"),
    ("cooperative", "agent_2.mass_kg=0", "agent_2.mass_kg: must be positive and finite, got 0.0"),
    ("pvtol", "sim.log_step_s=0.0015", "sim.log_step_s: must be a whole number of "
     "integration_step_s (0.001), got 0.0015"),
    ("pvtol", "sim.integration_step_s=1", "sim.integration_step_s: must not exceed log_step_s "
     "(0.01), got 1.0"),
    ("pvtol", "crosswind.force_bound_n=-1", "crosswind.force_bound_n: must be >= 0 and finite, "
     "got -1.0"),
    ("pvtol", "gains.k_tra=[10.0, 1.0, 1.0, 1.0]", "gains.k_tra: the closed chain s^4 + K_4 s^3 + "
     "K_3 s^2 + K_2 s + K_1 is not Hurwitz (a root at 0.9376+1.362j 1/s); every gain must be "
     "positive and the Routh conditions hold"),
    # a check across sections, or of the table's root
    ("pvtol", "crosswind.hold_s=0.0015", "crosswind.hold_s: must be a whole number of "
     "sim.integration_step_s (0.001), got 0.0015"),
    ("pvtol", "initial.thrust_n=0", "initial.thrust_n: must be positive (u = 0 is the law's "
     "singularity), got 0.0"),
    ("cooperative", "gravity_m_s2=0", "gravity_m_s2: must be positive and finite, got 0.0"),
    ("cooperative-pvtol", "schema_version=2", "schema_version: 2 is not supported (this is 1)"),
    ("cooperative", "initial.p_1_m=[-1.0, 0.0]", "initial.p_1_m: violates cable 1: 0.500000 m "
     "from its anchor (initial.p_l_m, initial.theta_l_rad) but agent_1.cable_length_m = 1.1 m"),
    # once a traceback from the equilibrium the run is scored against
    ("cooperative", "objective.y_2_d_m=5", "objective.y_2_d_m: 5.0 puts the cables' anchors "
     "5.400 m apart vertically at rest, more than the bar's length 2l = 1.0 m: no equilibrium "
     "with vertical cables (each anchor hangs agent_i.cable_length_m below its agent's "
     "objective)"),
])
def test_a_reproduce_table_error_names_the_dotted_key(target, override, message, tmp_path,
                                                      capsys) -> None:
    # named as in the project, not by the install's absolute path
    table = f"configs/reproduce/{TABLE_FILES[target]}"
    assert (CONFIG_DIR / TABLE_FILES[target]).is_file()
    assert _refusal(["reproduce", target, "--out", str(tmp_path / "out"),
                     "--set", override], capsys) == f"{table} (with --set): {message}"
    assert not (tmp_path / "out").exists()


def test_a_reproduce_params_file_error_names_the_file_and_the_dotted_key(tmp_path,
                                                                          capsys) -> None:
    path = tmp_path / "params.toml"
    path.write_text("[pvtol_agents]\nk_13 = 0.0\n")
    assert _refusal(["reproduce", "cooperative-pvtol", "--params", str(path),
                     "--out", str(tmp_path / "out")], capsys) == (
        f"{path}: pvtol_agents.k_13: must be positive and finite, got 0.0")


@pytest.mark.parametrize(("section", "typo", "meant"), [
    # once the 32 keys of [supervisor] alone, to be read through for the one misspelt
    ("supervisor", "own_mocap_stale_ss", "own_mocap_stale_s"),
    ("checks", "set_param", "set_params"),
    ("link", "conect_timeout_s", "connect_timeout_s"),
])
def test_a_misspelt_key_in_a_file_is_refused_with_the_key_meant(section, typo, meant, tmp_path,
                                                              capsys) -> None:
    path = _variant(tmp_path, COMPANION, f"[{section}]\n", f"[{section}]\n{typo} = 1\n")
    refusal = _refusal(["companion", "--config", str(path)], capsys)
    assert refusal.startswith(f"{path}: {section}.{typo}: unknown key (known: ")
    assert refusal.endswith(f"); did you mean {meant!r}?")

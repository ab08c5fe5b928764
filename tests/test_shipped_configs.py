"""Every TOML file shipped in configs/ loads through its schema, and every scenario flies.

Per kind of file, one place names the schema it is read with; a file in configs/ that no test
here reads is a failure too (a config nobody loads is a config nobody checked).
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from coop_fc import typed_config
from coop_fc.app.config import load_config, settings_digest, team_settings
from coop_fc.bus.session import BusSettings
from coop_fc.flightlog.replay import load_import_settings
from coop_fc.ops.mission import load_mission
from sitl import lockstep
from sitl.physics.spec import VehicleSpec
from sitl.scenario import available, load_scenario
from sitl.thesis.params import TABLE_FILES, load_params

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def _files(kind: str) -> list[Path]:
    return sorted((CONFIGS / kind).glob("*.toml"))


def test_every_shipped_file_belongs_to_a_known_kind():
    known = {"companions", "missions", "replay", "reproduce", "scenarios", "vehicle_types",
             "zenoh"}
    kinds = {p.parent.name for p in CONFIGS.rglob("*.toml")}
    assert kinds <= known, f"configs/ has files of unchecked kinds: {sorted(kinds - known)}"


@pytest.mark.parametrize("path", _files("companions"), ids=lambda p: p.stem)
def test_companion_configs_load(path):
    load_config(path, ())


@pytest.mark.parametrize("path", _files("missions"), ids=lambda p: p.stem)
def test_mission_files_load(path):
    assert load_mission(path).steps


@pytest.mark.parametrize("path", _files("replay"), ids=lambda p: p.stem)
def test_replay_settings_load(path):
    # a replay of them is in tests/flightlog/test_replay.py
    assert load_import_settings(path).params.terms


@pytest.mark.parametrize("path", _files("zenoh"), ids=lambda p: p.stem)
def test_zenoh_settings_load(path):
    typed_config.load_file(BusSettings, path)


@pytest.mark.parametrize("path", _files("vehicle_types"), ids=lambda p: p.stem)
def test_vehicle_types_load(path):
    spec = typed_config.load_file(VehicleSpec, path)
    assert spec.mass_kg > 0.0


def test_every_reproduction_table_loads():
    shipped = {p.name for p in _files("reproduce")}
    assert shipped == set(TABLE_FILES.values())
    for target in TABLE_FILES:
        load_params(target)


@pytest.mark.parametrize("name", available())
def test_every_scenario_takes_off(name):
    """Half a second of each scenario: it loads, builds its world and flies finite numbers."""
    result = lockstep.run(load_scenario(name), max_duration_s=0.5)
    trace = result.trace
    assert trace.t_s and trace.t_s[-1] >= 0.4
    last = trace.vehicle_p[-1]
    assert all(math.isfinite(c) for p in last for c in p)
    assert all(0.0 <= u <= 1.0 for u in trace.thrust_sp[-1])


def test_a_broken_scenario_is_refused_with_file_and_key(tmp_path):
    """Negative check: the smoke test above would catch a bad shipped file."""
    bad = tmp_path / "broken.toml"
    text = (CONFIGS / "scenarios" / "thesis-experiment.toml").read_text()
    bad.write_text(text.replace("seed =", "seeed =", 1))
    with pytest.raises(typed_config.ConfigError) as err:
        load_scenario(str(bad))
    assert "broken.toml" in str(err.value) and "seeed" in str(err.value)


@pytest.mark.parametrize(("override", "reason"), [
    ("controller.max_tilt_rad=3.0", "must be in (0, π/2), got 3.0"),
    ("controller.damping_n_s_per_m=-1.0", "must be >= 0"),
    ("controller.max_thrust_fraction=1.5", "need 0 <= min_thrust_fraction"),
])
def test_a_scenario_controller_the_core_refuses_is_refused_at_load(override, reason):
    with pytest.raises(typed_config.ConfigError) as err:
        load_scenario("thesis-experiment", (override,))
    assert err.value.key == override.split("=")[0] and reason in err.value.reason


@pytest.mark.parametrize("flavour", ["", "-ardupilot"])
def test_the_thesis_teams_configs_share_their_team_settings(flavour):
    leader, follower = (load_config(CONFIGS / "companions" / f"thesis-{role}{flavour}.toml", ())
                        for role in ("leader", "follower"))
    assert team_settings(leader) == team_settings(follower)
    assert settings_digest(leader) == settings_digest(follower)


def test_the_plate_teams_configs_share_their_team_settings_and_fly_the_scenarios_vehicles():
    members = [load_config(CONFIGS / "companions" / f"plate-{role}.toml", ())
               for role in ("leader", "left", "right")]
    assert len({settings_digest(c) for c in members}) == 1
    scenario = load_scenario("three-agents-plate").scenario
    assert [c.vehicle.id for c in members] == [v.name for v in scenario.vehicles]
    assert [c.vehicle.sysid for c in members] == [1, 2, 3]
    assert load_mission(CONFIGS / "missions" / "plate_transport.toml").agents == tuple(
        c.vehicle.id for c in members)

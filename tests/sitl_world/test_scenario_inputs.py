"""Scenario values out of range, inconsistent or unflyable fail at load with the key named."""

from __future__ import annotations

from pathlib import Path

import pytest

from coop_fc.typed_config import ConfigError
from sitl.scenario import SCENARIOS_DIR, VEHICLE_TYPES_DIR, load_scenario


def _variant(tmp_path: Path, old: str, new: str, name: str = "thesis-experiment") -> Path:
    text = (SCENARIOS_DIR / f"{name}.toml").read_text()
    assert old in text
    path = tmp_path / "variant.toml"
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("sim.control_rate_hz=300", "sim.control_rate_hz: 300.0 Hz is not a whole number"),
        ("sim.step_s=0.0015", "sim.control_rate_hz: 100.0 Hz is not a whole number"),
        ("sim.inner_loop.rate_hz=300", "sim.inner_loop.rate_hz: 300.0 Hz is not a whole"),
        ("seed=-1", "seed: must be >= 0, got -1"),
        ("mission.hover_s=-1", "mission.hover_s: must be >= 0 and finite, got -1.0"),
        ("mission.waypoints=[{position_enu_m=[1.0,0.0,1.6],hold_s=-2.0}]",
         "mission.waypoints[0].hold_s: must be >= 0 and finite, got -2.0"),
        ("success.load_position_tol_m=-1", "success.load_position_tol_m: must be positive"),
        ("success.spacing_tol_m=0", "success.spacing_tol_m: must be positive"),
        ("success.offset_tol_m=-0.05", "success.offset_tol_m: must be positive"),
        ("success.max_tension_n=nan", "success.max_tension_n: must be finite"),
        ("success.safety_distance_m=-0.1", "success.safety_distance_m: must be >= 0"),
        # once accepted at load and a traceback when the run built its thrust model
        ("vehicles[0].companion_quadratic_factor=7",
         "vehicles[0].companion_quadratic_factor: must be in [0, 1], got 7.0"),
        # once accepted: the run then failed its criteria with no word of why
        ("mission.waypoints=[{position_enu_m=[1.0,-0.5,-5.0]}]",
         "mission.waypoints[0].position_enu_m[2]: the height must be > 0 (above the floor), got "
         "-5.0"),
        ("vehicles[1].start_xy_m=[0.0,-0.5]",
         "vehicles[1].start_xy_m: vehicles must start at distinct start_xy_m"),
        ("cables[1].vehicle=0",
         "cables[1].vehicle: each vehicle carries at most one cable, got cables on vehicles "
         "[0, 0]"),
        ('vehicles[1].name="leader"', "vehicles[1].name: vehicle names must be unique"),
        ('controller.objective.leader="x"',
         "controller.objective.leader: 'x' is not a vehicle (vehicles: leader, follower)"),
        ("mission.takeoff_altitude_m=1.1",
         "mission.takeoff_altitude_m: 1.1 m cannot lift the load off the floor on 1.0 m cables"),
        ('success.spacing_pairs=[["leader","zz"]]',
         "success.spacing_pairs[0]: names an unknown vehicle in (leader, zz)"),
    ],
)
def test_bad_value_names_its_key(override: str, message: str) -> None:
    with pytest.raises(ConfigError) as info:
        load_scenario("thesis-experiment", (override,))
    assert message in str(info.value)


def test_a_formation_must_place_every_vehicle_and_no_other_body() -> None:
    """Once a traceback when the run built the terms of the vehicle left out."""
    offsets = 'controller.objective.offsets_enu_m={left=[-0.9,0.5,0.0],bogus=[-0.9,-0.5,0.0]}'
    with pytest.raises(ConfigError) as info:
        load_scenario("three-agents-plate", (offsets,))
    assert ("controller.objective.offsets_enu_m: must give every vehicle but the leader an "
            "offset, and name only vehicles: 'right' has none, 'bogus' is not a vehicle "
            "(vehicles: leader, left, right)") in str(info.value)


def test_cable_to_a_vehicle_that_does_not_exist(tmp_path: Path) -> None:
    path = _variant(tmp_path, "vehicle = 1\n", "vehicle = 5\n")
    with pytest.raises(ConfigError, match=r"cables\[1\]\.vehicle: must be below 2 \(there are 2 "
                       r"vehicles, indexed from 0\), got 5"):
        load_scenario(str(path))


def test_cable_to_an_anchor_the_load_does_not_have(tmp_path: Path) -> None:
    path = _variant(tmp_path, "anchor = 0\n", "anchor = 7\n")
    with pytest.raises(ConfigError, match=r"cables\[1\]\.anchor: must be below 2 \(the load has 2 "
                       r"anchors, indexed from 0\), got 7"):
        load_scenario(str(path))


def test_a_load_its_cables_cannot_balance_is_a_config_error() -> None:
    # A plate on two of its three corners: the centre of mass is off the line between them.
    with pytest.raises(ConfigError, match=r"cables: .*cannot balance its weight"):
        load_scenario("thesis-experiment", ("load.spec.kind=plate",))


def test_an_autopilot_belief_without_a_calibrated_companion_model(tmp_path: Path) -> None:
    path = _variant(tmp_path, 'type = "lab-quad-1500"\n',
                    'type = "lab-quad-1500"\nautopilot_thr_mdl_fac = 0.3\n')
    with pytest.raises(ConfigError, match=r"vehicles\[0\]\.autopilot_thr_mdl_fac: no calibrated"):
        load_scenario(str(path))


def test_an_unknown_vehicle_type_names_the_types_there_are() -> None:
    # once "no vehicle type 'lab-quad'" alone: which names there were, the user had to look up
    with pytest.raises(ConfigError) as info:
        load_scenario("thesis-experiment", ("vehicles[1].type=lab-quad",))
    known = sorted(p.stem for p in VEHICLE_TYPES_DIR.glob("*.toml"))
    assert known and str(info.value) == (
        "configs/scenarios/thesis-experiment.toml (with --set): vehicles[1].type: no vehicle "
        f"type 'lab-quad' in configs/vehicle_types/ (known: {', '.join(known)})"
    )


def test_an_autopilot_signing_key_file_without_a_key_names_its_key(tmp_path: Path) -> None:
    short = tmp_path / "short.key"
    short.write_text("00" * 16)
    for path, reason in ((short, f"key file {short} must hold the 32-byte key as 64 hex digits, "
                                 "it holds 32 characters"),
                         (tmp_path / "none.key", f"key file not found: {tmp_path / 'none.key'}")):
        key = f'vehicles[1].autopilot_signing_key_file="{path}"'
        with pytest.raises(ConfigError) as info:
            load_scenario("thesis-experiment", (key,))
        assert (info.value.key, info.value.reason) == (
            "vehicles[1].autopilot_signing_key_file", reason)
    short.write_text("ab" * 32)
    loaded = load_scenario("thesis-experiment", (
        f'vehicles[1].autopilot_signing_key_file="{short}"',
        "vehicles[1].autopilot_params={MAV_SIGN_CFG=2}"))
    assert loaded.scenario.vehicles[1].autopilot_params == {"MAV_SIGN_CFG": 2}

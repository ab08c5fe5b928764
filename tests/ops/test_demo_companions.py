"""`coop-fc demo`'s companion configs: found per mission agent for any shipped team, a scenario
or prefix without them refused before anything starts."""

from __future__ import annotations

from pathlib import Path

import pytest

from coop_fc.cli import main
from coop_fc.ops.demo import REPO_CONFIGS, DemoOptions, companion_configs
from coop_fc.ops.mission import load_mission
from coop_fc.typed_config import ConfigError
from sitl.scenario import load_scenario

COMPANIONS = REPO_CONFIGS / "companions"
THESIS = load_mission(REPO_CONFIGS / "missions" / "thesis_transport.toml")
PLATE = load_mission(REPO_CONFIGS / "missions" / "plate_transport.toml")
PLATE_MISSION = str(REPO_CONFIGS / "missions" / "plate_transport.toml")
PX4 = {"leader": "px4", "follower": "px4", "left": "px4", "right": "px4"}
THESIS_OBJECTIVE = load_scenario("thesis-experiment").scenario.controller.objective
PLATE_OBJECTIVE = load_scenario("three-agents-plate").scenario.controller.objective


def test_the_default_team_keeps_the_thesis_configs_and_the_plate_team_gets_its_own():
    assert companion_configs(DemoOptions(), THESIS, PX4, THESIS_OBJECTIVE) == {
        "leader": COMPANIONS / "thesis-leader.toml",
        "follower": COMPANIONS / "thesis-follower.toml"}
    ardupilot = {"leader": "ardupilot", "follower": "ardupilot"}
    assert companion_configs(DemoOptions(), THESIS, ardupilot, THESIS_OBJECTIVE) == {
        "leader": COMPANIONS / "thesis-leader-ardupilot.toml",
        "follower": COMPANIONS / "thesis-follower-ardupilot.toml"}
    plate = {a: COMPANIONS / f"plate-{a}.toml" for a in ("leader", "left", "right")}
    assert companion_configs(DemoOptions(), PLATE, PX4, PLATE_OBJECTIVE) == plate
    assert companion_configs(DemoOptions(companions="plate"), PLATE, PX4, PLATE_OBJECTIVE) == plate
    # a path prefix: configs of one's own, outside configs/companions/
    own = DemoOptions(companions=f"{COMPANIONS}/plate")
    assert companion_configs(own, PLATE, PX4, PLATE_OBJECTIVE) == plate


def test_a_prefix_without_a_config_for_every_agent_is_refused_naming_the_file_and_the_fix():
    with pytest.raises(ConfigError) as e:
        companion_configs(DemoOptions(companions="thesis"), PLATE, PX4, PLATE_OBJECTIVE)
    assert e.value.source == "configs/companions/thesis-left.toml"  # shipped: from the project
    assert e.value.reason == (
        "no such companion config for agent 'left' of mission 'plate-transport' (the demo "
        "starts each agent's companion from PREFIX-<agent>.toml, PREFIX-<agent>-ardupilot.toml "
        "on ArduCopter; --companions thesis has none for left, right); --companions plate has "
        "a config for each of them")
    # no shipped ArduCopter configs for the plate team: nothing to propose
    ardupilot = {"leader": "ardupilot", "left": "ardupilot", "right": "ardupilot"}
    with pytest.raises(ConfigError) as e:
        companion_configs(DemoOptions(), PLATE, ardupilot, PLATE_OBJECTIVE)
    assert e.value.source == "configs/companions/thesis-left-ardupilot.toml"
    assert "the default prefix 'thesis' has none for left, right)" in e.value.reason
    assert e.value.reason.endswith(
        "add the missing files, or name their prefix with --companions PREFIX")


def test_several_teams_for_the_agents_and_no_thesis_one_is_a_choice_left_to_the_user(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    (tmp_path / "companions").mkdir()
    for prefix in ("lab", "plate", "spare"):
        for agent in ("leader", "left", "right"):
            (tmp_path / "companions" / f"{prefix}-{agent}.toml").write_text(
                (COMPANIONS / f"plate-{agent}.toml").read_text())
    (tmp_path / "companions" / "spare-left.toml").unlink()
    monkeypatch.setattr("coop_fc.ops.demo.REPO_CONFIGS", tmp_path)
    with pytest.raises(ConfigError) as e:
        companion_configs(DemoOptions(), PLATE, PX4, PLATE_OBJECTIVE)
    assert str(e.value) == (
        "--companions: configs/companions/ has configs for every agent of mission "
        "'plate-transport' (leader, left, right) under several prefixes: lab, plate; name one "
        "with --companions PREFIX")
    lab = companion_configs(DemoOptions(companions="lab"), PLATE, PX4, PLATE_OBJECTIVE)
    assert lab["left"] == tmp_path / "companions" / "lab-left.toml"


def test_a_config_of_another_vehicle_or_autopilot_is_refused(tmp_path: Path):
    for agent in ("leader", "left"):
        (tmp_path / f"mine-{agent}.toml").write_text(
            (COMPANIONS / f"plate-{agent}.toml").read_text())
    (tmp_path / "mine-right.toml").write_text((COMPANIONS / "plate-left.toml").read_text())
    with pytest.raises(ConfigError) as e:
        companion_configs(DemoOptions(companions=f"{tmp_path}/mine"), PLATE, PX4, PLATE_OBJECTIVE)
    assert (e.value.source, e.value.key) == (str(tmp_path / "mine-right.toml"), "vehicle.id")
    assert e.value.reason.startswith("'left' is not the agent 'right' this config is started for")
    (tmp_path / "mine-right.toml").write_text((COMPANIONS / "plate-right.toml").read_text())
    ardupilot = {**PX4, "left": "ardupilot"}
    (tmp_path / "mine-left-ardupilot.toml").write_text(
        (COMPANIONS / "plate-left.toml").read_text())
    with pytest.raises(ConfigError) as e:
        companion_configs(DemoOptions(companions=f"{tmp_path}/mine"), PLATE, ardupilot,
                          PLATE_OBJECTIVE)
    assert (e.value.source, e.value.key) == (str(tmp_path / "mine-left-ardupilot.toml"),
                                             "link.autopilot")
    assert e.value.reason == "'px4', but the scenario puts 'left' on 'ardupilot'"


def test_the_demo_refuses_a_scenario_config_mismatch_with_exit_2_before_starting(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch):
    monkeypatch.chdir(tmp_path)  # a shipped file is named from the project's folder all the same
    runs = tmp_path / "runs"
    for args, text in (
        (["--companions", "thesis"], "configuration error: configs/companions/thesis-left.toml: "
                                     "no such companion config for agent 'left'"),
        (["--companions", "nope"], "--companions plate has a config for each of them"),
    ):
        code = main(["demo", "--scenario", "three-agents-plate", "--mission", PLATE_MISSION,
                     *args, "--out", str(runs)])
        assert code == 2
        assert text in capsys.readouterr().err
    assert main(["demo", "--companions", "plate", "--out", str(runs)]) == 2
    err = capsys.readouterr().err
    assert "error: configs/companions/plate-follower.toml: no such companion config" in err
    assert "--companions thesis has a config for each of them" in err
    assert not runs.exists()  # refused before the run folder, let alone a process


def test_a_config_flying_other_offsets_or_spacing_than_the_scenario_judges_is_refused(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]):
    """The demo scores a formation's offsets and a leader-follower spacing by the scenario's
    objective: a team flying others would be judged against the wrong ones."""
    for agent in ("leader", "left", "right"):
        text = (COMPANIONS / f"plate-{agent}.toml").read_text()
        if agent == "right":
            text = text.replace("right = [-0.8660254037844386, -0.5, 0.0]",
                                "right = [-1.2, -0.5, 0.0]")
        (tmp_path / f"wide-{agent}.toml").write_text(text)
    with pytest.raises(ConfigError) as e:
        companion_configs(DemoOptions(companions=f"{tmp_path}/wide"), PLATE, PX4,
                          PLATE_OBJECTIVE)
    assert (e.value.source, e.value.key) == (str(tmp_path / "wide-right.toml"),
                                             "control.objective.offsets_enu_m")
    assert "-1.2" in e.value.reason and "the scenario's controller.objective.offsets_enu_m" in (
        e.value.reason)
    for agent in ("leader", "follower"):
        text = (COMPANIONS / f"thesis-{agent}.toml").read_text()
        (tmp_path / f"far-{agent}.toml").write_text(
            text.replace("spacing_m = 1.0", "spacing_m = 1.5") if agent == "follower" else text)
    runs = tmp_path / "runs"
    assert main(["demo", "--companions", f"{tmp_path}/far", "--out", str(runs)]) == 2
    err = capsys.readouterr().err
    assert (f"{tmp_path / 'far-follower.toml'}: control.objective.spacing_m: 1.5, but the "
            "scenario's controller.objective.spacing_m is 1.0") in err
    assert not runs.exists()

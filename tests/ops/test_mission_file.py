"""Mission files: the shipped ones load; a file with an error names file, key or line, reason."""

from __future__ import annotations

from pathlib import Path

import pytest

from coop_fc.ops.mission import load_mission
from coop_fc.typed_config import ConfigError

MISSIONS = sorted((Path(__file__).parents[2] / "configs" / "missions").glob("*.toml"))
GOOD = """
schema_version = 1
name = "t"
agents = ["1", "2"]
leader_id = "1"
[[steps]]
action = "goto"
target_enu_m = [0.0, 1.0, 1.5]
[[steps]]
action = "land"
"""


@pytest.mark.parametrize("path", MISSIONS, ids=lambda p: p.name)
def test_shipped_missions_load(path: Path) -> None:
    mission = load_mission(path)
    assert mission.steps and mission.leader_id in mission.agents


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "m.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("old", "new", "key", "reason"),
    [
        ('target_enu_m = [0.0, 1.0, 1.5]', 'target_enu_m = [0.0, 1.0]', "steps[0].target_enu_m",
         "expected 3 values, got 2"),
        ('target_enu_m = [0.0, 1.0, 1.5]', 'target = [0.0, 1.0, 1.5]', "steps[0].target",
         "unknown key"),
        ('target_enu_m = [0.0, 1.0, 1.5]', 'target_enu_m = [0.0, 1.0, -5.0]',
         "steps[0].target_enu_m[2]", "the height must be > 0, got -5.0"),
        ('action = "land"', 'action = "altitude"\naltitudes_m = { "1" = 0.0 }',
         "steps[1].altitudes_m", "the height for '1' must be > 0, got 0.0"),
        ('action = "land"', 'action = "fly"', "steps[1].action", "must be one of"),
        ('action = "land"', 'action = "land"\ntolerance_m = -1.0', "steps[1].tolerance_m",
         "must be > 0"),
        ('action = "land"', 'action = "goto"', "steps[1].target_enu_m",
         "goto steps need 'target_enu_m'"),
        ('action = "land"', 'action = "altitude"', "steps[1].altitudes_m",
         "altitude steps need 'altitudes_m'"),
        ('action = "land"', 'action = "spacing"\nspacing_m = 0.0', "steps[1].spacing_m",
         "must be > 0, got 0.0"),
        ('action = "land"', 'action = "land"\nspacing_m = 0.0', "steps[1].spacing_m",
         "land steps take no 'spacing_m'"),
        ('leader_id = "1"', 'leader_id = "3"', "leader_id", "'3' is not in agents"),
        ('agents = ["1", "2"]', 'agents = ["1", "2/b"]', "agents[1]",
         "'2/b' is not a valid key chunk"),
        ('agents = ["1", "2"]', 'agents = ["1", ""]', "agents[1]",
         "'' is not a valid key chunk"),
        ('name = "t"\n', '', "name", "missing required key"),
        ('schema_version = 1', 'schema_version = 2', "schema_version", "2 is not"),
        ('leader_id = "1"', 'leader_id = "1"\nstart_timeout_s = 0.0', "start_timeout_s",
         "must be > 0, got 0.0"),
        ('leader_id = "1"', 'leader_id = "1"\nack_timeout_s = -1.0', "ack_timeout_s",
         "must be > 0, got -1.0"),
        ('leader_id = "1"', 'leader_id = "1"\nack_retries = 0', "ack_retries",
         "must be >= 1, got 0"),
        ('leader_id = "1"', 'leader_id = "1"\nstart_mode = "activ"', "start_mode",
         "'activ' is not a mode a companion reports (one of: preflight,"),
    ],
)
def test_a_mission_with_an_error_is_refused_naming_file_key_and_reason(
        tmp_path: Path, old: str, new: str, key: str, reason: str) -> None:
    assert old in GOOD
    path = _write(tmp_path, GOOD.replace(old, new))
    with pytest.raises(ConfigError) as e:
        load_mission(path)
    assert e.value.source == str(path)
    assert e.value.key == key
    assert reason in e.value.reason
    assert str(path) in str(e.value)


def test_a_toml_syntax_error_names_the_line(tmp_path: Path) -> None:
    path = _write(tmp_path, GOOD.replace('name = "t"', 'name = "t'))
    with pytest.raises(ConfigError, match=r"invalid TOML: .*line 3") as e:
        load_mission(path)
    assert str(path) in str(e.value)

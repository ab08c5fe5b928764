"""Every shipped companion config loads; bad values stop the start with file, key and reason."""

from __future__ import annotations

from pathlib import Path

import pytest

from coop_fc.app.config import load_config
from coop_fc.typed_config import ConfigError

CONFIGS = sorted((Path(__file__).resolve().parents[2] / "configs" / "companions").glob("*.toml"))


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.stem)
def test_shipped_config_loads(path):
    cfg = load_config(path)
    assert cfg.vehicle.id in cfg.bodies
    if cfg.mocap.load_body is not None:  # checked before take-off like every other body
        assert cfg.bodies[-1] == cfg.mocap.load_body


@pytest.mark.parametrize(
    ("override", "key", "reason"),
    [
        ("vehicle.sysid=0", "vehicle", "sysid must be in 1..250"),
        ('link.url="tcp:1.2.3.4:5"', "link", "udpin:HOST:PORT"),
        ('link.autopilot="inav"', "link.autopilot", "must be one of"),
        ("mocap.neighbours=[]", "<root>", "must be in mocap.neighbours"),
        ("supervisor.mocap_rate_band_hz=[200.0, 100.0]", "supervisor", "0 < low < high"),
        ("control.rate_hz=5.0", "control", "rate_hz must be in 20..1000"),
        ("link.timesync_rate_hz=100.0", "link", "timesync_rate_hz must be 0 (off)"),
        ('mocap.load_body="leader"', "<root>", "load_body 'leader' must be a body of its own"),
        ('link.autopilot_uid="5349544c00000001"', "link", "autopilot_uid must be the board's uid"),
        ('link.autopilot_uid="0xnothex"', "link", "0x followed by up to 16 hex digits"),
        ('link.autopilot_uid="0x10000000000000000"', "link", "got '0x10000000000000000'"),
    ],
)
def test_bad_value_names_file_key_and_reason(override, key, reason):
    path = next(p for p in CONFIGS if p.stem == "thesis-follower")
    with pytest.raises(ConfigError) as e:
        load_config(path, (override,))
    assert e.value.key == key and reason in e.value.reason
    assert "thesis-follower.toml" in str(e.value)


def test_mavsdk_backend_with_ardupilot_is_refused_with_the_reason():
    path = next(p for p in CONFIGS if p.stem == "ardupilot-example")
    with pytest.raises(ConfigError) as e:
        load_config(path, ('link.backend="mavsdk"',))
    assert e.value.key == "link"
    assert "backend 'mavsdk' flies PX4 only" in e.value.reason
    assert "use backend = 'pymavlink' for autopilot = 'ardupilot'" in e.value.reason


def test_autopilot_uid_is_read_as_the_hex_the_companion_prints():
    path = next(p for p in CONFIGS if p.stem == "thesis-leader")
    cfg = load_config(path, ('link.autopilot_uid="0x5349544C00000001"',))
    assert cfg.link.expected_uid == 0x5349544C00000001
    assert load_config(path, ()).link.expected_uid is None

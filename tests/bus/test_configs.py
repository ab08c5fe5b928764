"""Every shipped bus settings file loads and builds a zenoh configuration."""

from __future__ import annotations

from pathlib import Path

import pytest

from coop_fc.bus.session import BusError, BusSettings, zenoh_config
from coop_fc.typed_config import ConfigError, load, load_file

FILES = sorted((Path(__file__).parents[2] / "configs" / "zenoh").glob("*.toml"))


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_shipped_bus_settings_load(path: Path) -> None:
    settings = load_file(BusSettings, path)
    if settings.auth is None and settings.tls is None:
        assert zenoh_config(settings).get_json("mode") == f'"{settings.mode}"'
    else:  # their secrets are placeholders a lab provides
        with pytest.raises(BusError, match="secrets/"):
            zenoh_config(settings)


def test_bad_bus_settings_name_the_key() -> None:
    with pytest.raises(ConfigError, match="client mode needs the router's endpoint"):
        load(BusSettings, {"mode": "client"}, source="x.toml")
    with pytest.raises(ConfigError, match="needs a \\[tls\\] table"):
        load(BusSettings, {"listen": ["tls/127.0.0.1:7447"]}, source="x.toml")
    with pytest.raises(ConfigError, match="mode: must be one of"):
        load(BusSettings, {"mode": "server"}, source="x.toml")

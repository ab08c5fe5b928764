"""Every shipped bus settings file loads and builds a zenoh configuration."""

from __future__ import annotations

from pathlib import Path

import pytest

from coop_fc.bus.session import AuthSettings, BusError, BusSettings, check_files, zenoh_config
from coop_fc.cli import main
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
    # A fault inside an optional table names the key inside it, not the table alone.
    with pytest.raises(ConfigError) as caught:
        load(BusSettings, {"tls": {"mutual": True}}, source="x.toml")
    assert (caught.value.key, caught.value.reason) == (
        "tls.root_ca_certificate", "missing required key")


@pytest.mark.parametrize(("settings", "key", "reason"), [
    ({"connect": ["tcp/127.0.0.1:70000"]}, "connect[0]",
     "the port must be in 1..65535, got 70000"),
    ({"connect": ["tcp/10.0.0.1:7447", "tcp/10.0.0.1:0"]}, "connect[1]",
     "must be in 1..65535, got 0"),
    ({"listen": ["tcp/127.0.0.1:65536#iface=lo"]}, "listen[0]",
     "must be 0 (any) or in 1..65535, got 65536"),
    ({"listen": ["udp/127.0.0.1"]}, "listen[0]", "must be udp/HOST:PORT, got 'udp/127.0.0.1'"),
    ({"connect": ["tcp/10.0.0.1?iface=eth0"]}, "connect[0]",
     "must be tcp/HOST:PORT, got 'tcp/10.0.0.1?iface=eth0'"),
    ({"multicast_address": "224.0.0.224:99999"}, "multicast_address",
     "the port must be in 1..65535, got 99999"),
    ({"multicast_address": "224.0.0.224"}, "multicast_address",
     "must be HOST:PORT, got '224.0.0.224'"),
    ({"multicast_address": "10.0.0.1:7446"}, "multicast_address",
     "the group must be an IPv4 multicast address"),
    ({"mode": "client"}, "connect", "client mode needs the router's endpoint in 'connect'"),
])
def test_bad_ports_and_groups_name_the_endpoint(settings, key, reason) -> None:
    with pytest.raises(ConfigError) as e:
        load(BusSettings, settings, source="x.toml")
    assert e.value.key == key and reason in e.value.reason


def test_any_port_where_it_listens_and_ipv6_endpoints_pass() -> None:
    load(BusSettings, {"listen": ["tcp/[::1]:0", "unixsock-stream//tmp/z.sock"],
                       "connect": ["quic/router.lab:7447?prio=1"]}, source="x.toml")


def test_tls_settings_that_zenoh_would_not_honour_are_refused() -> None:
    ca = {"root_ca_certificate": "ca.pem"}
    with pytest.raises(ConfigError, match="needs listen_certificate and listen_private_key"):
        load(BusSettings, {"mode": "router", "listen": ["tls/0.0.0.0:7447"], "tls": ca},
             source="x.toml")
    client = {"mode": "client", "listen": [], "connect": ["tls/10.0.0.1:7447"]}
    with pytest.raises(ConfigError, match="mutual TLS: connecting over tls/ needs"):
        load(BusSettings, {**client, "tls": {**ca, "mutual": True}}, source="x.toml")
    with pytest.raises(ConfigError, match="presented only with mutual = true"):
        load(BusSettings, {**client, "tls": {**ca, "connect_certificate": "c.pem",
                                             "connect_private_key": "k.pem"}}, source="x.toml")
    # a router that only listens demands client certificates without having one itself
    router = load(BusSettings, {"mode": "router", "listen": ["tls/0.0.0.0:7447"],
                                "tls": {**ca, "listen_certificate": "r.pem",
                                        "listen_private_key": "r-key.pem", "mutual": True}},
                  source="x.toml")
    assert router.tls is not None and router.tls.mutual


def test_settings_built_in_code_are_checked_too() -> None:
    with pytest.raises(
        BusError, match=r"bus settings: connect: client mode needs the router.s endpoint"
    ):
        zenoh_config(BusSettings(mode="client"))


@pytest.mark.parametrize(("argv", "message"), [
    (["config", "show", "bus", "configs/zenoh/client-auth-tls.toml"],
     "configs/zenoh/client-auth-tls.toml: tls.root_ca_certificate: file not found: "
     "secrets/lab-ca.pem"),
    (["leader", "--bus", "configs/zenoh/router-auth.toml", "--wait-s", "0.5", "hold"],
     "configs/zenoh/router-auth.toml: auth.password_file: cannot read password file "
     "secrets/router.password: No such file or directory"),
    (["config", "show", "companion", "configs/companions/thesis-leader.toml",
      "--set", 'bus.auth={user="op", password_file="nope.password"}'],
     "configs/companions/thesis-leader.toml (with --set): bus.auth.password_file: cannot read "
     "password file nope.password: No such file or directory"),
    (["companion", "--config", "configs/companions/thesis-leader.toml",
      "--set", 'bus.tls={root_ca_certificate="nope.pem"}'],
     "configs/companions/thesis-leader.toml (with --set): bus.tls.root_ca_certificate: file not "
     "found: nope.pem"),
])
def test_a_file_the_bus_settings_name_that_cannot_be_read_stops_the_verb_at_start(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    # once a traceback (companion) or exit 1 without the file and key (leader), and `config
    # show` passed what the start then refused
    assert main(argv) == 2
    assert capsys.readouterr().err == f"coop-fc: configuration error: {message}\n"


def test_an_empty_password_file_is_refused_naming_the_key(tmp_path: Path) -> None:
    empty = tmp_path / "op.password"
    empty.write_text("\n")
    settings = BusSettings(auth=AuthSettings(user="op", password_file=str(empty)))
    with pytest.raises(ConfigError) as e:
        check_files(settings, source="lab.toml")
    assert str(e.value) == f"lab.toml: auth.password_file: password file {empty} is empty"


@pytest.mark.parametrize(("endpoint", "what"), [("unixsock-stream/", "unixsock-stream/"),
                                                ("tcp/127.0.0.1:7447?", "tcp/127.0.0.1:7447?")])
def test_an_endpoint_zenoh_refuses_stops_show_naming_the_key(endpoint, what, capsys) -> None:
    # forms our checks pass: once a traceback from the session's configuration
    assert main(["config", "show", "bus", "configs/zenoh/embedded.toml",
                 "--set", f'listen=["{endpoint}"]']) == 2
    err = capsys.readouterr().err
    assert err.startswith("coop-fc: configuration error: configs/zenoh/embedded.toml (with "
                          "--set): listen: zenoh refuses it: Endpoints must be of the form ")
    assert err.endswith(f": {what}\n") and ".rs:" not in err

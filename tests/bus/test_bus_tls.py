"""Real zenoh sessions over TLS: certificates made at test time by `openssl`, a router listening on
`tls/127.0.0.1:<free port>`, clients configured through `coop_fc.bus.session`."""

from __future__ import annotations

import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import pytest

from coop_fc.bus.session import BusError, BusSettings, TlsSettings, open_session
from coop_fc.bus.team_bus import TeamBus
from tests.bus.polling import wait_for
from tests.netutil import free_tcp_port, unique_team

pytestmark = [
    pytest.mark.process,
    pytest.mark.skipif(shutil.which("openssl") is None,
                       reason="the TLS tests make their certificates with the openssl command, "
                              "which is not installed"),
]

REFUSED = "cannot open a zenoh client session"


@dataclass(frozen=True)
class Pki:
    """PEM files of a throwaway lab CA, the certificates it signed, and an unrelated CA."""

    ca: str
    router_cert: str            # subjectAltName IP:127.0.0.1, DNS:localhost
    router_key: str
    companion_cert: str         # client certificate for mutual TLS
    companion_key: str
    misnamed_cert: str          # signed by the CA, but for another host name
    misnamed_key: str
    rogue_ca: str


def _openssl(*args: str) -> None:
    run = subprocess.run(["openssl", *args], capture_output=True, text=True, check=False)
    if run.returncode != 0:
        raise RuntimeError(f"openssl {args[0]} failed: {run.stderr.strip()}")


def _make_ca(tmp: Path, name: str) -> tuple[Path, Path]:
    cert, key = tmp / f"{name}.pem", tmp / f"{name}-key.pem"
    _openssl("req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1",
             "-nodes", "-keyout", str(key), "-out", str(cert), "-days", "1",
             "-subj", f"/CN={name}", "-addext", "basicConstraints=critical,CA:TRUE",
             "-addext", "keyUsage=critical,keyCertSign,cRLSign")
    return cert, key


def _issue(tmp: Path, ca: tuple[Path, Path], name: str, alt_names: str,
           usage: str) -> tuple[str, str]:
    cert, key, csr = tmp / f"{name}.pem", tmp / f"{name}-key.pem", tmp / f"{name}.csr"
    ext = tmp / f"{name}.ext"
    ext.write_text(f"subjectAltName={alt_names}\nbasicConstraints=critical,CA:FALSE\n"
                   f"keyUsage=critical,digitalSignature\nextendedKeyUsage={usage}\n")
    _openssl("req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
             "-keyout", str(key), "-out", str(csr), "-subj", f"/CN={name}")
    _openssl("x509", "-req", "-in", str(csr), "-CA", str(ca[0]), "-CAkey", str(ca[1]),
             "-set_serial", "0x" + name.encode().hex()[:16], "-days", "1",
             "-extfile", str(ext), "-out", str(cert))
    return str(cert), str(key)


@pytest.fixture(scope="module")
def pki(tmp_path_factory: pytest.TempPathFactory) -> Pki:
    tmp = tmp_path_factory.mktemp("pki")
    ca = _make_ca(tmp, "lab-ca")
    rogue_ca, _ = _make_ca(tmp, "rogue-ca")
    router = _issue(tmp, ca, "router", "IP:127.0.0.1,DNS:localhost", "serverAuth")
    companion = _issue(tmp, ca, "companion", "DNS:companion.lab.invalid", "clientAuth")
    misnamed = _issue(tmp, ca, "misnamed", "DNS:elsewhere.lab.invalid", "serverAuth")
    return Pki(str(ca[0]), *router, *companion, *misnamed, str(rogue_ca))


def _router(team: str, endpoint: str, cert: str, key: str, ca: str,
            mutual: bool = False) -> BusSettings:
    return BusSettings(team=team, mode="router", listen=(endpoint,), multicast_scouting=False,
                       tls=TlsSettings(root_ca_certificate=ca, listen_certificate=cert,
                                       listen_private_key=key, mutual=mutual))


def _client(team: str, endpoint: str, tls: TlsSettings | None) -> BusSettings:
    return BusSettings(team=team, mode="client", listen=(), connect=(endpoint,),
                       connect_timeout_s=1.0, tls=tls)


def test_tls_clients_exchange_leader_commands_and_others_are_refused(pki: Pki) -> None:
    team = unique_team("tls")
    port = free_tcp_port()
    endpoint = f"tls/127.0.0.1:{port}"
    trusted = TlsSettings(root_ca_certificate=pki.ca)
    with open_session(_router(team, endpoint, pki.router_cert, pki.router_key, pki.ca)), \
            open_session(_client(team, endpoint, trusted)) as operator_s, \
            open_session(_client(team, endpoint, trusted)) as companion_s:
        inbox = TeamBus(companion_s, team).command_inbox()
        operator = TeamBus(operator_s, team, sender="op")
        got = wait_for(lambda: operator.command("goto", target_enu_m=(0.5, -0.5, 1.6),
                                                speed_mps=0.3) and inbox.drain())
        assert (got[0].kind, got[0].sender) == ("goto", "op")
        assert got[0].target_enu_m == (0.5, -0.5, 1.6) and got[0].speed_mps == 0.3

        # plain TCP to the TLS port: no zenoh handshake without TLS
        with pytest.raises(BusError, match=REFUSED), \
                open_session(_client(team, f"tcp/127.0.0.1:{port}", None)):
            pass
        # a client that does not trust the lab's CA refuses the router's certificate
        untrusting = TlsSettings(root_ca_certificate=pki.rogue_ca)
        with pytest.raises(BusError, match=REFUSED), \
                open_session(_client(team, endpoint, untrusting)):
            pass


def test_client_refuses_a_router_certificate_for_another_name(pki: Pki) -> None:
    team = unique_team("tlsname")
    endpoint = f"tls/127.0.0.1:{free_tcp_port()}"
    with open_session(_router(team, endpoint, pki.misnamed_cert, pki.misnamed_key, pki.ca)):
        with pytest.raises(BusError, match=REFUSED), \
                open_session(_client(team, endpoint, TlsSettings(root_ca_certificate=pki.ca))):
            pass
        # the same certificate is accepted once the name check is off: the name was the reason
        unchecked = TlsSettings(root_ca_certificate=pki.ca, verify_name_on_connect=False)
        with open_session(_client(team, endpoint, unchecked)) as session:
            assert len(session.info.routers_zid()) == 1


def test_mutual_tls_router_refuses_a_client_without_a_certificate(pki: Pki) -> None:
    team = unique_team("mtls")
    endpoint = f"tls/127.0.0.1:{free_tcp_port()}"
    with_cert = TlsSettings(root_ca_certificate=pki.ca, connect_certificate=pki.companion_cert,
                            connect_private_key=pki.companion_key, mutual=True)
    router = _router(team, endpoint, pki.router_cert, pki.router_key, pki.ca, mutual=True)
    with open_session(router), \
            open_session(_client(team, endpoint, with_cert)) as companion_s, \
            open_session(_client(team, endpoint, with_cert)) as operator_s:
        inbox = TeamBus(companion_s, team).command_inbox()
        operator = TeamBus(operator_s, team)
        assert wait_for(lambda: operator.command("hold") and inbox.drain())[0].kind == "hold"
        with pytest.raises(BusError, match=REFUSED), \
                open_session(_client(team, endpoint, TlsSettings(root_ca_certificate=pki.ca))):
            pass

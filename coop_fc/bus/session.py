"""Zenoh sessions from typed settings.

The embedded default is peer mode on loopback with no router: every process listens on an
ephemeral TCP port of 127.0.0.1 and finds the others by multicast scouting restricted to the `lo`
interface (gossip then completes the mesh). That lets several companions, the SITL and the leader
on one host find each other with no fixed ports and no router. For a lab network, set `mode =
"client"` with `connect` naming the router's endpoint (multicast scouting off), or list the peers'
endpoints explicitly. Transport security is zenoh's own: TLS endpoints (`tls/host:port`) with
certificates from `[tls]`, and user–password authentication from `[auth]` (every link handshake
presents the user and password; a listener with a dictionary file refuses any other).
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import zenoh

from coop_fc.addresses import check_multicast, split_host_port
from coop_fc.bus.keys import check_chunk
from coop_fc.typed_config import ConfigError, KeyedValueError

_SCHEMES = ("tcp/", "udp/", "tls/", "quic/", "unixsock-stream/")


# Zenoh takes the connect timeout as integer milliseconds; ten minutes is a typo already.
MAX_CONNECT_TIMEOUT_S = 600.0
# The bounds of `lease_timeout_s`, how long an operator's lease not renewed counts
# (`bus.lease_book`): a fifth of it is the margin by which the companions' judgements of a
# lease's going may differ (0.1 s at the least, well above a LAN's jitter) and the period of
# the renewals, of which one comes within the leader tool's settling (`ops.lease`, 1 s).
LEASE_TIMEOUT_RANGE_S = (0.5, 4.0)


class BusError(RuntimeError):
    """The bus cannot be set up or reached (bad endpoint, router down, unreadable secret)."""


class BusValueError(BusError):
    """A value of the bus settings, at `key`, that a session cannot use: a file missing or
    unreadable, an endpoint zenoh refuses."""

    def __init__(self, key: str, reason: str) -> None:
        self.key = key
        self.reason = reason
        super().__init__(f"{key}: {reason}")


@dataclass(frozen=True)
class TlsSettings:
    """Paths to PEM files for zenoh's TLS links (`tls/...` endpoints).

    `root_ca_certificate` verifies the other side (a listener's certificate, and with `mutual` a
    connector's); a `tls/` listener needs its certificate and key. `mutual = true` (zenoh's
    `enable_mtls`) must be set on both sides: the listener then demands a client certificate and
    a connector presents `connect_certificate`/`connect_private_key` only when it is set.
    """

    root_ca_certificate: str
    listen_certificate: str = ""
    listen_private_key: str = ""
    connect_certificate: str = ""
    connect_private_key: str = ""
    mutual: bool = False
    verify_name_on_connect: bool = True

    def validate(self) -> None:
        if bool(self.listen_certificate) != bool(self.listen_private_key):
            raise KeyedValueError("listen_private_key", "goes with listen_certificate: give both "
                                  "or neither")
        if bool(self.connect_certificate) != bool(self.connect_private_key):
            raise KeyedValueError("connect_private_key", "goes with connect_certificate: give "
                                  "both or neither")
        if self.connect_certificate and not self.mutual:
            raise KeyedValueError("connect_certificate", "is presented only with mutual = true")


@dataclass(frozen=True)
class AuthSettings:
    """Zenoh user–password authentication. The password is read from `password_file` (keep it
    out of version control); `dictionary_file` (lines `user:password`) lists whom a listening
    process accepts."""

    user: str
    password_file: str
    dictionary_file: str = ""


@dataclass(frozen=True)
class BusSettings:
    """Where this process meets its team on Zenoh."""

    team: str = "default"
    mode: Literal["peer", "client", "router"] = "peer"
    listen: tuple[str, ...] = ("tcp/127.0.0.1:0",)
    connect: tuple[str, ...] = ()
    multicast_scouting: bool = True
    multicast_interface: str = "lo"
    multicast_address: str = "224.0.0.224:7446"
    connect_timeout_s: float = 5.0
    lease_timeout_s: float = 2.5
    tls: TlsSettings | None = None
    auth: AuthSettings | None = None

    def validate(self) -> None:
        """Each refusal names the key to change."""
        bad = KeyedValueError
        check_chunk("team", self.team)
        for key in ("listen", "connect"):
            for i, endpoint in enumerate(getattr(self, key)):
                where = f"{key}[{i}]"
                if not endpoint.startswith(_SCHEMES):
                    raise bad(where, f"endpoint {endpoint!r} must start with one of {_SCHEMES}")
                if endpoint.startswith("tls/") and self.tls is None:
                    raise bad(where, f"endpoint {endpoint!r} needs a [tls] table")
                _check_endpoint_port(where, endpoint, listening=key == "listen")
        group, _ = split_host_port("multicast_address", self.multicast_address)
        try:
            check_multicast("multicast_address", group)
        except KeyedValueError as e:
            raise bad("multicast_address", f"the group {e.reason}") from None
        if self.tls is not None:
            self._validate_tls(self.tls)
        if self.mode == "client" and not self.connect:
            raise bad("connect", "client mode needs the router's endpoint in 'connect'")
        if self.mode == "router" and not self.listen:
            raise bad("listen", "router mode needs at least one 'listen' endpoint")
        if not 0.0 < self.connect_timeout_s <= MAX_CONNECT_TIMEOUT_S:
            raise bad("connect_timeout_s", f"must be > 0 and at most "
                      f"{MAX_CONNECT_TIMEOUT_S:g}, got {self.connect_timeout_s}")
        low, high = LEASE_TIMEOUT_RANGE_S
        if not low <= self.lease_timeout_s <= high:
            raise bad("lease_timeout_s", f"must be {low:g} to {high:g} s, got "
                      f"{self.lease_timeout_s}")

    def _validate_tls(self, tls: TlsSettings) -> None:
        bad = KeyedValueError
        try:
            tls.validate()
        except KeyedValueError as e:
            raise e.below("tls") from None
        tls_listen = [e for e in self.listen if e.startswith("tls/")]
        # a peer also dials the tls/ endpoints it discovers by scouting
        dials_tls = any(e.startswith("tls/") for e in self.connect) or (
            self.mode == "peer" and bool(tls_listen))
        if tls_listen and not tls.listen_certificate:
            raise bad("tls.listen_certificate", f"listening on {tls_listen[0]!r} needs "
                      "listen_certificate and listen_private_key")
        if tls.mutual and dials_tls and not tls.connect_certificate:
            raise bad("tls.connect_certificate", "mutual TLS: connecting over tls/ needs "
                      "connect_certificate and connect_private_key")


def _check_endpoint_port(key: str, endpoint: str, *, listening: bool) -> None:
    """The port of an IP endpoint (`tcp/HOST:PORT`, metadata after `?` or `#` aside), refused
    naming `key`; 0, any free port, only where it listens."""
    scheme, _, rest = endpoint.partition("/")
    if scheme != "unixsock-stream":
        address = re.split("[?#]", rest, maxsplit=1)[0]
        split_host_port(key, address, any_ok=listening, form=f"{scheme}/HOST:PORT",
                        given=endpoint)


def zenoh_config(settings: BusSettings) -> zenoh.Config:
    """The zenoh.Config for `settings` (reads the password file). BusError if the settings break
    a rule (settings built in code get the checks a TOML file gets) or a file cannot be read."""
    try:
        settings.validate()
    except ValueError as e:
        raise BusError(f"bus settings: {e}") from None
    conf = zenoh.Config()

    def put(key: str, value: object) -> None:
        conf.insert_json5(key, json.dumps(value))

    put("mode", settings.mode)
    for key in ("listen", "connect"):
        try:
            put(f"{key}/endpoints", list(getattr(settings, key)))
        except zenoh.ZError as e:  # a form our checks pass and zenoh does not ("tcp/h:1?")
            raise BusValueError(key, f"zenoh refuses it: {_zenoh_reason(e)}") from None
    put("connect/timeout_ms", int(settings.connect_timeout_s * 1000))
    put("scouting/multicast/enabled", settings.multicast_scouting and settings.mode != "client")
    put("scouting/multicast/interface", settings.multicast_interface)
    put("scouting/multicast/address", settings.multicast_address)
    if settings.tls is not None:
        tls = settings.tls
        names = ["root_ca_certificate"]
        if tls.listen_certificate:
            names += ["listen_certificate", "listen_private_key"]
        if tls.connect_certificate:
            names += ["connect_certificate", "connect_private_key"]
        for name in names:
            put(f"transport/link/tls/{name}", _existing(f"tls.{name}", getattr(tls, name)))
        put("transport/link/tls/enable_mtls", tls.mutual)
        put("transport/link/tls/verify_name_on_connect", tls.verify_name_on_connect)
    if settings.auth is not None:
        auth = settings.auth
        put("transport/auth/usrpwd/user", auth.user)
        put("transport/auth/usrpwd/password",
            _read_secret("auth.password_file", auth.password_file))
        if auth.dictionary_file:
            put("transport/auth/usrpwd/dictionary_file",
                _existing("auth.dictionary_file", auth.dictionary_file))
    return conf


# zenoh's errors end with the Rust source line they were raised at (" at /…/x.rs:388."): that
# is its build's, not the user's.
_ZENOH_SOURCE = re.compile(r"\s+at \S+\.rs:\d+\.?")
_ZENOH_MESSAGE = re.compile(r'msg: "((?:[^"\\]|\\.)*)"')


def _zenoh_reason(e: Exception) -> str:
    """A zenoh error's text for the user: its message (inside a JSON5 parser's error, if
    that is what it is), without the Rust source lines."""
    text = str(e)
    said = _ZENOH_MESSAGE.search(text)
    return _ZENOH_SOURCE.sub("", said.group(1) if said else text)


@contextmanager
def open_session(settings: BusSettings) -> Iterator[zenoh.Session]:
    """Open a zenoh session for `settings`; closed on exit. BusError when it cannot open."""
    conf = zenoh_config(settings)
    try:
        session = zenoh.open(conf)
    except zenoh.ZError as e:
        where = ", ".join(settings.connect) or "the team"
        reason = _zenoh_reason(e)
        raise BusError(f"cannot open a zenoh {settings.mode} session to {where}: {reason}"
                       ) from None
    try:
        yield session
    finally:
        session.close()


def check_files(settings: BusSettings, *, source: str, prefix: str = "") -> None:
    """The files `settings` name (certificates, keys, password, user dictionary) exist and can
    be read, and zenoh takes its endpoints, as opening a session needs; ConfigError naming
    `source` and the key (under `prefix`, e.g. "bus." in a companion's file) otherwise. Checked
    at a verb's start, before anything is connected."""
    try:
        zenoh_config(settings)
    except BusValueError as e:
        raise ConfigError(source, prefix + e.key, e.reason) from None


def _existing(key: str, path: str) -> str:
    if not Path(path).is_file():
        raise BusValueError(key, f"file not found: {path}")
    return str(path)


def _read_secret(key: str, path: str) -> str:
    try:
        secret = Path(path).read_text().strip()
    except OSError as e:
        raise BusValueError(key, f"cannot read password file {path}: {e.strerror}") from None
    if not secret:
        raise BusValueError(key, f"password file {path} is empty")
    return secret

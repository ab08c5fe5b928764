"""Checks of network addresses in configuration: ports, IPv4 (multicast) addresses, host names,
HOST:PORT.

Each refuses with a `KeyedValueError` naming the key it checked, so that a `validate()` can call
it and `typed_config` reports the file and the full dotted key. The companion's links
(MAVLink over UDP, NatNet) are IPv4 only, and so are the multicast groups.
"""

from __future__ import annotations

import ipaddress
import re

from coop_fc.core.checks import KeyedValueError

_LABEL = re.compile(r"[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?")


def check_port(name: str, port: int, *, any_ok: bool = False) -> None:
    """A UDP/TCP port in 1..65535; 0 too when `any_ok` (it means "any free port")."""
    if not (0 if any_ok else 1) <= port <= 65535:
        allowed = "0 (any) or in 1..65535" if any_ok else "in 1..65535"
        raise KeyedValueError(name, f"must be {allowed}, got {port}")


def _is_ipv4(text: str) -> bool:
    try:
        ipaddress.IPv4Address(text)
    except ValueError:
        return False
    return True


def check_ipv4(name: str, text: str) -> None:
    """An IPv4 address in dotted form (no host name)."""
    if not _is_ipv4(text):
        raise KeyedValueError(name, f"must be an IPv4 address, got {text!r}")


def check_multicast(name: str, text: str) -> None:
    """An IPv4 multicast group address (224.0.0.0/4)."""
    if not (_is_ipv4(text) and ipaddress.IPv4Address(text).is_multicast):
        raise KeyedValueError(
            name, f"must be an IPv4 multicast address (224.0.0.0/4), got {text!r}"
        )


def check_host(name: str, text: str) -> None:
    """An IPv4 address or a syntactically valid host name (RFC 1123 labels, not all digits)."""
    labels = text.removesuffix(".").split(".")
    is_name = (
        len(text) <= 253
        and all(_LABEL.fullmatch(label) for label in labels)
        and not labels[-1].isdigit()
    )
    if not (is_name or _is_ipv4(text)):
        raise KeyedValueError(name, f"must be an IPv4 address or a host name, got {text!r}")


def split_host_port(
    name: str, text: str, *, any_ok: bool = False, form: str = "HOST:PORT", given: str = ""
) -> tuple[str, int]:
    """`HOST:PORT` → (host, port), the port checked (`check_port`, refused as "the port must
    be …"); the host is left to the caller (an IPv6 host keeps its brackets). When `text` is
    the address part of a longer value, `given` is that value and `form` what it must look like
    (`udpin:HOST:PORT`): a refusal quotes what the user wrote, not the part cut out of it."""
    host, _, port_text = text.rpartition(":")
    if not (host and port_text.isascii() and port_text.isdigit()):
        raise KeyedValueError(name, f"must be {form}, got {(given or text)!r}")
    port = int(port_text)
    try:
        check_port(name, port, any_ok=any_ok)
    except KeyedValueError as e:
        raise KeyedValueError(name, f"the port {e.reason}") from None
    return host, port

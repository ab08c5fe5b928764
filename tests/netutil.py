"""Test helpers for real sockets: free loopback ports and unique Zenoh team names.

A port handed out here is bound later by another process (a SITL, a companion), so it must not
be one the kernel may give meanwhile to any socket bound to port 0 (Zenoh's, pymavlink's, the
NatNet client's): ports are drawn at random below the kernel's ephemeral range.
"""

from __future__ import annotations

import random
import socket
import uuid
from pathlib import Path

_EPHEMERAL_RANGE = Path("/proc/sys/net/ipv4/ip_local_port_range")
_LOWEST_PORT = 10000


def _ephemeral_low() -> int:
    try:
        return int(_EPHEMERAL_RANGE.read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return 32768  # Linux's default


def _free_port(kind: socket.SocketKind) -> int:
    high = _ephemeral_low()
    if high <= _LOWEST_PORT + 1000:
        raise RuntimeError(f"the ephemeral port range starts at {high}: no room below it")
    for _ in range(200):
        port = random.randrange(_LOWEST_PORT, high)
        with socket.socket(socket.AF_INET, kind) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
            return port
    raise RuntimeError(f"no free port found in {_LOWEST_PORT}..{high - 1}")


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that is free right now and outside the ephemeral range."""
    return _free_port(socket.SOCK_DGRAM)


def free_tcp_port() -> int:
    """A TCP port on 127.0.0.1 that is free right now and outside the ephemeral range."""
    return _free_port(socket.SOCK_STREAM)


def unique_team(prefix: str = "test") -> str:
    """A team name no other test uses, so concurrent Zenoh tests do not hear each other."""
    return f"{prefix}-{uuid.uuid4().hex[:10]}"

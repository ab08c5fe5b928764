"""Test helpers for real sockets: free loopback ports and unique Zenoh team names."""

from __future__ import annotations

import socket
import uuid


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that is free right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def free_tcp_port() -> int:
    """A TCP port on 127.0.0.1 that is free right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def unique_team(prefix: str = "test") -> str:
    """A team name no other test uses, so concurrent Zenoh tests do not hear each other."""
    return f"{prefix}-{uuid.uuid4().hex[:10]}"

"""Polling helper for tests over real zenoh sessions (discovery takes a moment)."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any


def wait_for(poll: Callable[[], Any], timeout_s: float = 5.0) -> Any:
    """Call `poll` until it returns something truthy; fail after `timeout_s`."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        result = poll()
        if result:
            return result
        time.sleep(0.02)
    raise AssertionError(f"nothing after {timeout_s} s")

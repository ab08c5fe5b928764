"""A receive thread that its owner stops to read on the caller's thread instead, and restarts.

`MavlinkLink` and `NatNetSource` each hold one (`receive_on_caller` stops it): the thread runs
the owner's read loop, which checks `stopping` at least every wait of its own.
"""

from __future__ import annotations

import threading
from collections.abc import Callable


class ReceiveThread:
    """One named daemon thread running `loop`, started and stopped by its owner."""

    def __init__(self, name: str, loop: Callable[[], None]) -> None:
        self._name = name
        self._loop = loop
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    @property
    def running(self) -> bool:
        """Whether the thread was started and not stopped (it reads, not the caller)."""
        return self._thread is not None

    @property
    def stopping(self) -> bool:
        """Whether the loop is to return (checked by the loop)."""
        return self._stop.is_set()

    def start(self) -> None:
        """Start the thread; nothing if it runs."""
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._loop, name=self._name, daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Ask the loop to return and wait for it; nothing if no thread runs."""
        thread = self._thread
        if thread is not None:
            self._stop.set()
            thread.join()
            self._thread = None

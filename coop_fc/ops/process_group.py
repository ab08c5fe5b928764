"""Child processes of one run, each in its own process group, always stopped together.

Every child's stdout and stderr go to its own log file in the run folder. `stop_all` sends
SIGINT (the processes' clean shutdown), then SIGTERM, then SIGKILL to each child's process group,
waiting `grace_s` between steps, so that nothing the run started is left behind — also when the
caller fails or is interrupted (the group is a context manager).
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

from coop_fc.typed_config import PROJECT_DIR

# Runs `coop-fc VERB ...` with this interpreter, installed or not.
COOP_FC = [sys.executable, "-c", "import sys; from coop_fc.cli import main; sys.exit(main())"]


@dataclass
class Child:
    name: str
    argv: list[str]
    log_path: Path
    popen: subprocess.Popen[bytes]

    def exit_code(self) -> int | None:
        return self.popen.poll()

    def log_tail(self, lines: int = 5) -> str:
        try:
            text = self.log_path.read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return " | ".join(text[-lines:])


class ProcessGroup:
    """Starts named children with logs in `log_dir`; stops every one of them on exit."""

    def __init__(self, log_dir: Path, grace_s: float = 5.0) -> None:
        self.log_dir = log_dir
        self.grace_s = grace_s
        self.children: list[Child] = []
        log_dir.mkdir(parents=True, exist_ok=True)

    def start(self, name: str, argv: list[str]) -> Child:
        """Start `argv` as a child of the group. A SIGINT or SIGTERM that comes while it starts
        is handled once the group holds the child: raised inside `Popen`, after the child's exec,
        it left a child the group did not know, which its stop never reached."""
        log_path = self.log_dir / f"{name}.log"
        env = dict(os.environ)
        root = str(PROJECT_DIR)
        env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
        env["PYTHONUNBUFFERED"] = "1"
        deferred: list[int] = []
        with stop_signals(lambda signum, _frame: deferred.append(signum)):
            with log_path.open("wb") as log:
                popen = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT,
                                         stdin=subprocess.DEVNULL, env=env,
                                         start_new_session=True)
            child = Child(name, argv, log_path, popen)
            self.children.append(child)
        for signum in deferred:  # to the handlers in place before: the group's stop reaches it
            signal.raise_signal(signum)
        return child

    def first_exited(self) -> Child | None:
        """A child that has already exited (it should not have, while the run goes on)."""
        return next((c for c in self.children if c.exit_code() is not None), None)

    def stop_all(self) -> dict[str, int]:
        """Stop every child (SIGINT, SIGTERM, SIGKILL to its group); return the exit codes.
        A SIGINT or SIGTERM to us meanwhile (a second Ctrl-C) waits: the children, each in a
        session of its own, get no terminal signal, and an interrupted stop would leave them."""
        with stop_signals(signal.SIG_IGN):  # a signal that comes is dropped: the stop is on
            self._stop_each()
        for c in self.children:
            c.popen.wait()
        return {c.name: c.popen.returncode for c in self.children}

    def _stop_each(self) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            running = [c for c in self.children if c.exit_code() is None]
            if not running:
                break
            for c in running:
                _signal_group(c.popen.pid, sig)
            deadline = time.monotonic() + self.grace_s
            while time.monotonic() < deadline and any(c.exit_code() is None for c in running):
                time.sleep(0.05)

    def __enter__(self) -> ProcessGroup:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop_all()


@contextlib.contextmanager
def stop_signals(handler: Any) -> Iterator[None]:
    """SIGINT and SIGTERM handled by `handler` (a function, or `signal.SIG_IGN`) for the block,
    the previous handlers back after it; in the main thread only, where Python handles them
    (elsewhere the block runs as it is)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, before in previous.items():
            signal.signal(s, before)


def _signal_group(pgid: int, sig: signal.Signals) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.killpg(pgid, sig)

"""A real SITL process on free ports for the tests in this folder, stopped with SIGINT."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from tests.netutil import free_udp_port

REPO = Path(__file__).resolve().parents[2]
START_TIMEOUT_S = 20.0


def free_udp_block(n: int) -> int:
    """A base port b with b .. b+n-1 all free on 127.0.0.1 right now."""
    for _ in range(50):
        base = free_udp_port()
        if base + n > 65535:
            continue
        socks = []
        try:
            for k in range(n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", base + k))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no block of free UDP ports found")


@dataclass
class SitlRun:
    """A running `python -m sitl` and what it printed."""

    proc: subprocess.Popen[str]
    api_base: int
    gcs_port: int
    natnet_port: int
    out_dir: Path
    lines: list[str] = field(default_factory=list)

    def stop(self) -> str:
        """SIGINT, wait for a clean exit, return everything it printed."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            rest, _ = self.proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            rest, _ = self.proc.communicate()
            raise AssertionError("SITL did not stop within 10 s of SIGINT") from None
        self.lines.extend(rest.splitlines())
        assert self.proc.returncode == 0, "\n".join(self.lines)
        return "\n".join(self.lines)

    def served_api_port(self, vehicle: str) -> int:
        """The local port of `vehicle`'s API link, as the process printed it."""
        for line in self.lines:
            found = re.match(rf"sitl: vehicle {vehicle} .*MAVLink API udp 127.0.0.1:(\d+)", line)
            if found:
                return int(found.group(1))
        raise AssertionError(f"no API port printed for {vehicle}")

    def served_gcs_port(self, vehicle: str) -> int:
        """The local port of `vehicle`'s GCS link (its second MAVLink endpoint), as printed."""
        for line in self.lines:
            found = re.match(rf"sitl: vehicle {vehicle} .*, GCS udp 127.0.0.1:(\d+)", line)
            if found:
                return int(found.group(1))
        raise AssertionError(f"no GCS port printed for {vehicle}")

    def counter(self, name: str, link: str, key: str) -> int:
        """A receive counter from the counters the process prints at exit."""
        for line in self.lines:
            if line.startswith(f"sitl: counters {name}:"):
                part = line.split(f"'{link}': ", 1)[1] if link else line
                found = re.search(rf"{key}=(\d+)", part)
                assert found is not None, line
                return int(found.group(1))
        raise AssertionError(f"no counters for {name} in:\n" + "\n".join(self.lines))


def start_sitl(
    tmp_path: Path, *extra: str, scenario: str = "thesis-experiment", vehicles: int = 2
) -> SitlRun:
    """`scenario` served on free ports: `vehicles` API links from `api_base` on."""
    api_base = free_udp_block(vehicles)
    gcs_port = free_udp_port()
    natnet_port = free_udp_port()
    out_dir = tmp_path / "sitl"
    cmd = [
        sys.executable, "-m", "sitl", scenario, "--bind-ports", "any",
        "--mavlink-base-port", str(api_base), "--gcs-port", str(gcs_port),
        "--natnet-port", str(natnet_port), "--out", str(out_dir), *extra,
    ]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env
    )
    run = SitlRun(proc, api_base, gcs_port, natnet_port, out_dir)
    deadline = time.monotonic() + START_TIMEOUT_S
    assert proc.stdout is not None
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        run.lines.append(line.rstrip("\n"))
        if " running " in line:
            return run
    proc.kill()
    proc.communicate()
    raise AssertionError("SITL did not start:\n" + "\n".join(run.lines))


@pytest.fixture
def sitl(tmp_path: Path) -> Iterator[SitlRun]:
    run = start_sitl(tmp_path)
    yield run
    if run.proc.poll() is None:
        run.proc.kill()
        run.proc.communicate()

"""A companion killed with SIGKILL leaves a log readable up to its last second."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

from coop_fc.flightlog.reader import open_log
from tests.flightlog.standard_reader import message_count

CHILD = """
import dataclasses, sys, time
from coop_fc.flightlog.writer import LogHeader, LogWriter

@dataclasses.dataclass(frozen=True)
class Tick:
    index: int
    mono_us: int
    p_enu_m: tuple[float, float, float]

w = LogWriter(sys.argv[1], LogHeader("uav1"), flush_interval_s=0.2)
ch = w.channel("/tick", Tick)
print("started", flush=True)
i = 0
while True:
    now = time.monotonic_ns() // 1000
    ch.write(now, Tick(i, now, (i * 0.001, 0.5, 1.0 / 3.0)))
    i += 1
    time.sleep(0.005)
"""


def test_sigkilled_writer_leaves_a_readable_prefix(tmp_path):
    path = tmp_path / "killed.mcap"
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(path)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert child.stdout is not None and child.stdout.readline().strip() == "started"
        time.sleep(1.5)
    finally:
        kill_us = time.monotonic_ns() // 1000
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=10)
    assert child.returncode == -signal.SIGKILL

    log = open_log(path)
    assert log.truncated
    ticks = log.payloads("/tick")
    assert [t["index"] for t in ticks] == list(range(len(ticks)))  # a gap-free prefix
    assert len(ticks) > 100
    assert kill_us - ticks[-1]["mono_us"] < 1_000_000  # up to its last second
    assert ticks[-1]["p_enu_m"][2] == 1.0 / 3.0

    # The mcap library's own stream reader reads the same messages, then hits the cut.
    assert message_count(path) == len(ticks)

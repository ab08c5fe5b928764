"""Replay speed: a two-agent, 100 Hz flight (leader and follower logs) re-run through
`agent_controller.step` with bit-exact comparison of every setpoint, as a multiple of real time.

Target: >= 100x real time for the flight (both agents' logs, replayed in parallel on two cores).
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

from coop_fc.flightlog.reader import open_log
from coop_fc.flightlog.replay import replay_log, replay_logs
from tests.flightlog.synthetic import write_agent_log

DURATION_S = 60.0
TARGET_X = 100.0


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        paths = [write_agent_log(Path(tmp) / f"{a}.mcap", a, duration_s=DURATION_S)
                 for a in ("leader", "follower")]
        t0 = time.perf_counter()
        logs = [open_log(p) for p in paths]
        t1 = time.perf_counter()
        results = [replay_log(log) for log in logs]
        t2 = time.perf_counter()
        assert all(r.identical for r in results), "replay is not bit-exact"
        ticks = sum(r.ticks for r in results)
        print(f"flight: 2 agents x {DURATION_S:.0f} s at 100 Hz = {ticks} ticks")
        print(f"open (read + index) both logs: {t1 - t0:.3f} s")
        per_tick_us = (t2 - t1) / ticks * 1e6
        print(f"replay per tick (decode, step, exact compare): {per_tick_us:.1f} us")
        seq = DURATION_S / (t2 - t0)
        print(f"sequential, one process: {seq:.0f}x real time")
        workers = min(2, os.cpu_count() or 1)
        t3 = time.perf_counter()
        par = replay_logs(paths, workers=workers)
        t4 = time.perf_counter()
        assert all(r.identical for r in par)
        speed = DURATION_S / (t4 - t3)
        verdict = "ok" if speed >= TARGET_X else "BELOW TARGET"
        print(f"parallel, {workers} processes (start-up included): {speed:.0f}x real time "
              f"(target >= {TARGET_X:.0f}x) {verdict}")


if __name__ == "__main__":
    main()

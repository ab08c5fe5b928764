"""CPU use and real-time lag of the SITL process: two vehicles, 1 kHz physics, 120 Hz NatNet,
full PX4 onboard-link telemetry, with one companion-like client per vehicle (setpoints at
100 Hz, vision poses at 50 Hz, armed in OFFBOARD) and one NatNet client.

Target: <= 50 % of one core; the worst lag behind the wall clock is reported (the physics runs in
catch-up batches of about 2 ms, so a lag of a few ms is the schedule, not a fault).
"""

from __future__ import annotations

import os
import signal
import tempfile
import threading
import time
from pathlib import Path

import natnet
from pymavlink import mavutil

from tests.sitl_process.conftest import start_sitl

DURATION_S = 10.0
TARGET_CPU = 0.50


def _companion(
    port: int, sysid: int, stop: threading.Event, north_m: float, armed: dict[int, bool]
) -> None:
    c = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=sysid,
                                   source_component=191)
    c.wait_heartbeat(timeout=5)
    k = 0
    while not stop.is_set():
        # Armed in OFFBOARD at a thrust below hover: every loop runs, the vehicle stays down.
        c.mav.set_attitude_target_send(0, sysid, 1, 7, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0.4)
        if k % 2 == 0:
            c.mav.vision_position_estimate_send(0, north_m, 0.0, -0.08, 0, 0, 0)
        if k == 30:
            c.mav.command_long_send(sysid, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0)
        if k == 40:
            c.mav.command_long_send(sysid, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        while (m := c.recv_msg()) is not None:
            if m.get_type() == "STATUSTEXT":
                print(f"  vehicle {sysid} says: {m.text}")
            if m.get_type() == "HEARTBEAT" and k > 60:
                armed[sysid] = bool(m.base_mode & 128) and c.flightmode == "OFFBOARD"
        k += 1
        time.sleep(0.01)
    c.close()


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        run = start_sitl(Path(tmp))
        stop = threading.Event()
        armed: dict[int, bool] = {}
        threads = [
            threading.Thread(target=_companion, args=(run.api_base + i, i + 1, stop, n, armed))
            for i, n in enumerate((-0.5, 0.5))
        ]
        for t in threads:
            t.start()
        client = natnet.NatNetClient(server_ip_address="127.0.0.1", local_ip_address="127.0.0.1",
                                     command_port=run.natnet_port, use_multicast=False)
        frames: list[object] = []
        client.on_data_frame_received_event.handlers.append(frames.append)
        client.connect(timeout=5)
        client.run_async()
        time.sleep(DURATION_S)
        client.shutdown()
        stop.set()
        for t in threads:
            t.join()
        run.proc.send_signal(signal.SIGINT)
        _, status, usage = os.wait4(run.proc.pid, 0)
        out = run.proc.stdout.read() if run.proc.stdout else ""
        run.proc.returncode = os.waitstatus_to_exitcode(status)
    print(f"  vehicles armed in OFFBOARD at the end: {sorted(k for k, v in armed.items() if v)}")
    report = [line for line in out.splitlines() if line.startswith("sitl: stopped")]
    print(f"  NatNet frames received by one client in {DURATION_S:.0f} s: {len(frames)}"
          f" ({len(frames) / DURATION_S:.0f} Hz, target 120)")
    print(f"  process report: {report[0] if report else 'missing'}")
    cpu_s = usage.ru_utime + usage.ru_stime
    print(f"  process CPU (rusage, incl. start-up): {cpu_s:.2f} s")
    print(f"  target: <= {100 * TARGET_CPU:.0f} % of one core while holding real time")

"""The SITL process's lifecycle: SIGTERM stops it cleanly, its ports are released, its truth log
is a finished MCAP; --speed scales simulated time against the wall clock."""

from __future__ import annotations

import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from coop_fc.flightlog.reader import FlightLog
from sitl.process import TRUTH_TOPIC, TruthSample
from tests.netutil import free_udp_port
from tests.sitl_process.conftest import REPO, free_udp_block, start_sitl

pytestmark = pytest.mark.process


def test_sigterm_stops_cleanly_and_releases_ports(tmp_path: Path) -> None:
    run = start_sitl(tmp_path)
    ports = [int(p) for p in re.findall(r"udp 127\.0\.0\.1:(\d+)", "\n".join(run.lines))]
    assert len(ports) == 5  # two links per vehicle, one NatNet command port
    time.sleep(0.5)
    run.proc.send_signal(signal.SIGTERM)
    text = run.stop()
    assert "sitl: stopped after" in text
    for port in ports:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", port))  # released
    log = FlightLog(run.out_dir / "sitl-truth.mcap")
    assert not log.truncated and log.role == "sitl-truth"
    samples = log.decoded(TRUTH_TOPIC, TruthSample)
    assert len(samples) >= 40 and samples[0][1].modes == ("AUTO_LOITER", "AUTO_LOITER")


def test_speed_factor_runs_simulated_time_faster(tmp_path: Path) -> None:
    cmd = [sys.executable, "-m", "sitl", "thesis-experiment", "--bind-ports", "any",
           "--mavlink-base-port", str(free_udp_block(2)), "--gcs-port", str(free_udp_port()),
           "--natnet-port", "0", "--speed", "2", "--duration-s", "2"]
    done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=30)
    assert done.returncode == 0, done.stdout + done.stderr
    found = re.search(r"stopped after ([\d.]+) s simulated in ([\d.]+) s", done.stdout)
    assert found is not None, done.stdout
    assert float(found.group(1)) == pytest.approx(2.0, abs=0.01)
    assert float(found.group(2)) == pytest.approx(1.0, abs=0.1)
    assert "running thesis-experiment at 2x real time" in done.stdout


@pytest.mark.parametrize(
    ("option", "value", "said"),
    [
        ("--mavlink-base-port", "0", "argument --mavlink-base-port: must be a UDP port"),
        ("--natnet-port", "70000",
         "argument --natnet-port: must be 0 (any) or in 1..65535, got 70000"),
        ("--natnet-data-port", "-1",
         "argument --natnet-data-port: must be 0 (any) or in 1..65535, got -1"),
    ],
)
def test_bad_port_is_a_clear_error(tmp_path: Path, option: str, value: str, said: str) -> None:
    cmd = [sys.executable, "-m", "sitl", "thesis-experiment", option, value]
    done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=30)
    assert done.returncode != 0
    assert said in done.stderr and "Traceback" not in done.stderr


def test_a_port_in_use_is_one_line_naming_the_ports_to_change(tmp_path: Path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as held:
        held.bind(("127.0.0.1", 0))  # another SITL's NatNet port, say
        port = held.getsockname()[1]
        cmd = [sys.executable, "-m", "sitl", "thesis-experiment", "--bind-ports", "any",
               "--mavlink-base-port", str(free_udp_block(2)), "--gcs-port", str(free_udp_port()),
               "--natnet-port", str(port), "--duration-s", "1"]
        done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=30)
    assert done.returncode == 1, done.stdout + done.stderr
    (line,) = done.stderr.splitlines()
    assert line.startswith(f"sitl: cannot bind NatNet UDP 127.0.0.1:{port}: ")
    # --bind-ports any alone would not move this port, nor the ports the vehicles send to.
    assert "--natnet-port" in line and "--mavlink-base-port" in line and "--gcs-port" in line


def test_a_diverging_world_is_one_line_and_exit_1(tmp_path: Path) -> None:
    cmd = [sys.executable, "-m", "sitl", "thesis-experiment", "--bind-ports", "any",
           "--mavlink-base-port", str(free_udp_block(2)), "--gcs-port", str(free_udp_port()),
           "--natnet-port", "0", "--duration-s", "2", "--out", str(tmp_path),
           "--set", "ground.stiffness_n_m=1e9", "--set", "load.spec.mass_kg=0.01"]
    done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=30)
    assert done.returncode == 1, done.stdout + done.stderr
    lines = done.stderr.splitlines()
    assert len(lines) == 1, done.stderr  # the one line, no traceback (e.g. a float32 overflow)
    (line,) = lines
    assert line.startswith("sitl: thesis-experiment: the simulation diverged: non-finite state")
    assert "sim.step_s" in line and "stopped after" not in done.stdout
    assert not FlightLog(tmp_path / "sitl-truth.mcap").truncated

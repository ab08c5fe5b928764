"""MAVProxy on the shared GCS port sees vehicle 1 as a PX4 in HOLD and fetches its parameters."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

from sitl.autopilot.px4_params import SPECS
from tests.sitl_process.conftest import SitlRun

pytestmark = pytest.mark.process
MAVPROXY = Path(sys.executable).with_name("mavproxy.py")


def test_mavproxy_connects_and_fetches_parameters(sitl: SitlRun, tmp_path: Path) -> None:
    cmd = [
        sys.executable, str(MAVPROXY), f"--master=udpin:127.0.0.1:{sitl.gcs_port}",
        "--target-system=1", "--non-interactive", f"--state-basedir={tmp_path}",
    ]
    proxy = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                             cwd=tmp_path)
    lines: list[str] = []
    try:
        assert proxy.stdout is not None
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            line = proxy.stdout.readline()
            if not line:
                break
            lines.append(line.strip())
            if line.startswith("Received ") and "parameters" in line:
                break
    finally:
        proxy.terminate()
        proxy.communicate(timeout=10)
    text = "\n".join(lines)
    assert "Detected vehicle 1:1" in text, text
    assert "Mode LOITER" in text, text  # PX4's AUTO.LOITER (HOLD), decoded from custom_mode
    assert f"Received {len(SPECS)} parameters" in text, text
    saved = dict(
        line.split()[:2] for line in (tmp_path / "mav.parm").read_text().splitlines() if line
    )
    assert saved["MAV_SYS_ID"] == "1" and saved["MAV_TYPE"] == "2"  # INT32 decoded byte-wise
    assert float(saved["COM_OF_LOSS_T"]) == 1.0
    sitl.stop()

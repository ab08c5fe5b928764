"""The `natnet` client library (unicast, as several companions on one host use it) against the
SITL process: model definitions, every rigid body in every frame, positions equal to the ground
truth after Motive's up-axis conversion, within the configured noise."""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import motioncapture
import natnet
import numpy as np
import pytest

from coop_fc.flightlog.reader import FlightLog
from sitl.process import TRUTH_TOPIC, TruthSample
from tests.netutil import free_udp_port
from tests.sitl_process.conftest import SitlRun, start_sitl

pytestmark = pytest.mark.process


class Collector:
    """A unicast natnet client gathering frames and model definitions."""

    def __init__(self, port: int) -> None:
        self.client = natnet.NatNetClient(
            server_ip_address="127.0.0.1", local_ip_address="127.0.0.1", command_port=port,
            use_multicast=False,
        )
        self.frames: list[Any] = []
        self.models: list[Any] = []
        self._lock = threading.Lock()
        self.client.on_data_frame_received_event.handlers.append(self._frame)
        self.client.on_data_description_received_event.handlers.append(self.models.append)

    def _frame(self, frame: Any) -> None:
        with self._lock:
            self.frames.append(frame)

    def __enter__(self) -> Collector:
        self.client.connect(timeout=5.0)
        self.client.run_async()
        self.client.request_modeldef()
        return self

    def __exit__(self, *exc: object) -> None:
        self.client.shutdown()


def yup_to_enu(p: tuple[float, float, float]) -> np.ndarray:
    """Motive Y-up (x, y up, z) → ENU: east = x, north = −z, up = y."""
    return np.array([p[0], -p[2], p[1]])


def truth_positions(run: SitlRun) -> dict[str, np.ndarray]:
    samples = FlightLog(run.out_dir / "sitl-truth.mcap").decoded(TRUTH_TOPIC, TruthSample)
    last = samples[-1][1]
    names = ("leader", "follower")
    out = {n: np.array(v.position_enu_m) for n, v in zip(names, last.vehicles, strict=True)}
    out["load"] = np.array(last.load.position_enu_m)
    return out


def collect(run: SitlRun, seconds: float, clients: int = 1) -> list[Collector]:
    collectors = [Collector(run.natnet_port) for _ in range(clients)]
    for c in collectors:
        c.__enter__()
    time.sleep(seconds)
    for c in collectors:
        c.__exit__()
    return collectors


def test_every_body_every_frame_y_up_with_noise(tmp_path: Path) -> None:
    noise_m = 0.002
    run = start_sitl(tmp_path, "--mocap-noise-m", str(noise_m), "--natnet-latency-ms", "8")
    try:
        a, b = collect(run, 1.5, clients=2)
    finally:
        run.stop()
    # Both clients got the whole stream at 120 Hz (unicast to each that connected), no gaps.
    for c in (a, b):
        assert len(c.frames) >= 120
        numbers = [f.prefix.frame_number for f in c.frames]
        assert numbers == list(range(numbers[0], numbers[0] + len(numbers)))
        stamps = np.array([f.suffix.timestamp for f in c.frames])
        assert np.diff(stamps) == pytest.approx(1 / 120, abs=2e-3)
    names = {d.id_num: d.name for d in a.models[0].rigid_bodies}
    assert names == {1: "leader", 2: "follower", 3: "load"}
    truth = truth_positions(run)
    for body_id, name in names.items():
        poses = [
            rb
            for f in a.frames
            for rb in f.rigid_bodies
            if rb.id_num == body_id and rb.tracking_valid
        ]
        assert len(poses) == len(a.frames)
        enu = np.array([yup_to_enu(rb.pos) for rb in poses])
        # Resting bodies: the mean sits on the truth, the spread is the configured noise.
        np.testing.assert_allclose(enu.mean(axis=0), truth[name], atol=5 * noise_m / 10)
        assert np.std(enu[:, 0]) == pytest.approx(noise_m, rel=0.25)
    # Latency is visible in the frame suffix's high-resolution stamps (10 MHz clock).
    s = a.frames[-1].suffix
    assert (s.stamp_transmit - s.stamp_camera_mid_exposure) / 1e7 == pytest.approx(0.008, abs=1e-4)


def test_z_up_without_noise_is_the_truth(tmp_path: Path) -> None:
    run = start_sitl(
        tmp_path, "--up-axis", "z", "--mocap-noise-m", "0", "--mocap-rot-noise-rad", "0"
    )
    try:
        (c,) = collect(run, 0.8)
    finally:
        run.stop()
    truth = truth_positions(run)
    frame = c.frames[-1]
    by_id = {rb.id_num: rb for rb in frame.rigid_bodies}
    for body_id, name in ((1, "leader"), (2, "follower"), (3, "load")):
        np.testing.assert_allclose(by_id[body_id].pos, truth[name], atol=1e-4)
    # The load bar lies along north (yaw 90° in ENU): its quaternion (x, y, z, w) says so.
    qx, qy, qz, qw = by_id[3].rot
    assert abs(qz) == pytest.approx(abs(qw), abs=1e-3) and abs(qx) < 1e-3 and abs(qy) < 1e-3


def test_multicast_transmission_reaches_a_multicast_client(tmp_path: Path) -> None:
    data_port = free_udp_port()
    run = start_sitl(tmp_path, "--multicast", "--natnet-data-port", str(data_port))
    client = natnet.NatNetClient(
        server_ip_address="127.0.0.1", local_ip_address="127.0.0.1",
        command_port=run.natnet_port, data_port=data_port, use_multicast=True,
    )
    got: list[Any] = []
    client.on_data_frame_received_event.handlers.append(got.append)
    try:
        client.connect(timeout=5.0)
        client.run_async()
        time.sleep(1.0)
        client.shutdown()
    finally:
        run.stop()
    numbers = [f.prefix.frame_number for f in got]
    assert len(numbers) >= 100
    assert numbers == list(range(numbers[0], numbers[0] + len(numbers)))  # once each, in order
    assert {rb.id_num for rb in got[-1].rigid_bodies} == {1, 2, 3}


def test_motioncapture_library_reads_every_body_over_multicast(tmp_path: Path) -> None:
    """libmotioncapture's OptiTrack backend (the `motioncapture` package) takes the transmission
    type and data port from SERVERINFO and joins the multicast group on the given interface."""
    data_port = free_udp_port()
    run = start_sitl(tmp_path, "--multicast", "--natnet-data-port", str(data_port),
                     "--mocap-noise-m", "0", "--mocap-rot-noise-rad", "0")
    try:
        mc = motioncapture.connect("optitrack", {
            "hostname": "127.0.0.1", "interface_ip": "127.0.0.1",
            "port_command": str(run.natnet_port),
        })
        for _ in range(30):
            mc.waitForNextFrame()
        bodies = {name: (np.array(rb.position), rb.rotation) for name, rb in mc.rigidBodies.items()}
    finally:
        run.stop()
    truth = truth_positions(run)
    assert sorted(bodies) == ["follower", "leader", "load"]
    for name, (position_yup, _) in bodies.items():
        np.testing.assert_allclose(yup_to_enu(tuple(position_yup)), truth[name], atol=1e-3)
    load_q = bodies["load"][1]  # bar along north: 90° about Motive's up axis (+y)
    assert abs(load_q.y) == pytest.approx(abs(load_q.w), abs=1e-3) and abs(load_q.x) < 1e-3

"""The libmotioncapture source without a server: each frame's poses converted to ENU at the edge,
counted frames, missing and bad samples, the package missing, and the server probe."""

from __future__ import annotations

import math
import socket
import sys
import time
from types import SimpleNamespace

import pytest

from coop_fc.adapters.mocap import MocapError
from coop_fc.adapters.mocap_poses import RATE_WINDOW_S
from coop_fc.adapters.motioncapture_source import (
    MotioncaptureSource,
    library_config,
    probe,
)
from coop_fc.app.config import load_config
from coop_fc.cli.companion import make_mocap
from coop_fc.extras import MissingExtraError
from tests.app.test_config import CONFIGS
from tests.netutil import free_tcp_port, free_udp_port


def body(position, xyzw):
    """A pose as the library's Python API hands it out (`RigidBody`, `Quaternion`)."""
    x, y, z, w = xyzw
    return SimpleNamespace(position=position, rotation=SimpleNamespace(x=x, y=y, z=z, w=w))


YAW = (0.0, math.sin(0.3), 0.0, math.cos(0.3))  # 0.6 rad about the server's +y


def source(up_axis="y", bodies=("leader", "load")):
    return MotioncaptureSource(bodies, system="optitrack", host="127.0.0.1", up_axis=up_axis)


def test_a_y_up_frame_is_converted_to_enu_and_q_enu_flu():
    s = source()
    s._on_frame(10.0, {"leader": body((1.0, 3.0, -2.0), YAW),
                       "load": body((0.0, 0.5, 0.0), (0.0, 0.0, 0.0, 1.0)),
                       "other": body((9.0, 9.0, 9.0), (0.0, 0.0, 0.0, 1.0))})
    leader = s.latest("leader")
    assert leader is not None
    assert leader.position_enu_m == pytest.approx((1.0, 2.0, 3.0))  # (east, up, -north)
    # A yaw about the server's up axis (y) is a yaw about ENU z.
    assert leader.q_enu_flu == pytest.approx((math.cos(0.3), 0.0, 0.0, math.sin(0.3)))
    assert (leader.frame_number, leader.received_s, leader.frame_s) == (1, 10.0, 10.0)
    assert leader.server_latency_s is None and leader.tracking_valid
    assert s.latest("load").position_enu_m == pytest.approx((0.0, 0.0, 0.5))
    assert s.latest("other") is None  # not configured
    assert s.wait_frame(0.0) and not s.wait_frame(0.0)  # one frame, said once


def test_a_z_up_frame_passes_as_it_is():
    s = source(up_axis="z")
    s._on_frame(1.0, {"leader": body((1.0, 2.0, 3.0), YAW)})
    assert s.latest("leader").position_enu_m == pytest.approx((1.0, 2.0, 3.0))
    assert s.latest("leader").q_enu_flu == pytest.approx((math.cos(0.3), 0.0, math.sin(0.3), 0.0))


def test_frames_are_numbered_by_count_and_an_untracked_body_is_a_missing_sample():
    s = source()
    now = time.monotonic()
    level = (0.0, 0.0, 0.0, 1.0)
    for k in range(3):
        s._on_frame(now + k * 0.01, {"leader": body((0.0, 0.0, 0.0), level)})
    assert s.latest("leader").frame_number == 3 and s.frames_received == 3
    assert s.latest("load") is None  # never in a frame: the library leaves untracked bodies out
    assert dict(s.rates_hz(now + 0.02)) == {"leader": 3 / RATE_WINDOW_S, "load": 0.0}
    assert s.missing_bodies() == ("load",)
    assert s.bad_samples == 0  # a body left out of a frame is no bad sample
    s._on_frame(now, {"load": body((0.0, 0.0, 0.0), level)})  # only the load tracked now
    assert s.latest("leader").frame_number == 3  # the last pose stays, aging


def test_a_pose_that_is_none_is_counted_and_never_latest():
    s = source()
    # Qualisys lists an untracked body with an unset pose (zeros); a NaN is no pose either.
    s._on_frame(1.0, {"leader": body((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0)),
                      "load": body((math.nan, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))})
    assert s.latest("leader") is None and s.latest("load") is None
    assert s.bad_samples == 2
    assert s.last_bad_sample.startswith("load in frame 1: not finite")
    assert not s.wait_frame(0.0)  # no configured body's pose came


def test_each_system_is_given_its_settings():
    assert library_config("optitrack", "10.0.0.5", 1510, "10.0.0.9") == {
        "hostname": "10.0.0.5", "interface_ip": "10.0.0.9", "port_command": "1510"}
    assert library_config("qualisys", "qtm", 22222, "x") == {"hostname": "qtm", "port": "22222"}
    assert library_config("vicon", "vicon-pc", 801, "x") == {"hostname": "vicon-pc:801"}
    assert library_config("vrpn", "10.0.0.5", 3883, "x") == {"hostname": "10.0.0.5:3883"}
    assert MotioncaptureSource(["a"], system="vicon", host="h").port == 801


def test_no_server_is_refused_within_the_timeout():
    # The library's connect would wait for the answer without end, holding the interpreter.
    t0 = time.monotonic()
    with pytest.raises(MocapError, match=r"no optitrack server answered at 127\.0\.0\.1:\d+ "
                                         r"within 0\.3 s"):
        probe("optitrack", "127.0.0.1", free_udp_port(), 0.3)
    assert time.monotonic() - t0 < 1.0
    with pytest.raises(MocapError, match=r"no vicon server answered at 127\.0\.0\.1:\d+ \(.*"
                                         r"refused"):
        probe("vicon", "127.0.0.1", free_tcp_port(), 0.3)


def test_a_tcp_server_that_accepts_passes_the_probe():
    with socket.create_server(("127.0.0.1", 0)) as server:
        probe("qualisys", "127.0.0.1", server.getsockname()[1], 1.0)


def test_without_the_package_the_source_names_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "motioncapture", None)  # import fails
    overrides = ('mocap.source="motioncapture"', 'mocap.motioncapture_type="vicon"',
                 'mocap.motioncapture_host="vicon-pc"', 'mocap.up_axis="z"')
    cfg = load_config(next(p for p in CONFIGS if p.stem == "thesis-follower"), overrides)
    with pytest.raises(MissingExtraError, match=r"^needs motioncapture: pip install "
                                                r"'coop-fc\[motioncapture\]'$"):
        make_mocap(cfg)

"""The libmotioncapture source (`mocap.source = "motioncapture"`, type "optitrack") against the
SITL's emulated Motive server, streaming multicast and Y-up as Motive does by default: every
configured body's pose in ENU at the truth, and a body the server does not stream named."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest

from coop_fc.adapters.mocap import MocapError
from coop_fc.adapters.motioncapture_source import MotioncaptureSource
from tests.netutil import free_udp_port
from tests.sitl_process.conftest import start_sitl
from tests.sitl_process.test_natnet_clients import truth_positions

pytestmark = pytest.mark.process

BODIES = ("leader", "follower", "load")


def test_every_body_in_enu_at_the_truth_and_a_missing_one_named(tmp_path: Path) -> None:
    run = start_sitl(tmp_path, "--multicast", "--natnet-data-port", str(free_udp_port()),
                     "--mocap-noise-m", "0", "--mocap-rot-noise-rad", "0")
    try:
        source = MotioncaptureSource(BODIES, system="optitrack", host="127.0.0.1",
                                     port=run.natnet_port, up_axis="y")
        source.start(5.0)
        try:
            time.sleep(1.1)  # a whole rate window
            assert source.wait_frame(1.0)
            samples = {b: source.latest(b) for b in BODIES}
            rates = dict(source.rates_hz(time.monotonic()))
            assert source.missing_bodies() == ()
        finally:
            source.close()
        ghost = MotioncaptureSource(("leader", "ghost"), system="optitrack", host="127.0.0.1",
                                    port=run.natnet_port, up_axis="y")
        with pytest.raises(MocapError) as refused:
            ghost.start(0.5)
        missing = ghost.missing_bodies()
        ghost.close()
    finally:
        run.stop()
    truth = truth_positions(run)
    for name, sample in samples.items():
        assert sample is not None
        np.testing.assert_allclose(sample.position_enu_m, truth[name], atol=1e-3)
        assert time.monotonic() - sample.received_s < 5.0  # stamped on the monotonic clock
    # The bar lies along north: a yaw of 90° in ENU (Motive's +90° about its up axis, y).
    load = samples["load"]
    assert load is not None
    w, x, y, z = load.q_enu_flu
    assert abs(w) == pytest.approx(math.sqrt(0.5), abs=1e-3) and abs(z) == pytest.approx(abs(w))
    assert abs(x) < 1e-3 and abs(y) < 1e-3
    assert all(110.0 <= hz <= 130.0 for hz in rates.values()), rates  # the server's 120 Hz
    assert str(refused.value) == (
        "mocap bodies not streamed: ghost (the server streams: follower, leader, load); check "
        "the names on the mocap server (a body not tracked is left out of the frames)"
    )
    assert missing == ("ghost",)

"""The emulator's own NED/FRD maths against hand-worked rotations, and the NatNet packets decoded
by the `natnet` library's parser."""

from __future__ import annotations

import math

import numpy as np
import pytest
from natnet import DataDescriptions, DataFrame, ServerInfo, Version
from natnet.packet_buffer import PacketBuffer

from sitl.autopilot import ned
from sitl.mocap import natnet_codec as codec
from sitl.mocap.mocap_model import MocapNoise, q_motive, sample

H = math.sqrt(0.5)
C15, S15 = math.cos(math.radians(15)), math.sin(math.radians(15))


@pytest.mark.parametrize(
    "q_enu_flu, q_ned_frd",
    [
        # Facing east: forward = east, right = south, down: NED yaw +90°.
        ((1.0, 0.0, 0.0, 0.0), (H, 0.0, 0.0, H)),
        # Facing north (ENU yaw +90°): FRD axes are the NED axes.
        ((H, 0.0, 0.0, H), (1.0, 0.0, 0.0, 0.0)),
        # Facing north, right wing down 30°: +30° about the forward axis in FLU and in FRD.
        (
            (H * C15, H * S15, H * S15, H * C15),  # q_z(90°) ⊗ q_x(30°)
            (C15, S15, 0.0, 0.0),
        ),
    ],
)
def test_attitude_conversion_hand_worked(q_enu_flu: ned.Quat, q_ned_frd: ned.Quat) -> None:
    got = ned.q_ned_frd_from_enu_flu(q_enu_flu)
    # Compare as rotations (q ≡ -q).
    dot = abs(sum(a * b for a, b in zip(got, q_ned_frd, strict=True)))
    assert dot == pytest.approx(1.0, abs=1e-12)
    back = ned.q_enu_flu_from_ned_frd(got)
    assert abs(sum(a * b for a, b in zip(back, q_enu_flu, strict=True))) == pytest.approx(1.0)


def test_nose_down_pitch_points_thrust_north() -> None:
    q = ned.quat_from_euler(0.0, -0.2, 0.0)  # NED: yaw 0 (north), nose down
    thrust_ned = ned.rotate(q, (0.0, 0.0, -1.0))  # rotor thrust is body −z
    assert thrust_ned[0] > 0.19 and abs(thrust_ned[1]) < 1e-12
    assert ned.euler_from_quat(q) == pytest.approx((0.0, -0.2, 0.0))


def test_motive_y_up_maps_enu_axes() -> None:
    q = q_motive((H, 0.0, 0.0, H), "y")  # facing north in ENU: yaw 90° about up
    # In Y-up the world "up" is +y: the same rotation is 90° about +y.
    assert abs(q[0]) == pytest.approx(H) and abs(q[2]) == pytest.approx(H)
    s = sample(4, (1.0, 2.0, 3.0), (1.0, 0.0, 0.0, 0.0), "y", MocapNoise(0.0, 0.0),
               np.random.default_rng(0))  # no noise: the generator is not drawn from
    assert s.position_m == (1.0, 3.0, -2.0) and s.tracking_valid


def test_packets_decode_with_the_natnet_library() -> None:
    info_pkt = codec.server_info(1511, False, "239.255.42.99")
    mid, payload = codec.split(info_pkt)
    info = ServerInfo.read_from_buffer(PacketBuffer(payload), None)
    assert mid == codec.NAT_SERVERINFO and info.application_name == "Motive"
    assert info.nat_net_protocol_version == Version(4, 0, 0, 0)
    version = info.nat_net_protocol_version
    _, payload = codec.split(codec.model_definitions([(1, "leader"), (2, "load")]))
    models = DataDescriptions.read_from_buffer(PacketBuffer(payload), version)
    assert [(d.id_num, d.name) for d in models.rigid_bodies] == [(1, "leader"), (2, "load")]
    bodies = [
        codec.RigidBodySample(1, (1.0, 2.0, 3.0), (0.0, 0.0, H, H), True),
        codec.RigidBodySample(2, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), False),
    ]
    _, payload = codec.split(codec.frame_of_data(42, bodies, 1.25, 100, 150, 200))
    buf = PacketBuffer(payload)
    frame = DataFrame.read_from_buffer(buf, version)
    assert buf.pointer == len(payload)  # every byte accounted for
    assert frame.prefix.frame_number == 42
    rb = frame.rigid_bodies
    assert rb[0].pos == (1.0, 2.0, 3.0) and rb[0].tracking_valid and not rb[1].tracking_valid
    assert rb[0].rot == pytest.approx((0.0, 0.0, H, H))
    assert frame.suffix.timestamp == 1.25 and frame.suffix.stamp_transmit == 200
    with pytest.raises(ValueError, match="shorter than its header"):
        codec.split(b"\x07")

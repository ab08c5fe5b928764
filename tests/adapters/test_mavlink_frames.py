"""The direct MAVLink 2 framing gives pymavlink's bytes exactly, and pymavlink parses them."""

from __future__ import annotations

import math
import random

from pymavlink.dialects.v20 import common as mavlink2

from coop_fc.adapters import mavlink_signing
from coop_fc.adapters.mavlink_frames import FrameEncoder

_COV = [math.nan] + [0.0] * 20


class _Capture:
    def __init__(self) -> None:
        self.frames: list[bytes] = []

    def write(self, data: bytes) -> None:
        self.frames.append(data)


def test_frames_equal_pymavlink_and_parse_back() -> None:
    rng = random.Random(2)
    out = _Capture()
    mav = mavlink2.MAVLink(out, 7, 191)
    attitude = FrameEncoder(mavlink2.MAVLink_set_attitude_target_message, 7, 191).frame
    vision = FrameEncoder(mavlink2.MAVLink_vision_position_estimate_message, 7, 191).frame
    parser = mavlink2.MAVLink(None, 0, 0)
    for i in range(300):
        q = [rng.uniform(-1.0, 1.0) for _ in range(4)]
        thrust = 0.0 if i % 5 == 0 else rng.random()  # zero thrust: trailing zeros truncated
        t_ms = rng.randrange(2**32)
        seq = mav.seq
        mav.send(mav.set_attitude_target_encode(t_ms, 7, 1, 7, q, 0.0, 0.0, 0.0, thrust))
        frame = attitude(seq, t_ms, *q, 0.0, 0.0, 0.0, thrust, 7, 1, 7)
        assert frame == out.frames[-1]
        msg = parser.parse_char(frame)
        assert msg is not None and msg.get_type() == "SET_ATTITUDE_TARGET"
        assert (msg.type_mask, msg.target_system, msg.get_seq()) == (7, 7, seq)
        usec = rng.randrange(2**63)
        pose = [rng.uniform(-5.0, 5.0) for _ in range(6)]
        seq = mav.seq
        mav.send(mav.vision_position_estimate_encode(usec, *pose, _COV))
        assert vision(seq, usec, *pose, *_COV, 0) == out.frames[-1]


def test_all_zero_payload_keeps_one_byte() -> None:
    out = _Capture()
    mav = mavlink2.MAVLink(out, 1, 191)
    mav.send(mav.set_attitude_target_encode(0, 0, 0, 0, [0.0] * 4, 0.0, 0.0, 0.0, 0.0))
    frame = FrameEncoder(mavlink2.MAVLink_set_attitude_target_message, 1, 191).frame(
        0, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0, 0, 0
    )
    assert frame == out.frames[-1] and frame[1] == 1


def test_every_length_and_sequence_number_equals_pymavlink() -> None:
    """Payloads trimmed to several lengths (the last bytes zero or not), seq wrapping through
    0..255 twice: each frame the same bytes as pymavlink's, for the three messages streamed."""
    rng = random.Random(3)
    out = _Capture()
    mav = mavlink2.MAVLink(out, 3, 191)
    attitude = FrameEncoder(mavlink2.MAVLink_set_attitude_target_message, 3, 191).frame
    vision = FrameEncoder(mavlink2.MAVLink_vision_position_estimate_message, 3, 191).frame
    odometry = FrameEncoder(mavlink2.MAVLink_odometry_message, 3, 191).frame
    parser = mavlink2.MAVLink(None, 0, 0)
    lengths: set[int] = set()
    for i in range(512):
        q = [rng.uniform(-1.0, 1.0) for _ in range(4)]
        type_mask = (7, 0, 128, 1)[i % 4]  # the last payload byte: zero → trimmed
        seq = mav.seq
        mav.send(mav.set_attitude_target_encode(i, 3, 1, type_mask, q, 0.1, 0.0, 0.0, 0.5))
        frame = attitude(seq, i, *q, 0.1, 0.0, 0.0, 0.5, 3, 1, type_mask)
        assert frame == out.frames[-1]
        lengths.add(frame[1])
        msg = parser.parse_char(frame)
        assert msg is not None and (msg.get_seq(), msg.type_mask) == (seq, type_mask)

        cov = _COV if i % 3 else [0.0] * 21  # all-zero covariance: trimmed into the pose
        reset = i % 2
        seq = mav.seq
        mav.send(mav.vision_position_estimate_encode(i, 1.0, -2.0, 0.5, 0.1, 0.2, 0.3, cov, reset))
        frame = vision(seq, i, 1.0, -2.0, 0.5, 0.1, 0.2, 0.3, *cov, reset)
        assert frame == out.frames[-1]
        lengths.add(frame[1])

        seq = mav.seq
        mav.send(mav.odometry_encode(
            i, 1, 8, 1.0, -2.0, 0.5, q, 0.1, 0.2, 0.3, math.nan, math.nan, math.nan, cov, cov,
            reset, 3, i % 101,
        ))
        frame = odometry(
            seq, i, 1.0, -2.0, 0.5, *q, 0.1, 0.2, 0.3, math.nan, math.nan, math.nan, *cov, *cov,
            1, 8, reset, 3, i % 101,
        )
        assert frame == out.frames[-1]
        msg = parser.parse_char(frame)
        assert msg is not None and (msg.get_seq(), msg.estimator_type) == (seq, 3)
    assert len(lengths) >= 4


def test_signed_frames_equal_pymavlinks_signed_frames_and_share_its_timestamps() -> None:
    """With signing set up, the direct frames are pymavlink's signed bytes (flag, link id,
    timestamp, signature); framed and pymavlink-sent messages on one signing state get strictly
    rising timestamps, and a parser with the key accepts them, one with another key drops them."""
    key = bytes(range(32))
    rng = random.Random(4)
    out = _Capture()
    mav = mavlink2.MAVLink(out, 5, 191)
    mavlink_signing.set_up(mav, key, sign_outgoing=True, link_id=3)
    attitude = FrameEncoder(
        mavlink2.MAVLink_set_attitude_target_message, 5, 191, mav.signing
    ).frame_signed
    vision = FrameEncoder(
        mavlink2.MAVLink_vision_position_estimate_message, 5, 191, mav.signing
    ).frame_signed
    parser = mavlink2.MAVLink(None, 0, 0)
    mavlink_signing.set_up(parser, key, sign_outgoing=False)
    stranger = mavlink2.MAVLink(None, 0, 0)
    stranger.robust_parsing = True
    mavlink_signing.set_up(stranger, bytes(32), sign_outgoing=False)
    stamps: list[int] = []
    for i in range(300):
        q = [rng.uniform(-1.0, 1.0) for _ in range(4)]
        thrust = 0.0 if i % 5 == 0 else rng.random()
        seq, stamp = mav.seq, mav.signing.timestamp
        mav.send(mav.set_attitude_target_encode(i, 5, 1, 7, q, 0.0, 0.0, 0.0, thrust))
        reference = out.frames[-1]
        mav.signing.timestamp = stamp  # the same frame again, framed directly
        frame = attitude(seq, i, *q, 0.0, 0.0, 0.0, thrust, 5, 1, 7)
        assert frame == reference and frame[2] == mavlink2.MAVLINK_IFLAG_SIGNED
        assert frame[-13] == 3 and len(frame) == 10 + frame[1] + 2 + 13
        mav.seq = (seq + 1) & 0xFF
        pose = [rng.uniform(-5.0, 5.0) for _ in range(6)]
        seq = mav.seq
        mav.seq = (seq + 1) & 0xFF
        framed = vision(seq, i, *pose, *_COV, 0)  # interleaved with pymavlink's heartbeat
        mav.send(mav.heartbeat_encode(18, 8, 0, 0, 4))
        for data in (frame, framed, out.frames[-1]):
            stamps.append(int.from_bytes(data[-12:-6], "little"))
            assert parser.parse_char(data) is not None  # pymavlink checks the signature
            dropped = stranger.parse_char(data)
            assert dropped.get_type() == "BAD_DATA" and dropped.reason == "Invalid signature"
    assert stamps == sorted(set(stamps))  # strictly rising across both encoders
    assert stamps[-1] - stamps[0] == len(stamps) - 1

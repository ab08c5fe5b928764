"""The cached parser arguments give the `natnet` library's own answers."""

from __future__ import annotations

import itertools
import operator
import struct

import natnet
import pytest
from natnet.packet_buffer import PacketBuffer

from coop_fc.adapters.natnet_parse import CachedBuffer, CachedVersion
from sitl.mocap import natnet_codec
from sitl.mocap.natnet_codec import RigidBodySample

# Lengths 1–4, including equal prefixes of different lengths and a nonzero build number.
VERSIONS = [
    (0,), (2,), (4,), (2, 1), (2, 3), (2, 9), (2, 11), (3, 0), (4, 0), (4, 1), (4, 0, 0, 0),
    (4, 1, 0, 0), (4, 0, 0, 5), (4, 1, 2), (3, 9, 9, 9),
]
OPERATORS = [operator.ge, operator.gt, operator.le, operator.lt, operator.eq, operator.ne]


def test_ordering_is_the_librarys_for_every_pair_and_operator() -> None:
    for mine, theirs in itertools.product(VERSIONS, repeat=2):
        cached = CachedVersion(natnet.Version(*mine))
        for _ in range(2):  # the second round is answered from the cache
            for op in OPERATORS:
                expected = op(natnet.Version(*mine), natnet.Version(*theirs))
                assert op(cached, natnet.Version(*theirs)) == expected, (mine, op, theirs)


def test_the_librarys_prefix_rule_is_kept() -> None:
    # natnet 0.3 compares over the common components only: (4, 0, 0, 5) equals (4,); a
    # zero-padding comparison would call it greater.
    assert CachedVersion(natnet.Version(4, 0, 0, 5)) == natnet.Version(4)
    assert not CachedVersion(natnet.Version(4, 0, 0, 5)) > natnet.Version(4)
    assert CachedVersion(natnet.Version(4, 0, 0, 0)) < natnet.Version(4, 1)


def _frame(frame_number: int) -> bytes:
    bodies = [
        RigidBodySample(1, (0.5, 1.25, -2.0), (0.0, 0.6, 0.0, 0.8), True),
        RigidBodySample(2, (-1.0, 1.5, 0.25), (0.1, 0.2, 0.3, 0.927), True),
        RigidBodySample(3, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), False),
    ]
    return natnet_codec.frame_of_data(frame_number, bodies, 12.5, 1_000_000, 1_000_700, 1_001_200)


def _payload(cls: type, packet: bytes) -> PacketBuffer:
    buffer = cls(packet)
    buffer.read_uint16()
    buffer.read_uint16()
    return buffer


@pytest.mark.parametrize("frame_number", [1, 4_000_000_000])
def test_a_frame_parses_to_the_librarys_frame(frame_number: int) -> None:
    packet = _frame(frame_number)
    version = natnet.Version(4, 0, 0, 0)
    expected = natnet.DataFrame.read_from_buffer(_payload(PacketBuffer, packet), version)
    got = natnet.DataFrame.read_from_buffer(
        _payload(CachedBuffer, packet), CachedVersion(version)
    )
    assert got == expected
    assert got.prefix.frame_number == frame_number
    assert [rb.id_num for rb in got.rigid_bodies] == [1, 2, 3]
    assert got.rigid_bodies[0].pos == pytest.approx((0.5, 1.25, -2.0))
    assert got.rigid_bodies[2].tracking_valid is False


def test_model_definitions_parse_to_the_librarys() -> None:
    packet = natnet_codec.model_definitions([(1, "leader"), (2, "follower"), (3, "load")])
    version = natnet.Version(4, 0, 0, 0)
    expected = natnet.DataDescriptions.read_from_buffer(_payload(PacketBuffer, packet), version)
    got = natnet.DataDescriptions.read_from_buffer(
        _payload(CachedBuffer, packet), CachedVersion(version)
    )
    assert got == expected
    assert [rb.name for rb in got.rigid_bodies] == ["leader", "follower", "load"]


def test_every_read_helper_reads_what_the_librarys_does() -> None:
    data = struct.pack("<HIQfd3f", 7, 123_456, 2**40 + 3, 1.5, -2.25, 1.0, 2.0, 3.0) + b"name\0"
    ours, theirs = CachedBuffer(data), PacketBuffer(data)
    for read in ("read_uint16", "read_uint32", "read_uint64", "read_float32", "read_float64"):
        assert getattr(ours, read)() == getattr(theirs, read)()
        assert ours.pointer == theirs.pointer
    assert ours.read_float32_array(3) == theirs.read_float32_array(3) == (1.0, 2.0, 3.0)
    assert ours.read_string() == theirs.read_string() == "name"
    # The parsers also pass compiled formats.
    assert CachedBuffer(data).read(struct.Struct("<HI")) == (7, 123_456)

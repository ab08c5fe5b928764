"""Codec: exact round trips of frozen dataclasses, schema shape, clear errors."""

from __future__ import annotations

import dataclasses
import enum
import json
import math
import re
import struct
import typing
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from coop_fc.flightlog import codec


class Mode(enum.Enum):
    ACTIVE = "active"
    FAILSAFE = "failsafe"


@dataclasses.dataclass(frozen=True)
class Pose:
    p_enu_m: tuple[float, float, float]
    q_enu_flu: tuple[float, float, float, float]


@dataclasses.dataclass(frozen=True)
class Inputs:
    t_s: float
    own: Pose
    leader: Pose | None
    gains: tuple[float, ...]
    mode: Mode
    name: str
    armed: bool
    count: int
    flavour: str = "px4"


def bits(x: float) -> bytes:
    return struct.pack("<d", x)


def sample(t_s: float, leader: Pose | None) -> Inputs:
    own = Pose((t_s, -0.0, 1e-300), (1.0, 0.0, 0.0, 0.0))
    return Inputs(t_s, own, leader, (0.1, 2.0 / 3.0), Mode.FAILSAFE, "uav1", True, 7)


def test_round_trip_keeps_every_float_bit_and_type():
    obj = sample(0.1 + 0.2, Pose((math.pi, 5e-324, -1.5), (0.5, -0.5, 0.5, -0.5)))
    back = codec.decode(Inputs, codec.encode(obj))
    assert back == obj
    assert bits(back.own.p_enu_m[1]) == bits(-0.0)
    assert bits(back.t_s) == bits(0.1 + 0.2)
    assert isinstance(back.own.p_enu_m, tuple) and back.mode is Mode.FAILSAFE


@given(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=3, max_size=3))
def test_any_double_round_trips_bit_for_bit(xs):
    obj = Pose((xs[0], xs[1], xs[2]), (1.0, 0.0, 0.0, 0.0))
    back = codec.decode(Pose, codec.encode(obj))
    for a, b in zip(obj.p_enu_m, back.p_enu_m, strict=True):
        assert (math.isnan(a) and math.isnan(b)) or bits(a) == bits(b)


def test_non_finite_floats_are_valid_json_strings():
    payload = codec.encode(Pose((math.nan, math.inf, -math.inf), (1.0, 0.0, 0.0, 0.0)))

    def reject(token: str) -> None:
        raise AssertionError(f"bare {token} is not JSON")

    strict = json.loads(payload, parse_constant=reject)
    assert strict["p_enu_m"] == ["NaN", "Infinity", "-Infinity"]


def test_none_optional_round_trips():
    obj = sample(1.0, None)
    assert codec.decode(Inputs, codec.encode(obj)) == obj


def test_bytes_are_base64():
    @dataclasses.dataclass(frozen=True)
    class Frame:
        data: bytes

    payload = codec.encode(Frame(b"\xfd\x00\x01"))
    assert json.loads(payload) == {"data": "/QAB"}
    assert codec.decode(Frame, payload) == Frame(b"\xfd\x00\x01")


def test_schema_describes_fields():
    schema = codec.json_schema(Inputs)
    assert schema["title"] == "Inputs"
    assert schema["required"][:3] == ["t_s", "own", "leader"]
    own = schema["properties"]["own"]["properties"]["p_enu_m"]
    assert own == {
        "type": "array",
        "prefixItems": [{"type": "number"}] * 3,
        "minItems": 3,
        "maxItems": 3,
    }
    assert schema["properties"]["mode"]["enum"] == ["active", "failsafe"]


def test_decode_errors_name_the_field():
    good = json.loads(codec.encode(sample(1.0, None)))
    del good["armed"]
    with pytest.raises(codec.CodecError, match="Inputs: missing field 'armed'"):
        codec.from_jsonable(Inputs, good)
    extra = json.loads(codec.encode(sample(1.0, None)))
    extra["bogus"] = 1
    with pytest.raises(codec.CodecError, match="unknown field"):
        codec.from_jsonable(Inputs, extra)
    short = json.loads(codec.encode(sample(1.0, None)))
    short["own"]["p_enu_m"] = [1.0, 2.0]
    with pytest.raises(codec.CodecError, match="Pose: expected 3 values, got 2"):
        codec.from_jsonable(Inputs, short)


@dataclasses.dataclass(frozen=True)
class Sample:
    t_s: float
    mode: str = "px4"
    age_s: float | None = codec.since_schema(2, None)


def test_a_record_of_an_older_log_without_a_field_added_since_takes_its_default():
    older = {"t_s": 1.0, "mode": "ardupilot"}  # as schema 1 wrote it
    assert codec.from_jsonable(Sample, older) == Sample(1.0, "ardupilot", None)
    # Only a field marked since_schema may be absent; a plain default is still required.
    with pytest.raises(codec.CodecError, match="Sample: missing field 'mode'"):
        codec.from_jsonable(Sample, {"t_s": 1.0})
    with pytest.raises(codec.CodecError, match="Sample: missing field 't_s'"):
        codec.from_jsonable(Sample, {"mode": "px4"})
    with pytest.raises(codec.CodecError, match=re.escape("Sample: unknown field(s) bogus")):
        codec.from_jsonable(Sample, {"t_s": 1.0, "mode": "px4", "bogus": 1})


def test_a_float_field_takes_numbers_and_the_written_non_finite_spellings_only():
    @dataclasses.dataclass(frozen=True)
    class Gain:
        k: float
        on: bool

    for text in codec.NON_FINITE:
        assert codec.dumps(codec.to_jsonable(Gain(float(text), True))) == (
            f'{{"k":"{text}","on":true}}'.encode())
    assert math.isinf(codec.from_jsonable(Gain, {"k": "-Infinity", "on": True}).k)
    for bad in ("abc", "1.5", True, None):
        message = f"Gain: expected a number, got {bad!r}"
        with pytest.raises(codec.CodecError, match=re.escape(message)):
            codec.from_jsonable(Gain, {"k": bad, "on": True})
    with pytest.raises(codec.CodecError, match="Gain: expected true or false, got 1"):
        codec.from_jsonable(Gain, {"k": 1.0, "on": 1})
    # The same checks, by the JSON data a value stands in for.
    codec.check_like(2.0, "NaN")
    codec.check_like("Infinity", 3)
    codec.check_like("text", "other")
    with pytest.raises(codec.CodecError, match="expected a string, got 3"):
        codec.check_like("text", 3)
    codec.check_like([1.0], "x")  # not a number, bool or string: left to the decoders
    with pytest.raises(codec.CodecError, match="expected a number, got 'abc'"):
        codec.check_like(2, "abc")
    with pytest.raises(codec.CodecError, match=re.escape("expected true or false, got 1.0")):
        codec.check_like(False, 1.0)


def test_unsupported_type_is_rejected_up_front():
    @dataclasses.dataclass(frozen=True)
    class Bad:
        s: set[int]

    with pytest.raises(codec.CodecError, match="unsupported field type"):
        codec.check_record_type(Bad)


ENCODE_IN_CHILD = """
import dataclasses, functools, sys
from coop_fc.flightlog import codec

@dataclasses.dataclass(frozen=True)
class Gains:
    kp: float
    kd: float
    ki: float
    name: str

    @functools.cached_property
    def total(self) -> float:
        return self.kp + self.kd + self.ki

g = Gains(1.5, 0.25, 0.0, "uav1")
assert g.total == 1.75  # an extra key in the instance dict
sys.stdout.buffer.write(codec.encode(g))
"""


def test_encoding_is_in_field_order_whatever_the_hash_seed():
    import os
    import subprocess
    import sys

    outputs = set()
    for seed in ("1", "2", "3", "4"):
        env = {**os.environ, "PYTHONHASHSEED": seed}
        done = subprocess.run([sys.executable, "-c", ENCODE_IN_CHILD], env=env, check=True,
                              capture_output=True, timeout=60)
        outputs.add(done.stdout)
    assert outputs == {b'{"kp":1.5,"kd":0.25,"ki":0.0,"name":"uav1"}'}


def test_matcher_accepts_only_outputs_that_encode_to_the_logged_bytes():
    from coop_fc.core.agent_controller import TickOutputs

    match = codec.matcher(TickOutputs)
    assert match is not None
    base = TickOutputs(
        force_request_enu_n=(0.1, -0.0, 21.0), force_enu_n=(0.1, 0.0, 21.0),
        q_enu_flu=(1.0, 0.0, 0.0, 0.0), thrust_n=21.0, thrust_norm=0.6, psi=1.5,
        psi_terms=(("a", 0.5), ("b", 1.0)), active_terms=("a", "b"), dropped_terms=(),
        terms_changed=False, limits_active=("tilt",), own_position_stale=False,
        objective_gradient_n=(0.0, 0.0, -3.0), damping_n=(0.0, 0.0, 0.0))
    logged = codec.loads(codec.encode(base))
    assert match(base, logged)
    variants: list[dict[str, Any]] = [
        {"force_request_enu_n": (0.1, 0.0, 21.0)},  # sign of zero
        {"thrust_norm": math.nextafter(0.6, 1.0)},  # one ulp
        {"thrust_n": 21},  # an int where the log has a float: the bytes decide
        {"psi": math.nan},  # non-finite: the bytes decide
        {"terms_changed": 0},  # equal to False, written differently
        {"psi_terms": (("a", 0.5),)},
        {"psi_terms": (("a", 0.5), ("c", 1.0))},
        {"limits_active": ()},
        {"q_enu_flu": (1.0, 0.0, 0.0)},
    ]
    for change in variants:
        other = dataclasses.replace(base, **change)
        assert not match(other, logged), change
        assert (codec.encode(other) == codec.encode(base)) is False, change


class Shape(typing.Protocol):
    def area_m2(self) -> float: ...


@dataclasses.dataclass(frozen=True)
class Square:
    side_m: float
    corner_m: tuple[float, float]

    def area_m2(self) -> float:
        return self.side_m**2


@dataclasses.dataclass(frozen=True)
class Drawing:
    shapes: tuple[Shape, ...]
    frame: Shape | None
    own: Pose


@pytest.mark.parametrize(("path", "expected", "kind"), [
    (("shapes", 1, "side_m"), ("shapes", 1, "value", "side_m"), "Square"),
    (("shapes", 0, "corner_m", 1), ("shapes", 0, "value", "corner_m", 1), "Square"),
    (("frame", "side_m"), ("frame", "value", "side_m"), "Square"),
    (("own", "p_enu_m", 2), ("own", "p_enu_m", 2), None),
])
def test_a_fields_path_in_the_encoding_steps_into_the_value_of_a_tagged_one(path, expected, kind):
    """A value in a Protocol's slot is written {type, value}: its fields are one `value` deeper
    in the data, which is where the encoded path leads."""
    drawing = Drawing((Square(1.0, (0.0, 0.5)), Square(2.0, (3.0, 4.0))), Square(9.0, (0.0, 0.0)),
                      Pose((1.0, 2.0, 3.0), (1.0, 0.0, 0.0, 0.0)))
    assert codec.encoded_path(drawing, path) == (expected, kind)
    attribute: Any = drawing
    data = codec.to_jsonable(drawing)
    for step in path:
        attribute = getattr(attribute, step) if isinstance(step, str) else attribute[step]
    for step in expected:
        data = data[step]
    assert data == attribute


def test_key_problem_names_the_key_written_where_a_decode_names_the_field_missed():
    assert codec.key_problem(Sample, {"t_s": 1.0, "mode": "px4"}) is None  # age_s: since 2
    typo = codec.key_problem(Sample, {"t_s": 1.0, "mod": "px4"})
    assert typo == codec.KeyProblem(("mod",), True, ("age_s", "mode", "t_s"))
    with pytest.raises(codec.CodecError, match="Sample: missing field 'mode'"):
        codec.from_jsonable(Sample, {"t_s": 1.0, "mod": "px4"})
    assert codec.key_problem(tuple[Sample, ...], [{"t_s": 1.0, "mode": "px4"}, {"t_s": 2.0}]) == (
        codec.KeyProblem((1, "mode"), False, ("age_s", "mode", "t_s")))

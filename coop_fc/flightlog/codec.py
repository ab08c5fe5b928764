"""Exact dataclass ↔ JSON codec and JSON-schema generation for flight-log records.

A record type is a (frozen) dataclass whose fields are floats, ints, bools, strings, bytes, None,
Enums, tuples/lists of those, dicts or Mappings with string keys, nested dataclasses, and
Optional/Union/Literal of those. A field typed by a Protocol or other non-dataclass class (say
`tuple[Term, ...]`) holds dataclass instances of any concrete type, written as
{"type": "module:Class", "value": {...}}; decoding resolves the class from coop_fc's modules or
modules already imported, and never imports anything else.

Encoding is JSON with Python's float repr, which is the shortest string that parses back to the
same double, so every finite float (including -0.0) round-trips bit for bit. Non-finite
floats, which JSON cannot spell, are written as the strings "NaN", "Infinity", "-Infinity" and
parsed back by `float()`. Bytes are base64 strings (JSON schema `contentEncoding: base64`, which
Foxglove understands).

Encoders and decoders are compiled once per type (type hints are resolved at registration, not per
record): replay decodes every tick's inputs and must stay far faster than real time.
"""

from __future__ import annotations

import array
import base64
import dataclasses
import enum
import importlib
import itertools
import json
import math
import operator
import sys
import types
import typing
from collections.abc import Callable, Iterator, Mapping, Sequence
from functools import cache
from typing import Any, TypeVar

from coop_fc.core.records import SINCE_SCHEMA, record
from coop_fc.core.records import since_schema as since_schema

Encoder = Callable[[Any], Any]
Decoder = Callable[[Any], Any]
_T = TypeVar("_T")


def _per_type(build: Callable[[Any], _T]) -> Callable[[Any], _T]:
    """`functools.cache` of `build`, called with any type hint: the cache's stubs take only
    `Hashable` arguments, and mypy does not count `type[Any]` as one."""
    return cache(build)


class CodecError(ValueError):
    """A record cannot be encoded or decoded for its declared type."""


def _identity(value: Any) -> Any:
    return value


_SCALARS: dict[Any, dict[str, Any]] = {
    float: {"type": "number"},
    int: {"type": "integer"},
    bool: {"type": "boolean"},
    str: {"type": "string"},
    type(None): {"type": "null"},
    bytes: {"type": "string", "contentEncoding": "base64"},
}


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _is_union(tp: Any) -> bool:
    return typing.get_origin(tp) in (typing.Union, types.UnionType)


def _tuple_items(tp: Any) -> tuple[list[Any], bool]:
    """Item types of tuple/list hint `tp`, and whether the length is variable."""
    origin = typing.get_origin(tp)
    args = list(typing.get_args(tp))
    if origin is list:
        return [args[0] if args else Any], True
    if not args or args[-1] is Ellipsis:
        return [args[0] if args else Any], True
    return args, False


@_per_type
def encoder(tp: Any) -> Encoder:
    """A function turning a value of type `tp` into JSON-compatible data (tuples stay tuples)."""
    if tp in (float, int, bool, str, type(None), Any):
        return _identity
    if tp is bytes:
        return lambda b: base64.b64encode(b).decode("ascii")
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        return lambda e: e.value
    if dataclasses.is_dataclass(tp):
        return _dataclass_encoder(typing.cast(type, tp))
    if _is_polymorphic(tp):
        return _tagged_encode
    origin = typing.get_origin(tp)
    if origin is typing.Literal:
        return _identity
    if _is_union(tp):
        arms = [a for a in typing.get_args(tp) if a is not type(None)]
        encs = [encoder(a) for a in arms]
        if all(e is _identity for e in encs):
            return _identity
        if len(arms) == 1:
            enc = encs[0]
            return lambda v: None if v is None else enc(v)
        return _dynamic_encode
    if origin in (tuple, list):
        items, _ = _tuple_items(tp)
        encs = [encoder(a) for a in items]
        if all(e is _identity for e in encs):
            return _identity
        if len(encs) == 1:
            enc = encs[0]
            return lambda seq: [enc(v) for v in seq]
        return lambda seq: [e(v) for e, v in zip(encs, seq, strict=True)]
    if origin in (dict, Mapping):
        args = typing.get_args(tp)
        enc = encoder(args[1]) if args else _identity
        if enc is _identity and origin is dict:
            return _identity
        return lambda d: {k: enc(v) for k, v in d.items()}
    raise CodecError(f"unsupported field type {tp!r}")


def _is_polymorphic(tp: Any) -> bool:
    """A plain class (a Protocol, an ABC) standing for dataclasses of several concrete types."""
    return (
        isinstance(tp, type)
        and typing.get_origin(tp) is None
        and tp not in _SCALARS
        and not issubclass(tp, enum.Enum)
        and not dataclasses.is_dataclass(tp)
        and tp.__module__ != "builtins"
    )


def _type_tag(cls: type) -> str:
    return f"{cls.__module__}:{cls.__qualname__}"


def _tagged_encode(value: Any) -> Any:
    cls = type(value)
    if not dataclasses.is_dataclass(cls):
        raise CodecError(f"{cls.__qualname__} is not a dataclass and cannot be logged")
    return {"type": _type_tag(cls), "value": encoder(cls)(value)}


@cache
def _resolve_tag(tag: str) -> type:
    module_name, _, qualname = tag.partition(":")
    module = sys.modules.get(module_name)
    if module is None and (module_name == "coop_fc" or module_name.startswith("coop_fc.")):
        module = importlib.import_module(module_name)
    if module is None:
        raise CodecError(f"unknown record type {tag!r} (module not loaded)")
    obj: Any = module
    for part in qualname.split("."):
        obj = getattr(obj, part, None)
    if not (isinstance(obj, type) and dataclasses.is_dataclass(obj)):
        raise CodecError(f"unknown record type {tag!r}")
    return obj


def _tagged_decoder(base: type) -> Decoder:
    def dec_tagged(d: Any) -> Any:
        if not (isinstance(d, dict) and set(d) == {"type", "value"}):
            raise CodecError(f"expected {{type, value}} for a {base.__qualname__}, got {d!r}")
        return decoder(_resolve_tag(d["type"]))(d["value"])

    return dec_tagged


def _dataclass_encoder(cls: type) -> Encoder:
    hints = _hints(cls)
    fields = [(f.name, encoder(hints[f.name])) for f in dataclasses.fields(cls)]
    if all(enc is _identity for _, enc in fields) and not hasattr(cls, "__slots__"):
        # Field order, always: an instance dict with extra keys (a cached property) or filled in
        # another order must still give the same bytes in every process.
        names = tuple(name for name, _ in fields)

        def enc_plain(obj: Any) -> Any:
            d = vars(obj)
            return dict(d) if tuple(d) == names else {n: d[n] for n in names}

        return enc_plain
    return lambda obj: {name: enc(getattr(obj, name)) for name, enc in fields}


def _dynamic_encode(value: Any) -> Any:
    """Encoder for a multi-arm union: dispatch on the runtime type."""
    return encoder(type(value))(value)


@_per_type
def decoder(tp: Any) -> Decoder:
    """A function turning JSON data back into a value of type `tp`, exactly."""
    if tp is float:
        return _decode_float
    if tp is str:
        return _decode_str
    if tp is int:
        return _decode_int
    if tp in (type(None), Any):
        return _identity
    if tp is bool:
        return _decode_bool
    if tp is bytes:
        return lambda s: base64.b64decode(s)
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        return tp
    if dataclasses.is_dataclass(tp):
        return _dataclass_decoder(typing.cast(type, tp))
    if _is_polymorphic(tp):
        return _tagged_decoder(tp)
    origin = typing.get_origin(tp)
    if origin is typing.Literal:
        allowed = typing.get_args(tp)

        def dec_literal(v: Any) -> Any:
            if v not in allowed:
                raise CodecError(f"{v!r} is not one of {allowed!r}")
            return v

        return dec_literal
    if _is_union(tp):
        arms = [a for a in typing.get_args(tp) if a is not type(None)]
        optional = len(arms) < len(typing.get_args(tp))
        if len(arms) == 1:
            dec = decoder(arms[0])
            return (lambda v: None if v is None else dec(v)) if optional else dec
        return _union_decoder(arms, optional)
    if origin in (tuple, list):
        return _sequence_decoder(tp, origin)
    if origin in (dict, Mapping):
        args = typing.get_args(tp)
        dec = decoder(args[1]) if args else _identity
        return lambda d: {k: dec(v) for k, v in d.items()}
    raise CodecError(f"unsupported field type {tp!r}")


# How `dumps` writes the non-finite floats, which JSON has no number for.
NON_FINITE = ("NaN", "Infinity", "-Infinity")


def is_number(v: Any) -> bool:
    """`v` is JSON data of a float: a number (not a bool), or a non-finite one as `dumps` writes
    it."""
    return (isinstance(v, int | float) and not isinstance(v, bool)) or (
        isinstance(v, str) and v in NON_FINITE)


def check_like(logged: Any, value: Any) -> None:
    """Refuse `value` (CodecError) in place of JSON data `logged` as the decoders do: a number
    for a number, true or false for a bool, a string for a string; anything else is left to the
    decoders."""
    if is_number(logged):
        _decode_float(value)
    elif isinstance(logged, bool):
        _decode_bool(value)
    elif isinstance(logged, str):
        _decode_str(value)


def flatten(value: Any, prefix: str = "", *, empty: str | None = None
            ) -> Iterator[tuple[str, Any]]:
    """The leaves of JSON data `value` with their keys, `a.b` for a field and `v[0]` for an
    item. An empty list has no leaf, or the leaf `empty` when given (so that a list emptied is
    told by its own key)."""
    if isinstance(value, dict):
        for k, v in value.items():
            yield from flatten(v, f"{prefix}.{k}" if prefix else str(k), empty=empty)
    elif isinstance(value, list | tuple):
        for i, v in enumerate(value):
            yield from flatten(v, f"{prefix}[{i}]", empty=empty)
        if not value and empty is not None:
            yield prefix, empty
    else:
        yield prefix, value


def encoded_path(obj: Any, path: Sequence[str | int]) -> tuple[tuple[str | int, ...], str | None]:
    """Where the value at attribute path `path` of dataclass instance `obj` (field names, and
    indices into tuples and lists: ("terms", 0, "gain_n_per_m")) sits in `obj`'s encoding, and
    the class name of the innermost value on the way written tagged, or None. A value in a slot
    typed by a Protocol is written {"type": ..., "value": {...}}, its fields one "value" deeper:
    ("terms", 0, "value", "gain_n_per_m"), "AlignWith". So a refusal of the value can name it
    as it is written in a log's params or a replay's settings."""
    out: list[str | int] = []
    kind = None
    slot: Any = type(obj)
    node = obj
    for step in path:
        slot = _single_arm(slot)
        if _is_polymorphic(slot):
            out.append("value")
            kind = type(node).__qualname__
            slot = type(node)
        if isinstance(step, str):
            slot = _hints(type(node))[step]
            node = getattr(node, step)
        else:
            items, variable = _tuple_items(slot)
            slot = items[0] if variable else items[step]
            node = node[step]
        out.append(step)
    return tuple(out), kind


@dataclasses.dataclass(frozen=True)
class KeyProblem:
    """A key of JSON data that does not fit its record type (`key_problem`)."""

    path: tuple[str | int, ...]
    """Where, as the data writes it: a field by name, an item by index, a tagged value's fields
    under "value"."""
    unknown: bool
    """The last key of `path` is one the type has no field for (else a field it needs is
    missing)."""
    known: tuple[str, ...]
    """The fields there, sorted."""


def key_problem(tp: Any, data: Any) -> KeyProblem | None:
    """The first key of JSON data `data` that does not fit type `tp`, in field order, depth
    first: a key no field has, or a field's key missing (but one marked `since_schema`); None
    when every key fits, whatever the values (the decoders judge those). So a settings file's
    misspelt key can be named as written, where decoding it tells of the field it misses."""
    tp = _single_arm(tp)
    if dataclasses.is_dataclass(tp) and isinstance(data, dict):
        cls = typing.cast(type, tp)
        fields = [f for f in dataclasses.fields(cls) if f.init]
        known = tuple(sorted(f.name for f in fields))
        unknown = sorted(set(data) - set(known))
        if unknown:
            return KeyProblem((unknown[0],), True, known)
        hints = _hints(cls)
        for f in fields:
            if f.name not in data:
                if SINCE_SCHEMA in f.metadata:
                    continue
                return KeyProblem((f.name,), False, known)
            found = key_problem(hints[f.name], data[f.name])
            if found is not None:
                return dataclasses.replace(found, path=(f.name, *found.path))
        return None
    if (_is_polymorphic(tp) and isinstance(data, dict) and set(data) == {"type", "value"}
            and isinstance(data["type"], str)):
        try:
            cls = _resolve_tag(data["type"])
        except CodecError:
            return None
        found = key_problem(cls, data["value"])
        return None if found is None else dataclasses.replace(found, path=("value", *found.path))
    if typing.get_origin(tp) in (tuple, list) and isinstance(data, list):
        items, variable = _tuple_items(tp)
        for i, item in enumerate(data if variable else data[:len(items)]):
            found = key_problem(items[0] if variable else items[i], item)
            if found is not None:
                return dataclasses.replace(found, path=(i, *found.path))
    return None


def _single_arm(tp: Any) -> Any:
    """`X | None` → X, which the encoder writes as it writes X; any other hint as it is."""
    if _is_union(tp):
        arms = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(arms) == 1:
            return arms[0]
    return tp


def _decode_str(v: Any) -> str:
    if type(v) is str:
        return v
    raise CodecError(f"expected a string, got {v!r}")


def _decode_int(v: Any) -> int:
    if type(v) is int:
        return v
    raise CodecError(f"expected an integer, got {v!r}")


def _decode_float(v: Any) -> float:
    if type(v) is float:
        return v
    if not is_number(v):
        raise CodecError(f"expected a number, got {v!r}")
    return float(v)


def _decode_bool(v: Any) -> bool:
    if not isinstance(v, bool):
        raise CodecError(f"expected true or false, got {v!r}")
    return v


def _sequence_decoder(tp: Any, origin: Any) -> Decoder:
    items, variable = _tuple_items(tp)
    make = tuple if origin is tuple else list
    if variable:
        dec = decoder(items[0])
        if dec is _identity:
            return make
        if dec is _decode_float:
            return lambda seq: make(map(float, seq))
        return lambda seq: make(map(dec, seq))
    decs = [decoder(a) for a in items]
    n = len(decs)
    if all(d is _decode_float for d in decs):

        def dec_floats(seq: Any) -> Any:
            if len(seq) != n:
                raise CodecError(f"expected {n} values, got {len(seq)}")
            return make(map(float, seq))

        return dec_floats

    def dec_fixed(seq: Any) -> Any:
        if len(seq) != n:
            raise CodecError(f"expected {n} values, got {len(seq)}")
        return make(d(v) for d, v in zip(decs, seq, strict=True))

    return dec_fixed


def _union_decoder(arms: list[Any], optional: bool) -> Decoder:
    decs = [decoder(a) for a in arms]

    def dec_union(v: Any) -> Any:
        if v is None and optional:
            return None
        errors = []
        for arm, dec in zip(arms, decs, strict=True):
            if dataclasses.is_dataclass(arm) and not isinstance(v, dict):
                continue
            try:
                return dec(v)
            except (CodecError, TypeError, ValueError) as e:
                errors.append(str(e))
        raise CodecError(f"{v!r} matches none of {arms!r}: {'; '.join(errors)}")

    return dec_union


def _dataclass_decoder(cls: type) -> Decoder:
    hints = _hints(cls)
    init_fields = [f for f in dataclasses.fields(cls) if f.init]
    fields = [(f.name, decoder(hints[f.name])) for f in init_fields]
    names = {name for name, _ in fields}
    # A field added to a record type after its first schema is marked `since_schema(n)`: a
    # record of an older log, written without it, decodes with its default. Any other field
    # missing is an error.
    defaults = {f.name: f.default for f in init_fields if SINCE_SCHEMA in f.metadata}
    label = cls.__qualname__
    make = _record_maker(cls)

    def dec_dataclass(d: Any) -> Any:
        if not isinstance(d, dict):
            raise CodecError(f"{label}: expected an object, got {d!r}")
        if defaults and not defaults.keys() <= d.keys():  # an older record
            d = {**defaults, **d}
        try:
            kwargs = {name: dec(d[name]) for name, dec in fields}
        except KeyError as e:
            raise CodecError(f"{label}: missing field {e.args[0]!r}") from None
        except CodecError as e:
            raise CodecError(f"{label}: {e}") from None
        if len(d) != len(kwargs):
            extra = sorted(set(d) - names)
            raise CodecError(f"{label}: unknown field(s) {', '.join(extra)}")
        return make(kwargs)

    return dec_dataclass


def _record_maker(cls: type) -> Callable[[dict[str, Any]], Any]:
    """`cls(**values)`, by `core.records.record` when that builds the same instance: the
    dataclass-generated `__init__` (a frozen one sets each field through `object.__setattr__`,
    most of a decode's time), no `__post_init__`, no slots, every field an `__init__` argument."""
    init = cls.__dict__.get("__init__")
    generated = getattr(getattr(init, "__code__", None), "co_filename", "") == "<string>"
    if (generated and not hasattr(cls, "__post_init__") and not hasattr(cls, "__slots__")
            and all(f.init for f in dataclasses.fields(cls))):
        return lambda values: record(cls, values)
    return lambda values: cls(**values)


def to_jsonable(obj: Any) -> Any:
    """JSON-compatible data for dataclass instance `obj`."""
    return encoder(type(obj))(obj)


def from_jsonable(cls: type[Any], data: Any) -> Any:
    """Rebuild an instance of dataclass `cls` from `to_jsonable` output (or its JSON parse)."""
    return decoder(cls)(data)


Matcher = Callable[[Any, Any], bool]
_LEAF_KINDS = {float: "f", str: "s", bool: "b"}


def _field_kind(tp: Any) -> tuple[str, str] | None:
    """How a dataclass field's leaves are gathered: ("leaf", kind), ("seq", kind) for a tuple or
    list of one scalar type, ("rows", kinds) for a variable tuple of fixed scalar tuples."""
    if tp in _LEAF_KINDS:
        return "leaf", _LEAF_KINDS[tp]
    if typing.get_origin(tp) not in (tuple, list):
        return None
    items, variable = _tuple_items(tp)
    if all(a in _LEAF_KINDS for a in items) and len({_LEAF_KINDS[a] for a in items}) == 1:
        return "seq", _LEAF_KINDS[items[0]]
    if variable and typing.get_origin(items[0]) is tuple:
        row, row_variable = _tuple_items(items[0])
        if not row_variable and all(a in _LEAF_KINDS for a in row):
            return "rows", "".join(_LEAF_KINDS[a] for a in row)
    return None


def _gather_source(plan: list[tuple[str, str]]) -> str:
    """Source of `gather(v)`: the leaves of field values `v` as (floats, strs, bools, lengths),
    one straight-line expression per bucket (a per-leaf Python step cost more than the repr)."""
    buckets: dict[str, list[str]] = {"f": [], "s": [], "b": []}
    lens: list[str] = []
    rows: list[str] = []
    for i, (shape, kinds) in enumerate(plan):
        if shape == "leaf":
            buckets[kinds].append(f"v[{i}]")
        elif shape == "seq":
            buckets[kinds].append(f"*v[{i}]")
            lens.append(f"len(v[{i}])")
        else:
            lens += [f"len(v[{i}])", f"*map(len, v[{i}])"]
            rows.append(f"    r{i} = list(chain(v[{i}]))")
            for j, k in enumerate(kinds):
                buckets[k].append(f"*r{i}[{j}::{len(kinds)}]")
    lists = ", ".join(f"[{', '.join(buckets[k])}]" for k in "fsb")
    return "\n".join(["def gather(v):", *rows, f"    return {lists}, [{', '.join(lens)}]"])


_FLOAT = {float}


@_per_type
def matcher(tp: Any) -> Matcher | None:
    """For dataclass type `tp`, a test `match(obj, data)` that `obj` encodes to exactly the JSON
    `data` was parsed from (`dumps(encoder(tp)(obj)) == dumps(data)`) without writing any text:
    floats compare as their 8 bytes (sign of zero included) and must be floats on both sides,
    booleans by identity, strings by value, sequences with their lengths. It may answer False for
    a record that does encode to the same bytes (a non-finite float, an int in a float field):
    compare the bytes then. None when a field type is not handled (Optional, dict, Enum, bytes,
    nested records, Protocols).

    Replay compares every tick's outputs with the logged ones: `repr` of their floats was most of
    that cost; parsing the logged payload costs less, and this test gathers each kind of leaf in
    one expression, comparing them with C-level calls.
    """
    if not dataclasses.is_dataclass(tp) or _is_polymorphic(tp):
        return None
    hints = _hints(typing.cast(type, tp))
    names = tuple(f.name for f in dataclasses.fields(tp))
    kinds = [_field_kind(hints[n]) for n in names]
    if any(k is None for k in kinds):
        return None
    scope: dict[str, Any] = {"chain": itertools.chain.from_iterable}
    exec(_gather_source(typing.cast(list[tuple[str, str]], kinds)), scope)
    gather = scope["gather"]
    fields_of = operator.attrgetter(*names)
    values = fields_of if len(names) > 1 else lambda obj: (fields_of(obj),)
    same_objects = operator.is_
    doubles = array.array

    def match(obj: Any, data: Any) -> bool:
        if type(data) is not dict or tuple(data) != names:
            return False
        try:
            fa, sa, ba, la = gather(values(obj))
            fb, sb, bb, lb = gather(tuple(data.values()))
        except TypeError:  # a leaf where a sequence belongs, or the reverse
            return False
        # Strings from JSON are str, and only a str equals one.
        return (la == lb and sa == sb and len(ba) == len(bb) and all(map(same_objects, ba, bb))
                and set(map(type, fa + fb)) <= _FLOAT
                and doubles("d", fa).tobytes() == doubles("d", fb).tobytes())

    return match


def _replace_non_finite(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        nan, inf, minus_inf = NON_FINITE
        return nan if math.isnan(value) else (inf if value > 0 else minus_inf)
    if isinstance(value, dict):
        return {k: _replace_non_finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_replace_non_finite(v) for v in value]
    return value


_COMPACT = json.JSONEncoder(separators=(",", ":"), allow_nan=False)
# The C encoder `JSONEncoder.encode` builds on every call, built once (no circular-reference
# markers: records are trees). Same bytes as `json.dumps(data, separators=(",", ":"))`.
_C_ENCODE = (
    json.encoder.c_make_encoder(  # type: ignore[attr-defined]
        None, _COMPACT.default, json.encoder.encode_basestring_ascii, None, ":", ",", False,
        False, False)
    if getattr(json.encoder, "c_make_encoder", None) is not None else None
)


def _compact(data: Any) -> str:
    return "".join(_C_ENCODE(data, 0)) if _C_ENCODE is not None else _COMPACT.encode(data)


def dumps(data: Any) -> bytes:
    """Compact JSON bytes of JSON-compatible data; non-finite floats become strings."""
    try:
        text = _compact(data)
    except ValueError:
        text = _compact(_replace_non_finite(data))
    return text.encode()


# Set by `JSONDecoder.__init__`, but absent from the standard library's stubs.
_SCAN: Callable[[str, int], tuple[Any, int]] = json.JSONDecoder().scan_once  # type: ignore[attr-defined]


def loads(payload: bytes | str) -> Any:
    """`json.loads` of one compact JSON document, without its per-call wrappers (encoding
    detection, whitespace matching): replay parses two payloads per tick."""
    text = payload.decode() if isinstance(payload, bytes) else payload
    try:
        value, end = _SCAN(text, 0)
    except (StopIteration, ValueError):
        end = -1
    # Surrounding whitespace, trailing data or a syntax error: json.loads accepts or explains it.
    return value if end == len(text) else json.loads(text)


def encode(obj: Any) -> bytes:
    """JSON bytes of dataclass instance `obj` (exact: see the module docstring)."""
    return dumps(to_jsonable(obj))


def decode(cls: type[Any], payload: bytes | str) -> Any:
    """Inverse of `encode`."""
    return from_jsonable(cls, loads(payload))


@_per_type
def json_schema(tp: Any) -> dict[str, Any]:
    """JSON schema (draft 2020-12) describing how `encode` writes type `tp`."""
    if tp in _SCALARS:
        return dict(_SCALARS[tp])
    if tp is Any:
        return {}
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        return {"enum": [m.value for m in tp], "title": tp.__qualname__}
    if _is_polymorphic(tp):
        return {
            "type": "object",
            "title": tp.__qualname__,
            "description": "a concrete record: its Python type and its fields",
            "properties": {"type": {"type": "string"}, "value": {"type": "object"}},
            "required": ["type", "value"],
        }
    if dataclasses.is_dataclass(tp):
        cls = typing.cast(type, tp)
        hints = _hints(cls)
        fields = dataclasses.fields(cls)
        schema: dict[str, Any] = {
            "type": "object",
            "title": cls.__qualname__,
            "properties": {f.name: json_schema(hints[f.name]) for f in fields},
            "required": [f.name for f in fields],
            "additionalProperties": False,
        }
        doc = (cls.__doc__ or "").strip().splitlines()
        if doc and not doc[0].startswith(cls.__name__ + "("):
            schema["description"] = doc[0]
        return schema
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin is typing.Literal:
        return {"enum": list(args)}
    if _is_union(tp):
        return {"anyOf": [json_schema(a) for a in args]}
    if origin in (tuple, list):
        items, variable = _tuple_items(tp)
        if variable:
            return {"type": "array", "items": json_schema(items[0])}
        return {
            "type": "array",
            "prefixItems": [json_schema(a) for a in items],
            "minItems": len(items),
            "maxItems": len(items),
        }
    if origin in (dict, Mapping):
        return {"type": "object", "additionalProperties": json_schema(args[1]) if args else {}}
    raise CodecError(f"unsupported field type {tp!r}")


def check_record_type(cls: type[Any]) -> None:
    """Raise CodecError now (at start-up) if `cls` cannot be logged."""
    if not dataclasses.is_dataclass(cls):
        raise CodecError(f"{cls!r} is not a dataclass")
    encoder(cls)
    decoder(cls)
    json_schema(cls)

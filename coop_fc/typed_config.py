"""Typed configuration: frozen dataclasses filled from TOML, with `--set KEY=VALUE` overrides.

Unknown keys, missing required keys and values of the wrong type fail at load time with a
`ConfigError` naming the file, the full dotted key (as the user writes it in the file or after
`--set`) and the reason. A dataclass may define `validate(self) -> None` raising a
`KeyedValueError` naming the key below its own table (`rate_hz` in [control] is reported as
`control.rate_hz`); another ValueError is reported at the table's key. No value is ever silently
replaced by a default. An override's key is dotted and may pick an array's entry
(`cables[0].length_m`); an entry the array does not have is an error, and so is a key given
twice.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import re
import tomllib
import types
import typing
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar

# The refusal a `validate` raises; the configuration's sections import it from here.
from coop_fc.core.checks import KeyedValueError as KeyedValueError

T = TypeVar("T")

#: The project's folder, which holds the shipped configs/ (`shipped_name`).
PROJECT_DIR = Path(__file__).resolve().parents[1]

# A --set key's dots, except inside brackets; one part: a name, then any number of [index].
_KEY_DOT = re.compile(r"\.(?![^\[]*\])")
_KEY_PART = re.compile(r"([^.\[\]]+)((?:\[[^\[\]]*\])*)")
_KEY_INDEX = re.compile(r"\[([^\[\]]*)\]")


class ConfigError(ValueError):
    """A configuration value is missing, unknown or invalid."""

    def __init__(self, source: str, key: str, reason: str) -> None:
        self.source = source
        self.key = key
        self.reason = reason
        where = f"{source}: {key}" if key else source
        super().__init__(f"{where}: {reason}")


def shipped_name(path: Path) -> str:
    """How messages name a file the project ships, found by a verb from a name or as its
    default: from the project's folder (`configs/scenarios/thesis-experiment.toml`), whatever
    the working folder. A file a user gives is named as they typed it, not through this."""
    try:
        return path.relative_to(PROJECT_DIR).as_posix()
    except ValueError:  # not under the project's folder: its own path
        return str(path)


def read_toml(path: str | Path, *, name: str | None = None) -> dict[str, Any]:
    """Parse a TOML file; a syntax error is reported with file, line and column, a path that
    cannot be read or text that is not UTF-8 with the file and the reason. The file is named
    `name` when given (a shipped file's `shipped_name`), else by `path`."""
    p = Path(path)
    source = str(p) if name is None else name
    try:
        with p.open("rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(source, "", "file not found") from None
    except IsADirectoryError:
        raise ConfigError(source, "", "cannot read: is a directory") from None
    except OSError as e:
        raise ConfigError(source, "", f"cannot read: {e.strerror}") from None
    except UnicodeDecodeError as e:
        raise ConfigError(source, "", f"not UTF-8 text (byte {e.start}: {e.reason})") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(source, "", f"invalid TOML: {e}") from None


def parse_override(text: str) -> tuple[str, Any]:
    """`a.b=2.0` → ("a.b", 2.0); the value is read as a TOML value, else as a bare string."""
    if "=" not in text:
        raise ConfigError("--set", text, "expected KEY=VALUE")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not key:
        raise ConfigError("--set", text, "empty key")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key, value


def parse_overrides(texts: Sequence[str]) -> list[tuple[str, tuple[str | int, ...], Any]]:
    """Each `KEY=VALUE` of `texts`, in order, as (key, `key_path(key)`, value). A key given
    twice (the same path, however written) is a ConfigError: which of the two values the user
    meant is theirs to say, not the last one's to win silently."""
    given: dict[tuple[str | int, ...], str] = {}
    out = []
    for text in texts:
        key, value = parse_override(text)
        path = key_path(key)
        if path in given:
            raise ConfigError("--set", key, f"given twice ({given[path]}, then {text.strip()}): "
                              "give each key once")
        given[path] = text.strip()
        out.append((key, path, value))
    return out


def key_path(key: str) -> tuple[str | int, ...]:
    """`cables[0].length_m` → ("cables", 0, "length_m"): dotted names, each followed by any
    number of `[i]` indices (from 0) into arrays; ConfigError naming the key if malformed."""
    path: list[str | int] = []
    for part in _KEY_DOT.split(key):
        m = _KEY_PART.fullmatch(part)
        if m is None:
            raise ConfigError(
                "--set", key, f"malformed part {part!r} (expected NAME or NAME[INDEX]...)"
            )
        path.append(m[1])
        for raw in _KEY_INDEX.findall(m[2]):
            where = key_text(path)
            if not re.fullmatch(r"[+-]?[0-9]+", raw.strip()):
                raise ConfigError("--set", key, f"index [{raw}] of '{where}' is not an integer")
            if int(raw) < 0:
                raise ConfigError(
                    "--set", key, f"index [{raw}] of '{where}' is negative (entries count from 0)"
                )
            path.append(int(raw))
    return tuple(path)


def key_text(path: Sequence[str | int]) -> str:
    """("cables", 0, "length_m") → `cables[0].length_m`."""
    return "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in path).lstrip(".")


def check_step(node: Any, path: Sequence[str | int], depth: int, key: str) -> None:
    """Refuse step `path[depth]` of the override of `key` into `node`, the value at
    `path[:depth]`: a name needs a table, an index an array with that entry."""
    step = path[depth]
    where = key_text(path[:depth])
    if isinstance(step, int):
        if not isinstance(node, list):
            raise ConfigError("--set", key, f"'{where}' is not an array, it has no [{step}]")
        if step >= len(node):
            entries = {0: "no entries", 1: "1 entry, [0]"}.get(
                len(node), f"{len(node)} entries, [0] to [{len(node) - 1}]"
            )
            raise ConfigError("--set", key, f"index [{step}] out of range: '{where}' has {entries}")
    elif not isinstance(node, dict):
        pick = f"[{step}]" if step.isdigit() else f"[0].{step}"
        hint = f" (an array: index it, e.g. {where}{pick})" if isinstance(node, list) else ""
        raise ConfigError("--set", key, f"'{where}' is not a table{hint}")


def apply_overrides(data: dict[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    """Return a copy of `data` with each `KEY=VALUE` override set at its key (`key_path`); a
    table the data leaves out is created, an array entry must exist, a key may be given once
    (`parse_overrides`)."""
    out: dict[str, Any] = _deep_copy(data)
    for key, path, value in parse_overrides(overrides):
        node: Any = out
        for depth, step in enumerate(path):
            check_step(node, path, depth, key)
            if depth == len(path) - 1:
                node[step] = value
            elif isinstance(step, str) and step not in node:
                if isinstance(path[depth + 1], int):
                    where = key_text(path[: depth + 1])
                    missing = f"[{path[depth + 1]}] (set the whole array)"
                    raise ConfigError("--set", key, f"'{where}' is not set, so it has no {missing}")
                node = node.setdefault(step, {})
            else:
                node = node[step]
    return out


def did_you_mean(name: str, known: Iterable[str]) -> str:
    """"; did you mean 'KEY'?" for the known key an unknown `name` is most likely a misspelling
    of, "" when none is close (a key like none of them, e.g. a file given to the wrong verb)."""
    close = difflib.get_close_matches(name, sorted(known), n=1)
    return f"; did you mean {close[0]!r}?" if close else ""


def _unknown_key(name: str, known: Iterable[str]) -> str:
    """The reason an unknown key `name` is refused: the keys there are, and the one it likely
    misspells."""
    known = sorted(known)
    return f"unknown key (known: {', '.join(known)}){did_you_mean(name, known)}"


def load(cls: type[T], data: Mapping[str, Any], *, source: str, prefix: str = "") -> T:
    """Build dataclass `cls` from a TOML mapping, checking every key and type."""
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    if not isinstance(data, Mapping):
        raise ConfigError(source, prefix or "<root>", f"expected a table, got {_kind(data)}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(source, _join(prefix, unknown[0]), _unknown_key(unknown[0], fields))
    kwargs: dict[str, Any] = {}
    for name, field in fields.items():
        key = _join(prefix, name)
        if name in data:
            kwargs[name] = _convert(hints[name], data[name], source, key)
        elif field.default is dataclasses.MISSING and field.default_factory is dataclasses.MISSING:
            raise ConfigError(source, key, "missing required key")
    try:
        obj = cls(**kwargs)
        validate = getattr(obj, "validate", None)
        if validate is not None:
            validate()
    except KeyedValueError as e:
        raise ConfigError(source, _join(prefix, e.key), e.reason) from None
    except ValueError as e:
        if isinstance(e, ConfigError):
            raise
        raise ConfigError(source, prefix or "<root>", str(e)) from None
    return obj


def source_of(path: str | Path, overrides: Sequence[str] = ()) -> str:
    """How errors name a file loaded with `overrides`."""
    return str(path) if not overrides else f"{path} (with --set)"


def load_file(cls: type[T], path: str | Path, overrides: Sequence[str] = (), *,
              name: str | None = None) -> T:
    """Read `path`, apply overrides, build `cls`; errors name the file `name` when given (a
    shipped file's `shipped_name`), else by `path`."""
    data = apply_overrides(read_toml(path, name=name), overrides)
    return load(cls, data, source=source_of(path if name is None else name, overrides))


def to_dict(obj: Any) -> Any:
    """Dataclass → plain TOML-compatible data (tuples become lists)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    return obj


def _convert(tp: Any, value: Any, source: str, key: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        arms = [a for a in args if a is not type(None)]
        if len(arms) == 1:  # X | None given a value: X's error, naming the key inside it
            return _convert(arms[0], value, source, key)
        errors = []
        for arg in arms:
            try:
                return _convert(arg, value, source, key)
            except ConfigError as e:
                errors.append(e.reason if e.key == key else f"{e.key}: {e.reason}")
        raise ConfigError(source, key, "; ".join(errors))
    if origin is typing.Literal:
        if value not in args:
            allowed = ", ".join(map(repr, args))
            meant = did_you_mean(value, map(str, args)) if isinstance(value, str) else ""
            raise ConfigError(source, key, f"must be one of {allowed}, got {value!r}{meant}")
        return value
    if dataclasses.is_dataclass(tp):
        return load(typing.cast(type, tp), value, source=source, prefix=key)
    if origin in (tuple, list):
        if not isinstance(value, list | tuple):
            raise ConfigError(source, key, f"expected an array, got {_kind(value)}")
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise ConfigError(source, key, f"expected {len(args)} values, got {len(value)}")
            pairs = enumerate(zip(args, value, strict=True))
            items = [_convert(a, v, source, f"{key}[{i}]") for i, (a, v) in pairs]
        else:
            item_tp = args[0] if args else Any
            items = [_convert(item_tp, v, source, f"{key}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(source, key, f"expected a table, got {_kind(value)}")
        val_tp = args[1] if args else Any
        return {str(k): _convert(val_tp, v, source, f"{key}.{k}") for k, v in value.items()}
    if tp is Any:
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(source, key, f"expected true or false, got {_kind(value)}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(source, key, f"expected an integer, got {_kind(value)}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(source, key, f"expected a number, got {_kind(value)}")
        try:
            number = float(value)
        except OverflowError:  # an integer beyond any float (JSON has no bound on them)
            raise ConfigError(source, key, "must be finite, got an integer too large") from None
        if not math.isfinite(number):
            raise ConfigError(source, key, f"must be finite, got {value}")
        return number
    if tp is str:
        if not isinstance(value, str):
            # TOML reads 0x1234 or 12 unquoted as a number (shown here in decimal)
            quote = " (in quotes: a TOML number is not text)" if isinstance(
                value, (int, float)) and not isinstance(value, bool) else ""
            raise ConfigError(source, key, f"expected a string, got {_kind(value)}{quote}")
        return value
    raise TypeError(f"unsupported config type {tp!r} at {key}")


def _join(prefix: str, name: str) -> str:
    return f"{prefix}.{name}" if prefix else name


def _kind(value: Any) -> str:
    return f"{type(value).__name__} {value!r}"


def _deep_copy(data: Any) -> Any:
    if isinstance(data, dict):
        return {k: _deep_copy(v) for k, v in data.items()}
    if isinstance(data, list):
        return [_deep_copy(v) for v in data]
    return data

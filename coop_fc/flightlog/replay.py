"""`coop-fc log replay`: re-run `agent_controller.step` on a log's inputs, tick by tick.

With the logged parameters every output must equal the logged one bit for bit (as its exact
JSON encoding would: equal bytes ⇔ equal doubles; tested on the parsed values by
`codec.matcher`, and by the bytes where it cannot decide); the first tick and field that differ are
reported otherwise. With changed parameters (`--config`, `--set` on AgentParams fields) the
replayed outputs are what the new parameters would have commanded on the same inputs; they are
written beside the logged ones (CSV + figures). Every logged AgentParams record takes every
change, those the companion switched to in flight too (its fail-safe variant, the load share
dropped at touchdown); `change_report` says what each change did to each record. Note that this
is open loop: the vehicle's response to the different commands is not simulated (use the SITL
for that).

A .tlog or .ulg of a real flight is replayed the same way from `imports.read_flight` samples, with
the parameters and reference of a TOML file (see docs/flight-logs.md).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import struct
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import IO, Any

from coop_fc import typed_config
from coop_fc.core.agent_controller import (
    AgentParams,
    ControllerState,
    Reference,
    TickInputs,
    TickOutputs,
    step,
)
from coop_fc.flightlog import codec
from coop_fc.flightlog.imports import VehicleSample, read_flight
from coop_fc.flightlog.output import output_folder
from coop_fc.flightlog.reader import FlightLog, LogFormatError, open_log
from coop_fc.flightlog.records import TOPIC_INPUTS, TOPIC_OUTPUTS, TOPIC_PARAMS, TOPIC_STATE


class ReplayError(ValueError):
    """The log cannot be replayed (missing params or state, unpaired records, bad overrides)."""


KeyPath = tuple[str | int, ...]
"""A key as `typed_config.key_path` reads it: ("terms", 0, "value", "gain_n_per_m")."""


@dataclasses.dataclass(frozen=True)
class ParamsRecord:
    """One distinct AgentParams record of a log (a companion switches between a few: nominal,
    its fail-safe variant, the one without the load share once the load is down)."""

    ticks: tuple[tuple[int, int], ...]
    """The stretches of ticks flown with it: (first, last), 0-based, inclusive."""
    changed: tuple[tuple[Any, Any], ...]
    """Per entry of `ReplayResult.changes`: the logged value and the replayed one (JSON data)."""


@dataclasses.dataclass(frozen=True)
class Mismatch:
    tick: int
    """0-based index of the tick in the log."""
    time_s: float
    """The tick's time, s since the log's first record (as `log info` and `log export` count)."""
    field: str
    """Flattened field name, e.g. `q_enu_flu[2]`."""
    logged: Any
    replayed: Any


@dataclasses.dataclass(frozen=True)
class ReplayResult:
    vehicle_id: str
    ticks: int
    matched: int
    """Ticks whose outputs equal the logged ones bit for bit."""
    first_mismatch: Mismatch | None
    time_s: tuple[float, ...]
    """Each tick's time, s since the log's (or the flight's) first record."""
    logged: tuple[Any, ...]
    """Logged outputs as JSON data (empty for an imported flight)."""
    replayed: tuple[TickOutputs, ...]
    changes: tuple[str, ...] = ()
    """The parameter changes as applied, one per key: `--set KEY` or `FILE: KEY`."""
    params_records: tuple[ParamsRecord, ...] = ()
    """Each distinct logged AgentParams record, in the order first logged."""

    @property
    def identical(self) -> bool:
        return self.first_mismatch is None and self.ticks > 0


# --- parameter changes --------------------------------------------------------------------------

def _checked(where: str, logged: Any, value: Any) -> Any:
    """`value` for a field logged as `logged`, by the codec's check (`codec.check_like`), so
    that a wrong value is refused naming its key."""
    try:
        codec.check_like(logged, value)
    except codec.CodecError as e:
        raise ReplayError(f"{where}: {e}") from None
    return value


def _set_path(
    data: Any, key: str, path: Sequence[str | int], value: Any, *, absent_ok: bool = False
) -> None:
    """Set `key` at its `path` (`typed_config.key_path`: `terms[0].value.gain_n_per_m`) in JSON
    data; the key must exist, so a typo is an error, not a new field. With `absent_ok` an index
    past the end of an array sets nothing (a record without that entry: the fail-safe law's
    params have no terms)."""
    node = data
    for depth, part in enumerate(path):
        if absent_ok and isinstance(part, int) and isinstance(node, list) and part >= len(node):
            return
        typed_config.check_step(node, path, depth, key)
        if isinstance(part, str) and part not in node:
            known = ", ".join(sorted(node))
            raise ReplayError(f"--set {key}: no field {part!r} (fields: {known})"
                              f"{typed_config.did_you_mean(part, node)}")
        if depth == len(path) - 1:
            node[part] = _checked(f"--set {key}", node[part], value)
        else:
            node = node[part]


def _parsed(texts: Sequence[str]) -> list[tuple[str, KeyPath, Any]]:
    """`typed_config.parse_overrides`, its refusal (a key's syntax, an index, a key given twice)
    a ReplayError `--set KEY: why`, as every other one."""
    try:
        return typed_config.parse_overrides(texts)
    except typed_config.ConfigError as e:
        raise ReplayError(f"{e.source} {e.key}: {e.reason}") from None


def _override(data: Any, texts: Sequence[str], *, absent_ok: bool = False) -> None:
    """Apply `--set KEY=VALUE`s to JSON data (refusals as `_parsed`'s; `absent_ok` as
    `_set_path`'s)."""
    for key, path, value in _parsed(texts):
        try:
            _set_path(data, key, path, value, absent_ok=absent_ok)
        except typed_config.ConfigError as e:
            raise ReplayError(f"{e.source} {e.key}: {e.reason}") from None


def _table_paths(table: Mapping[str, Any], prefix: KeyPath = ()) -> Iterator[KeyPath]:
    """The keys of a `--config` table's values: into its tables, not into an array (which
    replaces the logged one whole)."""
    for k, v in table.items():
        if isinstance(v, dict):
            yield from _table_paths(v, (*prefix, k))
        else:
            yield (*prefix, k)


def _merge(base: Any, patch: Mapping[str, Any], where: str) -> Any:
    out = dict(base)
    for k, v in patch.items():
        if k not in out:
            raise ReplayError(f"{where}: no field {k!r} (fields: {', '.join(sorted(out))})"
                              f"{typed_config.did_you_mean(k, out)}")
        key = f"{where}.{k}"
        out[k] = _merge(out[k], v, key) if isinstance(v, dict) else _checked(key, out[k], v)
    return out


@dataclasses.dataclass(frozen=True)
class ParamChanges:
    """Changes applied to every logged AgentParams record: a TOML table, then KEY=VALUE. A gain
    asked for applies all flight long, in the records the companion switched to as well."""

    table: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    overrides: tuple[str, ...] = ()
    source: str = "--config"

    @property
    def empty(self) -> bool:
        return not self.table and not self.overrides

    def keys(self) -> tuple[tuple[str, KeyPath], ...]:
        """What the changes set, in the order applied: (label, path) per value of the table
        (`FILE: KEY`), then per `--set` (`--set KEY`). A table value that a `--set` sets again,
        or sets within, is the `--set`'s."""
        sets = [(f"--set {key}", path) for key, path, _ in _parsed(self.overrides)]
        table = [(f"{self.source}: {typed_config.key_text(path)}", path)
                 for path in _table_paths(self.table)
                 if not any(path[:len(p)] == p for _, p in sets)]
        return (*table, *sets)

    def apply(self, params_json: Any, *, absent_ok: bool = False) -> AgentParams:
        """The changed params of one logged record; with `absent_ok`, a `--set` of an array
        entry the record does not have leaves it as logged (`replay_log` refuses a key that no
        record has)."""
        data = _merge(params_json, self.table, self.source) if self.table else params_json
        data = json.loads(json.dumps(data))  # private copy to edit
        _override(data, self.overrides, absent_ok=absent_ok)
        try:
            return checked_params(data)
        except (codec.CodecError, ValueError, TypeError) as e:
            raise ReplayError(f"changed parameters are invalid: {e}") from None


def checked_params(data: Any) -> AgentParams:
    """AgentParams from their JSON data, refused as the companion would refuse them. A value
    `AgentParams.validate` refuses is a KeyedValueError keyed as the data writes it, which is
    how `--set` and a settings file name it (a term's field under its `value`), the term's kind
    beside it: `terms[0].value.gain_n_per_m (AlignWith): must be positive and finite, got -2.0`."""
    params: AgentParams = codec.from_jsonable(AgentParams, data)
    try:
        params.validate()
    except typed_config.KeyedValueError as e:
        path, kind = codec.encoded_path(params, typed_config.key_path(e.key))
        where = typed_config.key_text(path) + (f" ({kind})" if kind else "")
        raise typed_config.KeyedValueError(where, e.reason) from None
    return params


# --- replay of a coop-fc log --------------------------------------------------------------------


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return struct.pack("<d", a) == struct.pack("<d", b)
    return bool(type(a) is type(b) and a == b)


def first_difference(logged: Any, replayed: Any) -> tuple[str, Any, Any]:
    """The first flattened field where two JSON records differ (exactly)."""
    a = dict(codec.flatten(logged, empty="[]"))
    b = dict(codec.flatten(replayed, empty="[]"))
    for key in list(a) + [k for k in b if k not in a]:
        if key not in a or key not in b or not _same(a[key], b[key]):
            return key, a.get(key, "<absent>"), b.get(key, "<absent>")
    return "", None, None


def _why_not_replayable(log: FlightLog, missing: Sequence[str]) -> str:
    """Absent channels (not a companion's log) and empty ones (a companion that never flew: it
    logs the controller's ticks only while the force law commands) are told apart; a log cut
    short says so instead: its records may be past the cut."""
    channels = log.channels
    absent = [t for t in missing if t not in channels]
    empty = [t for t in missing if t in channels]
    why = []
    if absent:
        why.append(
            f"no {', '.join(absent)} records (replay needs the AgentParams, ControllerState, "
            "TickInputs and TickOutputs of agent_controller.step; this log has "
            f"{', '.join(sorted(channels)) or 'no channels'})"
        )
    if empty:
        cause = (f"the log is cut short ({log.truncation})" if log.truncated
                 else "the companion never flew")
        why.append(f"its {', '.join(empty)} channels hold no records ({cause})")
    elif log.truncated:  # the records may be past the cut
        why.append(f"the log is cut short ({log.truncation})")
    return "; ".join(why)


def replay_log(
    log: FlightLog, changes: ParamChanges | None = None, *, keep_logged: bool | None = None
) -> ReplayResult:
    """Re-run every logged tick; see the module docstring. `keep_logged` (default: when there
    are changes) keeps the logged outputs as JSON data for a comparison."""
    changes = changes or ParamChanges()
    needed = (TOPIC_PARAMS, TOPIC_STATE, TOPIC_INPUTS, TOPIC_OUTPUTS)
    missing = [t for t in needed if not log.has(t)]
    if missing:
        raise ReplayError(f"{log.path}: cannot be replayed: {_why_not_replayable(log, missing)}")
    if keep_logged is None:
        keep_logged = not changes.empty
    loads, dumps = codec.loads, codec.dumps
    dec_inputs = codec.decoder(TickInputs)
    dec_state = codec.decoder(ControllerState)
    encode = codec.encoder(TickOutputs)
    same = codec.matcher(TickOutputs)
    assert same is not None, "TickOutputs has a field type codec.matcher does not handle"
    keys = changes.keys()
    # A companion switches between a few AgentParams (fail-safe and back): decoding each once
    # also keeps the per-tick forms `step` derives from them. Each is numbered by its first
    # appearance, and `switches` holds (first tick, number) where the params in force change.
    record_of_payload: dict[bytes, int] = {}
    record_params: list[AgentParams] = []
    record_changed: list[tuple[tuple[Any, Any], ...]] = []
    first_raw: Any = None  # the first params record as logged (to refuse a key no record has)
    switches: list[tuple[int, int]] = []
    params: AgentParams | None = None
    state: ControllerState | None = None
    pending: TickOutputs | None = None
    start_us = log.start_us or 0
    times: list[float] = []
    logged: list[Any] = []
    replayed: list[TickOutputs] = []
    matched = 0
    first: Mismatch | None = None
    topics = (TOPIC_PARAMS, TOPIC_STATE, TOPIC_INPUTS, TOPIC_OUTPUTS)
    for r in log.records(topics, order="write"):
        topic = r.topic
        if topic == TOPIC_INPUTS:
            if params is None or state is None:
                absent = "params" if params is None else "controller state"
                raise ReplayError(f"{log.path}: a tick before any logged {absent}")
            inputs = dec_inputs(loads(r.data))
            state, out = step(state, inputs, params)
            pending = out
        elif topic == TOPIC_OUTPUTS:
            if pending is None:
                raise ReplayError(f"{log.path}: outputs at {r.log_time_us} us without inputs")
            out, pending = pending, None
            time_s = (r.log_time_us - start_us) / 1e6
            tick = len(replayed)
            times.append(time_s)
            replayed.append(out)
            # Exact either way: the value test answers for nearly every tick without writing
            # any float text; the bytes decide whatever it cannot (NaN, an int for a float).
            logged_json = loads(r.data)
            logged.append(logged_json if keep_logged else None)
            if same(out, logged_json) or dumps(encode(out)) == r.data:
                matched += 1
                continue
            logged[-1] = logged_json
            if first is None:
                replayed_json = json.loads(codec.encode(out))
                key, a, b = first_difference(logged_json, replayed_json)
                first = Mismatch(tick, time_s, key, a, b)
        elif topic == TOPIC_PARAMS:
            number = record_of_payload.get(r.data)
            if number is None:
                number = record_of_payload[r.data] = len(record_params)
                raw = loads(r.data)
                logged_params: AgentParams = codec.from_jsonable(AgentParams, raw)
                if changes.empty:
                    record_params.append(logged_params)
                    record_changed.append(())
                else:
                    first_raw = raw if first_raw is None else first_raw
                    changed = changes.apply(raw, absent_ok=True)
                    record_params.append(changed)
                    old, new = codec.to_jsonable(logged_params), codec.to_jsonable(changed)
                    record_changed.append(tuple((_at(old, p), _at(new, p)) for _, p in keys))
            params = record_params[number]
            if not switches or switches[-1][1] != number:
                # the tick this record is first in force for (one is stepped awaiting outputs)
                switches.append((len(replayed) + (pending is not None), number))
        else:
            state = dec_state(loads(r.data))
    for k in range(len(keys)):
        if record_changed and all(changed[k][0] is _ABSENT for changed in record_changed):
            changes.apply(first_raw)  # in no record: refused as the key's own error
    full_logged = tuple(logged) if keep_logged else ()
    stretches: list[list[tuple[int, int]]] = [[] for _ in record_params]
    ends = [tick for tick, _ in switches[1:]] + [len(replayed)]
    for (start, number), end in zip(switches, ends, strict=True):
        if end > start:
            stretches[number].append((start, end - 1))
    records = tuple(ParamsRecord(tuple(ticks), changed)
                    for ticks, changed in zip(stretches, record_changed, strict=True))
    return ReplayResult(log.vehicle_id, len(replayed), matched, first, tuple(times),
                        full_logged, tuple(replayed), tuple(label for label, _ in keys), records)


_ABSENT = object()
"""`_at`'s value at a key the data does not have (a --config array longer than the logged)."""


def _at(data: Any, path: KeyPath) -> Any:
    """The value at `path` in JSON data, or `_ABSENT`."""
    for part in path:
        try:
            data = data[part]
        except (KeyError, IndexError, TypeError):
            return _ABSENT
    return data


def _shown(value: Any) -> str:
    """A value as the report shows it: a float as Python and TOML write it (inf too), other
    JSON data as JSON."""
    if value is _ABSENT:
        return "absent"
    return repr(value) if isinstance(value, float) else json.dumps(value, ensure_ascii=False)


_STRETCHES_SHOWN = 4


def _ticks_text(stretches: Sequence[tuple[int, int]]) -> str:
    """`ticks 0–2423`, or with several stretches their count first: `320 ticks: 0–249,
    280–349` (the first few of many, and how many there are)."""
    if not stretches:
        return "no ticks"
    spans = [f"{a}–{b}" if b > a else f"{a}" for a, b in stretches]
    if len(spans) == 1:
        return f"ticks {spans[0]}" if stretches[0][1] > stretches[0][0] else f"tick {spans[0]}"
    count = sum(b - a + 1 for a, b in stretches)
    more = (f", … ({len(spans)} stretches)" if len(spans) > _STRETCHES_SHOWN else "")
    return f"{count} ticks: {', '.join(spans[:_STRETCHES_SHOWN])}{more}"


def change_report(result: ReplayResult) -> list[str]:
    """One line per parameter change: its logged → replayed value in each distinct params
    record and the ticks flown with that record, e.g. `--set force_law.load_share_kg: 0.435 →
    0.435 (unchanged) in record 1 (ticks 0–2423); 0.0 → 0.435 in record 2 (ticks 2424–2840)`.
    Every record takes every change, so a value the companion itself changed in flight (the
    load share it drops at touchdown) is overwritten too: this is where that shows."""
    lines = []
    for k, label in enumerate(result.changes):
        effects = []
        for number, record in enumerate(result.params_records, 1):
            ticks = _ticks_text(record.ticks)
            if record.changed[k][0] is _ABSENT:
                effects.append(f"not in record {number} ({ticks}): left as logged")
                continue
            old, new = (_shown(v) for v in record.changed[k])
            same = " (unchanged)" if old == new else ""
            effects.append(f"{old} → {new}{same} in record {number} ({ticks})")
        lines.append(f"{label}: {'; '.join(effects)}")
    return lines


def changes_title(result: ReplayResult) -> str:
    """The changes in brief, for a figure: `--set force_law.load_share_kg = 0.435; ...` (a
    change sets the same value in every record)."""
    return "; ".join(f"{label} = {_shown(result.params_records[0].changed[k][1])}"
                     for k, label in enumerate(result.changes))


# --- replay of an imported real flight ---------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class ImportReplaySettings:
    """What a single-vehicle flight log lacks: the agent's parameters and its reference."""

    params: AgentParams
    reference: Reference
    pose_age_s: float = 0.0


def _unknown_key(name: str, known: Sequence[str]) -> str:
    """The reason a settings file's key `name` is refused: the keys there, the likeliest meant."""
    return f"unknown key (known: {', '.join(known)}){typed_config.did_you_mean(name, known)}"


def load_import_settings(path: str | Path, overrides: Sequence[str] = ()) -> ImportReplaySettings:
    """TOML with `[params]` (AgentParams fields; terms as {type, value} tables) and
    `[reference]` (position_enu_m, yaw_rad); `overrides` (`--set KEY=VALUE`) change `[params]`
    fields by the same paths as in the replay of a coop-fc log. A key misspelt or missing, in
    any table, is refused naming it as the file writes it (`params.force_law.mass_kg`)."""
    data = typed_config.read_toml(path)
    source = typed_config.source_of(path, overrides)
    unknown = sorted(set(data) - {"params", "reference", "pose_age_s"})
    if unknown:
        known = ("params", "pose_age_s", "reference")
        raise typed_config.ConfigError(str(path), unknown[0], _unknown_key(unknown[0], known))
    for key in ("params", "reference"):
        if key not in data:
            raise typed_config.ConfigError(str(path), key, "missing required table")
    _override(data["params"], overrides)
    for key, cls in (("params", AgentParams), ("reference", Reference)):
        problem = codec.key_problem(cls, data[key])
        if problem is not None:
            where = typed_config.key_text((key, *problem.path))
            name = str(problem.path[-1])
            raise typed_config.ConfigError(source, where, _unknown_key(name, problem.known)
                                           if problem.unknown else "missing required key")
    try:
        params = checked_params(data["params"])
    except typed_config.KeyedValueError as e:
        raise typed_config.ConfigError(source, f"params.{e.key}", e.reason) from None
    except (codec.CodecError, ValueError, TypeError) as e:
        raise typed_config.ConfigError(source, "params", str(e)) from None
    try:
        reference: Reference = codec.from_jsonable(Reference, data["reference"])
    except (codec.CodecError, ValueError, TypeError) as e:
        raise typed_config.ConfigError(source, "reference", str(e)) from None
    try:
        pose_age_s = codec.decoder(float)(data.get("pose_age_s", 0.0))
    except codec.CodecError as e:
        raise typed_config.ConfigError(source, "pose_age_s", str(e)) from None
    return ImportReplaySettings(params, reference, pose_age_s)


def import_settings_table(settings: ImportReplaySettings) -> dict[str, Any]:
    """`settings` as their file writes them, every value given: `[params]` and `[reference]` as
    a coop-fc log records them, and `pose_age_s` (`load_import_settings` reads it back)."""
    return {"pose_age_s": settings.pose_age_s,
            "reference": codec.to_jsonable(settings.reference),
            "params": codec.to_jsonable(settings.params)}


def replay_flight(
    samples: Sequence[VehicleSample], settings: ImportReplaySettings
) -> ReplayResult:
    """What coop-fc would have commanded at each sample of a real flight (open loop)."""
    state = ControllerState()
    t0 = samples[0].t_us if samples else 0
    times, outs = [], []
    for s in samples:
        t_s = (s.t_us - t0) * 1e-6
        inputs = TickInputs(t_s, s.p_enu_m, s.v_enu_m_s, settings.pose_age_s, settings.reference)
        state, out = step(state, inputs, settings.params)
        times.append(t_s)
        outs.append(out)
    return ReplayResult("import", len(outs), 0, None, tuple(times), (), tuple(outs))


# --- comparison output --------------------------------------------------------------------------

_COMPARED = ("thrust_norm", "thrust_n", "force_enu_n", "q_enu_flu", "limits_active")


def write_comparison(
    result: ReplayResult, out_dir: Path, changes: str | None = None
) -> list[Path]:
    """CSV of logged vs replayed key outputs per tick, and figures of both; `changes` titles
    the figure (default: `changes_title`)."""
    from coop_fc.flightlog.plot import plot_replay_comparison

    path = output_folder(out_dir) / "replay_comparison.csv"
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        cols: list[str] = []
        for name in _COMPARED:
            cols += [f"{name}:replayed"] + ([f"{name}:logged"] if result.logged else [])
        w.writerow(["time_s", *cols])
        for i, t in enumerate(result.time_s):
            out = codec.to_jsonable(result.replayed[i])
            row: list[Any] = [repr(t)]
            for name in _COMPARED:
                row.append(json.dumps(out[name]))
                if result.logged:
                    row.append(json.dumps(result.logged[i][name]))
            w.writerow(row)
    title = changes_title(result) if changes is None else changes
    return [path, *plot_replay_comparison(result, out_dir, title)]


def run_cli(
    path: Path, *, config: Path | None, overrides: Sequence[str], out_dir: Path | None,
    stdout: IO[str], stderr: IO[str],
) -> int:
    """The `log replay` verb: exit 0 on a bit-exact replay or a written comparison, 1 when an
    unchanged replay differs from the log, 2 on unusable input (one line on `stderr`, as the
    other `log` verbs)."""
    try:
        if path.suffix.lower() in (".tlog", ".ulg"):
            if config is None:
                raise ReplayError("replaying a .tlog/.ulg needs --config with [params] and "
                                  "[reference] (docs/flight-logs.md)")
            result = replay_flight(read_flight(path), load_import_settings(config, overrides))
            out = out_dir or path.with_suffix(".replay")
            # The figure names the settings it was replayed with, as a log's replay its changes.
            settings = "; ".join([str(config), *(f"--set {' = '.join(o.split('=', 1))}"
                                                 for o in overrides)])
            for p in write_comparison(result, out, settings):
                print(p, file=stdout)
            print(f"replayed {result.ticks} samples of {path}", file=stdout)
            return 0
        log = open_log(path)
        table = typed_config.read_toml(config) if config is not None else {}
        changes = ParamChanges(table, tuple(overrides), str(config or "--config"))
        result = replay_log(log, changes)
    except (ReplayError, LogFormatError, codec.CodecError, ValueError) as e:
        if isinstance(e, typed_config.ConfigError):
            raise
        print(f"coop-fc log replay: {e}", file=stderr)
        return 2
    suffix = " (log cut short)" if log.truncated else ""
    if changes.empty:
        if result.identical:
            print(f"{path}: all {result.ticks} ticks reproduced bit for bit{suffix}", file=stdout)
            return 0
        m = result.first_mismatch
        if m is None:
            print(f"{path}: no ticks to replay", file=stdout)
            return 1
        print(f"{path}: {result.matched}/{result.ticks} ticks identical; first difference at "
              f"tick {m.tick} (t = {m.time_s!r} s) in {m.field}: logged {m.logged!r}, "
              f"replayed {m.replayed!r}", file=stdout)
        return 1
    out = out_dir or path.with_suffix(".replay")
    for p in write_comparison(result, out):
        print(p, file=stdout)
    for line in change_report(result):
        print(line, file=stdout)
    m = result.first_mismatch
    where = (f"first changed command at tick {m.tick} (t = {m.time_s!r} s) in {m.field}"
             if m else "the changes leave every command as logged")
    print(f"{path}: {result.ticks} ticks replayed with changed parameters; {where}", file=stdout)
    return 0


def _replay_path(path: str) -> ReplayResult:
    return replay_log(open_log(path))


def replay_logs(paths: Sequence[str | Path], *, workers: int = 1) -> list[ReplayResult]:
    """Replay several agents' logs unchanged, in `workers` processes (logs are independent)."""
    names = [str(p) for p in paths]
    if workers <= 1 or len(names) <= 1:
        return [_replay_path(p) for p in names]
    from concurrent.futures import ProcessPoolExecutor

    # This process replays the first log while the others run in workers: one process start
    # and one result transfer fewer.
    with ProcessPoolExecutor(max_workers=min(workers, len(names)) - 1) as pool:
        rest = pool.map(_replay_path, names[1:])
        first = _replay_path(names[0])
        return [first, *rest]

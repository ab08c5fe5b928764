"""Flight-log reader: metadata, time-ordered records and pyulog-style columns from an MCAP log.

The file is read sequentially with the mcap library's stream reader, so a log whose writer was
killed (no summary, a partial record at the end) opens with everything up to its last complete
chunk; `FlightLog.truncated` says so. Times are integer µs: `log_time_us` on the shared
(wall-clock-anchored) time base, `mono_us` the writer's monotonic stamp.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any, Literal, NamedTuple

import numpy as np
from mcap.exceptions import McapError
from mcap.records import Channel, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from coop_fc.flightlog import codec
from coop_fc.flightlog.writer import (
    CONFIG_METADATA,
    HEADER_METADATA,
    PROFILE,
    SCHEMA_VERSION,
    STATS_METADATA,
)


class LogFormatError(ValueError):
    """The file is not a coop-fc flight log this version can read, or a record is malformed."""


class LogRecord(NamedTuple):
    topic: str
    log_time_us: int
    mono_us: int
    data: bytes
    """The JSON payload as written."""


@dataclasses.dataclass(frozen=True)
class ChannelInfo:
    topic: str
    schema_name: str
    schema: dict[str, Any]
    python_type: str
    count: int


class FlightLog:
    """One flight log loaded into memory (payloads stay raw JSON until asked for)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.profile = ""
        self.metadata: dict[str, dict[str, str]] = {}
        self.truncated = False
        self.truncation: str | None = None
        self._records: list[LogRecord] = []
        self._by_topic: dict[str, list[LogRecord]] = {}
        self._channel_meta: dict[str, tuple[str, dict[str, Any], str]] = {}
        self._load()

    def _load(self) -> None:
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        finished = False
        with self.path.open("rb") as f:
            reader = StreamReader(f, record_size_limit=1 << 30)
            try:
                for rec in reader.records:
                    if isinstance(rec, Message):
                        ch = channels[rec.channel_id]
                        r = LogRecord(
                            ch.topic, rec.log_time // 1000, rec.publish_time // 1000, rec.data
                        )
                        self._records.append(r)
                        self._by_topic[ch.topic].append(r)
                    elif isinstance(rec, Channel):
                        channels[rec.id] = rec
                        schema = schemas.get(rec.schema_id)
                        name = schema.name if schema else ""
                        body = json.loads(schema.data) if schema and schema.data else {}
                        py = rec.metadata.get("python_type", "")
                        self._channel_meta[rec.topic] = (name, body, py)
                        self._by_topic.setdefault(rec.topic, [])
                    elif isinstance(rec, Schema):
                        schemas[rec.id] = rec
                    elif isinstance(rec, Metadata):
                        self.metadata[rec.name] = dict(rec.metadata)
                    elif isinstance(rec, Footer):
                        finished = True
                    elif isinstance(rec, Header):
                        self.profile = rec.profile
            except McapError as e:
                if not self._records and not self.metadata:
                    raise LogFormatError(f"{self.path}: not an MCAP file ({e})") from None
                self.truncation = f"{type(e).__name__} {e}".strip()
        if not finished:
            self.truncated = True
            self.truncation = self.truncation or "no footer"
        if self.profile != PROFILE or HEADER_METADATA not in self.metadata:
            raise LogFormatError(
                f"{self.path}: not a coop-fc flight log (profile {self.profile!r})"
            )
        version = int(self.header.get("schema_version", "0"))
        if version > SCHEMA_VERSION:
            raise LogFormatError(
                f"{self.path}: log schema version {version} is newer than this coop-fc "
                f"({SCHEMA_VERSION}); upgrade coop-fc to read it"
            )
        # Stable sort: keeps write order on equal stamps.
        self._sorted = sorted(self._records, key=lambda r: r.log_time_us)

    # --- metadata ------------------------------------------------------------------------------

    @property
    def header(self) -> dict[str, str]:
        return self.metadata.get(HEADER_METADATA, {})

    @property
    def config(self) -> dict[str, Any]:
        """The effective configuration the writer was given."""
        raw = self.metadata.get(CONFIG_METADATA, {}).get("json", "{}")
        data: dict[str, Any] = json.loads(raw)
        return data

    @property
    def writer_stats(self) -> dict[str, str] | None:
        return self.metadata.get(STATS_METADATA)

    @property
    def vehicle_id(self) -> str:
        return self.header.get("vehicle_id", "")

    @property
    def role(self) -> str:
        return self.header.get("role", "")

    @property
    def channels(self) -> dict[str, ChannelInfo]:
        return {
            topic: ChannelInfo(topic, name, schema, py, len(self._by_topic.get(topic, [])))
            for topic, (name, schema, py) in self._channel_meta.items()
        }

    @property
    def start_us(self) -> int | None:
        return self._sorted[0].log_time_us if self._sorted else None

    @property
    def end_us(self) -> int | None:
        return self._sorted[-1].log_time_us if self._sorted else None

    @property
    def duration_s(self) -> float:
        if not self._sorted:
            return 0.0
        return (self._sorted[-1].log_time_us - self._sorted[0].log_time_us) * 1e-6

    # --- records -------------------------------------------------------------------------------

    def records(
        self, topics: Iterable[str] | None = None, *, order: Literal["time", "write"] = "time"
    ) -> Iterator[LogRecord]:
        """Records in log-time order (write order on equal stamps) or in write order, optionally
        of some topics only."""
        source = self._sorted if order == "time" else self._records
        if topics is None:
            yield from source
            return
        wanted = set(topics)
        for r in source:
            if r.topic in wanted:
                yield r

    def topic_records(self, topic: str) -> list[LogRecord]:
        """Records of one topic in write order; an unknown topic is an error naming the known."""
        try:
            return self._by_topic[topic]
        except KeyError:
            known = ", ".join(sorted(self._by_topic)) or "none"
            raise LogFormatError(f"{self.path}: no channel {topic!r} (channels: {known})") from None

    def has(self, topic: str) -> bool:
        return bool(self._by_topic.get(topic))

    def payloads(self, topic: str) -> list[Any]:
        return [json.loads(r.data) for r in self.topic_records(topic)]

    def decoded(self, topic: str, cls: type[Any]) -> list[tuple[int, Any]]:
        """(log_time_us, record) pairs of one topic rebuilt as `cls` instances, exactly."""
        dec = codec.decoder(cls)
        out = []
        for r in self.topic_records(topic):
            try:
                out.append((r.log_time_us, dec(json.loads(r.data))))
            except codec.CodecError as e:
                raise LogFormatError(f"{self.path}: {topic} at {r.log_time_us} us: {e}") from None
        return out

    def columns(self, topic: str) -> dict[str, np.ndarray]:
        """pyulog-style columns: `log_time_us`, `mono_us` and one array per flattened field
        (`a.b`, `v[0]`); numbers (None as NaN) become float64/int64/bool, text an object array."""
        recs = self.topic_records(topic)
        n = len(recs)
        cols: dict[str, list[Any]] = {}
        for i, r in enumerate(recs):
            for key, value in _flatten(json.loads(r.data)):
                col = cols.get(key)
                if col is None:
                    col = cols[key] = [None] * n
                col[i] = value
        out: dict[str, np.ndarray] = {
            "log_time_us": np.fromiter((r.log_time_us for r in recs), np.int64, n),
            "mono_us": np.fromiter((r.mono_us for r in recs), np.int64, n),
        }
        for key, values in cols.items():
            out[key] = _to_array(values)
        return out


def _flatten(value: Any, prefix: str = "") -> Iterator[tuple[str, Any]]:
    if isinstance(value, dict):
        for k, v in value.items():
            yield from _flatten(v, f"{prefix}.{k}" if prefix else str(k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from _flatten(v, f"{prefix}[{i}]")
    else:
        yield prefix, value


def _to_array(values: list[Any]) -> np.ndarray:
    kinds = {type(v) for v in values}
    if kinds <= {bool}:
        return np.array(values, dtype=bool)
    if kinds <= {int}:
        return np.array(values, dtype=np.int64)
    if kinds <= {int, float, type(None), bool} or (
        str in kinds and all(_is_numberish(v) for v in values)
    ):
        return np.array([math.nan if v is None else float(v) for v in values], dtype=np.float64)
    return np.array(values, dtype=object)


def _is_numberish(v: Any) -> bool:
    return v is None or isinstance(v, int | float) or v in ("NaN", "Infinity", "-Infinity")


def open_log(path: str | Path) -> FlightLog:
    """Load a coop-fc MCAP flight log (finished or cut short)."""
    p = Path(path)
    if not p.is_file():
        raise LogFormatError(f"{p}: no such file")
    return FlightLog(p)

"""Flight-log reader: metadata, time-ordered records and pyulog-style columns from an MCAP log.

The file is read sequentially, so a log whose writer was killed (no summary, a partial record at
the end) opens with everything up to its last complete chunk; `FlightLog.truncated` says so. A
chunk that cannot be read (it fails to decompress, its checksum or its records) ends the readable
log the same way, whatever follows it.
Records are framed here with `struct` (opcode, length) and message records split the same way;
chunks, schemas, channels, metadata, header and footer are parsed and decompressed by the mcap
library, and the indexes, which a sequential read does not need, are skipped: the library's
stream reader spends most of a log's opening time reading message records and indexes field by
field. Times are integer µs: `log_time_us` on the shared
(wall-clock-anchored) time base, `mono_us` the writer's monotonic stamp.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import struct
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any, Literal, NamedTuple

import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Header, McapRecord, Metadata, Schema
from mcap.stream_reader import get_chunk_data_stream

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
        self.truncation: str | None = None  # why the log ends early; None: it is whole
        self._records: list[LogRecord] = []
        self._by_topic: dict[str, list[LogRecord]] = {}
        self._channel_meta: dict[str, tuple[str, dict[str, Any], str]] = {}
        self._load()

    def _load(self) -> None:
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._after_footer = b""  # the file's bytes after its footer record
        data = self.path.read_bytes()
        if data[:len(_MAGIC)] != _MAGIC:
            hint = (" (a .tlog or .ulg flight is read by `coop-fc log replay FLIGHT --config "
                    "SETTINGS`)" if self.path.suffix.lower() in (".tlog", ".ulg") else "")
            raise LogFormatError(f"{self.path}: not an MCAP file (no MCAP magic){hint}")
        try:
            finished = self._split(data, len(_MAGIC), top_level=True)
        except McapError as e:
            raise LogFormatError(f"{self.path}: malformed MCAP record ({e})") from None
        if not finished:
            self.truncation = self.truncation or (
                "no footer: the writer did not finish it (killed, or its disk full)"
            )
        elif self._after_footer != _MAGIC:  # every record whole: the file's end is not
            tail = self._after_footer
            self.truncation = self.truncation or (
                "the closing magic after the footer is cut short" if _MAGIC.startswith(tail)
                else f"{len(tail) - len(_MAGIC)} bytes after the closing magic"
                if tail.startswith(_MAGIC) else "no closing magic after the footer"
            )
        if self.profile != PROFILE or HEADER_METADATA not in self.metadata:
            if self.truncation is not None:  # cut before the header: whose, it cannot say
                raise LogFormatError(
                    f"{self.path}: the log is cut short before its header ({self.truncation})"
                )
            raise LogFormatError(
                f"{self.path}: not a coop-fc flight log (profile {self.profile!r})"
            )
        version = int(self.header.get("schema_version", "0"))
        if version > SCHEMA_VERSION:
            raise LogFormatError(
                f"{self.path}: log schema version {version} is newer than this coop-fc "
                f"({SCHEMA_VERSION}); upgrade coop-fc to read it"
            )
        del self._schemas, self._channels, self._after_footer
        # Stable sort: keeps write order on equal stamps.
        self._sorted = sorted(self._records, key=lambda r: r.log_time_us)

    def _load_record(self, rec: McapRecord) -> None:
        if isinstance(rec, Channel):
            self._channels[rec.id] = rec
            schema = self._schemas.get(rec.schema_id)
            name = schema.name if schema else ""
            body = json.loads(schema.data) if schema and schema.data else {}
            py = rec.metadata.get("python_type", "")
            self._channel_meta[rec.topic] = (name, body, py)
            self._by_topic.setdefault(rec.topic, [])
        elif isinstance(rec, Schema):
            self._schemas[rec.id] = rec
        elif isinstance(rec, Metadata):
            self.metadata[rec.name] = dict(rec.metadata)
        elif isinstance(rec, Header):
            self.profile = rec.profile

    def _unknown_channel(self, channel_id: int) -> LogFormatError:
        return LogFormatError(f"{self.path}: message on channel {channel_id} before its channel")

    @property
    def truncated(self) -> bool:
        """Whether the log is not whole: it ends before its footer, or its end after the footer
        is not the closing magic (`truncation` says why)."""
        return self.truncation is not None

    def _split(self, data: bytes, offset: int, *, top_level: bool) -> bool:
        """Load the records of `data` (the file after its magic, or a decompressed chunk) from
        `offset`; True when the file's footer was reached. A record cut short or a chunk that
        cannot be read ends the file (sets `truncation`); inside a chunk, a cut is a
        LogFormatError, which makes `_load_chunk` drop the chunk whole."""
        size = len(data)
        head = _RECORD_HEAD.unpack_from
        message = _MESSAGE_HEAD.unpack_from
        channels = self._channels
        records = self._records
        by_topic = self._by_topic
        while offset < size:
            end = offset + _RECORD_HEAD.size
            if end <= size:
                opcode, length = head(data, offset)
                body = end
                end = body + length
            if end > size:
                where = f"the record at byte {offset} of {size} is incomplete"
                if not top_level:
                    raise LogFormatError(f"{self.path}: chunk {where}")
                self.truncation = where
                return False
            start, offset = offset, end
            if opcode == Opcode.MESSAGE:
                if length < _MESSAGE_HEAD.size:
                    raise LogFormatError(f"{self.path}: message record of {length} bytes")
                channel_id, _sequence, log_time, publish_time = message(data, body)
                ch = channels.get(channel_id)
                if ch is None:
                    raise self._unknown_channel(channel_id)
                r = LogRecord(ch.topic, log_time // 1000, publish_time // 1000,
                              data[body + _MESSAGE_HEAD.size:offset])
                records.append(r)
                by_topic[r.topic].append(r)
            elif opcode == Opcode.CHUNK and top_level:
                if problem := self._load_chunk(data[body:end]):
                    self.truncation = f"the chunk at byte {start} cannot be read ({problem})"
                    return False
            elif opcode == Opcode.FOOTER and top_level:
                self._after_footer = data[offset:]
                return True
            elif opcode in _PARSED:
                self._load_record(_PARSED[opcode](ReadDataStream(io.BytesIO(data[body:end]))))
        return False

    def _load_chunk(self, record: bytes) -> str:
        """Load one chunk's records, all or none; what is wrong with it ("" if nothing)."""
        loaded = len(self._records)
        try:
            chunk = Chunk.read(ReadDataStream(io.BytesIO(record)))
            stream, chunk_size = get_chunk_data_stream(chunk, validate_crc=True)
            self._split(stream.read(chunk_size), 0, top_level=False)
        except (McapError, zstandard.ZstdError, struct.error, ValueError) as e:
            for r in self._records[loaded:]:
                self._by_topic[r.topic].pop()
            del self._records[loaded:]
            return f"{type(e).__name__}: {e}"
        return ""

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
            for key, value in codec.flatten(json.loads(r.data)):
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


_MAGIC = b"\x89MCAP0\r\n"
_PARSED: dict[int, Any] = {
    Opcode.HEADER: Header.read,
    Opcode.SCHEMA: Schema.read,
    Opcode.CHANNEL: Channel.read,
    Opcode.METADATA: Metadata.read,
}
"""Records read by the library; the rest are messages, chunks, the footer, or not needed."""
_RECORD_HEAD = struct.Struct("<BQ")
"""Every MCAP record: opcode, length of the body."""
_MESSAGE_HEAD = struct.Struct("<HIQQ")
"""A Message body before its data: channel id, sequence, log_time and publish_time (ns)."""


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
    return v is None or isinstance(v, bool) or codec.is_number(v)


def not_a_file(path: Path) -> str:
    """Why `path` cannot be read as a log ("no such file", "is a directory"); "" for a file."""
    if path.is_file():
        return ""
    return "is a directory" if path.is_dir() else "no such file"


def open_log(path: str | Path) -> FlightLog:
    """Load a coop-fc MCAP flight log (finished or cut short)."""
    p = Path(path)
    if reason := not_a_file(p):
        raise LogFormatError(f"{p}: {reason}")
    return FlightLog(p)

"""MCAP flight-log writer: a non-blocking enqueue API in front of a background writer thread.

File layout (docs/flight-logs.md): MCAP profile "coop-fc", a `coop_fc.header` metadata record
(schema version, role, vehicle id, git revision, time anchor) and a `coop_fc.config` record (the
effective configuration as JSON) right after the MCAP header, then one channel per record type,
each with a JSON schema and JSON-encoded messages (exact for floats: see `codec`).

Time: the caller stamps every record with its own monotonic clock in integer µs (`mono_us`). The
writer keeps a `TimeAnchor` pairing that clock with the wall clock once, at open; each message's
MCAP log_time is anchor.wall_us + (mono_us - anchor.mono_us) in ns (µs resolution), so logs of
several companions whose wall clocks are synchronised (chrony/PTP, as mocap labs run) share one
time base, while a clock step during flight cannot reorder a log. publish_time carries the raw
monotonic stamp.

Crash safety: messages go into zstd chunks; the thread closes the chunk in progress and writes
(and by default fsyncs) it every `flush_interval_s`, so a process killed with SIGKILL leaves a
valid MCAP prefix holding everything up to its last flush. `reader.open_log` reads such an
unfinished file; `close()` writes the summary and index so the finished file is seekable.

Disk errors: the mcap library writes into memory (`_Staged`) and only whole flushes reach the
file. A write that fails (a full disk) is cut off the file again, back to the end of the last
complete one, and retried whole at the next flush; past `MAX_UNWRITTEN_BYTES` the writer gives up
and the file ends there. Either way it never holds a partial record followed by more data. A
file the disk refuses at open (its header, before any record) raises OSError naming the file,
as a file that cannot be created does.

Sharing the interpreter: Python threads take turns on one interpreter lock, and a control loop
that wakes while this thread encodes waits for it (docs/companion.md, Timing). `pause_in` lets the
loop reserve the time around its next tick: the thread does no work then, and what is enqueued
meanwhile waits for the pause to end.
"""

from __future__ import annotations

import collections
import dataclasses
import json
import os
import socket
import subprocess
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal, get_type_hints

from mcap.writer import CompressionType, Writer

from coop_fc import __version__
from coop_fc.flightlog import codec

SCHEMA_VERSION = 3
PROFILE = "coop-fc"
HEADER_METADATA = "coop_fc.header"
CONFIG_METADATA = "coop_fc.config"
STATS_METADATA = "coop_fc.writer_stats"

Role = Literal["companion", "sitl-truth", "import", "replay"]


class LogWriterError(RuntimeError):
    """The background writer failed to encode or write some records."""


@dataclasses.dataclass(frozen=True)
class TimeAnchor:
    """One simultaneous reading of the wall clock and the caller's monotonic clock, in µs."""

    wall_us: int
    mono_us: int

    @classmethod
    def now(cls) -> TimeAnchor:
        """Sample both system clocks (the monotonic one bracketed, to halve the skew)."""
        m0 = time.monotonic_ns()
        wall = time.time_ns()
        m1 = time.monotonic_ns()
        return cls(wall_us=wall // 1000, mono_us=(m0 + m1) // 2000)

    @classmethod
    def zero_now(cls) -> TimeAnchor:
        """Time 0 of a simulated clock (records stamped in simulated µs) at the wall clock now."""
        return cls(wall_us=time.time_ns() // 1000, mono_us=0)

    def log_time_us(self, mono_us: int) -> int:
        return self.wall_us + (mono_us - self.mono_us)


@dataclasses.dataclass(frozen=True)
class LogHeader:
    """What a log says about itself; written once at open."""

    vehicle_id: str
    role: Role = "companion"
    config: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    git_revision: str | None = None
    clock: str = "monotonic"
    """Name of the caller's clock behind `mono_us` ("monotonic", or "lockstep" in the SITL)."""


@dataclasses.dataclass(frozen=True)
class WriterStats:
    messages: int
    max_backlog: int
    """Most records waiting in the queue at once (measured by the writer thread as it takes
    each)."""
    errors: int
    """Records not written because of an encoding or disk error."""
    dropped: int
    """Records refused because the queue held `QUEUE_LIMIT`."""


HEADER_TYPES: Mapping[str, type] = {
    "schema_version": int, "role": str, "vehicle_id": str, "git_revision": str,
    "coop_fc_version": str, "clock": str, "anchor_wall_us": int, "anchor_mono_us": int,
    "hostname": str,
}
"""The type of each `HEADER_METADATA` entry as the writer has it (`LogWriter._header_metadata`);
MCAP metadata holds strings only."""


def metadata_values(name: str, entries: Mapping[str, str]) -> dict[str, Any]:
    """The entries of the writer's metadata record `name` (`HEADER_METADATA`, `STATS_METADATA`)
    as the values they were written from: an integer an int again, a string a string even when
    it reads as a number (a vehicle "7", a git revision of digits). An entry the writer does not
    write, or one that does not read as its type, stays the string it is."""
    types = {HEADER_METADATA: HEADER_TYPES, STATS_METADATA: get_type_hints(WriterStats)}.get(
        name, {})
    return {key: _parsed(text, types.get(key, str)) for key, text in entries.items()}


def _parsed(text: str, kind: type) -> Any:
    """`text`, which is `str(value)` of a value of type `kind`, as that value."""
    if kind is bool:
        return {"True": True, "False": False}.get(text, text)
    if kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            return text
    return text


def git_revision(path: str | Path | None = None) -> str | None:
    """`git describe --always --dirty` of the checkout holding `path` (default: coop_fc), or None
    when coop-fc does not run from a git checkout."""
    where = Path(path) if path is not None else Path(__file__).resolve().parent
    try:
        out = subprocess.run(
            ["git", "describe", "--always", "--dirty", "--abbrev=12"],
            cwd=where,
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


class LogChannel:
    """A declared topic: `write` is the non-blocking hot path (a type check and a queue put)."""

    __slots__ = ("_key", "_limit", "_pending", "_writer", "record_type", "topic")

    def __init__(self, writer: LogWriter, key: int, topic: str, record_type: type) -> None:
        self._writer = writer
        self._key = key
        self._pending = writer._pending
        self._limit = writer._queue_limit
        self.topic = topic
        self.record_type = record_type

    def write(self, mono_us: int, record: Any) -> None:
        """Enqueue `record` stamped `mono_us` (caller's monotonic clock, integer µs); a full
        queue drops it (counted)."""
        if type(record) is not self.record_type:
            raise TypeError(
                f"{self.topic}: expected {self.record_type.__qualname__}, "
                f"got {type(record).__qualname__}"
            )
        w = self._writer
        if w._closed:
            raise RuntimeError(f"{self.topic}: the flight log is closed")
        if len(self._pending) >= self._limit:
            w._drop()
            return
        self._pending.append((self._key, mono_us, record))


_POLL_S = 0.02
CHUNK_SIZE_BYTES = 8 * 1024 * 1024
"""Bound on a chunk's uncompressed size, above what a 500 Hz companion logs in a flush interval:
chunks end at the flushes, which wait out the loop's pause (`pause_in`), rather than at
whichever record fills one (ending a chunk runs milliseconds of the mcap library's Python)."""
MAX_PAUSE_S = 0.05
"""Longest pause `pause_in` accepts: a reservation around one tick, not a way to stop the log."""
QUEUE_LIMIT = 50_000
"""Records the queue holds (~10 s of a 500 Hz companion's ten a tick, ~1 kB each in memory);
a record enqueued beyond it is dropped and counted."""
MAX_UNWRITTEN_BYTES = 64 * 1024 * 1024
"""Log bytes kept in memory for a retry while the disk refuses them (minutes of a companion's
log); past it the writer gives up and the file ends at its last complete write."""


class _Staged:
    """The mcap writer's output stream: bytes held in memory until `LogWriter._commit` writes
    them to the file; `tell` counts them as written, so a retried write keeps every offset."""

    def __init__(self) -> None:
        self.data = bytearray()
        self.committed = 0
        """Bytes in the file: the end of its last complete write."""

    def write(self, data: bytes) -> int:
        self.data += data
        return len(data)

    def tell(self) -> int:
        return self.committed + len(self.data)

    def drop(self) -> None:
        """Forget the staged bytes: a new buffer, as the old one may still be viewed (by a
        write that failed, from its traceback) and a viewed bytearray cannot be resized."""
        self.data = bytearray()

    def flush(self) -> None:
        pass


class LogWriter:
    """Writes one MCAP flight log from any thread without blocking the caller on disk.

    Declare channels with `channel(topic, RecordType)` (at start-up: the record type is checked
    then), write with `LogChannel.write(mono_us, record)`, and `close()` at the end: every record
    enqueued before `close()` is written. Records lost (an error, a full queue) are counted;
    `error` names the first cause as it happens and `close()` raises naming them.
    """

    def __init__(
        self,
        path: str | Path,
        header: LogHeader,
        *,
        anchor: TimeAnchor | None = None,
        chunk_size_bytes: int = CHUNK_SIZE_BYTES,
        flush_interval_s: float = 0.5,
        fsync: bool = True,
        queue_limit: int = QUEUE_LIMIT,
    ) -> None:
        if flush_interval_s <= 0.0:
            raise ValueError(f"flush_interval_s must be > 0, got {flush_interval_s}")
        self.path = Path(path)
        self.header = header
        self.anchor = anchor if anchor is not None else TimeAnchor.now()
        self._flush_interval_s = flush_interval_s
        self._fsync = fsync
        self._queue_limit = queue_limit
        self._errors: list[str] = []
        self._lost = 0
        self._dropped = 0
        self._gave_up = False
        self._file = self.path.open("wb", buffering=0)
        self._out = _Staged()
        self._mcap = Writer(
            self._out,  # type: ignore[arg-type]  # write, tell and flush are all it uses
            chunk_size=chunk_size_bytes,
            compression=CompressionType.ZSTD,
        )
        self._mcap.start(profile=PROFILE, library=f"coop-fc/{__version__}")
        self._mcap.add_metadata(HEADER_METADATA, self._header_metadata())
        config_json = codec.dumps(dict(header.config)).decode()
        self._mcap.add_metadata(CONFIG_METADATA, {"json": config_json})
        self._messages = 0  # records in the file
        self._staged = 0  # records handed to the mcap writer since the last complete write
        try:
            self._commit()
        except OSError as e:  # a full or failing disk at open: say which file, like open() does
            self._file.close()
            raise OSError(e.errno, e.strerror or str(e), str(self.path)) from e
        self._pending: collections.deque[Any] = collections.deque()
        self._pause_s = (0.0, 0.0)  # (from, until) on time.monotonic: replaced whole
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._channels: dict[str, LogChannel] = {}
        self._closed = False
        self._max_backlog = 0
        # Writer-thread state: our channel key -> (MCAP channel id, encoder), sequence numbers.
        self._targets: dict[int, tuple[int, codec.Encoder]] = {}
        self._sequence: dict[int, int] = {}
        self._schema_ids: dict[type, int] = {}
        self._thread = threading.Thread(target=self._run, name="flightlog-writer", daemon=True)
        self._thread.start()

    def _header_metadata(self) -> dict[str, str]:
        h = self.header
        return {
            "schema_version": str(SCHEMA_VERSION),
            "role": h.role,
            "vehicle_id": h.vehicle_id,
            "git_revision": h.git_revision or "unknown",
            "coop_fc_version": __version__,
            "clock": h.clock,
            "anchor_wall_us": str(self.anchor.wall_us),
            "anchor_mono_us": str(self.anchor.mono_us),
            "hostname": socket.gethostname(),
        }

    def channel(self, topic: str, record_type: type) -> LogChannel:
        """Declare `topic` carrying dataclass `record_type`; the same call again returns it."""
        with self._lock:
            if self._closed:
                raise RuntimeError("the flight log is closed")
            existing = self._channels.get(topic)
            if existing is not None:
                if existing.record_type is not record_type:
                    raise ValueError(
                        f"{topic} already carries {existing.record_type.__qualname__}"
                    )
                return existing
            codec.check_record_type(record_type)
            ch = LogChannel(self, len(self._channels), topic, record_type)
            self._channels[topic] = ch
            self._pending.append(("channel", ch))
            return ch

    def pause_in(self, delay_s: float, duration_s: float) -> None:
        """Keep the writer thread idle from `delay_s` from now (≤ 0: now) for `duration_s`.

        Relative times, so the caller's clock need not be this thread's. A later call replaces
        the pause; records enqueued meanwhile are written when it ends.
        """
        if not 0.0 < duration_s <= MAX_PAUSE_S:
            raise ValueError(f"pause duration must be in (0, {MAX_PAUSE_S}] s, got {duration_s}")
        start_s = time.monotonic() + max(delay_s, 0.0)
        self._pause_s = (start_s, start_s + duration_s)

    @property
    def error(self) -> str | None:
        """The first error (a record not encoded, a write refused, a full queue), if any, for
        health reporting; a write that succeeds on a retry leaves it set."""
        return self._errors[0] if self._errors else None

    @property
    def backlog(self) -> int:
        """Records enqueued and not yet written."""
        return len(self._pending)

    def close(self) -> WriterStats:
        """Write everything enqueued, the summary and the index; raise LogWriterError if any
        record was lost or the file could not be finished."""
        with self._lock:
            if self._closed:
                raise RuntimeError("the flight log is already closed")
            self._closed = True
        self._stop.set()
        self._thread.join()
        stats = WriterStats(
            self._messages + self._staged, self._max_backlog, self._lost, self._dropped
        )
        finished = False
        if not self._gave_up:
            self._mcap.add_metadata(STATS_METADATA, {k: str(v) for k, v in vars(stats).items()})
            self._mcap.finish()
            try:
                self._commit()
                finished = True
            except OSError as e:
                self._note(f"closing failed: {e}")
                self._give_up()
        self._file.close()
        if finished and not (self._lost or self._dropped):
            return stats
        problems = [f"{self._lost} record(s) not written"] if self._lost else []
        if self._dropped:
            problems.append(f"{self._dropped} record(s) dropped at a full queue")
        if not finished:
            problems.append(f"no summary: the file ends at byte {self._out.committed}")
        shown = "; ".join(self._errors[:3])
        raise LogWriterError(f"{self.path}: {', '.join(problems)} ({shown})")

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        if not self._closed:
            self.close()

    # --- writer thread -------------------------------------------------------------------------

    def _run(self) -> None:
        # Polling a deque instead of blocking on a queue keeps `write` free of thread wake-ups
        # (a plain append); the thread drains every `_POLL_S` and flushes every flush interval,
        # in the middle of a drain too: a backlog does not hold the flushes back.
        pending = self._pending
        next_flush = time.monotonic() + self._flush_interval_s
        while True:
            stopping = self._stop.wait(_POLL_S)
            while True:
                if time.monotonic() >= next_flush:
                    self._wait_out_pause()
                    self._flush()
                    next_flush = time.monotonic() + self._flush_interval_s
                if not pending:
                    break
                self._wait_out_pause()
                # The queue only shrinks here, so its longest is measured just before a take.
                self._max_backlog = max(self._max_backlog, len(pending))
                self._handle(pending.popleft())
            if stopping:
                return  # drained: close() finishes the file

    def _wait_out_pause(self) -> None:
        while True:  # a pause renewed while this thread slept holds it again
            start_s, until_s = self._pause_s
            now = time.monotonic()
            if not start_s <= now < until_s:
                return
            time.sleep(until_s - now)

    def _handle(self, item: Any) -> None:
        is_record = item[0] != "channel"  # else a channel's declaration
        if self._gave_up:
            self._lost += is_record
            return
        try:
            if is_record:
                key, mono_us, record = item
                channel_id, enc = self._targets[key]
                seq = self._sequence[key] = self._sequence[key] + 1
                self._write(channel_id, seq, mono_us, codec.dumps(enc(record)))
            else:
                ch = item[1]
                self._targets[ch._key] = self._register(ch)
                self._sequence[ch._key] = 0
        except Exception as e:  # recorded, reported by `error` and raised by close()
            self._lost += is_record
            self._note(f"{type(e).__name__}: {e}")

    def _register(self, ch: LogChannel) -> tuple[int, codec.Encoder]:
        cls = ch.record_type
        schema_ids = self._schema_ids
        if cls not in schema_ids:
            schema = json.dumps(codec.json_schema(cls), separators=(",", ":"))
            name = f"{cls.__module__}.{cls.__qualname__}"
            schema_ids[cls] = self._mcap.register_schema(
                name=name, encoding="jsonschema", data=schema.encode()
            )
        channel_id = self._mcap.register_channel(
            topic=ch.topic,
            message_encoding="json",
            schema_id=schema_ids[cls],
            metadata={"python_type": f"{cls.__module__}:{cls.__qualname__}"},
        )
        return channel_id, codec.encoder(cls)

    def _write(self, channel_id: int, seq: int, mono_us: int, payload: bytes) -> None:
        self._mcap.add_message(
            channel_id=channel_id,
            log_time=self.anchor.log_time_us(mono_us) * 1000,
            publish_time=mono_us * 1000,
            data=payload,
            sequence=seq,
        )
        self._staged += 1

    def _flush(self) -> None:
        """End the chunk in progress and write it; a refused write stays staged for the next
        flush, up to MAX_UNWRITTEN_BYTES."""
        if self._gave_up:
            return
        self._mcap.flush()
        try:
            self._commit()
        except OSError as e:
            self._note(f"flush failed: {e}")
            if len(self._out.data) > MAX_UNWRITTEN_BYTES:
                self._give_up()

    def _commit(self) -> None:
        """Write (and fsync) every staged byte, or raise with the file cut back to its last
        complete write: a partial one is never followed by more data. The bytes are written in
        place, not copied: only the writer thread stages them (`close` once it has ended)."""
        out = self._out
        data = memoryview(out.data)
        try:
            done = 0
            while done < len(data):
                done += self._file.write(data[done:])
            if self._fsync:
                os.fsync(self._file.fileno())
        except OSError:
            try:
                self._file.truncate(out.committed)
                self._file.seek(out.committed)
            except OSError as e:  # the file's end is unknown: nothing more may follow
                self._note(f"cutting a failed write failed: {e}")
                self._give_up()
            raise
        out.committed += len(data)
        out.drop()
        self._messages += self._staged
        self._staged = 0

    def _give_up(self) -> None:
        """Write nothing more: the file ends at its last complete write; the records staged
        and all to come are counted as lost."""
        self._gave_up = True
        self._lost += self._staged
        self._staged = 0
        self._out.drop()

    def _drop(self) -> None:
        if not self._dropped:
            self._note(f"queue full ({self._queue_limit} records): records dropped")
        self._dropped += 1

    def _note(self, text: str) -> None:
        if len(self._errors) < 10 and text not in self._errors:
            self._errors.append(text)

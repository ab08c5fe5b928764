"""A disk that refuses writes (ENOSPC, simulated on the log's file object) costs the records it
refused and no more: the file never holds a partial record followed by later data, and the
reader ends a log at a chunk it cannot read instead of failing."""

from __future__ import annotations

import dataclasses
import errno
import io
import json
import time
from collections.abc import Callable, Iterable
from pathlib import Path

import pytest
from mcap.reader import make_reader

from coop_fc.cli import main
from coop_fc.flightlog import writer
from coop_fc.flightlog.reader import open_log
from coop_fc.flightlog.writer import LogChannel, LogHeader, LogWriter, LogWriterError
from tests.flightlog.standard_reader import message_count


@dataclasses.dataclass(frozen=True)
class Tick:
    index: int
    p_enu_m: tuple[float, float, float]


def write(ch: LogChannel, indexes: Iterable[int]) -> None:
    for i in indexes:
        ch.write(10_000 * i, Tick(i, (0.1 * i, -0.2 * i, 1.0 / 3.0)))


def wait_for(condition: Callable[[], object]) -> None:
    end = time.monotonic() + 5.0
    while not condition():
        assert time.monotonic() < end, "the writer thread did not get there"
        time.sleep(0.005)


def fill_disk(w: LogWriter, monkeypatch: pytest.MonkeyPatch) -> Callable[[], None]:
    """From now on the log's file takes half of the next write, then refuses every write, until
    the returned function frees the disk."""
    real = w._file.write
    torn: list[int] = []

    def full(data: memoryview) -> int:
        if not torn:
            torn.append(real(data[: len(data) // 2]))
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(w._file, "write", full)
    return lambda: monkeypatch.setattr(w._file, "write", real)


def indexes(path) -> list[int]:
    return [t["index"] for t in open_log(path).payloads("/tick")]


def started_log(tmp_path, ticks: int) -> tuple[Path, LogWriter, LogChannel]:
    """A log flushing every 20 ms whose first `ticks` records are on the disk."""
    path = tmp_path / "full.mcap"
    w = LogWriter(path, LogHeader("uav1"), fsync=False, flush_interval_s=0.02)
    ch = w.channel("/tick", Tick)
    write(ch, range(ticks))
    wait_for(lambda: w._messages == ticks)
    return path, w, ch


def test_a_disk_full_for_a_while_loses_nothing_once_it_frees(tmp_path, monkeypatch):
    path, w, ch = started_log(tmp_path, 100)
    good_size = path.stat().st_size
    free = fill_disk(w, monkeypatch)
    write(ch, range(100, 200))
    wait_for(lambda: w.error)
    time.sleep(0.05)  # more flushes refused
    assert path.stat().st_size == good_size  # the half write was cut off again
    free()
    write(ch, range(200, 300))
    stats = w.close()
    assert (stats.messages, stats.errors) == (300, 0)
    assert w.error == "flush failed: [Errno 28] No space left on device"
    assert indexes(path) == list(range(300)) and not open_log(path).truncated
    with path.open("rb") as f:  # the retried bytes landed where the index says
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == 300
        assert [m.log_time for _, _, m in reader.iter_messages()][-1] == (
            w.anchor.log_time_us(2_990_000) * 1000
        )
    assert message_count(path) == 300


def test_a_disk_that_stays_full_ends_the_log_and_counts_each_lost_record(tmp_path, monkeypatch):
    monkeypatch.setattr(writer, "MAX_UNWRITTEN_BYTES", 0)  # give up at the first refusal
    path, w, ch = started_log(tmp_path, 100)
    good_size = path.stat().st_size
    fill_disk(w, monkeypatch)
    write(ch, range(100, 150))
    wait_for(lambda: w._gave_up)
    write(ch, range(150, 175))
    with pytest.raises(LogWriterError) as e:
        w.close()
    assert str(e.value) == (
        f"{path}: 75 record(s) not written, no summary: the file ends at byte {good_size} "
        "(flush failed: [Errno 28] No space left on device)"
    )
    assert path.stat().st_size == good_size
    assert indexes(path) == list(range(100)) and open_log(path).truncated
    assert message_count(path) == 100


def test_a_disk_still_full_at_close_leaves_the_last_complete_write(tmp_path, monkeypatch):
    path, w, ch = started_log(tmp_path, 40)
    fill_disk(w, monkeypatch)
    write(ch, range(40, 60))
    with pytest.raises(LogWriterError, match=r": 20 record\(s\) not written, no summary"):
        w.close()
    assert indexes(path) == list(range(40))


class _FullDisk(io.FileIO):
    """A file on a disk that refuses every write."""

    def write(self, _data: object) -> int:
        raise OSError(errno.ENOSPC, "No space left on device")


def test_a_log_the_disk_refuses_at_open_is_an_os_error_naming_the_file(tmp_path, monkeypatch):
    path = tmp_path / "full.mcap"
    monkeypatch.setattr(Path, "open", lambda p, mode, buffering: _FullDisk(p, "wb"))
    with pytest.raises(OSError) as e:
        LogWriter(path, LogHeader("uav1"))
    assert (e.value.errno, e.value.filename) == (errno.ENOSPC, str(path))
    assert str(e.value) == f"[Errno 28] No space left on device: '{path}'"


def chunked_log(path) -> tuple[bytes, list[tuple[int, int]]]:
    """A finished log of 300 ticks in many chunks: its bytes, each chunk's (offset, length)."""
    w = LogWriter(path, LogHeader("uav1"), fsync=False, chunk_size_bytes=2_000)
    write(w.channel("/tick", Tick), range(300))
    w.close()
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    chunks = summary.chunk_indexes
    return path.read_bytes(), [(c.chunk_start_offset, c.chunk_length) for c in chunks]


@pytest.mark.parametrize("damage", ["torn then more data", "corrupted"])
def test_a_chunk_that_cannot_be_read_ends_the_log_as_a_cut(tmp_path, capsys, damage):
    data, chunks = chunked_log(tmp_path / "full.mcap")
    (start, length), (next_start, _) = chunks[3], chunks[4]
    bad: bytes | bytearray
    if damage == "torn then more data":  # a write cut in half, then the next flush's bytes
        bad = data[:start + length // 2] + data[next_start:]
    else:
        bad = bytearray(data)
        bad[start + length // 2] ^= 0xFF
    path = tmp_path / "bad.mcap"
    path.write_bytes(bytes(bad))
    log = open_log(path)
    assert log.truncated and log.truncation is not None
    assert log.truncation.startswith(f"the chunk at byte {start} cannot be read (")
    ticks = indexes(path)
    assert ticks == list(range(len(ticks))) and 20 < len(ticks) < 300
    assert main(["log", "info", str(path)]) == 0
    assert f"[cut short: the chunk at byte {start} cannot be read" in capsys.readouterr().out
    out = tmp_path / "export"
    assert main(["log", "export", str(path), "--csv", str(out)]) == 0
    meta = json.loads((out / "metadata.json").read_text())
    assert (meta["truncated"], meta["truncation"]) == (True, log.truncation)

"""Writer and reader: what the file holds, that standard MCAP readers open it, and that nothing
enqueued is lost."""

from __future__ import annotations

import dataclasses
import json
import math
import struct
import threading
import time
import typing

import numpy as np
import pytest
from mcap.reader import make_reader

from coop_fc.app.records import TickRecord
from coop_fc.core.agent_controller import Reference, TickInputs
from coop_fc.flightlog import codec
from coop_fc.flightlog.reader import LogFormatError, open_log
from coop_fc.flightlog.records import TOPIC_MAVLINK, TOPIC_TICK, MavlinkFrame
from coop_fc.flightlog.writer import LogHeader, LogWriter, LogWriterError, TimeAnchor


@dataclasses.dataclass(frozen=True)
class Sample:
    t_s: float
    p_enu_m: tuple[float, float, float]
    leader_p_enu_m: tuple[float, float, float] | None
    mode: str


ANCHOR = TimeAnchor(wall_us=1_700_000_000_000_000, mono_us=5_000_000)


def write_log(path, n=300, config=None):
    header = LogHeader("uav2", config=config or {"gains": {"k_v": 1.25}}, git_revision="abc123")
    with LogWriter(path, header, anchor=ANCHOR, fsync=False) as w:
        ch = w.channel("/sample", Sample)
        mav = w.channel(TOPIC_MAVLINK, MavlinkFrame)
        for i in range(n):
            leader = None if i % 3 == 0 else (1.0 / (i + 1), 0.0, -2.5)
            ch.write(5_000_000 + 10_000 * i, Sample(i * 0.01, (0.1 * i, -0.0, 1.0), leader, "a"))
            if i % 10 == 0:
                mav.write(5_000_000 + 10_000 * i, MavlinkFrame("tx", bytes([0xFD, i % 256])))
    return header


def test_a_schema_1_companion_tick_reads_with_the_fields_added_since(tmp_path):
    """A companion/tick record as schema 1 wrote it (no fused_estimate_age_s, nor schema 3's
    battery_pct) decodes as today's TickRecord, those fields None."""
    hints = typing.get_type_hints(TickRecord)
    since = ("fused_estimate_age_s", "battery_pct")
    fields = [(name, hint) for name, hint in hints.items() if name not in since]
    schema_1 = dataclasses.make_dataclass("TickRecord", fields, frozen=True)
    today = TickRecord(
        "active", "fly", "mission", "ok", "", (0.0, 0.0, 1.5), 0.004, None, "mocap", 0.2, True,
        6 << 16, (0.0, 0.0, 0.0), True, (1.0, 0.0, 0.0, 0.0), 0.5, 31.0, None, None, False, 0.02,
        64,
    )
    with LogWriter(tmp_path / "v1.mcap", LogHeader("uav1"), anchor=ANCHOR, fsync=False) as w:
        w.channel(TOPIC_TICK, schema_1).write(5_000_000, schema_1(**{
            name: getattr(today, name) for name, _ in fields
        }))
    ((_, rec),) = open_log(tmp_path / "v1.mcap").decoded(TOPIC_TICK, TickRecord)
    assert rec == dataclasses.replace(today, fused_estimate_age_s=None, battery_pct=None)


def test_a_schema_2_tick_input_reads_with_a_reference_standing_still():
    """Tick inputs as schema 2 wrote them, a reference with no velocity, decode with the
    velocity zero: the thesis' law those logs' companions flew, so that replay matches them."""
    today = TickInputs(1.0, (0.0, 0.0, 1.5), (0.0, 0.0, -0.1), 0.01,
                       Reference((0.0, 0.0, 1.4), 0.2, (0.0, 0.0, -0.3)), {"leader": None})
    schema_2 = json.loads(json.dumps(codec.to_jsonable(today)))
    del schema_2["reference"]["velocity_enu_m_s"]
    still = dataclasses.replace(today, reference=Reference((0.0, 0.0, 1.4), 0.2))
    assert codec.from_jsonable(TickInputs, schema_2) == still
    assert still.reference.velocity_enu_m_s == (0.0, 0.0, 0.0)


def test_header_config_and_exact_records(tmp_path):
    path = tmp_path / "a.mcap"
    write_log(path)
    log = open_log(path)
    assert not log.truncated
    assert log.vehicle_id == "uav2" and log.role == "companion"
    assert log.header["git_revision"] == "abc123" and log.header["schema_version"] == "3"
    assert log.config == {"gains": {"k_v": 1.25}}
    assert log.channels["/sample"].count == 300 and log.channels[TOPIC_MAVLINK].count == 30
    assert log.writer_stats is not None and log.writer_stats["messages"] == "330"
    recs = log.decoded("/sample", Sample)
    t_us, s = recs[7]
    assert t_us == ANCHOR.wall_us + 70_000
    assert s == Sample(0.07, (0.1 * 7, -0.0, 1.0), (1.0 / 8, 0.0, -2.5), "a")
    assert struct.pack("<d", s.p_enu_m[1]) == struct.pack("<d", -0.0)
    assert log.decoded(TOPIC_MAVLINK, MavlinkFrame)[1][1] == MavlinkFrame("tx", b"\xfd\x0a")
    assert log.duration_s == pytest.approx(2.99)


def test_a_log_missing_only_its_last_byte_reads_as_cut_short(tmp_path):
    # every record, the footer included, is whole: once read as a finished log
    path = tmp_path / "a.mcap"
    write_log(path)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[:-1])
    log = open_log(cut)
    assert log.truncation == "the closing magic after the footer is cut short"
    assert log.channels["/sample"].count == 300
    extended = tmp_path / "extended.mcap"
    extended.write_bytes(path.read_bytes() + b"sixteen bytes..!")
    assert open_log(extended).truncation == "16 bytes after the closing magic"


def test_columns_are_numpy_arrays_with_none_as_nan(tmp_path):
    path = tmp_path / "a.mcap"
    write_log(path, n=6)
    cols = open_log(path).columns("/sample")
    np.testing.assert_array_equal(cols["mono_us"], 5_000_000 + 10_000 * np.arange(6))
    np.testing.assert_array_equal(cols["p_enu_m[0]"], 0.1 * np.arange(6))
    assert np.isnan(cols["leader_p_enu_m[0]"][0]) and cols["leader_p_enu_m[0]"][1] == 0.5
    assert cols["mode"].dtype == object and list(cols["mode"]) == ["a"] * 6


@dataclasses.dataclass(frozen=True)
class Tagged:
    tags: tuple[str, ...]


def test_columns_of_a_list_are_its_items_and_an_empty_list_has_none(tmp_path):
    path = tmp_path / "a.mcap"
    with LogWriter(path, LogHeader("uav2"), anchor=ANCHOR, fsync=False) as w:
        ch = w.channel("/tagged", Tagged)
        ch.write(5_000_000, Tagged(()))
        ch.write(5_010_000, Tagged(("a", "b")))
    cols = open_log(path).columns("/tagged")
    assert set(cols) == {"log_time_us", "mono_us", "tags[0]", "tags[1]"}
    assert list(cols["tags[0]"]) == [None, "a"]


def test_standard_mcap_reader_opens_finished_log_with_schemas(tmp_path):
    path = tmp_path / "a.mcap"
    write_log(path)
    with path.open("rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "coop-fc"
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == 330
        names = {m.name for m in reader.iter_metadata()}
        assert {"coop_fc.header", "coop_fc.config"} <= names
        schema, channel, message = next(iter(reader.iter_messages(topics=["/sample"])))
    assert schema is not None
    assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
    assert json.loads(schema.data)["properties"]["p_enu_m"]["minItems"] == 3
    assert json.loads(message.data)["p_enu_m"] == [0.0, -0.0, 1.0]


def test_nothing_enqueued_is_lost_at_close(tmp_path):
    path = tmp_path / "burst.mcap"
    w = LogWriter(path, LogHeader("uav1"), fsync=False)
    ch = w.channel("/sample", Sample)
    for i in range(20_000):
        ch.write(i, Sample(float(i), (0.0, 0.0, 0.0), None, "x"))
    stats = w.close()
    assert stats.messages == 20_000 and stats.errors == 0
    ts = [s.t_s for _, s in open_log(path).decoded("/sample", Sample)]
    assert ts == [float(i) for i in range(20_000)]


def test_chunks_end_at_the_flushes_not_at_the_records(tmp_path):
    """A flush interval's worth of a 500 Hz companion (~0.55 MiB here) stays one chunk: it is
    ended by the flush, not by whichever record would fill a smaller bound."""
    path = tmp_path / "chunks.mcap"
    w = LogWriter(path, LogHeader("uav1"), fsync=False, flush_interval_s=60.0)
    ch = w.channel("/sample", Sample)
    for i in range(6_000):  # ~100 bytes of JSON each
        ch.write(i, Sample(float(i), (0.1 * i, -0.2 * i, 1.0), (1.0, 2.0, 3.0), "active"))
    w.close()
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    chunks = summary.chunk_indexes
    assert len(chunks) == 1 and chunks[0].uncompressed_size > 512 * 1024


def renew_pause(w: LogWriter, for_s: float) -> None:
    """Renew the writer's pause as a control loop renews it, for `for_s`."""
    end = time.monotonic() + for_s
    while time.monotonic() < end:
        w.pause_in(0.0, 0.05)
        time.sleep(0.005)


def drained(w: LogWriter, within_s: float) -> int:
    """Wait, at most `within_s`, for the writer's thread to write what is enqueued: what is left."""
    end = time.monotonic() + within_s
    while w.backlog and time.monotonic() < end:
        time.sleep(0.005)
    return w.backlog


def test_a_pause_holds_records_back_and_loses_none(tmp_path):
    w = LogWriter(tmp_path / "pause.mcap", LogHeader("uav1"), fsync=False)
    ch = w.channel("/sample", Sample)
    assert drained(w, 2.0) == 0  # the channel's declaration, written by the thread
    w.pause_in(0.0, 0.05)
    ch.write(0, Sample(0.0, (0.0, 0.0, 0.0), None, "x"))
    renew_pause(w, 0.05)  # the thread finds the record at its 20 ms poll and waits
    for i in range(1, 10):
        ch.write(i, Sample(float(i), (0.0, 0.0, 0.0), None, "x"))
    renew_pause(w, 0.2)
    assert w.backlog == 10
    assert drained(w, 2.0) == 0  # written once the pauses stop, before close
    stats = w.close()
    assert stats.messages == 10
    assert stats.max_backlog == 10  # what piled up during the pause, counted once it ends


def hold_writer(w: LogWriter, monkeypatch: pytest.MonkeyPatch) -> threading.Event:
    """Keep the writer thread on the next record it writes until the returned event is set."""
    gate = threading.Event()
    write = w._write

    def held(*args: typing.Any) -> None:
        gate.wait(5.0)
        write(*args)

    monkeypatch.setattr(w, "_write", held)
    return gate


def test_a_backlog_is_measured_as_it_builds_and_holds_no_flush_back(tmp_path, monkeypatch):
    w = LogWriter(tmp_path / "backlog.mcap", LogHeader("uav1"), fsync=False,
                  flush_interval_s=0.01)
    ch = w.channel("/sample", Sample)
    gate = hold_writer(w, monkeypatch)
    flush = w._flush
    backlog_at_flush = []
    monkeypatch.setattr(w, "_flush", lambda: (backlog_at_flush.append(w.backlog), flush()))
    ch.write(0, Sample(0.0, (0.0, 0.0, 0.0), None, "x"))
    assert drained(w, 2.0) == 0  # the thread holds the first record
    for i in range(1, 501):
        ch.write(i, Sample(float(i), (0.0, 0.0, 0.0), None, "x"))
    time.sleep(0.02)  # past the flush interval
    gate.set()
    stats = w.close()
    assert stats.max_backlog == 500 and stats.messages == 501
    assert max(backlog_at_flush) == 500  # flushed once the held record was written


def test_a_full_queue_drops_records_and_counts_them(tmp_path, monkeypatch):
    path = tmp_path / "full.mcap"
    w = LogWriter(path, LogHeader("uav1"), fsync=False, queue_limit=100)
    ch = w.channel("/sample", Sample)
    gate = hold_writer(w, monkeypatch)
    for i in range(151):  # the first is held by the thread, 100 wait, 50 find the queue full
        ch.write(i, Sample(float(i), (0.0, 0.0, 0.0), None, "x"))
        while i == 0 and w.backlog:
            time.sleep(0.005)
    assert w.error == "queue full (100 records): records dropped"
    gate.set()
    with pytest.raises(LogWriterError, match=r": 50 record\(s\) dropped at a full queue \(queue"):
        w.close()
    log = open_log(path)
    assert log.writer_stats == {"messages": "101", "max_backlog": "100", "errors": "0",
                                "dropped": "50"}
    assert [s.t_s for _, s in log.decoded("/sample", Sample)] == [float(i) for i in range(101)]


@pytest.mark.parametrize("duration_s", [0.0, -0.001, 0.051, math.nan])
def test_pause_duration_out_of_range_is_refused(tmp_path, duration_s):
    with LogWriter(tmp_path / "p.mcap", LogHeader("uav1"), fsync=False) as w, pytest.raises(
        ValueError, match=r"pause duration must be in \(0, 0.05\] s"
    ):
        w.pause_in(0.0, duration_s)


def test_misuse_fails_loudly(tmp_path):
    w = LogWriter(tmp_path / "m.mcap", LogHeader("uav1"), fsync=False)
    ch = w.channel("/sample", Sample)
    with pytest.raises(TypeError, match="/sample: expected Sample, got MavlinkFrame"):
        ch.write(0, MavlinkFrame("rx", b""))
    with pytest.raises(ValueError, match="already carries Sample"):
        w.channel("/sample", MavlinkFrame)
    w.close()
    with pytest.raises(RuntimeError, match="closed"):
        ch.write(0, Sample(0.0, (0.0, 0.0, 0.0), None, "x"))


def test_reader_rejects_other_files(tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    with pytest.raises(LogFormatError, match="not an MCAP file"):
        open_log(junk)
    with pytest.raises(LogFormatError, match="no such file"):
        open_log(tmp_path / "missing.mcap")
    path = tmp_path / "a.mcap"
    write_log(path, n=3)
    with pytest.raises(LogFormatError, match=r"no channel '/nope' \(channels: /mavlink, /sample"):
        open_log(path).topic_records("/nope")

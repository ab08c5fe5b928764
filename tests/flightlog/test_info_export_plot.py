"""`log info`, `log export` and `log plot` on companion-style logs and the SITL truth log."""

from __future__ import annotations

import collections
import csv
import dataclasses
import itertools
import json
import math
import re
import typing
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink import mavutil

from coop_fc.cli import main
from coop_fc.core import frames, quat
from coop_fc.core.thrust_model import ThrustModel, normalized_to_thrust_n, thrust_n_to_normalized
from coop_fc.flightlog import info, mavlink_traffic, plot
from coop_fc.flightlog.info import summarize
from coop_fc.flightlog.reader import open_log
from tests.flightlog.flights import circle_flight, write_tlog
from tests.flightlog.synthetic import tick_charge_pct, write_agent_log, write_hover_log


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("logs")
    return (write_agent_log(d / "leader.mcap", "leader"),
            write_agent_log(d / "follower.mcap", "follower"))


def test_info_reports_rates_dropouts_and_transitions(logs, capsys):
    s = summarize(open_log(logs[0]))
    assert s.vehicle_id == "leader" and s.setpoint_rate_hz == pytest.approx(100.0)
    assert s.duration_s == pytest.approx(3.99)
    (stale,) = s.mocap_stale  # the leader's 0.3 s mocap dropout at 2.5 s
    assert stale.start_s == pytest.approx(2.5) and stale.length_s == pytest.approx(0.3)
    assert [(e.t_s, e.state) for e in s.events] == [
        (pytest.approx(2.5), "damping_only"), (pytest.approx(2.8), "nominal")]
    thrust = next(x for x in s.signals if x.name == "out.thrust_norm")
    assert 0.0 < thrust.minimum <= thrust.maximum <= 1.0
    assert main(["log", "info", str(logs[1])]) == 0
    text = capsys.readouterr().out
    assert "/tick/outputs" in text and "failsafe -> damping_only" in text


def test_info_measures_the_link_load_per_direction_and_message(logs, capsys):
    from pymavlink.dialects.v20 import common as mavlink

    link = summarize(open_log(logs[0])).link
    assert link is not None
    # 200 ATTITUDE_QUATERNION received, one every 20 ms from t = 0 to 3.98 s; nothing sent.
    (row,) = link.by_message
    assert (row.direction, row.name, row.count) == ("rx", "ATTITUDE_QUATERNION", 200)
    assert link.span_s == pytest.approx(3.98)
    assert row.rate_hz == pytest.approx(200 / 3.98)
    frame = mavlink.MAVLink_attitude_quaternion_message(0, 1.0, 0.0, 0.0, 0.0, 0.01, -0.02, 0.03,
                                                        [0.0] * 4).pack(mavlink.MAVLink(None))
    assert link.rx_bytes_per_s == pytest.approx(200 * len(frame) / 3.98)
    assert link.tx_bytes_per_s == 0.0
    assert main(["log", "info", str(logs[0])]) == 0
    out = capsys.readouterr().out
    assert "link       MAVLink over 4.0 s: tx 0.00 kB/s, rx " in out
    assert "rx   ATTITUDE_QUATERNION                200       50.3" in out


def _counting_decodes(monkeypatch: pytest.MonkeyPatch) -> list[object]:
    """The raw channel's records decoded from now on, one entry each."""
    decoded: list[object] = []
    datagrams = mavlink_traffic.datagrams

    def counted(of):
        for datagram in datagrams(of):
            decoded.append(datagram)
            yield datagram

    monkeypatch.setattr(mavlink_traffic, "datagrams", counted)
    return decoded


@pytest.mark.parametrize("backend", ["pymavlink", "mavsdk"])
def test_info_decodes_the_raw_channel_once_for_the_link_load_and_the_battery(
        tmp_path, monkeypatch, backend):
    # once: it was three times (for the load, to tell the backend, for the battery)
    log = open_log(write_agent_log(tmp_path / "leader.mcap", "leader", battery=True,
                                   backend=backend, other_senders=True))
    decoded = _counting_decodes(monkeypatch)
    s = summarize(log)
    assert len(decoded) == log.channels["/mavlink"].count
    assert s.battery is not None and s.battery[0].remaining_pct == 90


def test_info_gives_the_link_load_and_the_battery_each_pass_of_its_own_gave(tmp_path):
    # the figures of one pass, against those of a pass over the messages for the load and one
    # for the battery
    log = open_log(write_agent_log(tmp_path / "leader.mcap", "leader", battery=True,
                                   other_senders=True))
    s = summarize(log)
    assert s.link is not None and s.battery is not None
    counts: dict[tuple[str, str], list[int]] = {}
    stamps = []
    for t_us, way, msg in mavlink_traffic.messages(log):
        stamps.append(t_us)
        entry = counts.setdefault((way, msg.get_type()), [0, 0])
        entry[0] += 1
        entry[1] += len(msg.get_msgbuf())
    span_s = (stamps[-1] - stamps[0]) * 1e-6
    assert s.link.span_s == pytest.approx(span_s)
    # every sender's SYS_STATUS is load on the link, the autopilot's alone the battery
    assert counts[("rx", "SYS_STATUS")][0] == 3 * 8
    assert {(m.direction, m.name): m.count for m in s.link.by_message} == {
        key: n for key, (n, _) in counts.items()}
    assert {(m.direction, m.name): m.bytes_per_s * span_s for m in s.link.by_message} == (
        pytest.approx({key: size for key, (_, size) in counts.items()}))
    assert s.link.rx_bytes_per_s * span_s == pytest.approx(sum(b for _, b in counts.values()))
    known = [mavlink_traffic.battery(msg.to_dict()) for _, _, msg in mavlink_traffic.messages(
        log, "rx") if msg.get_type() == "SYS_STATUS" and (msg.get_srcSystem(),
                                                          msg.get_srcComponent()) == (1, 1)]
    known = [b for b in known if b.remaining_pct is not None]
    assert s.battery == (known[0], known[-1])
    assert (known[0].remaining_pct, known[-1].voltage_v) == (90, 15.2)


def test_info_gives_a_signal_that_reads_zero_no_sign(logs):
    # a force component exactly -0.0 (the codec keeps its sign) read "-0" as the range's end
    s = dataclasses.replace(summarize(open_log(logs[0])), signals=(
        info.SignalRange("out.force_enu_n[1]", -0.0, 2.5e-7), info.SignalRange("x", -1e-9, 0.0)))
    assert info.format_summary(s).splitlines()[-2:] == [
        f"           {'out.force_enu_n[1]':<40} {'0':>12} {'2.5e-07':>12}",
        f"           {'x':<40} {'-1e-09':>12} {'0':>12}",
    ]


def _heartbeat_frame() -> bytes:
    from pymavlink.dialects.v20 import common as mavlink

    return bytes(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(mavlink.MAVLink(None)))


def test_info_gives_no_rate_for_a_burst_or_a_log_a_few_ms_long(tmp_path, capsys):
    # A companion that refused at once: records of a stream a burst (once "11 3584.2 Hz"), a
    # last one 10 s later, and MAVLink for 4 ms; beside a 100 Hz channel that lasts 1.5 s.
    from coop_fc.flightlog.records import TOPIC_MAVLINK, LogEvent, MavlinkFrame
    from coop_fc.flightlog.writer import LogHeader, LogWriter

    frame = _heartbeat_frame()
    path = tmp_path / "refused.mcap"
    with LogWriter(path, LogHeader(vehicle_id="leader"), fsync=False) as w:
        status = w.channel("/status", LogEvent)
        for k in range(10):
            status.write(280 * k, LogEvent("note", f"line {k}"))
        status.write(10_000_000, LogEvent("lifecycle", "preflight → refused: no heartbeat",
                                          "refused"))
        raw = w.channel(TOPIC_MAVLINK, MavlinkFrame)
        for k in range(5):
            raw.write(1000 * k, MavlinkFrame("rx", frame))
        tick = w.channel("/tick", LogEvent)
        for k in range(151):
            tick.write(10_000 * k, LogEvent("tick", ""))
    s = summarize(open_log(path))
    rates = {c.topic: c.rate_hz for c in s.channels}
    assert rates == {"/status": None, TOPIC_MAVLINK: None, "/tick": pytest.approx(100.0)}
    assert s.setpoint_rate_hz is None  # no /tick/outputs at all
    assert main(["log", "info", str(path)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert not any(ln.startswith("setpoints") for ln in out)  # of a log without setpoints
    # 10 intervals over 10 s: the mean is a rate even where the median is a burst's.
    assert f"           {'/status':<24} {11:>6} {'–':>10} {1.0:>10.1f} {9.997:>11.3f}" in out
    assert "link       MAVLink over 0.004 s: too short for rates" in out
    assert f"           rx   {'HEARTBEAT':<30} {5:>7} {'–':>10} {'–':>8}" in out


def test_info_counts_a_channel_of_events_without_a_rate(tmp_path, capsys):
    # once "/truth/phase 4 0.1 0.1 11.340" of a sim's truth log: four mission phases are no
    # stream of 0.1 Hz; and "/events 11 – 1.0 9.997" of a refused companion's events
    from coop_fc.flightlog.records import TOPIC_COMMAND, TOPIC_EVENTS, LogEvent
    from coop_fc.flightlog.writer import LogHeader, LogWriter

    assert TOPIC_COMMAND in info.EVENT_CHANNELS  # the companion's, named as it writes it
    truth = tmp_path / "truth.mcap"
    write_truth(truth, phases=True)
    assert main(["log", "info", str(truth)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert f"           {'/truth/phase':<24} {4:>6}   events, no rate" in out
    assert f"           {'/truth/load':<24} {200:>6} {50.0:>10.1f} {50.0:>10.1f} {0.02:>11.3f}" \
        in out  # a stream beside it keeps its rates
    (phase,) = (c for c in summarize(open_log(truth)).channels if c.topic == "/truth/phase")
    assert (phase.events, phase.rate_hz, phase.mean_hz) == (True, None, None)
    path = tmp_path / "refused.mcap"
    with LogWriter(path, LogHeader(vehicle_id="leader"), fsync=False) as w:
        events = w.channel(TOPIC_EVENTS, LogEvent)
        for k in range(11):
            events.write(1_000_000 * k, LogEvent("note", f"line {k}"))
    assert main(["log", "info", str(path)]) == 0
    assert f"           {TOPIC_EVENTS:<24} {11:>6}   events, no rate" in (
        capsys.readouterr().out.splitlines())


def test_info_gives_the_mean_rate_of_a_channel_of_interleaved_bursts(tmp_path, capsys):
    # The raw MAVLink channel interleaves every message both ways: three frames 0.1 ms apart
    # every 10 ms for 2 s (a setpoint out, two telemetry messages in) are 300 frames a second,
    # where 1 / the median interval would read 10 kHz.
    from coop_fc.flightlog.records import TOPIC_MAVLINK, MavlinkFrame
    from coop_fc.flightlog.writer import LogHeader, LogWriter

    path = tmp_path / "bursts.mcap"
    with LogWriter(path, LogHeader(vehicle_id="leader"), fsync=False) as w:
        raw = w.channel(TOPIC_MAVLINK, MavlinkFrame)
        for k, j in itertools.product(range(201), range(3)):
            raw.write(10_000 * k + 100 * j, MavlinkFrame("rx", _heartbeat_frame()))
    (row,) = summarize(open_log(path)).channels
    assert row.mean_hz == pytest.approx(602 / 2.0002)
    assert main(["log", "info", str(path)]) == 0
    assert f"           {TOPIC_MAVLINK:<24} {603:>6} {'–':>10} {301.0:>10.1f} " in (
        capsys.readouterr().out)


def test_info_reports_the_mocap_latency_the_companion_saw(tmp_path, capsys):
    """The server's figure and the pose's age at the tick, from the companion's tick records
    (a lab's Motive at 150 ms latency once flew with no word of it anywhere but the CSV)."""
    from coop_fc.app.records import TickRecord
    from coop_fc.flightlog.records import TOPIC_TICK
    from coop_fc.flightlog.writer import LogHeader, LogWriter

    path = tmp_path / "slow-mocap.mcap"
    with LogWriter(path, LogHeader(vehicle_id="leader"), fsync=False) as w:
        ticks = w.channel(TOPIC_TICK, TickRecord)
        for k in range(100):
            seen = k >= 2  # no pose in the first two ticks
            ticks.write(10_000 * k, TickRecord(
                phase="active", control="fly", vertical="mission", health="ok", failsafe="",
                own_mocap_enu_m=(0.0, 0.0, 1.0) if seen else None,
                own_mocap_age_s=(0.002 + 0.0001 * (k % 10)) if seen else None,
                mocap_server_latency_s=0.150 if seen else None, velocity_source="mocap",
                heartbeat_age_s=0.1, armed=True, custom_mode=6 << 16,
                autopilot_velocity_enu_mps=(0.0, 0.0, 0.0), sent=True,
                q_enu_flu=(1.0, 0.0, 0.0, 0.0), thrust=0.5, compute_us=20.0,
                timesync_offset_ns=None, timesync_rtt_ns=None, timesync_converged=False))
    lat = summarize(open_log(path)).mocap_latency
    assert lat is not None
    assert (lat.server_median_ms, lat.server_max_ms) == (pytest.approx(150.0), pytest.approx(150.0))
    assert (lat.age_median_ms, lat.age_p99_ms) == (pytest.approx(2.5), pytest.approx(2.9))
    assert main(["log", "info", str(path)]) == 0
    assert ("latency    own pose server (mid-exposure → sent) median 150.0 ms, max 150.0 ms; age "
            "at the tick (received → tick) median 2.5 ms, p99 2.9 ms"
            ) in capsys.readouterr().out.splitlines()


def test_the_vision_delay_of_a_server_that_reports_no_latency_is_the_age_alone(tmp_path, capsys):
    """A server without high-resolution stamps (or its clock not yet measured): the figure is
    the pose's age at forwarding, and the line says the server's own latency is to be added."""
    from coop_fc.app.records import TickRecord
    from coop_fc.flightlog.records import TOPIC_TICK
    from coop_fc.flightlog.writer import LogHeader, LogWriter

    path = tmp_path / "unstamped-mocap.mcap"
    with LogWriter(path, LogHeader(vehicle_id="leader"), fsync=False) as w:
        ticks = w.channel(TOPIC_TICK, TickRecord)
        for k in range(100):
            ticks.write(10_000 * k, TickRecord(
                phase="active", control="fly", vertical="mission", health="ok", failsafe="",
                own_mocap_enu_m=(0.0, 0.0, 1.0), own_mocap_age_s=0.003 + 0.0002 * (k % 10),
                mocap_server_latency_s=None, velocity_source="mocap", heartbeat_age_s=0.1,
                armed=True, custom_mode=6 << 16, autopilot_velocity_enu_mps=(0.0, 0.0, 0.0),
                sent=True, q_enu_flu=(1.0, 0.0, 0.0, 0.0), thrust=0.5, compute_us=20.0,
                timesync_offset_ns=None, timesync_rtt_ns=None, timesync_converged=False))
    delay = summarize(open_log(path)).vision_delay
    assert delay is not None and not delay.server_included
    assert delay.delay_ms == pytest.approx(3.9)
    assert main(["log", "info", str(path)]) == 0
    assert ("vision     delay ~4 ms measured (pose age at forwarding; the server reported no "
            "latency: add its own, median over 100 ticks): set EKF2_EV_DELAY ≈ 4"
            ) in capsys.readouterr().out.splitlines()


@pytest.mark.parametrize("vehicle_max_thrust_n", [36.0, 44.0])
def test_info_says_which_thrust_model_the_flights_steady_hover_fits(tmp_path, capsys,
                                                                   vehicle_max_thrust_n):
    # flown with a 40 N model (quadratic factor 0.3) that over- or understates the vehicle: it
    # hovers off its reference, and only the hover's thrust tells
    log = write_hover_log(tmp_path / "leader.mcap", vehicle_max_thrust_n=vehicle_max_thrust_n)
    params = open_log(log).payloads("/agent/params")[0]
    model = ThrustModel(**params["thrust_model"])
    law = params["force_law"]
    weight = (law["mass_kg"] + law["load_share_kg"]) * law["gravity_m_s2"]
    assert main(["log", "info", str(log)]) == 0
    (line,) = (ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("hover "))
    found = re.fullmatch(
        r"hover      (0\.\d\d) of full thrust over (\d+\.\d) s of steady hover holding "
        r"\(m \+ w\) g = (\d+\.\d\d) N, the model's hover (0\.\d\d) "
        r"\(vehicle\.thrust_model\.max_thrust_n 40 N, quadratic_factor 0\.3\); the hover fits "
        r"max_thrust_n ≈ (\d+\.\d) N \(quadratic_factor kept\)", line)
    assert found is not None, line
    thrust, seconds, held, model_hover, fitted = map(float, found.groups())
    assert fitted == pytest.approx(vehicle_max_thrust_n, rel=0.005)
    assert held == pytest.approx(weight, abs=0.005)
    assert model_hover == pytest.approx(thrust_n_to_normalized(weight, model), abs=0.005)
    # the vehicle's true thrust at the command flown is its weight
    true_model = ThrustModel(vehicle_max_thrust_n, model.quadratic_factor)
    assert normalized_to_thrust_n(thrust, true_model) == pytest.approx(weight, rel=0.01)
    assert 6.0 < seconds <= 9.0  # within the 9 s of the active phase


def test_info_of_a_log_cut_after_a_ticks_inputs_still_gives_its_hover(tmp_path):
    log = open_log(write_hover_log(tmp_path / "leader.mcap", vehicle_max_thrust_n=36.0,
                                   cut_after_inputs=True))
    assert len(log.topic_records("/tick/inputs")) == len(log.topic_records("/tick/outputs")) + 1
    fit = summarize(log).hover
    assert fit is not None and fit.fitted_max_thrust_n == pytest.approx(36.0, rel=0.005)


def test_info_decodes_each_tick_record_once(tmp_path, monkeypatch):
    """The battery, hover, latency and vision lines all read the tick records, most of a
    companion log's payloads after the raw MAVLink: they are decoded once for all of them."""
    from coop_fc.flightlog import codec
    from coop_fc.flightlog.records import TOPIC_TICK

    log = open_log(write_hover_log(tmp_path / "leader.mcap", vehicle_max_thrust_n=36.0))
    ticks = {r.data for r in log.topic_records(TOPIC_TICK)}
    assert len(ticks) == log.channels[TOPIC_TICK].count  # each tick's payload its own
    decoded: collections.Counter[bytes] = collections.Counter()
    flattened: list[str] = []
    loads, columns = codec.loads, log.columns

    def counted_loads(payload):
        decoded.update([payload] if payload in ticks else [])
        return loads(payload)

    def counted_columns(topic):
        flattened.append(topic)
        return columns(topic)

    monkeypatch.setattr(codec, "loads", counted_loads)
    monkeypatch.setattr(log, "columns", counted_columns)
    s = summarize(log)
    assert None not in (s.battery, s.hover, s.mocap_latency, s.vision_delay)
    assert TOPIC_TICK not in flattened
    assert set(decoded[t] for t in ticks) == {1}


def test_info_of_a_companion_log_without_a_steady_hover_says_so(tmp_path, capsys):
    from coop_fc.app.records import TickRecord

    log = write_agent_log(tmp_path / "leader.mcap", "leader", ticks=TickRecord)  # climbing, moving
    assert main(["log", "info", str(log)]) == 0
    assert ("hover      no steady hover in the active phase (speed ≤ 0.1 m/s, acceleration ≤ "
            "0.2 m/s², tilt ≤ 3° for 2 s)") in capsys.readouterr().out.splitlines()


@pytest.mark.parametrize("clock, run", [("lockstep", "a lockstep run (coop-fc sim)"),
                                        ("simulated", "the real-time SITL process (coop-fc sitl)")])
def test_info_of_a_truth_log_says_what_it_is_and_only_what_it_holds(tmp_path, capsys, clock, run):
    # once "setpoints  –", "gaps 0", "mocap 0 stale stretch(es)" and "events 0" of the
    # simulator's log, which has no tick channel, no events, and vehicle "sitl (sitl-truth)"
    truth = tmp_path / "truth.mcap"
    write_truth(truth, clock=clock)
    assert main(["log", "info", str(truth)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[1] == (f"kind       SITL ground truth of {run}: the simulated vehicles, load "
                        "and cables, in simulated time")
    assert [ln.split()[0] for ln in lines if not ln.startswith(" ")] == [
        "log", "kind", "revision", "start", "channels"]
    assert not any("/tick" in ln for ln in lines)


def test_info_of_a_companion_log_says_whose_it_is(logs, capsys):
    assert main(["log", "info", str(logs[1])]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[1:3] == ["kind       companion flight log of vehicle 'follower'",
                          "revision   coop-fc test"]
    assert [ln.split()[0] for ln in lines if not ln.startswith(" ")] == [
        "log", "kind", "revision", "start", "setpoints", "channels", "gaps", "mocap", "events",
        "link", "signals"]


def test_export_writes_exact_csv_tlog_and_metadata(logs, tmp_path):
    out = tmp_path / "csv"
    assert main(["log", "export", str(logs[0]), "--out", str(out)]) == 0
    rows = list(csv.DictReader((out / "tick_outputs.csv").open()))
    logged = open_log(logs[0]).payloads("/tick/outputs")
    assert len(rows) == 400
    assert float(rows[57]["q_enu_flu[1]"]) == logged[57]["q_enu_flu"][1]  # repr: exact
    assert rows[57]["t_s"] == repr(0.57)
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["header"]["vehicle_id"] == "leader"
    assert (meta["truncated"], meta["truncation"]) == (False, None)  # a closed log: whole
    assert meta["channels"]["/tick/inputs"]["schema"]["title"] == "TickInputs"
    # The raw traffic opens with pymavlink's tlog reader, stamps on the shared time base.
    mlog = mavutil.mavlink_connection(str(out / "mavlink.tlog"))
    msgs = []
    while (m := mlog.recv_match(type="ATTITUDE_QUATERNION")) is not None:
        msgs.append(m)
    assert len(msgs) == 200
    start_us = open_log(logs[0]).start_us
    assert start_us is not None
    assert msgs[1]._timestamp == pytest.approx(start_us * 1e-6 + 0.02)
    q_ned_frd = frames.q_enu_flu_to_ned_frd(tuple(logged[2]["q_enu_flu"]))
    got = (msgs[1].q1, msgs[1].q2, msgs[1].q3, msgs[1].q4)
    assert got == pytest.approx(q_ned_frd, abs=1e-7)  # float32 on the wire


def test_export_metadata_keeps_the_types_the_header_was_written_with(tmp_path):
    # once every header and writer-stats value a string: "schema_version": "2",
    # "anchor_wall_us": "1765000000000000", "messages": "3"
    import socket

    from coop_fc import __version__
    from coop_fc.flightlog.records import TOPIC_EVENTS, LogEvent
    from coop_fc.flightlog.writer import (
        HEADER_TYPES,
        SCHEMA_VERSION,
        LogHeader,
        LogWriter,
        TimeAnchor,
        WriterStats,
    )
    from tests.flightlog.synthetic import ANCHOR_WALL_US

    config = {"bus": {"team": "lab-a"}, "control": {"rate_hz": 100.0, "enabled": True}}
    path = tmp_path / "7.mcap"  # a vehicle and a revision that read as numbers stay strings
    with LogWriter(path, LogHeader("7", config=config, git_revision="1234567"),
                   anchor=TimeAnchor(ANCHOR_WALL_US, 5), fsync=False) as w:
        events = w.channel(TOPIC_EVENTS, LogEvent)
        for k in range(3):
            events.write(k, LogEvent("note", f"line {k}"))
    out = tmp_path / "export"
    assert main(["log", "export", str(path), "--out", str(out)]) == 0
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["header"] == {
        "schema_version": SCHEMA_VERSION, "role": "companion", "vehicle_id": "7",
        "git_revision": "1234567", "coop_fc_version": __version__, "clock": "monotonic",
        "anchor_wall_us": ANCHOR_WALL_US, "anchor_mono_us": 5, "hostname": socket.gethostname(),
    }
    assert set(HEADER_TYPES) == set(open_log(path).header)  # every entry the writer writes
    assert meta["config"] == config  # its tables objects, its numbers and booleans theirs
    stats = meta["writer_stats"]
    assert list(stats) == [f.name for f in dataclasses.fields(WriterStats)]
    assert (stats["messages"], stats["errors"], stats["dropped"]) == (3, 0, 0)
    assert type(stats["max_backlog"]) is int
    # an entry that does not read as its type, or that the writer does not write: as it is
    from coop_fc.flightlog.writer import HEADER_METADATA, metadata_values

    assert metadata_values(HEADER_METADATA, {"schema_version": "two", "extra": "3"}) == {
        "schema_version": "two", "extra": "3"}


def write_truth(path, *, cut_mid_step=False, clock="lockstep", phases=False):
    """A lockstep truth log of 200 steps; `cut_mid_step`: the vehicles' records of a 201st
    step, as in a log cut between the records of one step; `clock` as its header names it
    ("simulated": the real-time SITL process's); `phases`: four mission phases on
    `/truth/phase`, each where it begins, as `sitl.truth_log.write_truth_log` writes them."""
    from coop_fc.flightlog.writer import LogHeader, LogWriter, TimeAnchor
    from sitl.truth_log import CablesTruth, LoadTruth, PhaseTruth, VehicleTruth
    from tests.flightlog.synthetic import ANCHOR_WALL_US, positions

    header = LogHeader("sitl", role="sitl-truth", clock=clock)
    with LogWriter(path, header, anchor=TimeAnchor(ANCHOR_WALL_US, 0), fsync=False) as w:
        chans = [w.channel(f"/truth/vehicle/{n}", VehicleTruth) for n in ("leader", "follower")]
        load = w.channel("/truth/load", LoadTruth)
        cables = w.channel("/truth/cables", CablesTruth)
        phase = w.channel("/truth/phase", PhaseTruth) if phases else None
        for k in range(0, 402 if cut_mid_step else 400, 2):
            if phase is not None and k % 100 == 0:
                phase.write(k * 10_000, PhaseTruth(("takeoff", "hold", "goto", "land")[k // 100]))
            t_us = k * 10_000
            for ch, p in zip(chans, positions(t_us * 1e-6), strict=True):
                ch.write(t_us, VehicleTruth("x", p, (0.0, 0.0, 0.0), 0.0, p, 0.5, ()))
            if k == 400:
                break
            load.write(t_us, LoadTruth((0.0, 0.5, 0.3), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0),
                                       False))
            cables.write(t_us, CablesTruth((4.2, 4.3), (False, False)))


def test_export_without_a_folder_writes_beside_the_log(logs, tmp_path, capsys):
    # README's `coop-fc log export LOG`: once refused for want of --csv DIR
    log = tmp_path / "leader.mcap"
    log.write_bytes(logs[0].read_bytes())
    assert main(["log", "export", str(log)]) == 0
    out = tmp_path / "leader.export"
    names = {p.name for p in out.iterdir()}
    assert {"tick_outputs.csv", "mavlink.tlog", "metadata.json"} <= names
    assert capsys.readouterr().out.splitlines()[-1] == str(out / "metadata.json")


_LEADER_EXPORT = ["agent_params.csv", "controller_state.csv", "events.csv", "mavlink.csv",
                  "tick_inputs.csv", "tick_outputs.csv", "mavlink.tlog", "metadata.json"]
"""The files `log export` writes of the leader's log, in the order an earlier export names them."""


def test_export_into_a_folder_of_an_earlier_export_is_refused_naming_its_files(logs, tmp_path,
                                                                              capsys):
    # once written beside them: the leader's mavlink.tlog and tick CSVs were left with the
    # truth log's CSVs, as if of the same log
    truth = tmp_path / "truth.mcap"
    write_truth(truth)
    out = tmp_path / "export"
    before = _earlier_run(["log", "export", str(logs[0])], out, ("notes.txt", "other.csv"),
                          capsys)
    for log in (truth, logs[0]):  # another log's export, and the same log's again
        assert main(["log", "export", str(log), "--out", str(out)]) == 2
        assert capsys.readouterr() == ("", (
            f"coop-fc log export: {out} holds files of an earlier export "
            f"({', '.join(_LEADER_EXPORT)}): beside them, which file is of which log could not "
            "be told; give --overwrite to replace them, or another --out folder\n"))
        assert _folder_files(out) == before  # nothing written, nothing removed
    # and beside the log, where an export goes without --out
    log = tmp_path / "leader.mcap"
    log.write_bytes(logs[0].read_bytes())
    assert main(["log", "export", str(log)]) == 0
    capsys.readouterr()
    assert main(["log", "export", str(log)]) == 2
    assert capsys.readouterr().err.startswith(
        f"coop-fc log export: {tmp_path / 'leader.export'} holds files of an earlier export (")


def test_export_with_overwrite_replaces_the_earlier_exports_files_only(logs, tmp_path, capsys):
    truth = tmp_path / "truth.mcap"
    write_truth(truth)
    out = tmp_path / "export"
    earlier = _earlier_run(["log", "export", str(logs[0])], out, ("notes.txt", "other.csv"),
                          capsys)
    assert main(["log", "export", str(truth), "--out", str(out), "--overwrite"]) == 0
    std = capsys.readouterr()
    exported = ["truth_cables.csv", "truth_load.csv", "truth_vehicle_follower.csv",
                "truth_vehicle_leader.csv", "metadata.json"]
    assert std.out.splitlines() == [str(out / name) for name in exported]
    assert std.err.splitlines() == [
        f"coop-fc log export: --overwrite: replaced the earlier export's metadata.json in {out}",
        f"coop-fc log export: --overwrite: removed the earlier export's "
        f"{', '.join(_LEADER_EXPORT[:-1])} from {out}: this export does not write them",
    ]
    now = _folder_files(out)
    assert sorted(now) == sorted([*exported, "notes.txt", "other.csv"])
    assert (now["notes.txt"], now["other.csv"]) == (b"mine", b"mine")
    assert json.loads(now["metadata.json"])["header"]["role"] == "sitl-truth"
    assert now["metadata.json"] != earlier["metadata.json"]
    # Back to the leader's: the truth's CSVs, which its metadata.json names, are removed too.
    assert main(["log", "export", str(logs[0]), "--out", str(out), "--overwrite"]) == 0
    assert capsys.readouterr().err.splitlines()[1] == (
        f"coop-fc log export: --overwrite: removed the earlier export's "
        f"{', '.join(exported[:-1])} from {out}: this export does not write them")
    assert sorted(_folder_files(out)) == sorted([*_LEADER_EXPORT, "notes.txt", "other.csv"])


def test_plot_writes_the_chapter5_figures_for_two_agents_and_the_truth(tmp_path):
    logs = [write_agent_log(tmp_path / f"{agent}.mcap", agent, battery=True)
            for agent in ("leader", "follower")]
    truth = tmp_path / "truth.mcap"
    write_truth(truth)
    out = tmp_path / "fig"
    assert main(["log", "plot", *map(str, logs), str(truth), "--out", str(out)]) == 0
    names = {p.stem for p in out.glob("*.png")}
    assert {"positions", "spacing", "altitudes", "speeds", "attitude", "angular_speed",
            "trajectory_3d", "force", "limits", "battery", "cable_tensions"} == names
    assert set(plot.FIGURES) == names  # every figure drawn is one an earlier plot is found by


def _folder_files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def _earlier_run(argv: list[str], out: Path, mine: tuple[str, ...], capsys) -> dict[str, bytes]:
    """`coop-fc ARGV --out OUT` once, then files of the user's own (`mine`) put beside its
    output: the folder's files, the run's lines read off."""
    assert main([*argv, "--out", str(out)]) == 0
    for name in mine:
        (out / name).write_bytes(b"mine")
    capsys.readouterr()
    return _folder_files(out)


def test_plot_into_a_folder_of_an_earlier_plot_is_refused_naming_its_figures(logs, tmp_path,
                                                                              capsys):
    # once drawn beside them: the truth log's cable_tensions.png of the earlier plot was left
    # with the new figures, as if of the same logs
    truth = tmp_path / "truth.mcap"
    write_truth(truth)
    out = tmp_path / "fig"
    before = _earlier_run(["log", "plot", *map(str, logs), str(truth)], out,
                          ("notes.txt", "photo.png"), capsys)
    assert main(["log", "plot", *map(str, logs), "--out", str(out)]) == 2
    figures = ", ".join(f"{name}.png" for name in plot.FIGURES if name != "battery")
    assert capsys.readouterr() == ("", (
        f"coop-fc log plot: {out} holds figures of an earlier plot ({figures}): beside them, "
        "which figure is of which logs could not be told; give --overwrite to replace them, or "
        "another --out folder\n"))
    assert _folder_files(out) == before  # nothing written, nothing removed


def test_plot_with_overwrite_replaces_the_earlier_plots_figures_only(logs, tmp_path, capsys):
    truth = tmp_path / "truth.mcap"
    write_truth(truth)
    out = tmp_path / "fig"
    earlier = _earlier_run(["log", "plot", *map(str, logs), str(truth)], out,
                          ("notes.txt", "photo.png"), capsys)
    # (--no-align: nothing said of the logs' clocks, which these logs give nothing to align by)
    assert main(["log", "plot", *map(str, logs), "--out", str(out), "--overwrite",
                 "--no-align"]) == 0
    std = capsys.readouterr()
    # no truth log now; these logs' traffic holds no SYS_STATUS, so no battery either time
    drawn = [name for name in plot.FIGURES if name not in ("cable_tensions", "battery")]
    assert std.out.splitlines() == [str(out / f"{name}.png") for name in drawn]
    assert std.err.splitlines() == [
        f"coop-fc log plot: --overwrite: replaced the earlier plot's "
        f"{', '.join(f'{name}.png' for name in drawn)} in {out}",
        f"coop-fc log plot: --overwrite: removed the earlier plot's cable_tensions.png from "
        f"{out}: these logs do not draw them",
    ]
    now = _folder_files(out)
    assert sorted(now) == sorted([*(f"{name}.png" for name in drawn), "notes.txt", "photo.png"])
    assert (now["notes.txt"], now["photo.png"]) == (b"mine", b"mine")
    assert now["spacing.png"] != earlier["spacing.png"]  # drawn again, without the truth's pair


def test_plot_into_a_folder_of_other_files_draws_beside_them(logs, tmp_path, capsys):
    out = tmp_path / "fig"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    (out / "photo.png").write_bytes(b"mine")
    assert main(["log", "plot", *map(str, logs), "--out", str(out), "--no-align"]) == 0
    assert capsys.readouterr().err == ""
    assert (out / "positions.png").is_file() and (out / "photo.png").read_bytes() == b"mine"


def test_plot_of_logs_of_other_flights_warns_and_still_draws(tmp_path, capsys, monkeypatch):
    # once drawn on one axis without a word: a follower of another team, flown 5 min later
    import matplotlib.figure

    from coop_fc.app.records import TickRecord
    from tests.flightlog.synthetic import ANCHOR_WALL_US, MOCAP_FRAME_0

    leader = write_agent_log(tmp_path / "leader.mcap", "leader", team="lab-a", ticks=TickRecord)
    # its mocap frames are another flight's too: nothing to align it by
    follower = write_agent_log(tmp_path / "follower.mcap", "follower", team="lab-b",
                               start_wall_us=ANCHOR_WALL_US + 300_000_000, ticks=TickRecord,
                               mocap_frame_0=MOCAP_FRAME_0 + 300 * 100)
    titles: list[str] = []
    real = matplotlib.figure.Figure.savefig

    def saving(fig, *args, **kwargs):
        titles.append(fig.get_suptitle())
        return real(fig, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", saving)
    out = tmp_path / "fig"
    assert main(["log", "plot", str(leader), str(follower), "--out", str(out)]) == 0
    said = [
        f"the logs do not overlap in time: {follower} starts 296.0 s after {leader} ends",
        f"the logs name different teams: {leader} team 'lab-a', {follower} team 'lab-b'",
    ]
    assert capsys.readouterr().err.splitlines() == [
        f"coop-fc log plot: {leader}: the clock the others are aligned to (400 mocap frames)",
        f"coop-fc log plot: {follower}: not aligned against {leader}: no mocap frame in common; "
        "on its own clock",
        *(f"coop-fc log plot: warning: {w}" for w in said)]
    assert (out / "positions.png").exists()
    assert titles and all(t.replace("\n", " ") == " ".join(f"warning: {w}" for w in said)
                          for t in titles)



def test_plot_of_one_vehicles_log_given_twice_warns(logs, tmp_path, capsys):
    # once drawn without a word: two lines named "leader" and a leader–leader spacing of 0 m
    import shutil

    again = tmp_path / "leader-copy.mcap"
    shutil.copy(logs[0], again)
    assert main(["log", "plot", str(logs[0]), str(again), str(logs[1]),
                 "--out", str(tmp_path / "f")]) == 0
    warnings = [ln for ln in capsys.readouterr().err.splitlines() if ": warning: " in ln]
    assert warnings == [
        f"coop-fc log plot: warning: the logs are of one vehicle twice: {logs[0]} and {again} "
        "are both 'leader'"]


def test_plot_of_one_flights_logs_warns_of_nothing(logs, tmp_path):
    from coop_fc.flightlog import plot

    truth = tmp_path / "truth.mcap"
    write_truth(truth)
    # the truth log names no team; the companions' logs, of one flight, the same one
    same = [write_agent_log(tmp_path / f"{a}.mcap", a, team="lab-a")
            for a in ("leader", "follower")]
    assert plot.mismatches([open_log(p) for p in (*logs, truth)]) == []
    assert plot.mismatches([open_log(p) for p in (*same, truth)]) == []


def test_spacing_is_drawn_between_agents_of_one_source(logs, tmp_path, monkeypatch):
    # with the truth log given, every pair of all series was drawn: a vehicle's estimate against
    # its own truth (~0 m) squeezed the real spacing's axis
    from coop_fc.flightlog import plot

    truth = tmp_path / "truth.mcap"
    write_truth(truth)
    drawn: list[tuple[str, str]] = []
    real = plot.spacing_pairs

    def recording(sources):
        pairs = real(sources)
        drawn.extend((a.name, b.name) for a, b in pairs)
        return pairs

    monkeypatch.setattr(plot, "spacing_pairs", recording)
    assert main(["log", "plot", *map(str, logs), str(truth), "--out", str(tmp_path / "f")]) == 0
    assert sorted(map(sorted, drawn)) == [["follower", "leader"],
                                          ["follower (truth)", "leader (truth)"]]



def test_spacing_is_drawn_only_while_both_agents_have_records(tmp_path, monkeypatch):
    # once the other agent's first or last position held: a follower whose log starts 2 s after
    # the leader's was drawn at its first position's distance for those 2 s
    import matplotlib.figure

    from tests.flightlog.synthetic import ANCHOR_WALL_US

    leader = write_agent_log(tmp_path / "leader.mcap", "leader")
    follower = write_agent_log(tmp_path / "follower.mcap", "follower",
                               start_wall_us=ANCHOR_WALL_US + 2_000_000)
    lines: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    real = matplotlib.figure.Figure.savefig

    def saving(fig, path, *args, **kwargs):
        lines[Path(path).stem] = [(np.asarray(ln.get_xdata(), dtype=float),
                                   np.asarray(ln.get_ydata(), dtype=float))
                                  for ln in fig.axes[0].lines]
        return real(fig, path, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", saving)
    assert main(["log", "plot", str(leader), str(follower), "--out", str(tmp_path / "f")]) == 0
    ((t, d),) = lines["spacing"]
    follower_span = (t >= 2.0 - 1e-9) & (t <= 2.0 + 3.99 + 1e-9)
    assert np.isnan(d[~follower_span]).all() and (~follower_span).sum() == 200
    leader_seen = np.isfinite(open_log(leader).columns("/tick/inputs")["position_enu_m[0]"])
    assert (np.isfinite(d) == (follower_span & leader_seen)).all()  # the leader's dropout aside



def test_limits_figure_spans_the_flight_also_with_no_limit_active(logs, tmp_path, monkeypatch):
    # once an empty axis from 0 to 1 s under "limits active: none", for a 4 s flight
    import matplotlib.figure

    seen: dict[str, tuple[str, tuple[float, float]]] = {}
    real = matplotlib.figure.Figure.savefig

    def saving(fig, path, *args, **kwargs):
        seen[Path(path).stem] = (fig.axes[0].get_title(), fig.axes[0].get_xlim())
        return real(fig, path, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", saving)
    assert not any(o["limits_active"] for p in logs for o in open_log(p).payloads("/tick/outputs"))
    assert main(["log", "plot", *map(str, logs), "--out", str(tmp_path / "f")]) == 0
    title, (left, right) = seen["limits"]
    assert title == "limits active: none"
    assert (left, right) == pytest.approx((0.0, 3.99))


def test_plot_draws_only_the_reference_axes_the_objective_reads(logs):
    from coop_fc.flightlog.plot import _companion_series

    leader, follower = (_companion_series(open_log(p)) for p in logs)
    logged_z = [r["reference"]["position_enu_m"][2] for r in open_log(logs[1]).payloads(
        "/tick/inputs")]
    assert leader.p_ref_enu_m is not None and follower.p_ref_enu_m is not None
    assert not np.isnan(leader.p_ref_enu_m).any()  # the leader holds its whole reference
    # Th. 5.2.1's follower aligns x with the leader, keeps its spacing on y, holds z_ref.
    assert np.isnan(follower.p_ref_enu_m[:, :2]).all()
    assert follower.p_ref_enu_m[:, 2].tolist() == logged_z


@pytest.mark.parametrize(("attitude", "backend"), [
    ("quaternion", "pymavlink"), ("euler", "pymavlink"), ("quaternion", "mavsdk")])
def test_plot_draws_the_attitude_the_autopilot_measured_from_either_message(tmp_path, attitude,
                                                                            backend):
    """PX4 streams ATTITUDE_QUATERNION, ArduCopter ATTITUDE only: from either, in raw frames or
    as the MAVSDK backend's JSON text, the attitude figure is the measured one (here the
    autopilot echoes the commanded attitude, on every second tick) and the body rates come back
    FRD → FLU. (A MAVSDK flight's once showed the commanded attitude only.)"""
    from coop_fc.flightlog.plot import _companion_series

    log = open_log(write_agent_log(tmp_path / "a.mcap", "leader", attitude=attitude,
                                   backend=backend))
    series = _companion_series(log)
    commanded = [quat.to_euler_zyx(tuple(o["q_enu_flu"])) for o in log.payloads("/tick/outputs")]
    assert series.rpy_label == "measured"
    assert series.rpy_rad is not None and series.omega_rad_s is not None
    assert len(series.rpy_rad) == len(commanded) // 2
    assert series.rpy_rad == pytest.approx(np.array(commanded[::2]), abs=1e-6)
    assert series.omega_rad_s[0] == pytest.approx((0.01, 0.02, -0.03), abs=1e-7)


@pytest.mark.parametrize("backend", ["pymavlink", "mavsdk"])
def test_plot_reads_the_raw_channel_once_for_the_attitude_and_the_battery(tmp_path, monkeypatch,
                                                                          backend):
    # once: it was twice (for the measured attitude, for the battery)
    log = open_log(write_agent_log(tmp_path / "leader.mcap", "leader", battery=True,
                                   backend=backend))
    decoded = _counting_decodes(monkeypatch)
    series = plot._companion_series(log)
    assert len(decoded) == log.channels["/mavlink"].count
    assert series.rpy_label == "measured"
    assert series.battery_pct is not None and list(series.battery_pct[1:]) == [
        90, 87, 84, 80, 77, 74, 71]


@pytest.mark.parametrize(("attitude", "backend"), [
    ("quaternion", "pymavlink"), ("euler", "pymavlink"), ("quaternion", "mavsdk")])
def test_plot_draws_the_autopilots_attitude_not_a_gimbals_on_the_link(tmp_path, attitude,
                                                                      backend):
    # a gimbal's attitude (and, in a pymavlink-backend log, another system's autopilot's), rolled
    # 0.5 rad from the vehicle's, comes before each of the autopilot's: drawn as the vehicle's,
    # the roll would jump between the two
    from coop_fc.flightlog.plot import _companion_series

    log = open_log(write_agent_log(tmp_path / "a.mcap", "leader", attitude=attitude,
                                   backend=backend, other_senders=True))
    series = _companion_series(log)
    commanded = [quat.to_euler_zyx(tuple(o["q_enu_flu"])) for o in log.payloads("/tick/outputs")]
    assert series.rpy_label == "measured"
    assert series.rpy_rad is not None and series.omega_rad_s is not None
    assert series.rpy_rad == pytest.approx(np.array(commanded[::2]), abs=1e-6)
    assert series.omega_rad_s == pytest.approx(np.array([(0.01, 0.02, -0.03)] * len(
        commanded[::2])), abs=1e-7)


def _saved_figures(monkeypatch) -> dict[str, Any]:
    """The figures `log plot` saves, by name, to be read after it."""
    import matplotlib.figure

    saved: dict[str, Any] = {}
    real = matplotlib.figure.Figure.savefig

    def saving(fig, path, *args, **kwargs):
        saved[Path(path).stem] = fig
        return real(fig, path, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", saving)
    return saved


_THRESHOLDS = {"supervisor": {"battery_takeoff_min_pct": 30.0, "battery_warn_pct": 25.0,
                               "battery_land_pct": 20.0}}


@pytest.mark.parametrize("backend", ["pymavlink", "mavsdk"])
def test_plot_draws_the_battery_the_autopilot_reported_and_the_companions_thresholds(
        tmp_path, monkeypatch, backend):
    # once no battery figure: the charge the companion lands the team at was in no figure
    saved = _saved_figures(monkeypatch)
    log = write_agent_log(tmp_path / "leader.mcap", "leader", battery=True, backend=backend,
                          config=_THRESHOLDS)
    follower = write_agent_log(tmp_path / "follower.mcap", "follower", config={
        "supervisor": {"battery_takeoff_min_pct": 0.0, "battery_warn_pct": 0.0,
                       "battery_land_pct": 25.0}}, battery=True)
    out = tmp_path / "fig"
    assert main(["log", "plot", str(log), str(follower), "--out", str(out)]) == 0
    assert (out / "battery.png").is_file()
    charge, voltage = saved["battery"].axes
    lines = {line.get_label(): line for line in charge.get_lines()}
    assert list(lines) == [
        "leader", "follower", "supervisor.battery_takeoff_min_pct 30 %",  # 0: no check, no line
        "supervisor.battery_warn_pct 25 %",  # the leader's alone: the follower's is off
        "supervisor.battery_land_pct 20 % (leader)", "supervisor.battery_land_pct 25 % (follower)"]
    assert lines["supervisor.battery_warn_pct 25 %"].get_linestyle() == "-."
    leader = lines["leader"]
    assert leader.get_xdata() == pytest.approx([0.5 * k for k in range(8)])
    assert np.isnan(leader.get_ydata()[0])  # -1: the charge not known yet
    assert list(leader.get_ydata()[1:]) == [90, 87, 84, 80, 77, 74, 71]
    assert list(lines["supervisor.battery_land_pct 20 % (leader)"].get_ydata()) == [20, 20]
    (leader_v, _) = voltage.get_lines()
    assert np.isnan(leader_v.get_ydata()[0])  # UINT16_MAX: not measured
    assert leader_v.get_ydata()[1:] == pytest.approx([16.0, 15.867, 15.733, 15.6, 15.467, 15.333,
                                                      15.2])
    assert (charge.get_ylabel(), voltage.get_ylabel()) == ("charge [%]", "pack voltage [V]")


def test_plot_draws_no_battery_for_logs_without_a_known_charge(logs, tmp_path):
    # a SYS_STATUS with battery_remaining -1 (no monitor) only, and no SYS_STATUS at all
    unknown = write_agent_log(tmp_path / "leader.mcap", "leader", duration_s=0.5, battery=True,
                              config=_THRESHOLDS)
    for given in ([unknown], list(logs)):
        out = tmp_path / f"fig{len(given)}"
        assert main(["log", "plot", *map(str, given), "--out", str(out)]) == 0
        assert (out / "positions.png").is_file() and not (out / "battery.png").exists()


@pytest.mark.parametrize("backend", ["pymavlink", "mavsdk"])
def test_info_gives_the_battery_at_the_logs_start_and_end(tmp_path, capsys, backend):
    log = write_agent_log(tmp_path / "leader.mcap", "leader", battery=True, backend=backend)
    assert main(["log", "info", str(log)]) == 0
    lines = capsys.readouterr().out.splitlines()
    # the first SYS_STATUS knew no charge: the start is the first that did
    assert lines[4] == "battery    90 % → 71 % (16.0 V → 15.2 V)"
    unknown = write_agent_log(tmp_path / "unknown.mcap", "leader", duration_s=0.5, battery=True)
    assert main(["log", "info", str(unknown)]) == 0
    assert not any(ln.startswith("battery") for ln in capsys.readouterr().out.splitlines())


def _schema_2_tick_record() -> type:
    """`TickRecord` as a log of schema 2 wrote it: without `battery_pct` and
    `own_mocap_frame_number`."""
    from coop_fc.app.records import TickRecord

    fields = [(n, h) for n, h in typing.get_type_hints(TickRecord).items()
              if n not in ("battery_pct", "own_mocap_frame_number")]
    return dataclasses.make_dataclass("TickRecord", fields, frozen=True)


def _altitude_times(saved: dict[str, Any]) -> dict[str, np.ndarray]:
    """The altitude figure's time axis of each series, by label."""
    return {ln.get_label(): np.asarray(ln.get_xdata()) for ln in saved["altitudes"].axes[0].lines}


def test_plot_aligns_companions_clocks_by_the_mocap_frames_they_received(tmp_path, capsys,
                                                                        monkeypatch):
    # their logs were on one timeline only as far as their computers' wall clocks agreed
    from coop_fc.app.records import TickRecord
    from tests.flightlog.synthetic import ANCHOR_WALL_US

    leader = write_agent_log(tmp_path / "leader.mcap", "leader", ticks=TickRecord)
    # the same ticks and frames, on a clock 3.2 ms ahead
    follower = write_agent_log(tmp_path / "follower.mcap", "follower", ticks=TickRecord,
                               start_wall_us=ANCHOR_WALL_US + 3_200)
    truth = tmp_path / "truth.mcap"
    write_truth(truth)
    saved = _saved_figures(monkeypatch)
    out = tmp_path / "fig"
    assert main(["log", "plot", str(leader), str(follower), str(truth), "--out", str(out)]) == 0
    assert capsys.readouterr().err.splitlines() == [
        f"coop-fc log plot: {leader}: the clock the others are aligned to (400 mocap frames)",
        f"coop-fc log plot: {follower}: clock offset +3.20 ms against {leader} (400 shared mocap "
        "frames, spread 0.00 ms): aligned by the offset alone: the shared frames span 4.0 s, "
        "under the 10 s a drift needs",
        f"coop-fc log plot: {truth}: not aligned: a SITL truth log names no mocap frame; on its "
        "own clock",
    ]
    t = _altitude_times(saved)
    np.testing.assert_array_equal(t["follower"], t["leader"])
    assert t["leader"][0] == t["leader (truth)"][0] == 0.0
    # on their own clocks: the follower 3.2 ms late, and nothing said
    assert main(["log", "plot", str(leader), str(follower), str(truth), "--out", str(out),
                 "--overwrite", "--no-align"]) == 0
    assert all(ln.startswith("coop-fc log plot: --overwrite: ")
               for ln in capsys.readouterr().err.splitlines())
    t = _altitude_times(saved)
    np.testing.assert_allclose(t["follower"] - t["leader"], 0.0032, atol=1e-9)


def test_plot_of_clocks_minutes_apart_aligns_them_and_warns_of_no_gap(tmp_path, capsys):
    # the same frames: one flight, whatever the clocks said
    from coop_fc.app.records import TickRecord
    from tests.flightlog.synthetic import ANCHOR_WALL_US

    leader = write_agent_log(tmp_path / "leader.mcap", "leader", ticks=TickRecord)
    follower = write_agent_log(tmp_path / "follower.mcap", "follower", ticks=TickRecord,
                               start_wall_us=ANCHOR_WALL_US - 300_000_000)
    out = tmp_path / "fig"
    assert main(["log", "plot", str(leader), str(follower), "--out", str(out)]) == 0
    assert capsys.readouterr().err.splitlines()[1:] == [
        f"coop-fc log plot: {follower}: clock offset −300000.00 ms against {leader} (400 shared "
        "mocap frames, spread 0.00 ms): aligned by the offset alone: the shared frames span "
        "4.0 s, under the 10 s a drift needs"]
    assert main(["log", "plot", str(leader), str(follower), "--out", str(out), "--overwrite",
                 "--no-align"]) == 0
    assert (f"coop-fc log plot: warning: the logs do not overlap in time: {leader} starts 296.0 s "
            f"after {follower} ends") in capsys.readouterr().err.splitlines()


def test_plot_puts_a_drifting_clock_back_on_the_first_logs_timeline(tmp_path, capsys,
                                                                   monkeypatch):
    # 15 s of the same ticks and frames, the follower's clock 3.2 ms ahead at its start and
    # running 41.8 ppm fast: a constant offset would leave its ends 0.3 ms apart
    from coop_fc.app.records import TickRecord
    from tests.flightlog.synthetic import shifted_copy

    leader = write_agent_log(tmp_path / "leader.mcap", "leader", ticks=TickRecord,
                             duration_s=15.0)
    own = write_agent_log(tmp_path / "follower-own.mcap", "follower", ticks=TickRecord,
                          duration_s=15.0)
    follower = shifted_copy(own, tmp_path / "follower.mcap", 3_200, 41.8)
    saved = _saved_figures(monkeypatch)
    assert main(["log", "plot", str(leader), str(follower), "--out", str(tmp_path / "fig")]) == 0
    # the offset at the middle of the shared frames, 7.5 s on
    assert capsys.readouterr().err.splitlines()[1:] == [
        f"coop-fc log plot: {follower}: clock offset +3.51 ms, drift +41.8 ppm against {leader} "
        "(1500 shared mocap frames, spread 0.00 ms): aligned"]
    t = _altitude_times(saved)
    np.testing.assert_allclose(t["follower"], t["leader"], atol=1.5e-6)


@pytest.mark.parametrize("case", ["older", "few", "none received", "counted"])
def test_plot_leaves_a_log_it_cannot_align_on_its_own_clock_saying_why(tmp_path, capsys,
                                                                      monkeypatch, case):
    from coop_fc.app.records import TickRecord
    from tests.flightlog.synthetic import ANCHOR_WALL_US, MOCAP_FRAME_0

    leader = write_agent_log(tmp_path / "leader.mcap", "leader", ticks=TickRecord)
    path = tmp_path / "follower.mcap"
    late = ANCHOR_WALL_US + 3_200  # its clock 3.2 ms ahead
    if case == "older":
        write_agent_log(path, "follower", ticks=_schema_2_tick_record(), start_wall_us=late)
        why = "not aligned: its tick records name no mocap frame (a log written before they did)"
    elif case == "few":  # its frames' numbers overlap the leader's in the last 10 only
        write_agent_log(path, "follower", ticks=TickRecord, mocap_frame_0=MOCAP_FRAME_0 + 390,
                        start_wall_us=late)
        why = (f"not aligned against {leader}: only 10 mocap frames in common (at least 20 "
               "needed)")
    elif case == "none received":
        write_agent_log(path, "follower", ticks=_ticks_without_mocap(), start_wall_us=late)
        why = "not aligned: its tick records name no own mocap frame (none was received)"
    else:  # libmotioncapture's frames, numbered by each companion's count from its start
        write_agent_log(path, "follower", ticks=TickRecord, start_wall_us=late,
                        config={"mocap": {"source": "motioncapture"}})
        why = ("not aligned: its mocap frames are counted by the companion, not numbered by "
               "the server (mocap.source = 'motioncapture')")
    saved = _saved_figures(monkeypatch)
    assert main(["log", "plot", str(leader), str(path), "--out", str(tmp_path / "fig")]) == 0
    assert f"coop-fc log plot: {path}: {why}; on its own clock" in (
        capsys.readouterr().err.splitlines())
    t = _altitude_times(saved)
    np.testing.assert_allclose(t["follower"] - t["leader"], 0.0032, atol=1e-9)


def _ticks_without_mocap() -> type:
    """`TickRecord` of a companion that never received its own mocap frame."""
    from coop_fc.app.records import TickRecord

    @dataclasses.dataclass(frozen=True)
    class Blind(TickRecord):
        def __post_init__(self) -> None:
            object.__setattr__(self, "own_mocap_frame_number", None)

    return Blind


def test_info_and_plot_read_the_charge_the_companions_ticks_acted_on(tmp_path, capsys,
                                                                    monkeypatch):
    # once only the SYS_STATUS in the raw traffic: not the charge each tick's supervisor saw
    from coop_fc.app.records import TickRecord

    log = write_agent_log(tmp_path / "leader.mcap", "leader", battery=True, ticks=TickRecord,
                          config=_THRESHOLDS)
    ticks = open_log(log).payloads("companion/tick")
    charges = [r["battery_pct"] for r in ticks]
    assert charges[0] is None and charges[-1] == tick_charge_pct(3.99)
    assert main(["log", "info", str(log)]) == 0
    # the charge the ticks' first and last known, the voltage the SYS_STATUS' still
    first = next(c for c in charges if c is not None)
    assert capsys.readouterr().out.splitlines()[4] == (
        f"battery    {first} % → {charges[-1]} % (16.0 V → 15.2 V)")
    saved = _saved_figures(monkeypatch)
    assert main(["log", "plot", str(log), "--out", str(tmp_path / "fig")]) == 0
    charge, voltage = saved["battery"].axes
    leader = charge.get_lines()[0]
    assert leader.get_label() == "leader" and len(leader.get_xdata()) == len(ticks)
    assert [None if math.isnan(y) else y for y in leader.get_ydata()] == charges
    assert len(voltage.get_lines()[0].get_ydata()) == 8  # every SYS_STATUS, 0.5 s apart
    assert "tick records" in charge.get_title()
    capsys.readouterr()  # the figures' paths
    # a log of schema 2, whose tick records carry no charge: the SYS_STATUS', as before
    older = write_agent_log(tmp_path / "older.mcap", "leader", battery=True,
                            ticks=_schema_2_tick_record())
    assert "battery_pct" not in open_log(older).payloads("companion/tick")[0]
    assert main(["log", "info", str(older)]) == 0
    assert capsys.readouterr().out.splitlines()[4] == "battery    90 % → 71 % (16.0 V → 15.2 V)"
    series = plot._companion_series(open_log(older))
    assert series.battery_pct is not None and list(series.battery_pct[1:]) == [
        90, 87, 84, 80, 77, 74, 71]


@pytest.mark.parametrize("backend", ["pymavlink", "mavsdk"])
def test_the_battery_is_the_autopilots_not_another_components_or_systems(tmp_path, capsys,
                                                                         monkeypatch, backend):
    # once a gimbal's SYS_STATUS (50 %, 11.1 V) on the vehicle's link was the battery too, and
    # another system's autopilot's in a pymavlink-backend log
    log = write_agent_log(tmp_path / "leader.mcap", "leader", battery=True, backend=backend,
                          other_senders=True)
    assert main(["log", "info", str(log)]) == 0
    assert capsys.readouterr().out.splitlines()[4] == "battery    90 % → 71 % (16.0 V → 15.2 V)"
    saved = _saved_figures(monkeypatch)
    assert main(["log", "plot", str(log), "--out", str(tmp_path / "fig")]) == 0
    charge, voltage = saved["battery"].axes
    (leader,) = charge.get_lines()
    assert list(leader.get_ydata()[1:]) == [90, 87, 84, 80, 77, 74, 71]
    assert 11.1 not in list(voltage.get_lines()[0].get_ydata())


def test_the_battery_of_a_mavsdk_log_without_senders_is_read_as_before(tmp_path, capsys):
    # a log of a MAVSDK backend that did not log the sender: of which component, it cannot tell
    log = write_agent_log(tmp_path / "leader.mcap", "leader", battery=True, backend="mavsdk",
                          sender_unlogged=True)
    assert main(["log", "info", str(log)]) == 0
    assert capsys.readouterr().out.splitlines()[4] == "battery    90 % → 71 % (16.0 V → 15.2 V)"


def test_the_attitude_figure_names_its_frames_and_the_sense_of_its_angles(logs, tmp_path,
                                                                           monkeypatch):
    # once "roll [deg]", "pitch [deg]", "yaw [deg]" of no named frame: its pitch is the
    # opposite of the autopilot's own (NED/FRD), its yaw 90° minus the autopilot's heading
    import matplotlib.figure

    seen: dict[str, tuple[str, list[str]]] = {}
    real = matplotlib.figure.Figure.savefig

    def saving(fig, path, *args, **kwargs):
        seen[Path(path).stem] = (fig.axes[0].get_title(), [ax.get_ylabel() for ax in fig.axes])
        return real(fig, path, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", saving)
    assert main(["log", "plot", *map(str, logs), "--out", str(tmp_path / "f")]) == 0
    title, labels = seen["attitude"]
    assert title == ("body FLU (x forward, y left, z up) in world ENU (x east, y north, z up): "
                     "z-y′-x″ Euler angles")
    assert labels == ["roll [deg]\n> 0: right side down", "pitch [deg]\n> 0: nose down",
                      "yaw [deg]\nfrom east, counter-clockwise"]
    # The senses the labels name, of the angles drawn (`quat.to_euler_zyx` of q_enu_flu).
    nose_down, right_down = quat.from_euler_zyx(0.0, 0.3, 0.0), quat.from_euler_zyx(0.3, 0.0, 0.0)
    assert quat.rotate(nose_down, (1.0, 0.0, 0.0))[2] < 0.0
    assert quat.rotate(right_down, (0.0, -1.0, 0.0))[2] < 0.0
    north = quat.from_euler_zyx(0.0, 0.0, math.pi / 2)
    assert quat.rotate(north, (1.0, 0.0, 0.0)) == pytest.approx((0.0, 1.0, 0.0))
    # and against the autopilot's: the same roll, the opposite pitch, yaw = 90° - heading
    q_ned_frd = quat.from_euler_zyx(0.2, 0.3, 0.4)
    assert quat.to_euler_zyx(frames.q_ned_frd_to_enu_flu(q_ned_frd)) == pytest.approx(
        (0.2, -0.3, math.pi / 2 - 0.4))


@pytest.mark.parametrize("verb", [["info"], ["export", "--csv", "OUT"], ["plot", "--out", "OUT"]])
def test_a_missing_or_foreign_file_is_one_line_and_exit_2(verb, tmp_path, capsys):
    foreign = tmp_path / "notes.mcap"
    foreign.write_text("not a log")
    folder = tmp_path / "folder.mcap"
    folder.mkdir()
    tlog = tmp_path / "flight.tlog"
    write_tlog(tlog, circle_flight(n=3))
    for path, reason in ((tmp_path / "absent.mcap", "no such file"),
                         (folder, "is a directory"),
                         (foreign, "not an MCAP file (no MCAP magic)"),
                         (tlog, "not an MCAP file (no MCAP magic) (a .tlog or .ulg flight is "
                                "read by `coop-fc log replay FLIGHT --config SETTINGS`)")):
        args = ["log", verb[0], str(path), *(str(tmp_path / a) if a == "OUT" else a
                                             for a in verb[1:])]
        assert main(args) == 2
        err = capsys.readouterr().err
        assert err == f"coop-fc log {verb[0]}: {path}: {reason}\n"


_CHANGED = ["--set", "force_law.damping_n_s_per_m=2.0"]


@pytest.mark.parametrize("verb, out", [
    (["export"], "it"), (["export", "--out"], "it"), (["export", "--out"], "below it"),
    (["plot", "--out"], "it"), (["plot", "--out"], "below it"),
    (["replay", *_CHANGED], "it"), (["replay", *_CHANGED, "--out"], "it"),
    (["replay", *_CHANGED, "--out"], "below it"),
])
def test_an_output_folder_that_is_a_file_is_refused_naming_it(verb, out, logs, tmp_path, capsys):
    # once "coop-fc: cannot write PATH: File exists" (or "Not a directory" below a file)
    log = tmp_path / "leader.mcap"
    log.write_bytes(logs[0].read_bytes())
    given = verb[-1] == "--out"
    file = tmp_path / "notes.txt" if given else log.with_suffix(f".{verb[0]}")
    file.write_text("mine")
    folder = file / "figures" if out == "below it" else file
    assert main(["log", verb[0], str(log), *verb[1:], *([str(folder)] if given else [])]) == 2
    which = f"{file} is" if out == "below it" else "it is"
    assert capsys.readouterr().err == (
        f"coop-fc: cannot write {folder}: {which} a file, not a folder (give --out a folder, or "
        "move the file away)\n")
    assert file.read_text() == "mine"


@pytest.mark.parametrize("name", ["folder.mcap", "folder.ulg"])
def test_replay_of_a_directory_says_it_is_one(name, tmp_path, capsys):
    folder = tmp_path / name
    folder.mkdir()
    assert main(["log", "replay", str(folder), "--config", str(tmp_path / "p.toml")]) == 2
    assert capsys.readouterr().err == f"coop-fc log replay: {folder}: is a directory\n"


def test_replay_of_a_log_without_controller_records_says_what_is_missing(tmp_path, capsys):
    import dataclasses

    from coop_fc.flightlog.writer import LogHeader, LogWriter

    @dataclasses.dataclass(frozen=True)
    class Other:
        x: float

    path = tmp_path / "other.mcap"
    with LogWriter(path, LogHeader("uav1"), fsync=False) as w:
        w.channel("companion/tick", Other).write(0, Other(1.0))
    assert main(["log", "replay", str(path)]) == 2
    assert "no /agent/params, /controller/state, /tick/inputs, /tick/outputs records" in (
        capsys.readouterr().err)


def _refused_companion_log(tmp_path):
    """A log as a companion refused before take-off writes it: its controller channels made,
    no tick flown."""
    from coop_fc.core.agent_controller import AgentParams, ControllerState, TickInputs, TickOutputs
    from coop_fc.flightlog import records
    from coop_fc.flightlog.writer import LogHeader, LogWriter

    path = tmp_path / "refused.mcap"
    with LogWriter(path, LogHeader("leader"), fsync=False) as w:
        w.channel(records.TOPIC_PARAMS, AgentParams)
        w.channel(records.TOPIC_INPUTS, TickInputs)
        w.channel(records.TOPIC_OUTPUTS, TickOutputs)
        w.channel(records.TOPIC_STATE, ControllerState).write(0, ControllerState())
    return path


def test_replay_of_a_companion_that_never_flew_says_its_channels_are_empty(tmp_path, capsys):
    path = _refused_companion_log(tmp_path)
    assert main(["log", "replay", str(path)]) == 2
    assert capsys.readouterr().err == (
        f"coop-fc log replay: {path}: cannot be replayed: its /agent/params, /tick/inputs, "
        "/tick/outputs channels hold no records (the companion never flew)\n")


def test_plot_of_a_log_without_controller_inputs_names_what_it_needs(tmp_path):
    from coop_fc.app import records as app
    from coop_fc.flightlog.plot import plot_logs
    from coop_fc.flightlog.records import TOPIC_COMMAND
    from coop_fc.flightlog.writer import LogHeader, LogWriter

    path = tmp_path / "runtime-only.mcap"
    with LogWriter(path, LogHeader("uav1"), fsync=False) as w:
        ch = w.channel(TOPIC_COMMAND, app.CommandRecord)
        ch.write(0, app.CommandRecord(True, "ok", "goto accepted", "goto"))
    with pytest.raises(ValueError, match="neither a companion log with /tick/inputs"):
        plot_logs([open_log(path)], tmp_path / "fig")


def test_plot_of_a_companion_that_never_flew_says_its_ticks_are_empty(tmp_path, capsys):
    # once "neither a companion log with /tick/inputs nor a SITL truth log" on a refused one
    path = _refused_companion_log(tmp_path)
    assert main(["log", "plot", str(path), "--out", str(tmp_path / "fig")]) == 2
    assert capsys.readouterr().err == (
        f"coop-fc log plot: {path}: its /tick/inputs channel holds no records (the companion "
        "never flew): nothing to plot\n")


def test_export_writes_the_traffic_in_time_order_whatever_the_write_order(tmp_path):
    # The companion's sending thread can log a datagram after the reading thread logged a later
    # one; a tlog whose stamps go back confuses its readers.
    from pymavlink.dialects.v20 import common as mavlink

    from coop_fc.flightlog.records import TOPIC_MAVLINK, Direction, MavlinkFrame
    from coop_fc.flightlog.writer import LogHeader, LogWriter, TimeAnchor

    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)

    def heartbeat(custom_mode):
        return bytes(mavlink.MAVLink_heartbeat_message(2, 12, 0, custom_mode, 4, 3).pack(mav))

    path = tmp_path / "leader.mcap"
    written: list[tuple[int, Direction, int]] = [
        (1000, "rx", 1), (1000, "rx", 2), (500, "tx", 3), (3000, "rx", 4), (2500, "tx", 5)]
    with LogWriter(path, LogHeader(vehicle_id="leader"), anchor=TimeAnchor(10**15, 0),
                   fsync=False) as w:
        raw = w.channel(TOPIC_MAVLINK, MavlinkFrame)
        for t_us, way, mode in written:
            raw.write(t_us, MavlinkFrame(way, heartbeat(mode)))
    out = tmp_path / "csv"
    assert main(["log", "export", str(path), "--csv", str(out)]) == 0
    mlog = mavutil.mavlink_connection(str(out / "mavlink.tlog"))
    read = []
    while (m := mlog.recv_match(type="HEARTBEAT")) is not None:
        read.append((round(m._timestamp * 1e6) - 10**15, m.custom_mode))
    assert read == [(500, 3), (1000, 1), (1000, 2), (2500, 5), (3000, 4)]


def test_export_of_a_record_with_its_own_t_s_keeps_every_column_name_once(tmp_path):
    # the SITL truth's simulated time `t_s` once made a second `t_s` column beside the export's
    import dataclasses

    from coop_fc.flightlog.writer import LogHeader, LogWriter, TimeAnchor

    @dataclasses.dataclass(frozen=True)
    class Sample:
        t_s: float
        x: float

    path = tmp_path / "truth.mcap"
    header = LogHeader("sitl", role="sitl-truth")
    with LogWriter(path, header, anchor=TimeAnchor(1_000_000, 0), fsync=False) as w:
        ch = w.channel("/sitl/truth", Sample)
        for k in range(3):
            ch.write(500_000 + k * 10_000, Sample(0.5 + k * 0.01, float(k)))
    out = tmp_path / "csv"
    assert main(["log", "export", str(path), "--out", str(out)]) == 0
    with (out / "sitl_truth.csv").open() as f:
        head = next(csv.reader(f))
    assert head == ["t_s", "log_time_us", "mono_us", "record.t_s", "x"]
    rows = list(csv.DictReader((out / "sitl_truth.csv").open()))
    assert [r["t_s"] for r in rows] == ["0.0", "0.01", "0.02"]  # since the first record
    assert [r["record.t_s"] for r in rows] == ["0.5", "0.51", "0.52"]  # the record's own


def test_export_of_a_mavsdk_backend_log_writes_no_tlog_and_says_why(tmp_path, capsys):
    # its raw channel holds decoded messages as JSON: once framed into a .tlog no tool could read
    from coop_fc.flightlog.records import TOPIC_MAVLINK, MavlinkFrame
    from coop_fc.flightlog.writer import LogHeader, LogWriter

    path = tmp_path / "mavsdk.mcap"
    with LogWriter(path, LogHeader(vehicle_id="leader"), fsync=False) as w:
        raw = w.channel(TOPIC_MAVLINK, MavlinkFrame)
        for k in range(3):
            raw.write(k * 1000, MavlinkFrame("rx", b'{"HEARTBEAT":{"type":2,"autopilot":12}}'))
    out = tmp_path / "csv"
    assert main(["log", "export", str(path), "--csv", str(out)]) == 0
    assert not (out / "mavlink.tlog").exists()
    lines = [json.loads(line) for line in (out / "mavlink_messages.jsonl").open()]
    assert lines[1] == {"t_s": 0.001, "direction": "rx",
                        "message": {"HEARTBEAT": {"type": 2, "autopilot": 12}}}
    assert len(lines) == 3
    assert capsys.readouterr().err == (
        "no mavlink.tlog: /mavlink holds the MAVSDK backend's decoded messages, not MAVLink "
        "frames (in mavlink_messages.jsonl)\n")


def test_plot_of_a_truth_log_cut_before_its_records_is_one_line_and_exit_2(tmp_path, capsys):
    # once a traceback: the truth's records were past the cut
    truth = tmp_path / "truth.mcap"
    write_truth(truth)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(truth.read_bytes()[:2000])
    assert main(["log", "plot", str(cut), "--out", str(tmp_path / "f")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"coop-fc log plot: {cut}: no ground truth (/sitl/truth or /truth/load "
                          "records); the log is cut short (")
    assert err.count("\n") == 1


def test_export_of_a_log_cut_short_says_so(logs, tmp_path, capsys):
    # once said in metadata.json alone
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(logs[0].read_bytes()[:-100])
    assert main(["log", "export", str(cut), "--csv", str(tmp_path / "csv")]) == 0
    err = capsys.readouterr().err
    assert err.startswith(f"{cut}: the log is cut short (") and err.endswith(
        "): exported up to its end\n")
    assert json.loads((tmp_path / "csv" / "metadata.json").read_text())["truncated"] is True


def test_a_truth_log_cut_between_the_records_of_one_step_plots_its_whole_steps(tmp_path):
    # the vehicles one record ahead of the load and cables once failed inside matplotlib
    from sitl.truth_log import read_truth

    truth = tmp_path / "truth.mcap"
    write_truth(truth, cut_mid_step=True)
    assert len(read_truth(open_log(truth)).t_us) == 200
    assert main(["log", "plot", str(truth), "--out", str(tmp_path / "f")]) == 0


@pytest.mark.parametrize("verb", ["info", "export", "plot", "replay"])
def test_every_log_verb_names_its_log_argument_log_and_says_what_it_takes(verb, capsys):
    # once `log info [-h] log` with no word on what to give it, and replay's `log` beside its
    # help's "LOG with suffix .replay"
    with pytest.raises(SystemExit):
        main(["log", verb, "--help"])
    out = capsys.readouterr().out
    usage, positional = out.split("\n\n")[0], out.split("positional arguments:\n")[1]
    assert usage.rstrip().endswith("LOG") or "LOG [LOG ...]" in usage
    first = positional.splitlines()[0].split()
    assert first[0] == "LOG" and len(first) > 1  # with a help text


@pytest.mark.parametrize("verb", [["info"], ["export", "--out", "OUT"], ["plot", "--out", "OUT"],
                                  ["replay"]])
def test_a_log_cut_within_its_header_says_it_is_cut_short(verb, logs, tmp_path, capsys):
    # once "not a coop-fc flight log (profile '')", or "(profile 'coop-fc')" for a cut in the
    # header metadata: a companion's log cut within its first bytes is still its log
    whole = logs[0].read_bytes()
    metadata_at = whole.index(b"coop_fc.header") - 13  # opcode, length, name length
    for size, where in ((20, "the record at byte 8 of 20 is incomplete"),
                        (metadata_at + 40, f"the record at byte {metadata_at} of "
                                           f"{metadata_at + 40} is incomplete")):
        cut = tmp_path / f"cut{size}.mcap"
        cut.write_bytes(whole[:size])
        args = ["log", verb[0], str(cut), *(str(tmp_path / a) if a == "OUT" else a
                                            for a in verb[1:])]
        assert main(args) == 2
        assert capsys.readouterr().err == (
            f"coop-fc log {verb[0]}: {cut}: the log is cut short before its header ({where})\n")



def test_a_log_cut_before_the_first_tick_says_it_is_cut_short_not_that_it_never_flew(
        tmp_path, capsys):
    # once "(the companion never flew)": a companion's ticks may be past the cut
    whole = _refused_companion_log(tmp_path).read_bytes()
    cut = tmp_path / "cut.mcap"
    for size in range(len(whole) - 1, 0, -1):  # the longest cut that loses the footer
        cut.write_bytes(whole[:size])
        log = open_log(cut)
        if log.truncation is not None and log.truncation.startswith("no footer"):
            break
    assert "/tick/inputs" in log.channels and not log.has("/tick/inputs")
    assert main(["log", "plot", str(cut), "--out", str(tmp_path / "fig")]) == 2
    assert capsys.readouterr().err == (
        f"coop-fc log plot: {cut}: its /tick/inputs channel holds no records (the log is cut "
        f"short ({log.truncation})): nothing to plot\n")
    assert main(["log", "replay", str(cut)]) == 2
    assert capsys.readouterr().err == (
        f"coop-fc log replay: {cut}: cannot be replayed: its /agent/params, /tick/inputs, "
        f"/tick/outputs channels hold no records (the log is cut short ({log.truncation}))\n")
    for size in range(1, len(whole)):  # the shortest cut that opens: no channel yet
        cut.write_bytes(whole[:size])
        try:
            log = open_log(cut)
            break
        except ValueError:
            continue
    assert not log.channels and log.truncation is not None
    assert main(["log", "plot", str(cut), "--out", str(tmp_path / "fig")]) == 2
    assert capsys.readouterr().err == (
        f"coop-fc log plot: {cut}: neither a companion log with /tick/inputs nor a SITL truth "
        f"log; the log is cut short ({log.truncation})\n")
    assert main(["log", "replay", str(cut)]) == 2
    assert capsys.readouterr().err.endswith(
        f"this log has no channels); the log is cut short ({log.truncation})\n")

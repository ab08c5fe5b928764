"""`coop-fc log info`: what is in a flight log, in one screen.

What kind of log it is (a companion's, the SITL's ground truth), duration, the battery at the
log's start and end (the charge the companion's tick records carry, or in a log of an older
schema the autopilot's SYS_STATUS in the raw MAVLink; the voltage from SYS_STATUS), agent,
channels with their rates and largest gaps, the setpoint rate, every logged event (fail-safe and
lifecycle transitions), stretches where the mocap input went stale, the own pose's latency and
the vision delay it makes (the server's latency plus the pose's age at forwarding, with the
estimator parameter of the log's autopilot to set it in), the MAVLink link's load per
direction and message (the per-drone link budget), and the range of every numeric input and
output signal.
A line is printed only for what the log holds: the SITL's truth log has no companion tick
channels, so no setpoint rate, tick gaps or mocap lines.
A companion's log also gets the thrust model its steady hover fits (`steady_hover`, by
`coop_fc.flightlog.hover`): the thrust calibration.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import math
from collections.abc import Iterable
from typing import Any

import numpy as np

from coop_fc.bus.text import number
from coop_fc.core import quat
from coop_fc.core.agent_controller import AgentParams
from coop_fc.core.force_law import ForceLaw
from coop_fc.flightlog import codec, hover
from coop_fc.flightlog.hover import HoverFit
from coop_fc.flightlog.mavlink_traffic import Battery, LinkTraffic, read_raw
from coop_fc.flightlog.reader import FlightLog
from coop_fc.flightlog.records import (
    TOPIC_COMMAND,
    TOPIC_EVENTS,
    TOPIC_INPUTS,
    TOPIC_OUTPUTS,
    TOPIC_PARAMS,
    TOPIC_STATE,
    TOPIC_TICK,
    TOPIC_TRUTH_PHASE,
)

GAP_FACTOR = 3.0
"""A gap is an interval longer than this many median periods of its channel."""

RATE_MIN_S = 1.0
"""A rate is given only over this long at least: a channel's when its intervals at that rate
(within GAP_FACTOR median periods) add up to it, the link's when its span does. A median over a
burst (events logged together, a log that ends at once) or counts over a few ms are no rate."""


EVENT_CHANNELS = frozenset({
    TOPIC_EVENTS,  # fail-safe and lifecycle transitions
    TOPIC_PARAMS,  # the AgentParams, at start and on every change
    TOPIC_STATE,  # the ControllerState, at start and whenever set other than by step
    TOPIC_COMMAND,  # each leader command's verdict
    TOPIC_TRUTH_PHASE,  # the mission phase, on every change
})
"""Channels of events: a record whenever something happens, not a stream. Their records are
counted, without a rate (the interval between two phases is no period) or a largest gap."""


@dataclasses.dataclass(frozen=True)
class ChannelSummary:
    topic: str
    count: int
    rate_hz: float | None
    """Median rate (1 / median interval): the rate a periodic channel runs at, gaps aside;
    None when the records at it span less than RATE_MIN_S together (fewer than two records, a
    burst, a log cut off at once)."""
    mean_hz: float | None
    """Records per second from the first to the last (gaps included): the rate to read for a
    channel that interleaves several streams (the raw MAVLink), whose median interval is that
    of its bursts; None over less than RATE_MIN_S."""
    max_gap_s: float
    """The largest interval between two records (for an event channel no gap: not printed)."""
    events: bool = False
    """An event channel (`EVENT_CHANNELS`): no rate, counted only."""


@dataclasses.dataclass(frozen=True)
class Gap:
    topic: str
    start_s: float
    """Time of the last record before the gap, s since the log's start."""
    length_s: float


@dataclasses.dataclass(frozen=True)
class Event:
    t_s: float
    kind: str
    state: str
    text: str


@dataclasses.dataclass(frozen=True)
class SignalRange:
    name: str
    minimum: float
    maximum: float


@dataclasses.dataclass(frozen=True)
class MocapLatency:
    """The own mocap pose's latency as the companion saw it, in ms: the server's own figure
    (mid-exposure → sent, NatNet's) and the pose's age at each tick (received → tick)."""

    server_median_ms: float | None
    server_max_ms: float | None
    age_median_ms: float
    age_p99_ms: float


@dataclasses.dataclass(frozen=True)
class VisionDelay:
    """How long after the camera took it the own pose reached the autopilot, measured: the
    delay its estimator's vision delay parameter is to cover, and that parameter."""

    delay_ms: float
    """The median over the ticks with a pose of the server's latency (mid-exposure → sent) plus
    the pose's age at the tick (received → tick), which the mocap forwarding goes out in; the age
    alone where the server reported no latency (`server_included` False)."""
    server_included: bool
    ticks: int
    """The ticks it is over."""
    parameter: str
    """The log's autopilot's parameter, in ms: PX4 EKF2_EV_DELAY, ArduPilot VISO_DELAY_MS."""


DELAY_PARAMETER = {"px4": "EKF2_EV_DELAY", "ardupilot": "VISO_DELAY_MS"}
"""The estimator's vision delay parameter (ms) per `link.autopilot`."""


# The companion's per-tick record carries these (coop_fc.app.records.TickRecord).
_SERVER_LATENCY = "mocap_server_latency_s"
_POSE_AGE = "own_mocap_age_s"
_TICK_CHARGE = "battery_pct"


def log_kind(role: str, vehicle_id: str, clock: str) -> str:
    """What a log is, in words, from its header's role, vehicle and clock."""
    if role == "sitl-truth":
        run = {"lockstep": " of a lockstep run (coop-fc sim)",
               "simulated": " of the real-time SITL process (coop-fc sitl)"}.get(clock, "")
        return f"SITL ground truth{run}: the simulated vehicles, load and cables, in simulated time"
    return f"{role or 'unknown'} flight log of vehicle {vehicle_id!r}"


@dataclasses.dataclass(frozen=True)
class LogSummary:
    path: str
    kind: str
    """What the log is (`log_kind`)."""
    vehicle_id: str
    role: str
    git_revision: str
    start_utc: str
    duration_s: float
    truncation: str | None
    """Why the log ends early (`FlightLog.truncation`); None for a closed log."""
    channels: tuple[ChannelSummary, ...]
    setpoint_rate_hz: float | None
    """`/tick/outputs`' rate (None as for a channel's)."""
    gaps: tuple[Gap, ...]
    mocap_stale: tuple[Gap, ...]
    """Stretches where the controller found its own mocap pose missing or too old."""
    events: tuple[Event, ...]
    link: LinkTraffic | None
    """The raw MAVLink channel's load; None without one."""
    signals: tuple[SignalRange, ...]
    mocap_latency: MocapLatency | None = None
    """None for a log without the companion's per-tick record (or no own pose in it)."""
    battery: tuple[Battery, Battery] | None = None
    """The battery at the first and the last known charge (`battery_span`); None for a log
    without one."""
    vision_delay: VisionDelay | None = None
    """None for a log without the companion's per-tick pose ages."""
    hover: HoverFit | None = None
    """The active phase's steady hover and the thrust model it fits (`steady_hover`); None for a
    log without one."""


Tick = tuple[int, dict[str, Any]]
"""A companion tick record: (log_time_us, its `TickRecord` payload as JSON data)."""


def tick_records(log: FlightLog) -> list[Tick] | None:
    """Every companion tick record decoded, in write order: decoded once for all that reads them
    (`summarize` hands them to each of its sections); None for a log without the channel."""
    if not log.has(TOPIC_TICK):
        return None
    return [(r.log_time_us, codec.loads(r.data)) for r in log.topic_records(TOPIC_TICK)]


def tick_charges(ticks: list[Tick] | None) -> list[tuple[int, int | None]] | None:
    """(log_time_us, charge %) of every companion tick record (`tick_records`): the charge its
    supervisor acted on at that tick (`TickRecord.battery_pct`, None where none was reported);
    None for a log whose tick records do not carry it (no such channel, or a log of schema 2 or
    older)."""
    if ticks is None or any(_TICK_CHARGE not in tick for _, tick in ticks):
        return None
    return [(t_us, tick[_TICK_CHARGE]) for t_us, tick in ticks]


def battery_span(
    batteries: Iterable[tuple[int, Battery]],
    charges: Iterable[tuple[int, int | None]] | None = None,
) -> tuple[Battery, Battery] | None:
    """The battery at the log's start and end: the first and the last of its `batteries`
    (`RawChannel.batteries`) with a charge; with the tick records' `charges` (`tick_charges`),
    the charge their first and last known one, the voltage still the SYS_STATUS'."""
    known = [b for _, b in batteries if b.remaining_pct is not None]
    if charges is None:
        return (known[0], known[-1]) if known else None
    pct = [c for _, c in charges if c is not None]
    if not pct:
        return None
    first, last = (known[0], known[-1]) if known else (Battery(None, None),) * 2
    return (dataclasses.replace(first, remaining_pct=pct[0]),
            dataclasses.replace(last, remaining_pct=pct[-1]))


def _finite(col: Iterable[float | None]) -> np.ndarray:
    """A series' finite numbers (a None, for no sample, dropped)."""
    values = np.array([v for v in col if v is not None], dtype=np.float64)
    return values[np.isfinite(values)]


def _pose_latencies(
    ticks: list[Tick] | None,
) -> tuple[list[float | None], list[float | None]] | None:
    """The tick records' own pose ages and the server's latencies (s, None where there was
    none); None for a log without them."""
    if not ticks or any(_POSE_AGE not in tick or _SERVER_LATENCY not in tick for _, tick in ticks):
        return None
    return [tick[_POSE_AGE] for _, tick in ticks], [tick[_SERVER_LATENCY] for _, tick in ticks]


def mocap_latency(ticks: list[Tick] | None) -> MocapLatency | None:
    """From the tick records' (`tick_records`) own pose ages and server latencies."""
    latencies = _pose_latencies(ticks)
    if latencies is None:
        return None
    age = _finite(latencies[0])
    if not age.size:
        return None
    server = _finite(latencies[1])
    return MocapLatency(
        float(np.median(server)) * 1e3 if server.size else None,
        float(server.max()) * 1e3 if server.size else None,
        float(np.median(age)) * 1e3,
        float(np.percentile(age, 99)) * 1e3,
    )


def vision_delay(log: FlightLog, ticks: list[Tick] | None) -> VisionDelay | None:
    """The own pose's delay from the camera to the forwarding (`VisionDelay`), per tick record
    (`tick_records`) the server's latency plus the pose's age, and the log's autopilot's
    parameter for it (its configuration's `link.autopilot`, PX4 where it names none, as the
    companion's default); None without the tick records' ages."""
    latencies = _pose_latencies(ticks)
    if latencies is None:
        return None
    ages, servers = latencies
    both = _finite(None if a is None or s is None else a + s
                   for a, s in zip(ages, servers, strict=True))
    delays = both if both.size else _finite(ages)
    if not delays.size:
        return None
    link = log.config.get("link")
    autopilot = link.get("autopilot", "px4") if isinstance(link, dict) else "px4"
    return VisionDelay(float(np.median(delays)) * 1e3, bool(both.size), int(delays.size),
                       DELAY_PARAMETER.get(autopilot, DELAY_PARAMETER["px4"]))


def steady_hover(log: FlightLog, ticks: list[Tick] | None) -> HoverFit | None:
    """`hover.hover_fit` of a companion's log: its flying ticks' inputs and outputs, eligible in
    the active phase (their tick record's, `tick_records`, at the same stamp) with the own pose
    fresh, each carrying the weight of the AgentParams in force, (m + w) g, by the thrust model
    logged first (a companion flies one); None without these channels or a stretch of steady
    hover.
    Only the fields read are taken from each record (`FlightLog.columns` flattens them all)."""
    if ticks is None or not all(log.has(t) for t in (TOPIC_PARAMS, TOPIC_INPUTS, TOPIC_OUTPUTS)):
        return None
    active_us = {t_us for t_us, tick in ticks if tick["phase"] == "active"}
    decode = codec.decoder(AgentParams)
    models = []
    lift_n = math.nan
    t_s, velocity, weight, active = [], [], [], []
    for r in log.records((TOPIC_PARAMS, TOPIC_INPUTS), order="write"):
        if r.topic == TOPIC_PARAMS:
            params: AgentParams = decode(codec.loads(r.data))
            lift_n = ForceLaw(params.force_law).lift_n
            models.append(params.thrust_model)
            continue
        tick = codec.loads(r.data)
        t_s.append(tick["time_s"])
        velocity.append(tick["velocity_enu_m_s"])
        weight.append(lift_n)
        active.append(r.log_time_us in active_us)
    outputs = [codec.loads(r.data) for r in log.topic_records(TOPIC_OUTPUTS)]
    n = min(len(t_s), len(outputs))  # a log cut short between a tick's inputs and outputs
    weight_n = np.array(weight[:n])
    return hover.hover_fit(
        np.array(t_s[:n], dtype=np.float64),
        np.array(velocity[:n], dtype=np.float64).reshape(n, 3),
        np.array([quat.tilt_rad(o["q_enu_flu"]) for o in outputs[:n]]),
        np.array(active[:n], dtype=bool) & np.isfinite(weight_n)
        & ~np.array([o["own_position_stale"] for o in outputs[:n]], dtype=bool),
        np.array([o["thrust_norm"] for o in outputs[:n]], dtype=np.float64),
        weight_n,
        models[0],
    )


def _intervals_s(stamps_us: np.ndarray) -> np.ndarray:
    return np.diff(np.sort(stamps_us)).astype(np.float64) * 1e-6


def _mean_rate_hz(dt: np.ndarray) -> float | None:
    """Intervals per second over the span of the intervals `dt` (s), when it lasts RATE_MIN_S."""
    span_s = float(dt.sum())
    return dt.size / span_s if span_s >= RATE_MIN_S else None


def _median_rate_hz(dt: np.ndarray, median: float) -> float | None:
    """1 / `median` of the intervals `dt` (s), when those at that rate last RATE_MIN_S."""
    if median <= 0 or dt[dt <= GAP_FACTOR * median].sum() < RATE_MIN_S:
        return None
    return 1.0 / median


def _stretches(t_us: np.ndarray, flag: np.ndarray, start_us: int) -> list[Gap]:
    """Runs of True in `flag`, from the first flagged tick to the first clear one after it."""
    out = []
    on = flag.astype(bool)
    edges = np.flatnonzero(np.diff(np.concatenate(([False], on, [False])).astype(np.int8)))
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        end = t_us[b] if b < len(t_us) else t_us[-1]
        out.append(Gap("mocap", (int(t_us[a]) - start_us) * 1e-6, (int(end) - int(t_us[a])) * 1e-6))
    return out


def summarize(log: FlightLog) -> LogSummary:
    start_us = log.start_us or 0
    channels = []
    gaps = []
    for topic, info in sorted(log.channels.items()):
        stamps = np.array([r.log_time_us for r in log.topic_records(topic)], dtype=np.int64)
        dt = _intervals_s(stamps)
        positive = dt[dt > 0]
        median = float(np.median(positive)) if positive.size else 0.0
        of_events = topic in EVENT_CHANNELS
        channels.append(
            ChannelSummary(
                topic,
                info.count,
                None if of_events else _median_rate_hz(dt, median),
                None if of_events else _mean_rate_hz(dt),
                float(dt.max()) if dt.size else 0.0,
                of_events,
            )
        )
        if topic in (TOPIC_INPUTS, TOPIC_OUTPUTS) and median > 0:
            sorted_stamps = np.sort(stamps)
            for i in np.flatnonzero(dt > GAP_FACTOR * median):
                gaps.append(Gap(topic, (sorted_stamps[i] - start_us) * 1e-6, float(dt[i])))
    controller = {t: log.columns(t) for t in (TOPIC_INPUTS, TOPIC_OUTPUTS) if log.has(t)}
    mocap_stale = []
    if (cols := controller.get(TOPIC_OUTPUTS)) and "own_position_stale" in cols:
        mocap_stale = _stretches(cols["log_time_us"], cols["own_position_stale"], start_us)
    rates = {c.topic: c.rate_hz for c in channels}
    events = []
    if log.has(TOPIC_EVENTS):
        for r in log.topic_records(TOPIC_EVENTS):
            e = json.loads(r.data)
            events.append(
                Event(
                    (r.log_time_us - start_us) * 1e-6,
                    e.get("kind", ""),
                    e.get("state", ""),
                    e.get("text", ""),
                )
            )
    signals = []
    for topic, topic_cols in controller.items():
        for name, col in topic_cols.items():
            if name in ("log_time_us", "mono_us") or col.dtype == object:
                continue
            values = col.astype(np.float64)
            finite = values[np.isfinite(values)]
            if finite.size:
                prefix = "in" if topic == TOPIC_INPUTS else "out"
                signals.append(
                    SignalRange(f"{prefix}.{name}", float(finite.min()), float(finite.max()))
                )
    start_utc = (
        datetime.datetime.fromtimestamp(start_us * 1e-6, datetime.UTC).isoformat(
            timespec="milliseconds"
        )
        if log.start_us is not None
        else "-"
    )
    raw = read_raw(log)  # one pass over the raw channel, most of a long flight's log
    ticks = tick_records(log)
    return LogSummary(
        path=str(log.path),
        kind=log_kind(log.role, log.vehicle_id, log.header.get("clock", "")),
        vehicle_id=log.vehicle_id,
        role=log.role,
        git_revision=log.header.get("git_revision", "unknown"),
        start_utc=start_utc,
        duration_s=log.duration_s,
        truncation=log.truncation,
        channels=tuple(channels),
        setpoint_rate_hz=rates.get(TOPIC_OUTPUTS),
        gaps=tuple(gaps),
        mocap_stale=tuple(mocap_stale),
        events=tuple(events),
        link=raw.link,
        signals=tuple(signals),
        mocap_latency=mocap_latency(ticks),
        vision_delay=vision_delay(log, ticks),
        battery=battery_span(raw.batteries, tick_charges(ticks)),
        hover=steady_hover(log, ticks),
    )


def format_summary(s: LogSummary, *, max_signals: int = 60) -> str:
    """The summary as `log info` prints it: a line only for what the log holds (no setpoint,
    tick-gap or mocap line without the tick channels, no events line without `/events`)."""
    topics = {c.topic for c in s.channels}
    lines = [
        f"log        {s.path}",
        f"kind       {s.kind}",
        f"revision   coop-fc {s.git_revision}",
        f"start      {s.start_utc}, duration {s.duration_s:.3f} s"
        + (f"  [cut short: {s.truncation}]" if s.truncation else ""),
    ]
    if s.battery is not None:
        first, last = s.battery
        volts = ("" if first.voltage_v is None and last.voltage_v is None else
                 f" ({_volts(first.voltage_v)} → {_volts(last.voltage_v)})")
        lines.append(f"battery    {first.remaining_pct} % → {last.remaining_pct} %{volts}")
    if {TOPIC_TICK, TOPIC_OUTPUTS} <= topics:
        lines.append(f"hover      {_hover(s.hover)}")
    if TOPIC_OUTPUTS in topics:
        lines.append(f"setpoints  {_rate(s.setpoint_rate_hz, 0, unit=' Hz')}")
    lines.append("channels   topic                     count    rate_hz    mean_hz   max_gap_s")
    for c in s.channels:
        row = (f"{c.topic:<24} {c.count:>6}   events, no rate" if c.events else
               f"{c.topic:<24} {c.count:>6} {_rate(c.rate_hz, 10)} {_rate(c.mean_hz, 10)} "
               f"{c.max_gap_s:>11.3f}")
        lines.append(f"           {row}")
    if topics & {TOPIC_INPUTS, TOPIC_OUTPUTS}:
        lines.append(f"gaps       {len(s.gaps)} (intervals > {GAP_FACTOR:g}x the median period)")
    for g in s.gaps[:20]:
        lines.append(f"           {g.topic} at {g.start_s:.3f} s: {g.length_s:.3f} s")
    if TOPIC_OUTPUTS in topics:
        lines.append(f"mocap      {len(s.mocap_stale)} stale stretch(es) (own pose missing or old)")
    for g in s.mocap_stale[:20]:
        lines.append(f"           from {g.start_s:.3f} s for {g.length_s:.3f} s")
    if s.mocap_latency is not None:
        lat = s.mocap_latency
        server = (
            f"server (mid-exposure → sent) median {lat.server_median_ms:.1f} ms, max "
            f"{lat.server_max_ms:.1f} ms; " if lat.server_median_ms is not None
            and lat.server_max_ms is not None else "server: not reported; "
        )
        lines.append(f"latency    own pose {server}age at the tick (received → tick) median "
                     f"{lat.age_median_ms:.1f} ms, p99 {lat.age_p99_ms:.1f} ms")
    if s.vision_delay is not None:
        v = s.vision_delay
        measured = ("mocap server latency + pose age at forwarding" if v.server_included
                    else "pose age at forwarding; the server reported no latency: add its own")
        lines.append(f"vision     delay ~{v.delay_ms:.0f} ms measured ({measured}, median over "
                     f"{v.ticks} ticks): set {v.parameter} ≈ {v.delay_ms:.0f}")
    if TOPIC_EVENTS in topics:
        lines.append(f"events     {len(s.events)}")
    for e in s.events:
        state = f" -> {e.state}" if e.state else ""
        lines.append(f"           {e.t_s:9.3f} s  {e.kind}{state}: {e.text}")
    if s.link is not None:
        k = s.link
        rated = k.span_s >= RATE_MIN_S
        lines.append(
            f"link       MAVLink over {k.span_s:.1f} s: tx {k.tx_bytes_per_s / 1000:.2f} kB/s, "
            f"rx {k.rx_bytes_per_s / 1000:.2f} kB/s (frame bytes: UDP payload)"
            if rated
            else f"link       MAVLink over {k.span_s:.3f} s: too short for rates"
        )
        lines.append("           way  message                          count    rate_hz     kB/s")
        for m in k.by_message:
            rate = _rate(m.rate_hz if rated else None, 10)
            load = _rate(m.bytes_per_s / 1000 if rated else None, 8, ".2f")
            lines.append(f"           {m.direction}   {m.name:<30} {m.count:>7} {rate} {load}")
    if s.signals:
        lines.append("signals    name                                          min          max")
        for sig in s.signals[:max_signals]:
            lines.append(f"           {sig.name:<40} {number(sig.minimum, '>12.5g')} "
                         f"{number(sig.maximum, '>12.5g')}")
        if len(s.signals) > max_signals:
            lines.append(f"           ... {len(s.signals) - max_signals} more (log export)")
    return "\n".join(lines)


def _rate(value: float | None, width: int, spec: str = ".1f", unit: str = "") -> str:
    """A rate right-aligned in `width` columns, with its unit; "–" where there is none."""
    return f"{value:>{width}{spec}}{unit}" if value is not None else f"{'–':>{width}}"


def _hover(fit: HoverFit | None) -> str:
    if fit is None:
        return (f"no steady hover in the active phase (speed ≤ {hover.SPEED_MAX_M_S:g} m/s, "
                f"acceleration ≤ {hover.ACCEL_MAX_M_S2:g} m/s², tilt ≤ "
                f"{math.degrees(hover.TILT_MAX_RAD):g}° for {hover.MIN_STRETCH_S:g} s)")
    f = fit.model.quadratic_factor
    return (f"{fit.thrust_norm:.2f} of full thrust over {fit.duration_s:.1f} s of steady hover "
            f"holding (m + w) g = {fit.weight_n:.2f} N, the model's hover {fit.model_hover:.2f} "
            f"(vehicle.thrust_model.max_thrust_n {fit.model.max_thrust_n:g} N"
            + (f", quadratic_factor {f:g}" if f else "")
            + f"); the hover fits max_thrust_n ≈ {fit.fitted_max_thrust_n:.1f} N"
            + (" (quadratic_factor kept)" if f else ""))


def _volts(value: float | None) -> str:
    return "–" if value is None else f"{value:.1f} V"

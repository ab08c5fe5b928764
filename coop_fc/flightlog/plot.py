"""`coop-fc log plot`: the thesis' chapter-5 figures from companion logs, on one time base.

Positions x, y, z per agent with references, spacing between agents, altitudes, speeds, attitude
(roll, pitch, yaw of the body FLU in the world ENU, named on the figure), angular speed and the 3D
trajectory, plus force components, limits active and, when a SITL truth log is given
(`sitl.truth_log.read_truth`: the lockstep run's or the real-time SITL process's), the vehicles'
true positions, the load and the cable tensions. Companion logs give the agent's own estimate
(inputs), the commanded attitude (outputs) and, when the raw MAVLink channel (of either backend)
holds the autopilot's ATTITUDE_QUATERNION (PX4) or ATTITUDE (ArduCopter), the measured attitude
and body rates (NED/FRD → ENU/FLU by `coop_fc.core.frames`), and, when a charge was known, the
battery's charge and pack voltage with the companion's battery thresholds: the charge the
companion's tick records carry (what its supervisor acted on), or, in a log of an older schema,
its SYS_STATUS' as the voltage always; the raw channel's from one pass over it, `log info`'s
(`mavlink_traffic.read_raw`), and of the sender the companion reads (not a gimbal's on the same
link). Time is seconds since the earliest record of all logs given, on the logs' shared time base
or, with `clocks` (`align_logs`: several companions' clocks put against the first's by the
mocap frames they received, `flightlog.align`), with each log's clock offset and drift taken off.

Logs that cannot be of one flight (`mismatches`: time spans that do not overlap, companions of
different teams) are still drawn, with a warning on every figure; `coop-fc log plot` says it on
stderr too.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from coop_fc.core import quat
from coop_fc.core.agent_controller import AgentParams
from coop_fc.core.vec import Vec3
from coop_fc.extras import needs
from coop_fc.flightlog import codec, mavlink_traffic
from coop_fc.flightlog.align import ClockOffset, Receptions, clock_offsets, to_reference_us
from coop_fc.flightlog.info import tick_charges, tick_records
from coop_fc.flightlog.output import earlier_files, output_folder
from coop_fc.flightlog.reader import FlightLog, LogFormatError
from coop_fc.flightlog.records import TOPIC_INPUTS, TOPIC_MAVLINK, TOPIC_OUTPUTS, TOPIC_PARAMS

if TYPE_CHECKING:
    from coop_fc.flightlog.replay import ReplayResult


@dataclasses.dataclass
class AgentSeries:
    name: str
    t_us: np.ndarray
    p_enu_m: np.ndarray
    """(N, 3); NaN where the agent had no position."""
    v_enu_m_s: np.ndarray
    p_ref_enu_m: np.ndarray | None = None
    """(N, 3); NaN on the axes the agent's objective in force did not read."""
    rpy_rad: np.ndarray | None = None
    """(M, 3) attitude (measured when available, else commanded) at `rpy_t_us`."""
    rpy_t_us: np.ndarray | None = None
    rpy_label: str = ""
    omega_rad_s: np.ndarray | None = None
    """(M, 3) body rates FLU at `rpy_t_us` (measured only)."""
    force_enu_n: np.ndarray | None = None
    limits: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)
    battery_t_us: np.ndarray | None = None
    """The stamps of the charge: the companion's ticks, or the autopilot's SYS_STATUS in a log
    whose tick records do not carry it; None when no charge was known."""
    battery_pct: np.ndarray | None = None
    """Charge, %, at `battery_t_us`; NaN where it was not known (battery_remaining -1)."""
    battery_v_t_us: np.ndarray | None = None
    """The autopilot's SYS_STATUS stamps (empty without one), when `battery_t_us` is set."""
    battery_v: np.ndarray | None = None
    """Pack voltage, V, at `battery_v_t_us`; NaN where it was not known (UINT16_MAX)."""
    battery_from_ticks: bool = False
    """The charge is the tick records' (else the SYS_STATUS')."""
    battery_thresholds: dict[str, float] = dataclasses.field(default_factory=dict)
    """The companion's battery checks in force (`BATTERY_THRESHOLDS` its configuration sets
    above 0, which turns a check off), by key."""


ATTITUDE_TITLE = ("body FLU (x forward, y left, z up) in world ENU (x east, y north, z up): "
                  "z-y′-x″ Euler angles")
"""The attitude figure's frames and angles: `quat.to_euler_zyx` of q_enu_flu, the commanded
attitude as logged and the measured one as `coop_fc.core.frames` turns the autopilot's NED/FRD
into. Against the autopilot's own angles (NED/FRD) the roll is the same, the pitch has the
opposite sign and the yaw is 90° minus its heading."""
ATTITUDE_AXES = ("roll [deg]\n> 0: right side down", "pitch [deg]\n> 0: nose down",
                 "yaw [deg]\nfrom east, counter-clockwise")


BATTERY_THRESHOLDS = ("supervisor.battery_takeoff_min_pct", "supervisor.battery_warn_pct",
                      "supervisor.battery_land_pct")
"""The companion's battery checks (`coop_fc.app.supervisor`), drawn on the battery figure when a
log's configuration holds them: no take-off below the first, a warning in flight at the second,
the team lands at the third."""

FIGURES = ("positions", "spacing", "altitudes", "speeds", "attitude", "angular_speed",
           "trajectory_3d", "force", "limits", "battery", "cable_tensions")
"""Every figure `plot_logs` draws, by name (`NAME.png`); which of them depends on the logs."""


def earlier_figures(out_dir: str | Path) -> list[Path]:
    """The files in `out_dir` named as a figure of `FIGURES` (an earlier plot's), in that order."""
    return earlier_files(out_dir, (f"{name}.png" for name in FIGURES))


def _vec(cols: dict[str, np.ndarray], name: str, n: int = 3) -> np.ndarray:
    return np.column_stack([cols[f"{name}[{i}]"].astype(float) for i in range(n)])


def _companion_series(log: FlightLog) -> AgentSeries:
    cin = log.columns(TOPIC_INPUTS)
    n = len(cin["log_time_us"])
    p = _vec(cin, "position_enu_m") if "position_enu_m[0]" in cin else np.full((n, 3), np.nan)
    p_ref = _vec(cin, "reference.position_enu_m")
    p_ref[~_reference_axes_read(log, n)] = np.nan
    s = AgentSeries(log.vehicle_id, cin["log_time_us"], p, _vec(cin, "velocity_enu_m_s"),
                    p_ref_enu_m=p_ref)
    if log.has(TOPIC_OUTPUTS):
        outs = log.payloads(TOPIC_OUTPUTS)
        t_out = np.array([r.log_time_us for r in log.topic_records(TOPIC_OUTPUTS)])
        s.force_enu_n = np.array([o["force_enu_n"] for o in outs], dtype=float)
        names = sorted({k for o in outs for k in o["limits_active"]})
        s.limits = {k: np.array([k in o["limits_active"] for o in outs]) for k in names}
        s.rpy_t_us = t_out
        s.rpy_rad = np.array([quat.to_euler_zyx(tuple(o["q_enu_flu"])) for o in outs])
        s.rpy_label = "commanded"
    batteries: tuple[tuple[int, mavlink_traffic.Battery], ...] = ()
    if log.has(TOPIC_MAVLINK):
        raw = mavlink_traffic.read_raw(log)  # one pass, most of a long flight's log
        measured = _measured_attitude(raw)
        if measured is not None:
            s.rpy_t_us, s.rpy_rad, s.omega_rad_s = measured
            s.rpy_label = "measured"
        batteries = raw.batteries
    charges = tick_charges(tick_records(log))
    if charges is None:
        charges = [(t, b.remaining_pct) for t, b in batteries]
    else:
        s.battery_from_ticks = True
    if any(pct is not None for _, pct in charges):
        nan = float("nan")
        s.battery_t_us = np.array([t for t, _ in charges], dtype=np.int64)
        s.battery_pct = np.array([nan if pct is None else pct for _, pct in charges], dtype=float)
        s.battery_v_t_us = np.array([t for t, _ in batteries], dtype=np.int64)
        s.battery_v = np.array([nan if b.voltage_v is None else b.voltage_v
                                for _, b in batteries], dtype=float)
        s.battery_thresholds = _battery_thresholds(log)
    return s


def _reference_axes_read(log: FlightLog, n: int) -> np.ndarray:
    """(n, 3) booleans per tick: the reference axes the objective terms in force read (the
    follower of Th. 5.2.1 reads only z). Every axis for ticks before any logged AgentParams."""
    read = np.ones((n, 3), dtype=bool)
    decode = codec.decoder(AgentParams)
    axes_by_payload: dict[bytes, np.ndarray] = {}
    current = np.ones(3, dtype=bool)
    tick = 0
    for r in log.records((TOPIC_PARAMS, TOPIC_INPUTS), order="write"):
        if r.topic == TOPIC_INPUTS:
            read[tick] = current
            tick += 1
            continue
        axes = axes_by_payload.get(r.data)
        if axes is None:
            params: AgentParams = decode(codec.loads(r.data))
            axes = np.zeros(3, dtype=bool)
            for term in params.terms:
                axes[list(term.reference_axes)] = True
            axes_by_payload[r.data] = axes
        current = axes
    return read


def _measured_attitude(
    raw: mavlink_traffic.RawChannel,
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The attitude and body rates the autopilot reported (`RawChannel.attitudes`: not a
    gimbal's or another system's): its ATTITUDE_QUATERNION messages, or its ATTITUDE messages
    when it sent no quaternion (ArduCopter), in the raw channel of either backend."""
    by_kind: dict[str, tuple[list[int], list[tuple[float, float, float]], list[Vec3]]] = {
        kind: ([], [], []) for kind in mavlink_traffic.ATTITUDE_MESSAGES
    }
    for t_us, kind, q_enu_flu, omega_flu in raw.attitudes:
        t, rpy, omega = by_kind[kind]
        t.append(t_us)
        rpy.append(quat.to_euler_zyx(q_enu_flu))
        omega.append(omega_flu)
    for t, rpy, omega in by_kind.values():
        if t:
            return np.array(t), np.array(rpy), np.array(omega)
    return None


def _battery_thresholds(log: FlightLog) -> dict[str, float]:
    """The `BATTERY_THRESHOLDS` a companion log's configuration sets above 0 (0: no check)."""
    found = {}
    for key in BATTERY_THRESHOLDS:
        section, name = key.split(".")
        table = log.config.get(section)
        value = table.get(name) if isinstance(table, dict) else None
        if isinstance(value, int | float) and not isinstance(value, bool) and value > 0:
            found[key] = float(value)
    return found


def _truth_series(log: FlightLog) -> tuple[list[AgentSeries], dict[str, Any]]:
    """Vehicles, load and cable tensions of a SITL truth log of either writer."""
    from sitl.truth_log import read_truth

    tr = read_truth(log)
    agents = [
        AgentSeries(f"{name} (truth)", tr.t_us, tr.vehicle_p[:, i], tr.vehicle_v[:, i],
                    p_ref_enu_m=None if tr.reference_p is None else tr.reference_p[:, i])
        for i, name in enumerate(tr.names)
    ]
    return agents, {"load": (tr.t_us, tr.load_p), "tension": (tr.t_us, tr.tension_n)}


_TIME_FIELDS = ("t_us", "rpy_t_us", "battery_t_us", "battery_v_t_us")
"""The stamps of an `AgentSeries` (µs on its log's timeline)."""


def _shifted(s: AgentSeries, clock: ClockOffset | None) -> AgentSeries:
    """The series with every stamp on the reference's timeline (`clock`: its log's clock
    against it; None: left on its own)."""
    if clock is None:
        return s
    stamps: dict[str, Any] = {name: _on_reference_us(t, clock) for name in _TIME_FIELDS
                              if (t := getattr(s, name)) is not None}
    return dataclasses.replace(s, **stamps)


def _on_reference_us(t_us: np.ndarray, clock: ClockOffset | None) -> np.ndarray:
    """A log's stamps on the reference's timeline (`clock` None: as they are)."""
    return t_us if clock is None else to_reference_us(clock, t_us)


def _span_on_reference_us(log: FlightLog, clock: ClockOffset | None) -> tuple[int, int] | None:
    """The log's first and last stamps on the reference's timeline; None for an empty log."""
    if log.start_us is None or log.end_us is None:
        return None
    start, end = _on_reference_us(np.array([log.start_us, log.end_us]), clock)
    return int(start), int(end)


_FRAME = "own_mocap_frame_number"
_AGE = "own_mocap_age_s"


def _receptions(log: FlightLog) -> Receptions | str:
    """The own mocap frames a companion log's tick records name, each received at the tick's
    time less the sample's age; else why there are none."""
    if log.role == "sitl-truth":
        return "a SITL truth log names no mocap frame"
    source = log.config.get("mocap", {}).get("source", "natnet")
    if source != "natnet":  # MocapSample.frame_number is then the companion's own count
        return (f"its mocap frames are counted by the companion, not numbered by the server "
                f"(mocap.source = {source!r})")
    ticks = tick_records(log) or []
    if not ticks or _FRAME not in ticks[0][1]:  # one schema for every record of a log
        return "its tick records name no mocap frame (a log written before they did)"
    seen = [(t_us, tick) for t_us, tick in ticks if tick[_FRAME] is not None]
    if not seen:
        return "its tick records name no own mocap frame (none was received)"
    return Receptions(np.array([tick[_FRAME] for _, tick in seen], dtype=np.int64),
                      np.array([t_us - tick[_AGE] * 1e6 for t_us, tick in seen]))


@dataclasses.dataclass(frozen=True)
class LogAlignment:
    """How one log is put on the timeline of the figures."""

    clock: ClockOffset | None
    """Its clock against the reference log's, taken off its stamps (`align.to_reference_us`);
    None: on its own clock (the reference's, or one that could not be aligned)."""
    text: str
    """What was done, and why: "LOG: clock offset +3.20 ms, drift +41.8 ppm against FIRST (…):
    aligned"."""


def align_logs(logs: Sequence[FlightLog]) -> list[LogAlignment] | None:
    """Each log's clock against the first companion log's whose ticks name mocap frames (the
    reference), from the frames both received (`align.clock_offsets`); a log that cannot be put
    against it (a truth log, an older log, too few frames in common) stays on its own clock,
    saying why. None for fewer than two companion logs: nothing to align."""
    if sum(log.role != "sitl-truth" for log in logs) < 2:
        return None
    found = [_receptions(log) for log in logs]
    out = [LogAlignment(None, f"{log.path}: not aligned: {r}; on its own clock"
                        if isinstance(r, str) else "") for log, r in zip(logs, found, strict=True)]
    seen = [i for i, r in enumerate(found) if isinstance(r, Receptions)]
    if not seen:
        return out
    receptions = [r for r in found if isinstance(r, Receptions)]
    ref = logs[seen[0]].path
    out[seen[0]] = LogAlignment(None, f"{ref}: the clock the others are aligned to "
                                   f"({len(np.unique(receptions[0].frame_numbers))} mocap frames)")
    for i, est in zip(seen[1:], clock_offsets(receptions) if len(seen) > 1 else [], strict=True):
        path = logs[i].path
        if isinstance(est, ClockOffset):
            drift = "" if est.drift_ppm is None else f", drift {_signed(est.drift_ppm, 1)} ppm"
            how = "aligned" if est.drift_ppm is not None else (
                f"aligned by the offset alone: {est.no_drift}")
            out[i] = LogAlignment(est, (
                f"{path}: clock offset {_signed(est.offset_us * 1e-3, 2)} ms{drift} against "
                f"{ref} ({est.shared_frames} shared mocap frames, spread "
                f"{est.spread_us * 1e-3:.2f} ms): {how}"))
        else:
            out[i] = LogAlignment(
                None, f"{path}: not aligned against {ref}: {est.reason}; on its own clock")
    return out


def _signed(value: float, decimals: int) -> str:
    """`value` with its sign, a minus as printed ("−3.21")."""
    return f"{'−' if value < 0 else '+'}{abs(value):.{decimals}f}"


def spacing_pairs(sources: list[list[AgentSeries]]) -> list[tuple[AgentSeries, AgentSeries]]:
    """Every pair of agents within each source (the companions' logs; each truth log)."""
    return [pair for agents in sources for pair in itertools.combinations(agents, 2)]


def mismatches(logs: Sequence[FlightLog],
               clocks: Sequence[ClockOffset | None] | None = None) -> list[str]:
    """Why the logs may not be of one flight, one line each: two logs whose time spans do not
    overlap (another flight, or clocks far apart), on the reference's timeline with `clocks`
    (`align_logs`'), companion logs whose configurations name different teams (`bus.team`; a
    truth log names none), and two companion logs of one vehicle. Empty when nothing is amiss."""
    found = []
    on = clocks if clocks is not None else [None] * len(logs)
    spans = sorted(
        (*span, str(log.path)) for log, clock in zip(logs, on, strict=True)
        if (span := _span_on_reference_us(log, clock)) is not None
    )
    for (_, end_a, a), (start_b, _, b) in itertools.combinations(spans, 2):
        if start_b > end_a:
            found.append(f"the logs do not overlap in time: {b} starts "
                         f"{(start_b - end_a) * 1e-6:.1f} s after {a} ends")
    teams = {str(log.path): team for log in logs if (team := _team(log)) is not None}
    if len(set(teams.values())) > 1:
        named = ", ".join(f"{path} team {team!r}" for path, team in teams.items())
        found.append(f"the logs name different teams: {named}")
    by_vehicle: dict[str, list[str]] = {}
    for log in logs:
        if log.role != "sitl-truth":
            by_vehicle.setdefault(log.vehicle_id, []).append(str(log.path))
    for vehicle, paths in by_vehicle.items():
        if len(paths) > 1:  # drawn twice under one name
            found.append(f"the logs are of one vehicle twice: {' and '.join(paths)} are both "
                         f"{vehicle!r}")
    return found


def _team(log: FlightLog) -> str | None:
    """The team a companion log's configuration names; None for a log without one."""
    bus = log.config.get("bus")
    team = bus.get("team") if isinstance(bus, dict) else None
    return team if isinstance(team, str) else None


def plot_logs(logs: Sequence[FlightLog], out_dir: str | Path,
              clocks: Sequence[ClockOffset | None] | None = None) -> list[Path]:
    """Write the figures (PNG) into `out_dir`; returns their paths. `clocks`, one per log
    (`align_logs`'), put its stamps on the reference's timeline; without them every log is on
    its own clock. Each
    figure carries the `mismatches` of the logs, if any, as its title."""
    with needs("plot"):
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

    if not logs:
        raise ValueError("no logs to plot")
    out = output_folder(Path(out_dir))
    agents: list[AgentSeries] = []
    # Spacing is drawn between agents of one source: the companions' estimates, or one truth
    # log's vehicles (a vehicle's estimate against its own truth is no spacing).
    sources: list[list[AgentSeries]] = [[]]
    extra: dict[str, Any] = {}
    log_clocks = clocks if clocks is not None else [None] * len(logs)
    for log, clock in zip(logs, log_clocks, strict=True):
        if log.role == "sitl-truth":
            truth_agents, truth_extra = _truth_series(log)
            truth_agents = [_shifted(a, clock) for a in truth_agents]
            agents += truth_agents
            sources.append(truth_agents)
            extra.update({k: (_on_reference_us(t, clock), v) for k, (t, v) in truth_extra.items()})
        elif log.has(TOPIC_INPUTS):
            agents.append(_shifted(_companion_series(log), clock))
            sources[0].append(agents[-1])
        elif TOPIC_INPUTS in log.channels:  # a companion that refused: no flying tick logged
            why = (f"the log is cut short ({log.truncation})" if log.truncated
                   else "the companion never flew")
            raise LogFormatError(
                f"{log.path}: its {TOPIC_INPUTS} channel holds no records ({why}): nothing to plot"
            )
        else:
            cut = f"; the log is cut short ({log.truncation})" if log.truncated else ""
            raise LogFormatError(
                f"{log.path}: neither a companion log with {TOPIC_INPUTS} nor a SITL truth "
                f"log{cut}"
            )
    t0 = min(span[0] for log, clock in zip(logs, log_clocks, strict=True)
             if (span := _span_on_reference_us(log, clock)) is not None)
    warning = "\n".join(
        textwrap.fill(f"warning: {w}", 110, break_long_words=False, break_on_hyphens=False)
        for w in mismatches(logs, clocks)
    )

    def ts(t_us: np.ndarray) -> np.ndarray:
        return (t_us.astype(np.int64) - t0) * 1e-6

    written: list[Path] = []

    def save(fig: Any, name: str) -> None:
        assert name in FIGURES, name  # earlier_figures finds every figure drawn
        if warning:
            fig.suptitle(warning, color="tab:red", fontsize=7)
        fig.tight_layout()
        path = out / f"{name}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)

    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 7))
    for ax, i, label in zip(axes, range(3), ("x", "y", "z"), strict=True):
        for a in agents:
            line, = ax.plot(ts(a.t_us), a.p_enu_m[:, i], label=a.name)
            if a.p_ref_enu_m is not None and not np.isnan(a.p_ref_enu_m[:, i]).all():
                ax.plot(ts(a.t_us), a.p_ref_enu_m[:, i], "--", color=line.get_color(),
                        label=f"{a.name} ref")
        ax.set_ylabel(f"{label} [m]")
        ax.grid(True)
    # One legend for the three axes: a reference may be drawn on some of them only.
    legend = {lab: h for ax in axes for h, lab in zip(*ax.get_legend_handles_labels(), strict=True)}
    axes[0].legend(legend.values(), legend.keys(), fontsize=7, ncol=2)
    axes[-1].set_xlabel("t [s]")
    save(fig, "positions")

    pairs = spacing_pairs(sources)
    if pairs:
        fig, ax = plt.subplots(figsize=(8, 4))
        for a, b in pairs:
            # None outside b's records: a clamped end would draw a spacing nobody logged.
            pb = np.column_stack([np.interp(a.t_us, b.t_us, b.p_enu_m[:, i], np.nan, np.nan)
                                  for i in range(3)])
            ax.plot(ts(a.t_us), np.linalg.norm(a.p_enu_m - pb, axis=1), label=f"{a.name}–{b.name}")
        ax.set_ylabel("spacing [m]")
        ax.set_xlabel("t [s]")
        ax.legend(fontsize=7)
        ax.grid(True)
        save(fig, "spacing")

    fig, ax = plt.subplots(figsize=(8, 4))
    for a in agents:
        ax.plot(ts(a.t_us), a.p_enu_m[:, 2], label=a.name)
    if "load" in extra:
        ax.plot(ts(extra["load"][0]), extra["load"][1][:, 2], "k", label="load")
    ax.set_ylabel("altitude z [m]")
    ax.set_xlabel("t [s]")
    ax.legend(fontsize=7)
    ax.grid(True)
    save(fig, "altitudes")

    fig, ax = plt.subplots(figsize=(8, 4))
    for a in agents:
        ax.plot(ts(a.t_us), np.linalg.norm(a.v_enu_m_s, axis=1), label=a.name)
    ax.set_ylabel("speed [m/s]")
    ax.set_xlabel("t [s]")
    ax.legend(fontsize=7)
    ax.grid(True)
    save(fig, "speeds")

    with_att = [a for a in agents if a.rpy_rad is not None and a.rpy_t_us is not None]
    if with_att:
        fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 7))
        for ax, i, label in zip(axes, range(3), ATTITUDE_AXES, strict=True):
            for a in with_att:
                assert a.rpy_rad is not None and a.rpy_t_us is not None
                ax.plot(ts(a.rpy_t_us), np.degrees(a.rpy_rad[:, i]),
                        label=f"{a.name} ({a.rpy_label})")
            ax.set_ylabel(label, fontsize=8)
            ax.grid(True)
        axes[0].set_title(ATTITUDE_TITLE, fontsize=8)
        axes[0].legend(fontsize=7)
        axes[-1].set_xlabel("t [s]")
        save(fig, "attitude")

    with_rates = [a for a in agents if a.omega_rad_s is not None]
    if with_rates:
        fig, ax = plt.subplots(figsize=(8, 4))
        for a in with_rates:
            assert a.omega_rad_s is not None and a.rpy_t_us is not None
            ax.plot(ts(a.rpy_t_us), np.linalg.norm(a.omega_rad_s, axis=1), label=a.name)
        ax.set_ylabel("angular speed [rad/s]")
        ax.set_xlabel("t [s]")
        ax.legend(fontsize=7)
        ax.grid(True)
        save(fig, "angular_speed")

    fig = plt.figure(figsize=(7, 6))
    ax3 = fig.add_subplot(projection="3d")
    for a in agents:
        ax3.plot(a.p_enu_m[:, 0], a.p_enu_m[:, 1], a.p_enu_m[:, 2], label=a.name)
    if "load" in extra:
        lp = extra["load"][1]
        ax3.plot(lp[:, 0], lp[:, 1], lp[:, 2], "k", label="load")
    ax3.set_xlabel("x [m]")
    ax3.set_ylabel("y [m]")
    ax3.set_zlabel("z [m]")
    ax3.legend(fontsize=7)
    save(fig, "trajectory_3d")

    with_force = [a for a in agents if a.force_enu_n is not None]
    if with_force:
        fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 7))
        for ax, i, label in zip(axes, range(3), ("F_x", "F_y", "F_z"), strict=True):
            for a in with_force:
                assert a.force_enu_n is not None and a.rpy_t_us is not None
                ax.plot(ts(a.t_us[: len(a.force_enu_n)]), a.force_enu_n[:, i], label=a.name)
            ax.set_ylabel(f"{label} [N]")
            ax.grid(True)
        axes[0].legend(fontsize=7)
        axes[-1].set_xlabel("t [s]")
        save(fig, "force")

        fig, ax = plt.subplots(figsize=(8, 3 + 0.3 * len(with_force)))
        row = 0
        labels = []
        for a in with_force:
            for name, on in a.limits.items():
                t = ts(a.t_us[: len(on)])
                ax.fill_between(t, row + 0.1, row + 0.9, where=on, step="post")
                labels.append(f"{a.name}: {name}")
                row += 1
        ax.set_yticks([i + 0.5 for i in range(row)], labels, fontsize=7)
        # The flight's ticks, also with no limit active (the axis was 0-1 s then).
        ticks = np.concatenate([ts(a.t_us[: len(a.force_enu_n)]) for a in with_force
                                if a.force_enu_n is not None])
        if len(ticks):
            ax.set_xlim(ticks.min(), ticks.max())
        ax.set_xlabel("t [s]")
        ax.set_title("limits active" if row else "limits active: none")
        save(fig, "limits")

    with_battery = [a for a in agents if a.battery_t_us is not None]
    if with_battery:
        fig, axes = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
        for a in with_battery:
            assert a.battery_t_us is not None and a.battery_pct is not None
            assert a.battery_v_t_us is not None and a.battery_v is not None
            line, = axes[0].plot(ts(a.battery_t_us), a.battery_pct, label=a.name)
            axes[1].plot(ts(a.battery_v_t_us), a.battery_v, color=line.get_color(),
                         label=a.name)
        # One line per threshold and value; the agents named when they set it differently.
        for key, style in zip(BATTERY_THRESHOLDS, (":", "-.", "--"), strict=True):
            by_value: dict[float, list[str]] = {}
            for a in with_battery:
                if key in a.battery_thresholds:
                    by_value.setdefault(a.battery_thresholds[key], []).append(a.name)
            for value, names in by_value.items():
                whose = f" ({', '.join(names)})" if len(by_value) > 1 else ""
                axes[0].axhline(value, linestyle=style, color="tab:red",
                                label=f"{key} {value:g} %{whose}")
        axes[0].set_ylabel("charge [%]")
        axes[0].legend(fontsize=7)
        axes[1].set_ylabel("pack voltage [V]")
        if all(np.isnan(a.battery_v).all() for a in with_battery if a.battery_v is not None):
            axes[1].set_title("pack voltage: not reported", fontsize=8)
        from_ticks = {a.battery_from_ticks for a in with_battery}
        axes[0].set_title("charge: " + " and ".join(
            ("the companion's tick records" if ticks else "the autopilot's SYS_STATUS")
            for ticks in sorted(from_ticks, reverse=True)), fontsize=8)
        for ax in axes:
            ax.grid(True)
        axes[-1].set_xlabel("t [s]")
        save(fig, "battery")

    if "tension" in extra:
        fig, ax = plt.subplots(figsize=(8, 4))
        t, tension = extra["tension"]
        for i in range(tension.shape[1]):
            ax.plot(ts(t), tension[:, i], label=f"cable {i}")
        ax.set_ylabel("tension [N]")
        ax.set_xlabel("t [s]")
        ax.legend(fontsize=7)
        ax.grid(True)
        save(fig, "cable_tensions")
    return written


def _pick(record: Any, name: str, index: int | None) -> float:
    value = record[name] if index is None else record[name][index]
    return float(value)


def plot_replay_comparison(result: ReplayResult, out_dir: Path, changes: str = "") -> list[Path]:
    """Thrust, force and attitude: replayed (and logged, when there is a log) against time;
    `changes`, the parameter changes replayed, is the title (and the PNG's Description)."""
    with needs("plot"):
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

    from coop_fc.flightlog import codec

    t = np.array(result.time_s)
    new = [codec.to_jsonable(o) for o in result.replayed]
    fig, axes = plt.subplots(5, 1, sharex=True, figsize=(8, 10))
    series = [("thrust_norm", None, "thrust [0-1]")] + [
        ("force_enu_n", i, f"F_{c} [N]") for i, c in enumerate("xyz")
    ]
    for ax, (name, i, label) in zip(axes, series, strict=False):
        ax.plot(t, [_pick(o, name, i) for o in new], label="replayed")
        if result.logged:
            ax.plot(t, [_pick(o, name, i) for o in result.logged], "--", label="logged")
        ax.set_ylabel(label)
        ax.grid(True)
    tilt_new = [math.degrees(quat.tilt_rad(tuple(o["q_enu_flu"]))) for o in new]
    axes[4].plot(t, tilt_new, label="replayed")
    if result.logged:
        tilt_old = [math.degrees(quat.tilt_rad(tuple(o["q_enu_flu"]))) for o in result.logged]
        axes[4].plot(t, tilt_old, "--", label="logged")
    axes[4].set_ylabel("tilt [deg]")
    axes[4].grid(True)
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel("t [s]")
    if changes:
        fig.suptitle(f"replayed with {changes}", fontsize=8, wrap=True)
    fig.tight_layout()
    path = out_dir / "replay_comparison.png"
    fig.savefig(path, dpi=110, metadata={"Description": changes} if changes else None)
    plt.close(fig)
    return [path]

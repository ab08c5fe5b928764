"""The simulator's ground-truth logs (MCAP, role `sitl-truth`) and their one reader.

Two writers: the lockstep run (`write_truth_log`, one JSON-schema'd channel per record type,
stamped with lockstep time) and the real-time SITL process (`sitl.process`, one `TruthSample`
per record on `PROCESS_TRUTH_TOPIC`, stamped with simulated time). `read_truth` turns either into
the same arrays, used by the figures and by the demo's scoring.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from coop_fc import typed_config
from coop_fc.core.quat import tilt_rad
from coop_fc.flightlog.reader import FlightLog, LogFormatError
from coop_fc.flightlog.records import TOPIC_TRUTH_PHASE
from coop_fc.flightlog.writer import LogHeader, LogWriter, TimeAnchor, git_revision

if TYPE_CHECKING:
    from sitl.lockstep import RunResult

PROCESS_TRUTH_TOPIC = "/sitl/truth"

Vec3T = tuple[float, float, float]


@dataclass(frozen=True)
class VehicleTruth:
    name: str
    position_enu_m: Vec3T
    velocity_enu_m_s: Vec3T
    tilt_rad: float
    reference_enu_m: Vec3T
    thrust_setpoint: float
    dropped_terms: tuple[str, ...]


@dataclass(frozen=True)
class LoadTruth:
    position_enu_m: Vec3T
    velocity_enu_m_s: Vec3T
    q_enu_flu: tuple[float, float, float, float]
    on_ground: bool


@dataclass(frozen=True)
class CablesTruth:
    tension_n: tuple[float, ...]
    slack: tuple[bool, ...]


@dataclass(frozen=True)
class PhaseTruth:
    phase: str


def write_truth_log(result: RunResult, path: Path, started: TimeAnchor | None = None) -> Path:
    """The run's ground truth as an MCAP log; `started` anchors simulated time 0 (the wall clock
    when the run began; default: now)."""
    tr = result.trace
    header = LogHeader(
        vehicle_id="sitl", role="sitl-truth", clock="lockstep",
        config=typed_config.to_dict(result.scenario.scenario), git_revision=git_revision(),
    )
    # An offline writer, faster than the disk: an unbounded queue keeps every record of the run
    # (the companion's bounded one drops what a long run enqueues beyond it). Records are stamped
    # in simulated µs.
    with LogWriter(path, header, anchor=started or TimeAnchor.zero_now(), fsync=False,
                   queue_limit=sys.maxsize) as log:
        vehicles = [log.channel(f"/truth/vehicle/{n}", VehicleTruth) for n in tr.names]
        load = log.channel("/truth/load", LoadTruth)
        cables = log.channel("/truth/cables", CablesTruth)
        phase = log.channel(TOPIC_TRUTH_PHASE, PhaseTruth)
        last_phase = None
        for k, t in enumerate(tr.t_s):
            us = round(t * 1e6)
            for i, ch in enumerate(vehicles):
                ch.write(us, VehicleTruth(
                    tr.names[i], tr.vehicle_p[k][i], tr.vehicle_v[k][i],
                    tr.vehicle_tilt_rad[k][i], tr.reference_p[k][i], tr.thrust_sp[k][i],
                    tr.dropped_terms[k][i],
                ))
            load.write(us, LoadTruth(tr.load_p[k], tr.load_v[k], tr.load_q[k],
                                     tr.load_on_ground[k]))
            cables.write(us, CablesTruth(tr.tension_n[k], tr.slack[k]))
            if tr.phase[k] != last_phase:
                phase.write(us, PhaseTruth(tr.phase[k]))
                last_phase = tr.phase[k]
    return path


@dataclass(frozen=True)
class TruthSeries:
    """Ground truth as arrays on the log's time base (ENU, SI units).

    `vehicle_p`, `vehicle_v` [sample, vehicle, xyz], `vehicle_tilt_rad` [sample, vehicle],
    `load_p`, `load_v` [sample, xyz], `tension_n`, `slack` [sample, cable]; `reference_p`
    [sample, vehicle, xyz] only in the lockstep log (the real-time SITL does not see references).
    """

    t_us: np.ndarray
    names: tuple[str, ...]
    vehicle_p: np.ndarray
    vehicle_v: np.ndarray
    vehicle_tilt_rad: np.ndarray
    load_p: np.ndarray
    load_v: np.ndarray
    tension_n: np.ndarray
    slack: np.ndarray
    reference_p: np.ndarray | None = None

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays `sitl.outcome.flight_criteria` judges."""
        return {"vehicle_p": self.vehicle_p, "vehicle_tilt_rad": self.vehicle_tilt_rad,
                "load_p": self.load_p, "load_v": self.load_v,
                "tension_n": self.tension_n, "slack": self.slack}


def read_truth(log: FlightLog) -> TruthSeries:
    """The ground truth of a `sitl-truth` log of either writer; LogFormatError when it has none
    (saying so when the log is cut short: its records may be past the cut)."""
    if log.has(PROCESS_TRUTH_TOPIC):
        return _read_process_truth(log)
    if log.has("/truth/load"):
        return _read_lockstep_truth(log)
    raise LogFormatError(
        f"{log.path}: no ground truth ({PROCESS_TRUTH_TOPIC} or /truth/load records)"
        + _if_cut(log)
    )


def _if_cut(log: FlightLog) -> str:
    """What a missing-truth error adds for a log cut short (its records may be past the cut)."""
    return f"; the log is cut short ({log.truncation})" if log.truncated else ""


def _read_process_truth(log: FlightLog) -> TruthSeries:
    samples = log.payloads(PROCESS_TRUTH_TOPIC)
    if not samples:
        raise ValueError(f"{log.path}: {PROCESS_TRUTH_TOPIC} has no records")
    t_us = np.array([r.log_time_us for r in log.topic_records(PROCESS_TRUTH_TOPIC)], np.int64)
    vehicles = log.config.get("scenario", {}).get("vehicles", [])
    n = len(samples[0]["vehicles"])
    names = tuple(v["name"] for v in vehicles) if len(vehicles) == n else tuple(
        f"vehicle{i}" for i in range(n))
    return TruthSeries(
        t_us=t_us, names=names,
        vehicle_p=np.array([[v["position_enu_m"] for v in s["vehicles"]] for s in samples]),
        vehicle_v=np.array([[v["velocity_enu_m_s"] for v in s["vehicles"]] for s in samples]),
        vehicle_tilt_rad=np.array(
            [[tilt_rad(tuple(v["q_enu_flu"])) for v in s["vehicles"]] for s in samples]),
        load_p=np.array([s["load"]["position_enu_m"] for s in samples]),
        load_v=np.array([s["load"]["velocity_enu_m_s"] for s in samples]),
        tension_n=np.array([s["cable_tensions_n"] for s in samples], dtype=float),
        slack=np.array([s["cable_slack"] for s in samples], dtype=bool),
    )


def _read_lockstep_truth(log: FlightLog) -> TruthSeries:
    def vec(c: dict[str, np.ndarray], name: str) -> np.ndarray:
        return np.column_stack([c[f"{name}[{i}]"].astype(float) for i in range(3)])

    def indexed(c: dict[str, np.ndarray], name: str) -> np.ndarray:
        keys = sorted((k for k in c if k.startswith(f"{name}[")),
                      key=lambda k: int(k[len(name) + 1:-1]))
        return np.column_stack([c[k] for k in keys])

    topics = sorted(t for t in log.channels if t.startswith("/truth/vehicle/"))
    every = [log.columns(t) for t in (*topics, "/truth/load", "/truth/cables")]
    # Each step is one record per channel: a log cut mid-step has some channels one step ahead.
    steps = min(len(c["log_time_us"]) for c in every)
    if steps == 0:
        raise LogFormatError(f"{log.path}: no whole step of ground truth{_if_cut(log)}")
    *cols, load, cables = ({k: v[:steps] for k, v in c.items()} for c in every)
    return TruthSeries(
        t_us=load["log_time_us"].astype(np.int64),
        names=tuple(t.rsplit("/", 1)[-1] for t in topics),
        vehicle_p=np.stack([vec(c, "position_enu_m") for c in cols], axis=1),
        vehicle_v=np.stack([vec(c, "velocity_enu_m_s") for c in cols], axis=1),
        vehicle_tilt_rad=np.column_stack([c["tilt_rad"].astype(float) for c in cols]),
        load_p=vec(load, "position_enu_m"), load_v=vec(load, "velocity_enu_m_s"),
        tension_n=indexed(cables, "tension_n").astype(float),
        slack=indexed(cables, "slack").astype(bool),
        reference_p=np.stack([vec(c, "reference_enu_m") for c in cols], axis=1),
    )

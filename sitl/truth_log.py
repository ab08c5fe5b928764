"""The simulator's ground-truth log: an MCAP file (role `sitl-truth`) through the project's
flight-log writer, one JSON-schema'd channel per record type, stamped with lockstep time."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from coop_fc import typed_config
from coop_fc.flightlog.writer import LogHeader, LogWriter
from sitl.lockstep import RunResult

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


def write_truth_log(result: RunResult, path: Path) -> Path:
    tr = result.trace
    header = LogHeader(
        vehicle_id="sitl", role="sitl-truth", clock="lockstep",
        config=typed_config.to_dict(result.scenario.scenario),
    )
    with LogWriter(path, header, fsync=False) as log:
        vehicles = [log.channel(f"/truth/vehicle/{n}", VehicleTruth) for n in tr.names]
        load = log.channel("/truth/load", LoadTruth)
        cables = log.channel("/truth/cables", CablesTruth)
        phase = log.channel("/truth/phase", PhaseTruth)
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

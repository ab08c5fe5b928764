"""Flight-log records of the companion (one MCAP channel each; see docs/companion.md).

Every tick writes one `TickRecord`: its inputs (mocap, telemetry, reference), the supervisor's
observation and decision, the controller's internals and the setpoint put on the wire. Events,
leader-command verdicts and the raw MAVLink datagrams in both directions go to their own channels.
All stamps are the companion's monotonic clock in µs (the writer anchors it to wall time).
"""

from __future__ import annotations

import dataclasses

from coop_fc.core.quat import Quat
from coop_fc.core.vec import Vec3

TOPIC_TICK = "companion/tick"
TOPIC_EVENT = "companion/event"
TOPIC_COMMAND = "companion/command"
TOPIC_MAVLINK = "mavlink/raw"


@dataclasses.dataclass(frozen=True)
class TickRecord:
    phase: str
    control: str  # idle / fly / none
    vertical: str
    health: str
    failsafe: str
    # inputs
    own_position_enu_m: Vec3 | None
    own_mocap_age_s: float | None
    velocity_enu_mps: Vec3  # the velocity the damping used
    velocity_source: str  # "mocap" (filtered) or "autopilot"
    neighbours_enu_m: tuple[tuple[str, Vec3 | None], ...]
    reference_enu_m: Vec3
    heartbeat_age_s: float | None
    armed: bool
    custom_mode: int
    autopilot_velocity_enu_mps: Vec3
    # internals
    psi: float
    gradient_n: Vec3
    force_enu_n: Vec3
    limited_force_enu_n: Vec3
    dropped_terms: tuple[str, ...]
    limits_active: tuple[str, ...]
    # output
    sent: bool
    q_enu_flu: Quat
    thrust: float
    compute_us: float  # time spent in this tick before the send


@dataclasses.dataclass(frozen=True)
class EventRecord:
    phase: str
    text: str


@dataclasses.dataclass(frozen=True)
class CommandRecord:
    accepted: bool
    code: str
    reason: str
    kind: str | None


@dataclasses.dataclass(frozen=True)
class MavlinkRecord:
    direction: str  # "in" from the autopilot, "out" to it
    data: bytes

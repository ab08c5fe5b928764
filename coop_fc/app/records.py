"""Flight-log records the companion adds to those of the log layer (see docs/companion.md).

The controller's own records go on the log layer's channels (`coop_fc.flightlog.records`): the
`AgentParams` on every change, the `ControllerState` at start, and per flying tick the exact
`TickInputs` handed to `agent_controller.step` and the `TickOutputs` it returned, so that
`coop-fc log replay` re-runs the flight bit for bit. Events go to `/events` (`LogEvent`), raw
MAVLink to `/mavlink` (`MavlinkFrame`). What only the runtime knows is recorded here: every
tick's `TickRecord` (the supervisor's decision, telemetry, the raw mocap sample, the setpoint put
on the wire) on `TOPIC_TICK` and every leader command's verdict on `TOPIC_COMMAND` (channels
named in `coop_fc.flightlog.records`, where the log tools read them). Stamps are the companion's
monotonic clock, µs.
"""

from __future__ import annotations

import dataclasses

from coop_fc.core.quat import Quat
from coop_fc.core.vec import Vec3
from coop_fc.flightlog.codec import since_schema


@dataclasses.dataclass(frozen=True)
class TickRecord:
    """One tick of the runtime, whether or not the controller ran (idle, none)."""

    phase: str
    control: str
    """idle / fly / none (supervisor.Control)."""
    vertical: str
    health: str
    failsafe: str
    own_mocap_enu_m: Vec3 | None
    """The latest raw mocap position of the own body (the controller gets the filtered one)."""
    own_mocap_age_s: float | None
    """Age of that sample at this tick (receive → tick), s."""
    mocap_server_latency_s: float | None
    """The mocap server's own latency for that sample (camera mid-exposure → transmit), s; None
    before the server's clock rate is measured or when it sends no high-resolution stamps."""
    velocity_source: str
    """Which velocity the damping used: "mocap" (filtered) or "autopilot"."""
    heartbeat_age_s: float | None
    armed: bool
    custom_mode: int
    autopilot_velocity_enu_mps: Vec3
    sent: bool
    """A setpoint went on the wire this tick (False: control "none", or withheld)."""
    q_enu_flu: Quat
    """The setpoint of this tick (the controller's, or the idle one)."""
    thrust: float
    """Normalised collective thrust 0..1 of that setpoint."""
    compute_us: float
    """Time spent in this tick before the send, µs (on the ground it includes reading the
    team's messages; in flight they are read after the send)."""
    timesync_offset_ns: int | None
    """TIMESYNC estimate: autopilot clock − companion monotonic clock, ns (None: no reply yet)."""
    timesync_rtt_ns: int | None
    """Round trip of the TIMESYNC sample the offset comes from, ns."""
    timesync_converged: bool
    """Forwarded mocap is stamped in the autopilot's clock (else in the companion's)."""
    fused_estimate_age_s: float | None = since_schema(2, None)
    """Age of the autopilot's latest LOCAL_POSITION_NED at this tick, s (None: none yet). With
    own mocap stale, past `supervisor.autopilot_velocity_stale_s` it hands the vehicle back
    (records of older logs read None)."""
    battery_pct: int | None = since_schema(3, None)
    """The battery's charge the supervisor acts on at this tick: the autopilot's SYS_STATUS
    battery_remaining, % (None: none reported, -1, or a record of an older log)."""
    own_mocap_frame_number: int | None = since_schema(3, None)
    """The mocap server's frame number of the own sample (`MocapSample.frame_number`; None: no
    sample yet, or a record of an older log). Every companion of a team receives the same
    frames, so a frame received at the tick's time minus `own_mocap_age_s` is an event common
    to their logs: `coop-fc log plot` aligns their clocks on these (`flightlog.align`). With
    `mocap.source = "motioncapture"` it is the source's count of frames read, not aligned by."""


@dataclasses.dataclass(frozen=True)
class CommandRecord:
    accepted: bool
    code: str
    reason: str
    kind: str | None

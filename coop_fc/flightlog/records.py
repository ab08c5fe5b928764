"""The channels of a coop-fc flight log and the record types the log layer itself defines.

Per tick the companion writes, in this order and with the tick's monotonic stamp:
`TOPIC_INPUTS` (the exact `TickInputs` handed to `agent_controller.step`), then `TOPIC_OUTPUTS`
(the `TickOutputs` it returned: setpoint and internals). `TOPIC_PARAMS` (`AgentParams`) and
`TOPIC_STATE` (`ControllerState`) are written before the first tick and again whenever the
companion changes them other than through `step` (new gains, a reset). That is all replay needs to
re-run every tick exactly: the state is carried from tick to tick as `step` returns it.

Every channel name a writer and a reader share is here, whichever package writes it: the
companion's runtime records (`coop_fc.app.records`) and the SITL truth log's phase
(`sitl.truth_log`) too, so that the log tools read them without importing their writers.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

TOPIC_PARAMS = "/agent/params"
TOPIC_STATE = "/controller/state"
TOPIC_INPUTS = "/tick/inputs"
TOPIC_OUTPUTS = "/tick/outputs"
TOPIC_MAVLINK = "/mavlink"
TOPIC_EVENTS = "/events"
TOPIC_TICK = "companion/tick"
"""The companion's `TickRecord` of every tick (`coop_fc.app.records`)."""
TOPIC_COMMAND = "companion/command"
"""The companion's `CommandRecord`: each leader command's verdict (`coop_fc.app.records`)."""
TOPIC_TRUTH_PHASE = "/truth/phase"
"""The lockstep truth log's mission phase, on every change (`sitl.truth_log`)."""

Direction = Literal["rx", "tx"]


@dataclasses.dataclass(frozen=True)
class MavlinkFrame:
    """One raw MAVLink packet as it crossed the companion's link."""

    direction: Direction
    """"rx" from the autopilot, "tx" to it."""
    data: bytes
    """The packet bytes, MAVLink framing included (base64 in the JSON payload)."""


@dataclasses.dataclass(frozen=True)
class LogEvent:
    """A lifecycle or fail-safe transition, or any other line worth finding again."""

    kind: str
    """Machine-readable category, e.g. "failsafe", "lifecycle", "link"."""
    text: str
    """Human-readable description."""
    state: str = ""
    """The state entered, for transitions (e.g. the fail-safe state's name)."""

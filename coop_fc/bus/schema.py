"""Versioned JSON payloads of the team bus: leader commands, agent states, status events.

Every payload is one JSON object carrying `type`, `schema_version`, `seq` (per-sender, strictly
increasing) and `stamp_s` (sender's UNIX time, seconds). Vectors are ENU metres (or m/s, N) as
named. Decoding checks the version first, then every field: unknown fields, missing fields, wrong
types and non-finite numbers raise `SchemaError`, whose `code` says which class of fault it was
(the companion reports that code back when it rejects a command).

Each payload type has its own version, raised when its layout gains a field an older decoder
would reject (unknown fields are errors): an older coop-fc then drops the payload as
`unknown_version`, and a newer one still decodes the older versions it lists.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal, get_args

from coop_fc.core.vec import Vec3
from coop_fc.typed_config import ConfigError, load, to_dict

SCHEMA_VERSION = 1  # of leader commands and status events
# Agent states: 2 adds `autopilot_id`, 3 `battery_remaining_pct`; a state of an earlier version
# (an older coop-fc's) decodes without the fields that came after it.
AGENT_STATE_VERSION = 3
# The agent-state version each of these optional fields came in: an earlier state cannot carry it.
_AGENT_STATE_FIELD_VERSIONS: Mapping[str, int] = {"autopilot_id": 2, "battery_remaining_pct": 3}
# The versions decoded, per payload type.
SUPPORTED_VERSIONS: Mapping[str, frozenset[int]] = {
    "leader_command": frozenset({1}),
    "agent_state": frozenset({1, 2, AGENT_STATE_VERSION}),
    "status_event": frozenset({1}),
}
_ANY_VERSION = frozenset().union(*SUPPORTED_VERSIONS.values())  # a payload of no known type
# The longest `autopilot_id` accepted: room for its longest form, a system id, an address and a
# host name (at most 253 characters).
MAX_AUTOPILOT_ID_CHARS = 300
# An agent state's `battery_remaining_pct`: a percent, as SYS_STATUS battery_remaining reads.
MAX_BATTERY_PCT = 100
# The largest payload decoded: every legitimate one is well under 2 KiB, and a companion decodes
# on its control thread, so a flood of large payloads must not cost it a long parse.
MAX_PAYLOAD_BYTES = 8192
# An agent state's `settings_digest`: this many lowercase hex digits (coop_fc.app.config).
SETTINGS_DIGEST_CHARS = 12
_HEX_DIGITS = frozenset("0123456789abcdef")

CommandKind = Literal["goto", "spacing", "altitude", "hold", "land", "abort"]
COMMAND_KINDS: tuple[str, ...] = get_args(CommandKind)
Health = Literal["ok", "degraded", "failsafe"]
EventKind = Literal["command_accepted", "command_rejected", "failsafe", "mode", "mission"]

# The agent mode a companion publishes once it is on the ground with motors stopped, and the
# modes that mean "touched down"; the mission runner's `land` step completes when every agent
# reports one of ON_GROUND_MODES (a companion may exit right after disarming).
MODE_LANDED = "landed"
ON_GROUND_MODES = frozenset({"disarming", MODE_LANDED})


class SchemaError(ValueError):
    """A payload cannot be decoded. `code` is one of: malformed, unknown_version, non_finite."""

    def __init__(self, message: str, *, code: str = "malformed", seq: int | None = None,
                 sender: str | None = None) -> None:
        super().__init__(message)
        self.code = code
        self.seq = seq
        self.sender = sender


@dataclass(frozen=True)
class LeaderCommand:
    """A reference for the team from the leader / operator.

    - goto: `target_enu_m` is the leader agent's desired position p_1,d (ENU, m); optional
      `speed_mps` caps how fast the companion moves its reference towards it.
    - spacing: `spacing_m` is the formation distance d between leader and follower (m, > 0).
    - altitude: `altitudes_m` maps agent id → desired altitude z_i,d (ENU z, m); "*" means all.
    - hold: keep the current position; land: descend and stop; abort: stop the mission now
      (each companion falls back to its safe law and lands).
    """

    kind: CommandKind
    seq: int
    stamp_s: float
    sender: str
    target_enu_m: Vec3 | None = None
    speed_mps: float | None = None
    spacing_m: float | None = None
    altitudes_m: dict[str, float] = field(default_factory=dict)
    schema_version: int = SCHEMA_VERSION

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Structural rules (which fields each kind needs); limits are command_check's job."""
        if self.kind not in COMMAND_KINDS:
            known = ", ".join(COMMAND_KINDS)
            raise ValueError(f"unknown command kind {self.kind!r} (known: {known})")
        needs = {
            "goto": ("target_enu_m",),
            "spacing": ("spacing_m",),
            "altitude": ("altitudes_m",),
        }.get(self.kind, ())
        for name in needs:
            if not is_given(getattr(self, name)):
                raise ValueError(f"the {self.kind} command needs '{name}'")
        extra = [
            name
            for name in ("target_enu_m", "speed_mps", "spacing_m", "altitudes_m")
            if is_given(getattr(self, name)) and name not in needs
            and not (self.kind == "goto" and name == "speed_mps")
        ]
        if extra:
            raise ValueError(f"the {self.kind} command takes no '{extra[0]}'")
        if self.seq < 0:
            raise ValueError(f"seq must be >= 0, got {self.seq}")


def is_given(value: object) -> bool:
    """Whether an optional field is set: any number counts, 0.0 too; no altitudes do not."""
    return value is not None and value != {}


@dataclass(frozen=True)
class AgentState:
    """One agent's published state: pose and motion (ENU), commanded force, mode and health.

    `settings_digest` stands for the settings its team must share (`coop_fc.app.config.
    team_settings`); teammates refuse to take off with an agent whose digest differs from
    theirs. Optional: a state without it (an older companion's) decodes with None.

    `autopilot_id` (version 2) names the autopilot the agent's companion flies
    (`coop_fc.adapters.link.AutopilotIdentity.autopilot_id`); teammates refuse to take off
    beside an agent flying the same one. None: not known (its companion is not connected), or
    a version-1 state, which cannot carry it.

    `battery_remaining_pct` (version 3) is the battery's charge its autopilot reports (SYS_STATUS
    battery_remaining, `coop_fc.adapters.link.Telemetry.battery_remaining_pct`), an integer 0 to
    100, for the operator to see. None: the autopilot reports none, or a version-1 or version-2
    state, which cannot carry it.
    """

    agent_id: str
    seq: int
    stamp_s: float
    role: str
    mode: str
    health: Health
    position_enu_m: Vec3
    velocity_enu_mps: Vec3
    force_enu_n: Vec3
    reference_enu_m: Vec3 | None = None
    load_position_enu_m: Vec3 | None = None
    settings_digest: str | None = None
    autopilot_id: str | None = None
    battery_remaining_pct: int | None = None
    schema_version: int = AGENT_STATE_VERSION

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        d = self.settings_digest
        if d is not None and not (len(d) == SETTINGS_DIGEST_CHARS and _HEX_DIGITS.issuperset(d)):
            raise ValueError(
                f"settings_digest must be {SETTINGS_DIGEST_CHARS} lowercase hex digits, got {d!r}"
            )
        for name, version in _AGENT_STATE_FIELD_VERSIONS.items():
            if self.schema_version < version and getattr(self, name) is not None:
                raise ValueError(
                    f"{name} needs schema_version {version}, got {self.schema_version}"
                )
        a = self.autopilot_id
        if a is not None and not 0 < len(a) <= MAX_AUTOPILOT_ID_CHARS:
            raise ValueError(
                f"autopilot_id must be 1 to {MAX_AUTOPILOT_ID_CHARS} characters, got {len(a)}"
            )
        b = self.battery_remaining_pct
        if b is not None and not 0 <= b <= MAX_BATTERY_PCT:
            raise ValueError(
                f"battery_remaining_pct must be 0 to {MAX_BATTERY_PCT} (%), got {b}"
            )


@dataclass(frozen=True)
class StatusEvent:
    """An event worth telling the operator: a command accepted or rejected (with the reason),
    a fail-safe or mode transition, or mission progress. `code` is a short machine-readable tag
    (e.g. `outside_geofence`), `reason` the readable sentence."""

    source: str
    seq: int
    stamp_s: float
    kind: EventKind
    code: str
    reason: str
    command_seq: int | None = None
    command_sender: str | None = None
    schema_version: int = SCHEMA_VERSION


Payload = LeaderCommand | AgentState | StatusEvent

_TYPES: dict[str, type[Any]] = {
    "leader_command": LeaderCommand,
    "agent_state": AgentState,
    "status_event": StatusEvent,
}
_NAMES = {cls: name for name, cls in _TYPES.items()}


def encode(payload: Payload) -> bytes:
    """Payload → compact JSON bytes; a non-finite number raises SchemaError (never sent)."""
    data = {"type": _NAMES[type(payload)]}
    data.update({k: v for k, v in to_dict(payload).items() if v is not None})
    try:
        return json.dumps(data, allow_nan=False, separators=(",", ":")).encode()
    except ValueError:
        raise SchemaError(f"{data['type']} has a non-finite value: {payload}",
                          code="non_finite") from None


def decode(raw: bytes | str) -> Payload:
    """JSON bytes → the payload its `type` names, checking version and every field. Any fault of
    the input, however it is built, is a SchemaError."""
    if len(raw) > MAX_PAYLOAD_BYTES:
        raise SchemaError(f"payload of {len(raw)} bytes, larger than {MAX_PAYLOAD_BYTES}")
    try:
        data = json.loads(raw)
    except (ValueError, RecursionError) as e:  # not UTF-8, not JSON, nested or numbers too deep
        raise SchemaError(f"not JSON: {e}") from None
    if not isinstance(data, dict):
        raise SchemaError(f"expected a JSON object, got {type(data).__name__}")
    # The seq and sender a rejection names; a JSON true is a Python int, and no seq.
    raw_seq = data.get("seq")
    seq = raw_seq if isinstance(raw_seq, int) and not isinstance(raw_seq, bool) else None
    sender = data.get("sender") if isinstance(data.get("sender"), str) else None
    version = data.get("schema_version")
    kind = data.get("type")
    supported = _ANY_VERSION
    if isinstance(kind, str):
        supported = SUPPORTED_VERSIONS.get(kind, _ANY_VERSION)
    if not isinstance(version, int) or version not in supported:
        raise SchemaError(
            f"unknown schema_version {version!r} (supported: "
            f"{', '.join(map(str, sorted(supported)))})",
            code="unknown_version", seq=seq, sender=sender,
        )
    name = data.pop("type", None)
    cls = _TYPES.get(name) if isinstance(name, str) else None
    if cls is None:
        raise SchemaError(f"unknown payload type {name!r} (known: {', '.join(_TYPES)})",
                          seq=seq, sender=sender)
    try:
        obj: Payload = load(cls, data, source=str(name))
    except ConfigError as e:
        code = "non_finite" if e.reason.startswith("must be finite") else "malformed"
        raise SchemaError(str(e), code=code, seq=seq, sender=sender) from None
    return obj


def decode_as(cls: type[Any], raw: bytes | str) -> Any:
    """Decode and check that the payload is a `cls` (LeaderCommand, AgentState, StatusEvent)."""
    obj = decode(raw)
    if not isinstance(obj, cls):
        raise SchemaError(f"expected {_NAMES[cls]}, got {_NAMES[type(obj)]}")
    return obj


def replace(payload: Any, **changes: Any) -> Any:
    """A copy of a payload with some fields changed (e.g. a new seq and stamp)."""
    return dataclasses.replace(payload, **changes)

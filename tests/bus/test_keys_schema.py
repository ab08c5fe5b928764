"""Key layout and payload encoding: every payload round-trips; faults decode to coded errors."""

from __future__ import annotations

import json

import pytest

from coop_fc.bus import keys
from coop_fc.bus.schema import (
    AgentState,
    LeaderCommand,
    Payload,
    SchemaError,
    StatusEvent,
    decode,
    decode_as,
    encode,
    replace,
)

COMMANDS = [
    LeaderCommand("goto", 1, 100.0, "op", target_enu_m=(1.0, -2.0, 1.5), speed_mps=0.4),
    LeaderCommand("spacing", 2, 100.5, "op", spacing_m=1.2),
    LeaderCommand("altitude", 3, 101.0, "op", altitudes_m={"1": 1.5, "2": 1.3}),
    LeaderCommand("hold", 4, 101.5, "op"),
    LeaderCommand("land", 5, 102.0, "op"),
    LeaderCommand("abort", 6, 102.5, "op"),
]
STATE = AgentState("2", 7, 55.0, "follower", "flying", "degraded", (0.1, 1.0, 1.3),
                   (0.0, -0.2, 0.05), (0.3, 0.1, 9.7), reference_enu_m=(0.0, 1.0, 1.3),
                   load_position_enu_m=(0.0, 0.5, 0.3))
TEAM_STATE = replace(STATE, settings_digest="0123456789ab",
                     autopilot_id="system 2, uid 0x5349544c00000002", battery_remaining_pct=57)
EVENT = StatusEvent("2", 9, 56.0, "command_rejected", "outside_geofence", "target outside",
                    command_seq=4, command_sender="op")


def test_keys_live_under_the_team_prefix() -> None:
    assert keys.leader_command("lab") == "coop/lab/leader/cmd"
    assert keys.agent_state("lab", "2") == "coop/lab/agent/2/state"
    assert keys.agent_status("lab", "2") == "coop/lab/agent/2/status"
    assert keys.alive("lab", "1") == "coop/lab/alive/1"
    assert keys.agent_id_of(keys.agent_state("lab", "uav-3")) == "uav-3"
    assert keys.agent_id_of(keys.alive("lab", "7")) == "7"


def test_an_operator_lease_key_names_its_sender_and_when_it_was_taken() -> None:
    key = keys.operator_lease("lab", "host-42-ab12cd", 1_700_000_000_123_456_789)
    assert key == "coop/lab/operator/host-42-ab12cd/1700000000123456789"
    assert keys.operator_lease_of(key) == ("host-42-ab12cd", 1_700_000_000_123_456_789)
    assert keys.all_operator_leases("lab") == "coop/lab/operator/*/*"
    for other in (keys.alive("lab", "1"), "coop/lab/operator/host/soon"):
        with pytest.raises(ValueError, match="names no operator lease"):
            keys.operator_lease_of(other)
    with pytest.raises(ValueError, match="sender: 'a/b' is not a valid key chunk"):
        keys.operator_lease("lab", "a/b", 1)


@pytest.mark.parametrize("bad", ["", "a/b", "*", "x$y", "te am"])
def test_keys_refuse_wildcards_and_separators(bad: str) -> None:
    with pytest.raises(ValueError, match="not a valid key chunk"):
        keys.team_prefix(bad)


@pytest.mark.parametrize("payload", [*COMMANDS, STATE, TEAM_STATE, EVENT],
                         ids=lambda p: type(p).__name__)
def test_every_payload_round_trips(payload: Payload) -> None:
    raw = encode(payload)
    data = json.loads(raw)
    version = 3 if isinstance(payload, AgentState) else 1  # each type its own
    assert data["schema_version"] == version and "seq" in data and "stamp_s" in data
    assert decode(raw) == payload


def _command_json(**changes: object) -> bytes:
    data = json.loads(encode(COMMANDS[0]))
    data.update(changes)
    return json.dumps(data).encode()


def test_a_state_without_a_settings_digest_still_decodes() -> None:
    data = json.loads(encode(TEAM_STATE))
    del data["settings_digest"]  # as a companion without team-settings digests publishes it
    del data["autopilot_id"], data["battery_remaining_pct"]
    state = decode(json.dumps(data))
    assert state == STATE and isinstance(state, AgentState) and state.settings_digest is None


def test_a_version_1_state_of_an_older_companion_decodes_without_an_autopilot_identity() -> None:
    data = {**json.loads(encode(TEAM_STATE)), "schema_version": 1}
    del data["autopilot_id"], data["battery_remaining_pct"]  # version 1 has no such fields
    state = decode(json.dumps(data))
    assert isinstance(state, AgentState) and state.schema_version == 1
    assert state.autopilot_id is None and state.settings_digest == "0123456789ab"
    assert state.battery_remaining_pct is None


def test_a_version_2_state_of_an_older_companion_decodes_without_a_battery() -> None:
    data = {**json.loads(encode(TEAM_STATE)), "schema_version": 2}
    del data["battery_remaining_pct"]  # version 2 has no such field
    state = decode(json.dumps(data))
    assert isinstance(state, AgentState) and state.schema_version == 2
    assert state.battery_remaining_pct is None
    assert state.autopilot_id == "system 2, uid 0x5349544c00000002"


def test_a_version_1_state_cannot_carry_an_autopilot_identity() -> None:
    data = {**json.loads(encode(TEAM_STATE)), "schema_version": 1}
    del data["battery_remaining_pct"]
    with pytest.raises(SchemaError, match="autopilot_id needs schema_version 2, got 1") as e:
        decode(json.dumps(data))
    assert e.value.code == "malformed"


@pytest.mark.parametrize("version", [1, 2])
def test_a_state_before_version_3_cannot_carry_a_battery(version: int) -> None:
    data = {**json.loads(encode(TEAM_STATE)), "schema_version": version}
    del data["autopilot_id"]
    with pytest.raises(SchemaError, match=f"battery_remaining_pct needs schema_version 3, got "
                                          f"{version}") as e:
        decode(json.dumps(data))
    assert e.value.code == "malformed"


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("payload", [COMMANDS[0], EVENT], ids=lambda p: type(p).__name__)
def test_versions_2_and_3_are_an_agent_states_only(payload: Payload, version: int) -> None:
    # An older decoder drops a newer state as unknown_version; the other types stay 1.
    data = {**json.loads(encode(payload)), "schema_version": version}
    with pytest.raises(SchemaError,
                       match=rf"unknown schema_version {version} \(supported: 1\)") as e:
        decode(json.dumps(data))
    assert e.value.code == "unknown_version"


def test_an_agent_state_of_a_later_version_is_unknown_naming_the_ones_read() -> None:
    data = {**json.loads(encode(TEAM_STATE)), "schema_version": 4}
    with pytest.raises(SchemaError,
                       match=r"unknown schema_version 4 \(supported: 1, 2, 3\)") as e:
        decode(json.dumps(data))
    assert e.value.code == "unknown_version"


@pytest.mark.parametrize("bad", [-1, 101, 127])
def test_a_battery_charge_outside_0_to_100_is_malformed(bad: int) -> None:
    data = {**json.loads(encode(TEAM_STATE)), "battery_remaining_pct": bad}
    with pytest.raises(SchemaError,
                       match=f"battery_remaining_pct must be 0 to 100 \\(%\\), got {bad}") as e:
        decode(json.dumps(data))
    assert e.value.code == "malformed"
    with pytest.raises(ValueError, match="battery_remaining_pct must be 0 to 100"):
        replace(STATE, battery_remaining_pct=bad)


@pytest.mark.parametrize("bad", [57.5, True, "57"])
def test_a_battery_charge_is_an_integer(bad: object) -> None:
    data = {**json.loads(encode(TEAM_STATE)), "battery_remaining_pct": bad}
    with pytest.raises(SchemaError, match="battery_remaining_pct: expected an integer") as e:
        decode(json.dumps(data))
    assert e.value.code == "malformed"


@pytest.mark.parametrize("charge", [0, 100])
def test_an_empty_and_a_full_battery_round_trip(charge: int) -> None:
    state = replace(STATE, battery_remaining_pct=charge)
    assert decode(encode(state)) == state


@pytest.mark.parametrize("bad", ["", "x" * 301])
def test_an_empty_or_overlong_autopilot_identity_is_malformed(bad: str) -> None:
    with pytest.raises(ValueError, match="autopilot_id must be 1 to 300 characters"):
        replace(STATE, autopilot_id=bad)


@pytest.mark.parametrize("bad", ["", "0123456789a", "0123456789abc", "0123456789AB", "xyz"])
def test_a_malformed_settings_digest_is_malformed(bad: str) -> None:
    data = {**json.loads(encode(STATE)), "settings_digest": bad}
    with pytest.raises(SchemaError, match="settings_digest must be 12 lowercase hex") as e:
        decode(json.dumps(data))
    assert e.value.code == "malformed"
    with pytest.raises(ValueError, match="settings_digest must be 12 lowercase hex"):
        replace(STATE, settings_digest=bad)


def test_unknown_version_is_coded() -> None:
    with pytest.raises(SchemaError, match="unknown schema_version 2") as e:
        decode(_command_json(schema_version=2))
    assert e.value.code == "unknown_version" and e.value.seq == 1 and e.value.sender == "op"


def test_unknown_field_is_malformed_and_named() -> None:
    with pytest.raises(SchemaError, match="yaw_rad: unknown key") as e:
        decode(_command_json(yaw_rad=0.3))
    assert e.value.code == "malformed"


def test_nan_in_json_is_non_finite() -> None:
    raw = _command_json(target_enu_m=[float("nan"), -2.0, 1.5])
    with pytest.raises(SchemaError, match="must be finite") as e:
        decode(raw)
    assert e.value.code == "non_finite"


def test_encode_refuses_non_finite() -> None:
    cmd = LeaderCommand("spacing", 1, 0.0, "op", spacing_m=float("inf"))
    with pytest.raises(SchemaError) as e:
        encode(cmd)
    assert e.value.code == "non_finite"


def test_kind_needs_its_fields() -> None:
    with pytest.raises(ValueError, match="the goto command needs 'target_enu_m'"):
        LeaderCommand("goto", 1, 0.0, "op")
    with pytest.raises(ValueError, match="the land command takes no 'spacing_m'"):
        LeaderCommand("land", 1, 0.0, "op", spacing_m=1.0)
    with pytest.raises(SchemaError, match="the spacing command needs 'spacing_m'"):
        decode(_command_json(kind="spacing", target_enu_m=None))
    for name in ("spacing_m", "speed_mps"):  # zero is a value, not an absent field
        with pytest.raises(ValueError, match=f"the hold command takes no '{name}'"):
            LeaderCommand("hold", 1, 0.0, "op", **{name: 0.0})  # type: ignore[arg-type]  # by name
    with pytest.raises(ValueError, match="the altitude command needs 'altitudes_m'"):
        LeaderCommand("altitude", 1, 0.0, "op")
    assert LeaderCommand("spacing", 1, 0.0, "op", spacing_m=0.0).spacing_m == 0.0


def test_decode_as_checks_the_type() -> None:
    with pytest.raises(SchemaError, match="expected leader_command, got agent_state"):
        decode_as(LeaderCommand, encode(STATE))
    with pytest.raises(SchemaError, match="not JSON"):
        decode(b"\xff{")


def test_a_boolean_seq_is_no_sequence_number_for_the_verdict() -> None:
    # JSON's true is a Python int: taken for the seq, the rejection's status event carried
    # command_seq true, which no decoder of status events accepts, and the verdict was lost.
    with pytest.raises(SchemaError, match="seq: expected an integer, got bool") as e:
        decode(_command_json(seq=True))
    assert e.value.code == "malformed" and e.value.seq is None and e.value.sender == "op"
    event = replace(EVENT, command_seq=e.value.seq)
    assert decode(encode(event)) == event

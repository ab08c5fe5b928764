"""Every shipped companion config loads; bad values stop the start with file, key and reason."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from coop_fc.app.config import load_config, settings_digest, signing_key, team_settings
from coop_fc.typed_config import ConfigError, to_dict

CONFIGS = sorted((Path(__file__).resolve().parents[2] / "configs" / "companions").glob("*.toml"))


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.stem)
def test_shipped_config_loads(path):
    cfg = load_config(path)
    assert cfg.vehicle.id in cfg.bodies
    if cfg.mocap.load_body is not None:  # checked before take-off like every other body
        assert cfg.bodies[-1] == cfg.mocap.load_body


@pytest.mark.parametrize(
    ("override", "key", "reason"),
    [
        ("vehicle.sysid=0", "vehicle.sysid", "must be in 1..250"),
        ('link.url="tcp:1.2.3.4:5"', "link.url", "udpin:HOST:PORT"),
        ('link.autopilot="inav"', "link.autopilot", "must be one of"),
        ("mocap.neighbours=[]", "mocap.neighbours",
         "must list control.objective.leader 'leader': a follower's objective needs"),
        ("supervisor.mocap_rate_band_hz=[200.0, 100.0]", "supervisor.mocap_rate_band_hz",
         "0 < low < high"),
        ("supervisor.fresh_again_after_s=0", "supervisor.fresh_again_after_s", "must be > 0"),
        ("supervisor.fresh_again_after_s=6.0", "supervisor.fresh_again_after_s",
         "must be at most 5 s (a longer dwell keeps inputs that came back out of the "
         "objective), got 6.0"),
        ("supervisor.geofence_margin_m=-0.5", "supervisor.geofence_margin_m",
         "must be finite and >= 0, got -0.5"),
        ("supervisor.max_ground_tilt_rad=1.6", "supervisor.max_ground_tilt_rad",
         "must be > 0 and < pi/2, got 1.6"),
        ("supervisor.max_estimate_offset_m=0", "supervisor.max_estimate_offset_m",
         "must be finite and > 0"),
        ("supervisor.max_estimate_heading_rad=3.5", "supervisor.max_estimate_heading_rad",
         "must be > 0 and < pi"),
        ("supervisor.max_ground_height_m=0", "supervisor.max_ground_height_m",
         "must be finite and > 0, got 0"),
        ("supervisor.battery_takeoff_min_pct=15", "supervisor.battery_takeoff_min_pct",
         "must be above battery_land_pct (20 %; or 0, no check)"),
        ("supervisor.battery_warn_pct=35", "supervisor.battery_warn_pct",
         "must be at most battery_takeoff_min_pct (30 %; or 0, no warning)"),
        ("supervisor.battery_warn_pct=15", "supervisor.battery_warn_pct",
         "must be above battery_land_pct (20 %; or 0, no warning)"),
        ("control.rate_hz=5.0", "control.rate_hz", "must be in 20..1000"),
        ("link.timesync_rate_hz=100.0", "link.timesync_rate_hz", "must be 0 (off)"),
        ('mocap.load_body="leader"', "mocap.load_body", "'leader' must be a body of its own"),
        ('link.autopilot_uid="5349544c00000001"', "link.autopilot_uid", "must be the board's uid"),
        ('link.autopilot_uid="0xnothex"', "link.autopilot_uid",
         "0x followed by up to 16 hex digits"),
        ("link.autopilot_uid=0x1234", "link.autopilot_uid",
         "expected a string, got int 4660 (in quotes: a TOML number is not text)"),
        ('link.autopilot_uid="0x10000000000000000"', "link.autopilot_uid",
         "got '0x10000000000000000'"),
        ("team.state_rate_hz=0", "team.state_rate_hz", "must be positive"),
        ("log.flush_interval_s=-1", "log.flush_interval_s", "must be positive"),
        ("log.flush_interval_s=0", "log.flush_interval_s", "must be positive"),
        ("mocap.command_port=70000", "mocap.command_port", "must be in 1..65535, got 70000"),
        ("mocap.data_port=0", "mocap.data_port", "must be in 1..65535, got 0"),
        ("mocap.connect_timeout_s=-5", "mocap.connect_timeout_s", "must be positive"),
        ('mocap.server_ip="999.1.1.1"', "mocap.server_ip", "must be an IPv4 address"),
        ('mocap.local_ip="localhost"', "mocap.local_ip", "must be an IPv4 address"),
        ('mocap.multicast_address="239.255.42"', "mocap.multicast_address", "must be an IPv4"),
        ('mocap.multicast_address="10.0.0.1"', "mocap.multicast_address",
         "multicast address (224.0.0.0/4)"),
        ("link.connect_timeout_s=-1", "link.connect_timeout_s", "must be positive"),
        ("link.command_timeout_s=0", "link.command_timeout_s", "must be positive"),
        ("link.identity_window_s=-1", "link.identity_window_s", "must be positive"),
        ("link.command_retries=-1", "link.command_retries", "must be in 0..20, got -1"),
        ("link.command_retries=1000000", "link.command_retries", "must be in 0..20"),
        # Values once accepted that would hang, crash or fly wrong (the key and why).
        ("link.identity_window_s=1e300", "link.identity_window_s",
         "must be positive and at most 600, got 1e+300"),
        ("link.connect_timeout_s=3600", "link.connect_timeout_s", "must be positive and at most"),
        ("bus.connect_timeout_s=1e16", "bus.connect_timeout_s", "must be > 0 and at most 600"),
        # a frozen operator would hold the team's lease that long (and the renewals' period,
        # a fifth of it, must come within the operator's settling of a second)
        ("bus.lease_timeout_s=10", "bus.lease_timeout_s", "must be 0.5 to 4 s, got 10"),
        ("bus.lease_timeout_s=0.1", "bus.lease_timeout_s", "must be 0.5 to 4 s, got 0.1"),
        ('vehicle.id="a/b"', "vehicle.id", "'a/b' is not a valid key chunk"),
        ('vehicle.id=""', "vehicle.id", "'' is not a valid key chunk"),
        ("vehicle.mass_kg=0", "vehicle.mass_kg", "must be positive and finite, got 0"),
        ("vehicle.load_share_kg=-1", "vehicle.load_share_kg", "must be >= 0"),
        ("supervisor.landed_height_m=5", "supervisor.landed_height_m",
         "must be > 0 and at most max_ground_height_m (0.3 m, the height a vehicle may stand "
         "at): a touchdown seen higher disarms in the air, got 5"),
        ("checks.offboard_loss_actions=[]", "checks.offboard_loss_actions",
         "must allow at least one action"),
        ("checks.offboard_loss_actions=[7]", "checks.offboard_loss_actions[0]",
         "7 is none of PX4's COM_OBL_RC_ACT values"),
        ("checks.offboard_loss_actions=[4, 6]", "checks.offboard_loss_actions[1]",
         "6 Terminate and 7 Disarm drop"),
        ("mission.takeoff_altitude_m=10", "mission.takeoff_altitude_m",
         "10 m must be inside the geofence's heights (0..2.5 m"),
        ("control.objective.spacing_m=0.1", "control.objective.spacing_m",
         "0.1 m must be inside the spacing the commands accept (0.3..3 m"),
        ("team.teammates=[]", "team.teammates", "must list control.objective.leader 'leader'"),
        ('team.teammates=["leader", "leader"]', "team.teammates", "lists an agent twice"),
        ('mocap.neighbours=["leader", "leader"]', "mocap.neighbours", "lists a body twice"),
        ("mocap.command_port=1511", "mocap.data_port",
         "must differ from command_port, both are 1511"),
        ("control.damping_n_s_per_m=0.0", "control.damping_n_s_per_m", "must be positive"),
        ("vehicle.mass_kg=10", "vehicle.mass_kg",
         "the vehicle cannot hover with its load share: (mass_kg + load_share_kg) g = "),
        ("supervisor.own_mocap_stale_s=0.001", "supervisor.own_mocap_stale_s",
         "0.001 s must exceed the frame period of the slowest mocap stream mocap_rate_band_hz "
         "accepts (0.0125 s)"),
        ("supervisor.neighbour_stale_s=0.01", "supervisor.neighbour_stale_s", "0.01 s must"),
        ("supervisor.max_mocap_latency_s=0.1", "supervisor.max_mocap_latency_s",
         "0.1 s must be below own_mocap_stale_s (0.1 s): a pose taken that long before it "
         "arrives is already older than own_mocap_stale_s allows"),
        ("supervisor.teammate_state_timeout_s=0.05", "supervisor.teammate_state_timeout_s",
         "0.05 s must exceed two periods of team.state_rate_hz (0.1 s)"),
        ("supervisor.max_loop_gap_s=1.5", "supervisor.max_loop_gap_s",
         "1.5 s must be at most checks.offboard_loss_timeout_max_s (1 s), the longest the "
         "autopilot goes without setpoints before its fail-safe takes the vehicle"),
        ("supervisor.max_loop_gap_s=0.02", "supervisor.max_loop_gap_s",
         "0.02 s must exceed two periods of control.rate_hz (0.02 s): one late tick would hand "
         "the vehicle back"),
        ("supervisor.teammate_state_timeout_s=0.5", "supervisor.teammate_state_timeout_s",
         "0.5 s must be at least max_loop_gap_s (1 s): a pause of our own loop between the two "
         "would read every teammate as silent, and land the team on them"),
        ("supervisor.team_ready_timeout_s=1", "supervisor.team_ready_timeout_s",
         "1 s must exceed stream_before_engage_s (1.2 s), when the wait for the team begins"),
        ("control.rate_hz=1000", "control.spin_s",
         "must be in 0..a quarter of the period at rate_hz = 1000 (0.00025 s)"),
        ('link.url="udpin:not a host:14540"', "link.url",
         "the host must be an IPv4 address or a host name, got 'not a host'"),
        ('link.url="udpout:999.1.1.1:14540"', "link.url", "got '999.1.1.1'"),
        ('link.url="udpin:127.0.0.1:99999"', "link.url", "the port must be in 1..65535, got 99999"),
        ('link.url="udpin:127.0.0.1"', "link.url", "must be udpin:HOST:PORT or udpout:HOST:PORT, "
         "got 'udpin:127.0.0.1'"),
        ("checks.guided_timeout_max_s=0", "checks.guided_timeout_max_s", "must be positive"),
        ("checks.gcs_failsafe_timeout_max_s=-1", "checks.gcs_failsafe_timeout_max_s",
         "must be positive"),
        # What the companion builds its controller from, checked by the core's own rules.
        ("control.max_tilt_rad=3.0", "control.max_tilt_rad", "must be in (0, π/2), got 3.0"),
        ("control.damping_n_s_per_m=-1.0", "control.damping_n_s_per_m", "must be >= 0"),
        ("control.damping_limit_n=0.0", "control.damping_limit_n", "must be positive"),
        ("control.reference_speed_mps=0.0", "control.reference_speed_mps", "must be positive"),
        ("control.max_thrust_fraction=1.5", "control.max_thrust_fraction",
         "need 0 <= min_thrust_fraction < max_thrust_fraction <= 1, got 0.05, 1.5"),
        ("control.min_thrust_fraction=0.95", "control.min_thrust_fraction",
         "need 0 <= min_thrust_fraction < max_thrust_fraction <= 1, got 0.95, 0.9"),
    ],
)
def test_bad_value_names_file_key_and_reason(override, key, reason):
    path = next(p for p in CONFIGS if p.stem == "thesis-follower")
    with pytest.raises(ConfigError) as e:
        load_config(path, (override,))
    assert e.value.key == key and reason in e.value.reason
    assert "thesis-follower.toml" in str(e.value)


def test_mavsdk_backend_with_ardupilot_is_refused_with_the_reason():
    path = next(p for p in CONFIGS if p.stem == "ardupilot-example")
    with pytest.raises(ConfigError) as e:
        load_config(path, ('link.backend="mavsdk"',))
    assert e.value.key == "link.backend"
    assert "'mavsdk' flies PX4 only" in e.value.reason
    assert "use backend = 'pymavlink' for autopilot = 'ardupilot'" in e.value.reason


def test_autopilot_uid_is_read_as_the_hex_the_companion_prints():
    path = next(p for p in CONFIGS if p.stem == "thesis-leader")
    cfg = load_config(path, ('link.autopilot_uid="0x5349544C00000001"',))
    assert cfg.link.expected_uid == 0x5349544C00000001
    assert load_config(path, ()).link.expected_uid is None


MOTIONCAPTURE = ('mocap.source="motioncapture"', 'mocap.motioncapture_type="qualisys"',
                 'mocap.motioncapture_host="qtm.lab"')


def test_the_motioncapture_source_loads_with_its_type_and_host():
    path = next(p for p in CONFIGS if p.stem == "thesis-follower")
    mocap = load_config(path, MOTIONCAPTURE).mocap
    assert (mocap.source, mocap.motioncapture_type, mocap.motioncapture_port) == (
        "motioncapture", "qualisys", None)
    assert mocap.server == "qtm.lab (qualisys, through libmotioncapture)"
    assert load_config(path, ()).mocap.server == "127.0.0.1"  # NatNet's, as before


@pytest.mark.parametrize(
    ("overrides", "key", "reason"),
    [
        # A type the library does not accept: the list, and the one likely meant.
        ((MOTIONCAPTURE[0], 'mocap.motioncapture_type="vicn"', MOTIONCAPTURE[2]),
         "mocap.motioncapture_type",
         "must be one of 'optitrack', 'qualisys', 'vicon', 'vrpn', got 'vicn'; did you mean "
         "'vicon'?"),
        (MOTIONCAPTURE[::2], "mocap.motioncapture_type",
         "missing: source = 'motioncapture' needs the system's type, one of 'optitrack', "),
        (MOTIONCAPTURE[:2], "mocap.motioncapture_host", "missing: source = 'motioncapture' "
         "needs the mocap server's host name or address"),
        ((*MOTIONCAPTURE, "mocap.motioncapture_port=0"), "mocap.motioncapture_port",
         "must be in 1..65535, got 0"),
        # A NatNet key with the other source, and the other way round: a mistake, said.
        ((*MOTIONCAPTURE, "mocap.command_port=1600"), "mocap.command_port",
         "a NatNet setting, but source = 'motioncapture' (which reads motioncapture_host and "
         "motioncapture_port): leave it out"),
        ((*MOTIONCAPTURE, "mocap.multicast=true"), "mocap.multicast", "a NatNet setting"),
        (('mocap.motioncapture_host="qtm.lab"',), "mocap.motioncapture_host",
         "a libmotioncapture setting, but source = 'natnet': set source = 'motioncapture'"),
        ((*MOTIONCAPTURE, 'mocap.local_ip="10.0.0.9"'), "mocap.local_ip",
         "libmotioncapture reads it for OptiTrack only"),
        ((MOTIONCAPTURE[0], 'mocap.motioncapture_type="vicon"', MOTIONCAPTURE[2]),
         "mocap.up_axis",
         "libmotioncapture streams Vicon Z-up"),
    ],
)
def test_a_key_of_the_other_mocap_source_or_a_missing_one_is_refused(overrides, key, reason):
    path = next(p for p in CONFIGS if p.stem == "thesis-follower")
    with pytest.raises(ConfigError) as e:
        load_config(path, overrides)
    assert e.value.key == key and reason in e.value.reason


@pytest.mark.parametrize("override", [
    'link.url="udpout:router.lab-1.local:14550"', 'link.url="udpin:localhost:14540"',
    "link.command_retries=0", 'mocap.server_ip="10.0.0.2"',
])
def test_good_addresses_and_counts_load(override):
    load_config(next(p for p in CONFIGS if p.stem == "thesis-follower"), (override,))


LEADER = CONFIGS[[p.stem for p in CONFIGS].index("thesis-leader")]


@pytest.mark.parametrize(
    "overrides",
    [
        ("mission.takeoff_altitude_m=1.5",),
        ("mission.land_speed_mps=0.2",),
        ("control.objective.spacing_m=1.2",),
        ('control.objective.leader="follower"', 'mocap.neighbours=["follower"]'),
        ('control.objective.kind="bounded_altitude"',),
        ("commands.max_step_m=0.5",),
        ("commands.geofence.max_enu_m=[3.0, 3.0, 3.0]",),
        ('team.teammates=["follower", "third"]',),
        ('bus.team="other"',),
        ("bus.lease_timeout_s=2.0",),
    ],
    ids=lambda o: o[0].split("=")[0],
)
def test_each_shared_setting_changes_the_settings_digest(overrides):
    base = load_config(LEADER)
    assert settings_digest(load_config(LEADER, overrides)) != settings_digest(base)


def test_the_settings_digest_is_short_stable_and_ignores_what_agents_differ_in():
    digest = settings_digest(load_config(LEADER))
    assert len(digest) == 12 and set(digest) <= set("0123456789abcdef")
    for same in ("mission.takeoff_altitude_m=1.60", "vehicle.mass_kg=2.0", "control.rate_hz=200.0",
                 "mission.climb_speed_mps=0.5", "control.objective.leader_gain_n_per_m=3.0"):
        assert settings_digest(load_config(LEADER, (same,))) == digest, same
    two = (settings_digest(load_config(LEADER, (f"mission.takeoff_altitude_m={z}",)))
           for z in ("2", "2.0"))
    assert len(set(two)) == 1  # an integer in TOML is the same number
    shared = team_settings(load_config(LEADER))
    assert shared["team.members"] == ["follower", "leader"]
    commands = shared["commands"]
    assert isinstance(commands, dict)
    assert commands["geofence"]["min_enu_m"] == [-3.0, -3.0, 0.0]


@pytest.mark.parametrize("override", ["checks.offboard_loss_actions=[0, 4, 5]",
                                      "supervisor.landed_height_m=0.3",
                                      "control.objective.spacing_m=3.0"])
def test_values_at_the_new_bounds_load(override):
    load_config(next(p for p in CONFIGS if p.stem == "thesis-follower"), (override,))


# The thesis follower as one member of a three-agent formation (leader, follower, third).
FORMATION = (
    'control.objective.kind="formation"',
    "control.objective.offsets_enu_m={follower=[0.0, 1.0, 0.0], third=[0.0, -1.0, 0.0]}",
)


def test_a_formation_member_reading_every_teammate_loads():
    path = next(p for p in CONFIGS if p.stem == "thesis-follower")
    cfg = load_config(
        path, (*FORMATION, 'mocap.neighbours=["leader", "third"]',
               'team.teammates=["leader", "third"]'),
    )
    assert cfg.control.objective.kind == "formation"


@pytest.mark.parametrize(
    ("overrides", "key", "reason"),
    [
        # The separation barrier to "third" would never get its pose: dropped every tick.
        (('team.teammates=["leader", "third"]',), "mocap.neighbours",
         "must list 'third': the formation objective's terms for 'follower' need their poses"),
        (('mocap.neighbours=["leader", "third"]',), "team.teammates",
         "must list the formation's members 'third'"),
        (('mocap.neighbours=["leader", "third"]', 'team.teammates=["leader", "third"]',
          'vehicle.id="fourth"'), "control.objective.offsets_enu_m",
         "agent 'fourth' is not in the formation (members: follower, leader, third)"),
    ],
)
def test_a_formation_member_missing_a_teammate_is_refused_at_load(overrides, key, reason):
    path = next(p for p in CONFIGS if p.stem == "thesis-follower")
    with pytest.raises(ConfigError) as e:
        load_config(path, (*FORMATION, *overrides))
    assert e.value.key == key and reason in e.value.reason, e.value


@pytest.mark.parametrize(
    ("stem", "overrides", "reason"),
    [
        ("thesis-leader-ardupilot", ('link.mocap_message="vision_position_estimate"',),
         "ArduPilot is sent the mocap as ODOMETRY"),
        # Once a traceback at start (exit 1): the MAVSDK link refused it only when built.
        ("thesis-leader", ('link.backend="mavsdk"', 'link.mocap_message="odometry"'),
         "the MAVSDK backend forwards the mocap as VISION_POSITION_ESTIMATE only"),
    ],
)
def test_a_mocap_message_the_link_would_not_send_is_refused_at_load(stem, overrides, reason):
    path = next(p for p in CONFIGS if p.stem == stem)
    with pytest.raises(ConfigError) as e:
        load_config(path, overrides)
    assert e.value.key == "link.mocap_message" and reason in e.value.reason, e.value


def test_the_mocap_message_left_out_is_the_autopilots(tmp_path):
    for stem, expected in (("thesis-leader-ardupilot", "odometry"),
                           ("thesis-leader", "vision_position_estimate")):
        path = next(p for p in CONFIGS if p.stem == stem)
        lines = [line for line in path.read_text().splitlines()
                 if not line.startswith("mocap_message")]
        bare = tmp_path / f"{stem}.toml"
        bare.write_text("\n".join(lines) + "\n")
        cfg = load_config(bare)
        assert cfg.link.mocap_message is None
        assert cfg.link.forwarded_mocap_message == expected


def test_a_formations_shape_is_a_team_setting_and_leader_follower_digests_stay():
    """Members flying different offsets (or barrier radii) would each fly its own idea of the
    formation: the digests differ, so the team refuses before take-off."""
    path = next(p for p in CONFIGS if p.stem == "thesis-follower")
    team = ('mocap.neighbours=["leader", "third"]', 'team.teammates=["leader", "third"]')
    base = settings_digest(load_config(path, (*FORMATION, *team)))
    other = (
        'control.objective.kind="formation"',
        "control.objective.offsets_enu_m={follower=[0.0, 1.5, 0.0], third=[0.0, -1.0, 0.0]}",
    )
    assert settings_digest(load_config(path, (*other, *team))) != base
    radius = "control.objective.separation_radius_m=0.9"
    assert settings_digest(load_config(path, (*FORMATION, *team, radius))) != base
    follow = "mission.land_follow_max_speed_mps=0.5"  # one follower down with the leader slower
    assert settings_digest(load_config(path, (*FORMATION, *team, follow))) != base
    assert "mission.land_follow_max_speed_mps" not in team_settings(load_config(LEADER))
    assert "control.objective.offsets_enu_m" not in team_settings(load_config(LEADER))
    # a spacing a formation does not fly is no reason to refuse a teammate
    spacing = "control.objective.spacing_m=1.4"
    assert settings_digest(load_config(path, (*FORMATION, *team, spacing))) == base
    assert settings_digest(load_config(LEADER, (spacing,))) != settings_digest(load_config(LEADER))


KEY_HEX = bytes(range(32)).hex()


def _key_file(tmp_path: Path, text: str, mode: int = 0o600) -> Path:
    path = tmp_path / "lab.key"
    path.write_text(text)
    path.chmod(mode)
    return path


def test_a_signing_key_file_is_read_as_64_hex_digits(tmp_path, caplog):
    path = _key_file(tmp_path, KEY_HEX.upper() + "\n")
    leader = next(p for p in CONFIGS if p.stem == "thesis-leader")
    cfg = load_config(leader, (f'link.signing_key_file="{path}"',))
    assert signing_key(cfg.link) == bytes(range(32))
    assert caplog.records == []  # owner-only: nothing to say
    # What the flight log's config copy and `config show` print: the file, never the key.
    shown = json.dumps(to_dict(cfg))
    assert str(path) in shown and KEY_HEX not in shown.lower()


@pytest.mark.parametrize(
    ("text", "reason"),
    [
        ("abc", "must hold the 32-byte key as 64 hex digits, it holds 3 characters"),
        ("zz" * 32, "must hold the 32-byte key as 64 hex digits (0-9, a-f), it holds other "
                    "characters"),
        (KEY_HEX + "00", "it holds 66 characters"),
    ],
)
def test_a_signing_key_file_without_a_key_is_refused_naming_it(tmp_path, text, reason):
    path = _key_file(tmp_path, text)
    leader = next(p for p in CONFIGS if p.stem == "thesis-leader")
    with pytest.raises(ConfigError) as e:
        load_config(leader, (f'link.signing_key_file="{path}"',))
    assert e.value.key == "link.signing_key_file"
    assert e.value.reason.startswith(f"key file {path} ") and e.value.reason.endswith(reason)
    assert text not in str(e.value)  # the file's content is never repeated


def test_a_missing_or_unreadable_signing_key_file_is_refused_naming_it(tmp_path):
    leader = next(p for p in CONFIGS if p.stem == "thesis-leader")
    for path, reason in ((tmp_path / "none.key", f"key file not found: {tmp_path / 'none.key'}"),
                         (tmp_path, f"cannot read key file {tmp_path}: Is a directory")):
        with pytest.raises(ConfigError) as e:
            load_config(leader, (f'link.signing_key_file="{path}"',))
        assert (e.value.key, e.value.reason) == ("link.signing_key_file", reason)


def test_a_signing_key_file_every_user_may_read_is_warned_about(tmp_path, caplog):
    path = _key_file(tmp_path, KEY_HEX, mode=0o644)
    leader = next(p for p in CONFIGS if p.stem == "thesis-leader")
    load_config(leader, (f'link.signing_key_file="{path}"',))
    assert [r.getMessage() for r in caplog.records] == [
        f"link.signing_key_file {path} can be read by every user of this computer (the MAVLink "
        f"signing key: whoever reads it can command the vehicle): chmod 600 {path}"
    ]


def test_signing_with_the_mavsdk_backend_is_refused_with_the_reason(tmp_path):
    path = _key_file(tmp_path, KEY_HEX)
    leader = next(p for p in CONFIGS if p.stem == "thesis-leader")
    with pytest.raises(ConfigError) as e:
        load_config(leader, ('link.backend="mavsdk"', f'link.signing_key_file="{path}"'))
    assert e.value.key == "link.signing_key_file"
    assert e.value.reason == (
        "the MAVSDK backend cannot sign its frames (mavsdk 4.1's Python API has no MAVLink 2 "
        "signing): use backend = 'pymavlink' to sign, or leave signing_key_file out"
    )

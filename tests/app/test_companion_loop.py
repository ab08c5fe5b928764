"""The companion's loop carrying out the supervisor's endings, against an in-process link and
mocap (no sockets: the autopilot's timing is scripted here, e.g. an arm ACK that takes 0.6 s)."""

from __future__ import annotations

import collections
import dataclasses
import errno
import json
import math
import re
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import ClassVar

import pytest
from mcap.reader import make_reader

from coop_fc.adapters.link import (
    MAV_AUTOPILOT_PX4,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_NAV_LAND,
    MAV_CMD_SET_MESSAGE_INTERVAL,
    AutopilotIdentity,
    AutopilotLink,
    CommandResult,
    LinkError,
    Telemetry,
)
from coop_fc.adapters.mocap import MocapSample, MocapSource
from coop_fc.adapters.mocap_poses import UpAxis, to_enu
from coop_fc.adapters.team import TeamChannel
from coop_fc.app.companion import (
    EXIT_CUT_SHORT,
    EXIT_HANDED_BACK,
    EXIT_LANDED,
    EXIT_REFUSED,
    Companion,
)
from coop_fc.app.config import CompanionConfig, load_config, settings_digest
from coop_fc.app.control import idle_setpoint
from coop_fc.bus.command_check import Lease
from coop_fc.bus.schema import AgentState, StatusEvent, replace
from coop_fc.core import quat
from coop_fc.core.pose_jump import PoseBreak
from coop_fc.core.vec import Vec3
from coop_fc.flightlog.writer import LogHeader, LogWriter, LogWriterError
from sitl.autopilot.px4_params import ParamTable
from sitl.mocap.mocap_model import enu_to_motive, q_motive

CONFIG = Path(__file__).parents[2] / "configs" / "companions" / "thesis-leader.toml"
FOLLOWER_CONFIG = CONFIG.with_name("thesis-follower.toml")
PX4_OFFBOARD = 6 << 16
PX4_AUTO_LAND = 4 << 16 | 6 << 24
ARM_ACK_S = 0.6


class ScriptedAutopilot:
    """A PX4 in the loop's terms (an `AutopilotLink`): ACKs every command (the arm after
    ARM_ACK_S, on the command worker's thread), reports the vehicle at `position_enu_m` and the
    battery's charge `battery_pct` (None: none reported) and, as its fused attitude, the latest
    mocap attitude forwarded (EKF2 fusing the vision yaw), records every setpoint; its parameters
    the emulated PX4's defaults (which the profile accepts, writing what it sets)."""

    sysid = 1

    def __init__(self, on_arm_request: threading.Event | None = None) -> None:
        self.armed = False
        self.mode = 0
        self.position_enu_m: Vec3 = (0.0, 0.0, 0.0)
        self.battery_pct: int | None = None
        # ("arm" | "disarm" | "land" | "mode", armed after)
        self.commands: list[tuple[str, bool]] = []
        self.setpoints: list[tuple[float, float]] = []  # (height m, thrust)
        self.mocap_sent: list[object] = []  # the mocap samples forwarded
        self.fused_q_enu_flu: quat.Quat | None = None  # the latest attitude forwarded
        self.setpoints_ended = 0  # `end_setpoints` calls
        self.identity = AutopilotIdentity(1, 1, MAV_AUTOPILOT_PX4, 2, "127.0.0.1:14580")
        self.params = ParamTable()
        self._on_arm_request = on_arm_request

    def connect(self, timeout_s: float) -> AutopilotIdentity:
        return self.identity

    def close(self) -> None:
        pass

    def telemetry(self) -> Telemetry:
        now = time.monotonic()
        return Telemetry(
            heartbeat_s=now, armed=self.armed, custom_mode=self.mode,
            landed_state=1 if self.position_enu_m[2] == 0.0 else 2,  # ON_GROUND, IN_AIR
            local_position_s=now, position_enu_m=self.position_enu_m,
            attitude_s=now if self.fused_q_enu_flu is not None else None,
            attitude_q_enu_flu=self.fused_q_enu_flu,
            battery_remaining_pct=self.battery_pct,
        )

    def command(self, command: int, params: Sequence[float]) -> CommandResult:
        if command == MAV_CMD_COMPONENT_ARM_DISARM and params[0] == 1.0:
            if self._on_arm_request is not None:
                self._on_arm_request.set()
            time.sleep(ARM_ACK_S)
            self.armed = True
            self.commands.append(("arm", True))
        elif command == MAV_CMD_COMPONENT_ARM_DISARM:
            self.armed = False
            self.commands.append(("disarm", False))
        elif command == MAV_CMD_NAV_LAND:
            self.mode = PX4_AUTO_LAND
            self.commands.append(("land", self.armed))
        else:
            self.mode = PX4_OFFBOARD
            self.commands.append(("mode", self.armed))
        return CommandResult(command, 0, 1)

    def read_param(self, name: str) -> float:
        return self.params[name]

    def set_param(self, name: str, value: float) -> float:
        return self.params.set(name, value)

    def unanswered_cause(self) -> str:
        return ""

    def end_setpoints(self) -> None:
        self.setpoints_ended += 1

    def send_attitude_target(self, q_enu_flu: quat.Quat, thrust: float, time_boot_ms: int) -> None:
        self.setpoints.append((self.position_enu_m[2], thrust))

    def send_mocap(
        self, position_enu_m: Vec3, q_enu_flu: quat.Quat, velocity_enu_mps: Vec3 | None,
        time_usec: int, reset_counter: int,
    ) -> None:
        self.mocap_sent.append((position_enu_m, q_enu_flu, velocity_enu_mps, time_usec))
        self.fused_q_enu_flu = q_enu_flu

    def receive_on_caller(self) -> None:
        pass

    def read_waiting(self) -> None:
        pass

    def receive_on_thread(self) -> None:
        pass


class Mocap:
    """A `MocapSource` with every configured body fresh at 120 Hz (no frame waited for); the own
    body where the autopilot says it is."""

    bad_datagrams = 0
    last_bad_datagram = ""
    bad_samples = 0
    last_bad_sample = ""
    events: ClassVar[collections.deque[str]] = collections.deque()  # nothing to say

    def __init__(self, bodies: tuple[str, ...], ap: ScriptedAutopilot) -> None:
        self.bodies = bodies
        self._ap = ap

    def position_of(self, body: str) -> Vec3:
        return self._ap.position_enu_m if body == "leader" else (1.0, 0.0, 0.0)

    def sample(self, body: str) -> MocapSample:
        now = time.monotonic()
        return MocapSample(body, self.position_of(body), quat.IDENTITY, 0, now, now, None, True)

    @property
    def pose_breaks(self) -> collections.deque[PoseBreak]:
        return collections.deque()  # no restart of the stream

    def latest(self, body: str) -> MocapSample | None:
        return self.sample(body)

    def missing_bodies(self) -> tuple[str, ...]:
        return ()

    def rates_hz(self, _now_s: float) -> tuple[tuple[str, float], ...]:
        return tuple((b, 120.0) for b in self.bodies)

    def start(self, _timeout_s: float) -> None:
        pass

    def receive_on_caller(self) -> None:
        pass

    def wait_frame(self, _timeout_s: float) -> bool:
        return True


class Team:
    """A `TeamChannel` with no teammates (and no other claim on our id) that keeps what the
    companion publishes."""

    def __init__(self) -> None:
        self.statuses: list[StatusEvent] = []

    def others_claim(self, _settle_s: float) -> bool:
        return False

    def announce(self) -> None:
        pass

    def poll_states(self) -> list[AgentState]:
        return []

    def say_undecodable_states(self, _say: object) -> None:
        pass

    def poll_commands(self) -> list[tuple[str, bytes]]:
        return []

    def poll_alive(self) -> set[str]:
        return set()

    def leases(self) -> set[Lease]:
        return set()

    def next_seq(self, _stream: str) -> int:
        return len(self.statuses)

    def publish_state(self, _state: AgentState) -> None:
        pass

    def publish_status(self, event: StatusEvent) -> None:
        self.statuses.append(event)


def on_fakes(cfg: CompanionConfig, ap: AutopilotLink, mocap: MocapSource,
             team: TeamChannel | None = None, log_writer: LogWriter | None = None) -> Companion:
    """The companion on its ports (fakes, checked as what it takes) and a flight log."""
    return Companion(cfg, link=ap, mocap=mocap, team=team, log_writer=log_writer)


def companion(ap: ScriptedAutopilot, *overrides: str) -> Companion:
    cfg = load_config(CONFIG, ("team.teammates=[]", *overrides))
    return on_fakes(cfg, ap, Mocap(cfg.bodies, ap))


def test_a_stop_while_the_arm_ack_is_on_its_way_leaves_the_vehicle_disarmed():
    stop = threading.Event()
    ap = ScriptedAutopilot(on_arm_request=stop)  # the operator stops as the arm goes out
    c = companion(ap)
    assert c.loop(stop) == EXIT_LANDED
    assert ap.commands == [("mode", False), ("arm", True), ("disarm", False)]
    assert not ap.armed
    assert c.state.supervisor.reason == "disarmed"


def test_a_landing_that_times_out_in_the_air_hands_back_to_the_autopilots_land_mode(caplog):
    ap = ScriptedAutopilot()
    c = companion(
        ap, "mission.takeoff_altitude_m=0.3", "mission.climb_speed_mps=1.0",
        "supervisor.land_timeout_s=1.0",
    )
    stop = threading.Event()

    fed: dict[str, int] = {}

    def fly() -> None:  # the vehicle climbs at take-off, then hangs at 0.3 m whatever it is told
        while c.state.supervisor.phase != "takeoff":
            time.sleep(0.01)
        ap.position_enu_m = (0.0, 0.0, 0.3)
        while c.state.supervisor.phase != "active":
            time.sleep(0.01)
        stop.set()  # SIGTERM: land
        while c.state.supervisor.phase != "handed_back":
            time.sleep(0.01)
        fed["setpoints"], fed["mocap"] = len(ap.setpoints), len(ap.mocap_sent)
        time.sleep(0.5)  # the autopilot's land mode lands it on the mocap we still forward
        fed["mocap_later"] = len(ap.mocap_sent)
        ap.armed = False

    pilot = threading.Thread(target=fly, daemon=True)
    pilot.start()
    with caplog.at_level("INFO", logger="coop_fc.companion"):
        assert c.loop(stop) == EXIT_HANDED_BACK
    pilot.join(timeout=5.0)
    assert c.state.supervisor.phase == "handed_back"
    assert "landing timed out after 1 s in the air (height 0.30 m)" in c.state.supervisor.reason
    assert ap.commands == [("mode", False), ("arm", True), ("land", True)]
    said = "the autopilot left the companion control mode: it has the vehicle"
    assert sum(said in r.getMessage() for r in caplog.records) == 1
    assert fed["mocap_later"] >= fed["mocap"] + 10  # mocap forwarded until the disarm (50 Hz)
    assert len(ap.setpoints) <= fed["setpoints"] + 1  # and no setpoint
    idle_thrust = idle_setpoint(0.0)[1]
    in_the_air = [thrust for height_m, thrust in ap.setpoints if height_m > 0.0]
    assert len(in_the_air) > 100 and min(in_the_air) > idle_thrust + 0.1


def test_a_flight_log_error_is_said_once_and_published_and_the_flight_goes_on(
    tmp_path, monkeypatch, caplog
):
    ap = ScriptedAutopilot()
    cfg = load_config(CONFIG, ("team.teammates=[]",))
    writer = LogWriter(tmp_path / "f.mcap", LogHeader("leader"), fsync=False,
                       flush_interval_s=0.02)

    def disk_full(_data: object) -> int:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(writer._file, "write", disk_full)
    team = Team()
    c = on_fakes(cfg, ap, Mocap(cfg.bodies, ap), team, writer)
    stop = threading.Event()
    said = "flight log error: flush failed: [Errno 28] No space left on device"

    def operator() -> None:  # lands once the error is out, and a few flushes have failed more
        end = time.monotonic() + 5.0
        while time.monotonic() < end and not any(e.reason.startswith(said)
                                                 for e in team.statuses):
            time.sleep(0.01)
        time.sleep(0.1)
        stop.set()

    threading.Thread(target=operator, daemon=True).start()
    with caplog.at_level("INFO", logger="coop_fc.companion"):
        assert c.loop(stop) == EXIT_LANDED
    assert [e.kind for e in team.statuses if e.reason.startswith(said)] == ["mode"]
    assert sum(said in r.getMessage() for r in caplog.records) == 1
    with pytest.raises(LogWriterError, match="not written"):
        writer.close()



FOLLOWER_AUTOPILOT = "system 2, uid 0x5349544c00000002"  # the follower companion's


class TeamWithFollower(Team):
    """The bus with the follower alive, armed and waiting, publishing `digest`; keeps the
    states the companion publishes."""

    def __init__(self, digest: str) -> None:
        super().__init__()
        self.digest = digest
        self.states: list[AgentState] = []

    def poll_states(self) -> list[AgentState]:
        return [AgentState("follower", 1, time.time(), "follower", "waiting_team", "ok",
                           (1.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 14.7),
                           settings_digest=self.digest, autopilot_id=FOLLOWER_AUTOPILOT)]

    def poll_alive(self) -> set[str]:
        return {"follower"}

    def publish_state(self, state: AgentState) -> None:
        self.states.append(state)


def fly_until_takeoff_then_land(c: Companion) -> int:
    """Run the loop, the operator landing the team once the common take-off began (a landing
    from the take-off: the mission cut short, EXIT_CUT_SHORT)."""
    stop = threading.Event()

    def operator() -> None:
        end = time.monotonic() + 10.0
        while time.monotonic() < end and c.state.supervisor.phase != "takeoff":
            time.sleep(0.01)
        stop.set()

    threading.Thread(target=operator, daemon=True).start()
    return c.loop(stop)


def test_a_follower_configured_with_another_take_off_altitude_is_refused_before_arming():
    ap = ScriptedAutopilot()
    cfg = load_config(CONFIG)
    theirs = settings_digest(load_config(FOLLOWER_CONFIG, ("mission.takeoff_altitude_m=1.5",)))
    team = TeamWithFollower(theirs)
    c = on_fakes(cfg, ap, Mocap(cfg.bodies, ap), team)
    assert c.loop(threading.Event()) == EXIT_REFUSED
    reason = c.state.supervisor.reason
    assert reason.startswith("team settings differ from teammate follower (settings digest "
                             f"follower {theirs}, ours {settings_digest(cfg)})")
    assert ap.commands == [] and not ap.armed
    # Its states carry what mocap shows of the load (for the team's and the operator's view).
    assert team.states and all(s.load_position_enu_m == (1.0, 0.0, 0.0) for s in team.states)
    refusals = [e.reason for e in team.statuses if e.code == "refused"]
    assert refusals == [f"preflight → refused: {reason}"]
    assert team.states and {s.settings_digest for s in team.states} == {settings_digest(cfg)}


def test_its_states_carry_the_batterys_charge_its_autopilot_reports():
    # the operator's `status` could not show a vehicle's charge: the states carried none
    ap = ScriptedAutopilot()
    ap.battery_pct = 57
    cfg = load_config(CONFIG)
    team = TeamWithFollower("0" * 12)  # another digest: refused before arming
    c = on_fakes(cfg, ap, Mocap(cfg.bodies, ap), team)
    assert c.loop(threading.Event()) == EXIT_REFUSED
    assert team.states and {s.battery_remaining_pct for s in team.states} == {57}
    assert team.states[-1].mode == "refused"


def test_its_tick_records_carry_the_batterys_charge_the_supervisor_acted_on(tmp_path):
    # once only in the raw MAVLink traffic: `log plot` and `log info` decoded SYS_STATUS again
    ap = ScriptedAutopilot()
    ap.battery_pct = 57
    cfg = load_config(CONFIG)
    path = tmp_path / "leader.mcap"
    writer = LogWriter(path, LogHeader("leader"), fsync=False)
    c = on_fakes(cfg, ap, Mocap(cfg.bodies, ap), TeamWithFollower("0" * 12), writer)
    assert c.loop(threading.Event()) == EXIT_REFUSED
    writer.close()
    with path.open("rb") as f:  # the mcap library's reader, as any tool reads the log
        ticks = [json.loads(message.data) for _, _, message in
                 make_reader(f).iter_messages(topics=["companion/tick"])]
    assert ticks and {t["battery_pct"] for t in ticks} == {57}


class NumberedMocap(Mocap):
    """Frames numbered as a 120 Hz server numbers them, each received at its frame's time."""

    def sample(self, body: str) -> MocapSample:
        number = int(time.monotonic() * 120.0)
        received = number / 120.0
        return MocapSample(body, self.position_of(body), quat.IDENTITY, number, received,
                           received, None, True)


def test_its_tick_records_carry_the_own_mocap_frame_and_when_it_was_received(tmp_path):
    # every companion receives the same frames: a frame's number and its receive time on the
    # log's clock are what `log plot` aligns several companions' logs by
    ap = ScriptedAutopilot()
    cfg = load_config(CONFIG)
    path = tmp_path / "leader.mcap"
    writer = LogWriter(path, LogHeader("leader"), fsync=False)
    team = TeamWithFollower(settings_digest(cfg))
    c = on_fakes(cfg, ap, NumberedMocap(cfg.bodies, ap), team, writer)
    assert fly_until_takeoff_then_land(c) == EXIT_CUT_SHORT
    writer.close()
    with path.open("rb") as f:
        stamped = [(message.publish_time // 1000, json.loads(message.data)) for _, _, message in
                   make_reader(f).iter_messages(topics=["companion/tick"])]
    assert len({t["own_mocap_frame_number"] for _, t in stamped}) > 10
    for mono_us, t in stamped:
        received_s = mono_us * 1e-6 - t["own_mocap_age_s"]
        assert received_s == pytest.approx(t["own_mocap_frame_number"] / 120.0, abs=2e-6)


def test_a_follower_with_the_same_team_settings_takes_off_with_us():
    ap = ScriptedAutopilot()
    cfg = load_config(CONFIG)
    assert settings_digest(load_config(FOLLOWER_CONFIG)) == settings_digest(cfg)
    team = TeamWithFollower(settings_digest(cfg))
    c = on_fakes(cfg, ap, Mocap(cfg.bodies, ap), team)
    assert fly_until_takeoff_then_land(c) == EXIT_CUT_SHORT
    assert any(e.code == "takeoff" and "common take-off" in e.reason for e in team.statuses)
    assert ("arm", True) in ap.commands and ("disarm", False) in ap.commands
    # Every phase entered is published on the tick it is entered, the terminal one included
    # (the process exits on it: at the state period, the team once saw only the token go).
    phases = [s.mode for s in team.states]
    entered = [e.reason.split(": ")[0].split(" → ")[1] for e in team.statuses if " → " in e.reason]
    published = [p for k, p in enumerate(phases) if k == 0 or phases[k - 1] != p]
    assert published[published[0] == "preflight":] == entered
    assert phases[-1] == "landed"


class TeamWithFollowerLate(TeamWithFollower):
    """The follower still in its pre-flight checks for `late_s`, then armed and waiting."""

    def __init__(self, digest: str, late_s: float) -> None:
        super().__init__(digest)
        self.ready_s = time.monotonic() + late_s

    def poll_states(self) -> list[AgentState]:
        states = super().poll_states()
        if time.monotonic() < self.ready_s:
            states = [dataclasses.replace(s, mode="preflight") for s in states]
        return states


def test_the_flight_log_files_only_transitions_as_lifecycle_events(tmp_path):
    """A published line that is no transition (the wait for the team, a rate warning, a pause
    of the loop) was filed as a `lifecycle` event carrying the phase: `coop-fc log info` showed
    "lifecycle -> landing: mocap body follower at 37 Hz …" before the landing it did not
    cause."""
    from coop_fc.flightlog.reader import open_log

    ap = ScriptedAutopilot()
    cfg = load_config(CONFIG)
    writer = LogWriter(tmp_path / "f.mcap", LogHeader("leader"), fsync=False)
    team = TeamWithFollowerLate(settings_digest(cfg), late_s=2.0)
    c = on_fakes(cfg, ap, Mocap(cfg.bodies, ap), team, writer)
    assert fly_until_takeoff_then_land(c) == EXIT_CUT_SHORT
    writer.close()
    events = open_log(tmp_path / "f.mcap").payloads("/events")
    waits = [e for e in events if e["text"].startswith("waiting for every teammate")]
    assert waits and all((e["kind"], e["state"]) == ("note", "") for e in waits)
    for e in events:
        if e["kind"] == "lifecycle":
            assert re.match(rf"\w+ → {e['state']}: ", e["text"]), e
    lifecycle = [e["state"] for e in events if e["kind"] == "lifecycle"]
    assert lifecycle[0] == "streaming" and lifecycle[-1] == "landed"
    # On the bus the wait is a status event as before.
    assert any(ev.reason.startswith("waiting for every teammate") for ev in team.statuses)


class TeamWithFollowerLandingFirst(TeamWithFollower):
    """The follower in `mode`; once `end_next` is set, the alive poll finds its token gone with
    its `landed` state just received (not yet read): its companion ended between two ticks."""

    def __init__(self, digest: str) -> None:
        super().__init__(digest)
        self.mode = "waiting_team"
        self.end_next = False
        self._pending: list[AgentState] = []
        self._alive = True
        self.polls_after_end = 0  # the state reads since the token went

    def _state(self, mode: str) -> AgentState:
        return AgentState("follower", 1, time.time(), "follower", mode, "ok", (1.0, 0.0, 0.0),
                          (0.0, 0.0, 0.0), (0.0, 0.0, 14.7), settings_digest=self.digest,
                          autopilot_id=FOLLOWER_AUTOPILOT)

    def poll_states(self) -> list[AgentState]:
        self.polls_after_end += not self._alive
        pending, self._pending = self._pending, []
        return pending if not self._alive else [self._state(self.mode)]

    def poll_alive(self) -> set[str]:
        if self.end_next:
            self.end_next, self._alive = False, False
            self._pending = [self._state("landed")]
        return {"follower"} if self._alive else set()


def test_a_teammate_that_landed_and_left_between_two_ticks_is_no_failsafe(monkeypatch, caplog):
    """In flight the team's states are read after the setpoint: a teammate's last state
    (`landed`) and its token's end, come together, are read in that order, not as a loss."""
    ap = ScriptedAutopilot()
    cfg = load_config(CONFIG, ("mission.takeoff_altitude_m=0.3", "mission.climb_speed_mps=1.0"))
    team = TeamWithFollowerLandingFirst(settings_digest(cfg))
    c = on_fakes(cfg, ap, Mocap(cfg.bodies, ap), team)
    stop = threading.Event()

    def phase(name: str) -> None:
        end = time.monotonic() + 10.0
        while time.monotonic() < end and c.state.supervisor.phase != name:
            time.sleep(0.005)

    def fly() -> None:
        phase("takeoff")
        team.mode = "active"
        ap.position_enu_m = (0.0, 0.0, 0.3)
        phase("active")
        team.mode = "landing"
        stop.set()  # the operator lands the team
        phase("landing")
        time.sleep(0.2)
        team.end_next = True  # the follower touched down first, said landed and exited
        time.sleep(0.3)
        ap.position_enu_m = (0.0, 0.0, 0.0)

    tick, ticks_after_end = c.tick, []
    monkeypatch.setattr(
        c, "tick", lambda now: (ticks_after_end.extend([now] * (not team._alive)), tick(now))[1])
    threading.Thread(target=fly, daemon=True).start()
    with caplog.at_level("INFO", logger="coop_fc.companion"):
        assert c.loop(stop) == EXIT_LANDED
    assert not team._alive  # the follower did leave, in our landing
    assert "fail-safe" not in caplog.text and "gone" not in caplog.text, caplog.text
    # Read before the setpoint on the tick the token went only: on the later ones (landing
    # on, ~0.3 s) the states are read once, after it, as in any flight.
    assert len(ticks_after_end) > 10
    assert team.polls_after_end == 2 + len(ticks_after_end)


class LinkInUse(ScriptedAutopilot):
    """An autopilot link whose port another companion already listens on."""

    def connect(self, timeout_s: float) -> AutopilotIdentity:
        raise LinkError("cannot open udpin:127.0.0.1:14540: [Errno 98] Address already in use")


class TeamWithLeaderFlying(Team):
    """The bus, as the link for `agent_id` sees it, where another companion already claims the
    leader's id."""

    def __init__(self, agent_id: str) -> None:
        super().__init__()
        self.agent_id = agent_id
        self.published: list[object] = []
        self.announced = False

    def others_claim(self, _settle_s: float) -> bool:
        return self.agent_id == "leader"

    def announce(self) -> None:
        self.announced = True

    def publish_state(self, state: object) -> None:
        self.published.append(state)

    def publish_status(self, event: StatusEvent) -> None:
        self.published.append(event)


def test_a_second_companion_for_a_vehicle_refuses_and_stays_off_the_team_bus():
    """Its refusal must not reach the team as the flying leader's state (a teammate would land
    for it), nor its token (gone at its exit, read as the leader's loss)."""
    ap = LinkInUse()
    cfg = load_config(CONFIG)
    team = TeamWithLeaderFlying(cfg.vehicle.id)
    c = on_fakes(cfg, ap, Mocap(cfg.bodies, ap), team)
    assert c.run(threading.Event()) == EXIT_REFUSED
    assert c.state.supervisor.reason.startswith("cannot open udpin:127.0.0.1:14540")
    assert c.connect_problems[1] == (
        "another companion of vehicle 'leader' is already on team 'thesis' (another session "
        "claims its id): one companion per vehicle; this one stays off the team bus")
    assert team.published == [] and not team.announced and ap.commands == []


def test_a_companion_alone_with_its_id_announces_itself_on_the_team():
    ap = LinkInUse()
    cfg = load_config(FOLLOWER_CONFIG)
    team = TeamWithLeaderFlying(cfg.vehicle.id)
    c = on_fakes(cfg, ap, Mocap(cfg.bodies, ap), team)
    assert c.run(threading.Event()) == EXIT_REFUSED  # its own link problem, said on the bus
    assert team.announced and c.connect_problems == (
        "cannot open udpin:127.0.0.1:14540: [Errno 98] Address already in use",)
    assert any(isinstance(p, AgentState) and p.mode == "refused" for p in team.published)


class FlyingAutopilot(ScriptedAutopilot):
    """An autopilot another companion (or a pilot) already flies: armed, in OFFBOARD, in the
    air."""

    def __init__(self) -> None:
        super().__init__()
        self.armed, self.mode, self.position_enu_m = True, PX4_OFFBOARD, (0.0, 0.0, 1.0)


class ConnectingFlyingAutopilot(FlyingAutopilot):
    """The same, reached through `connect`: records every parameter read or write."""

    def __init__(self) -> None:
        super().__init__()
        self.param_calls: list[str] = []

    def read_param(self, name: str) -> float:
        self.param_calls.append(f"read {name}")
        return 0.0

    def set_param(self, name: str, value: float) -> float:
        self.param_calls.append(f"set {name}")
        return value


@pytest.mark.parametrize("stop", [False, True], ids=["flying", "stop_signal_at_once"])
def test_a_companion_started_against_an_armed_autopilot_refuses_and_sends_it_nothing(stop):
    """Not a parameter read or written, nor a setpoint, command or mocap sample; not disarmed
    under whoever flies it, even with a stop signal already there (Ctrl-C while it connects)."""
    ap = ConnectingFlyingAutopilot()
    cfg = load_config(CONFIG, ("team.teammates=[]", "checks.set_params=true"))
    c = on_fakes(cfg, ap, Mocap(cfg.bodies, ap))
    stopped = threading.Event()
    if stop:
        stopped.set()
    assert c.run(stopped) == EXIT_REFUSED
    assert c.state.supervisor.reason.startswith(
        "the autopilot is armed before the companion engaged: ")
    assert ap.param_calls == [] and ap.commands == [] and ap.setpoints == []
    assert ap.mocap_sent == []
    assert ap.armed


def test_an_armed_autopilot_refused_in_the_loop_hears_of_it_on_the_team_bus():
    ap = FlyingAutopilot()
    team = Team()
    cfg = load_config(CONFIG, ("team.teammates=[]",))
    c = on_fakes(cfg, ap, Mocap(cfg.bodies, ap), team)
    assert c.loop(threading.Event()) == EXIT_REFUSED
    assert ap.commands == [] and ap.setpoints == [] and ap.mocap_sent == [] and ap.armed
    assert [e.code for e in team.statuses] == ["refused"]


def test_an_autopilot_that_disarms_during_the_take_off_ends_the_flight_at_once():
    ap = ScriptedAutopilot()
    c = companion(ap, "mission.takeoff_altitude_m=1.0")
    disarm: dict[str, float] = {}  # when, and how many setpoints were sent by then

    def land_detector() -> None:  # PX4's "Disarmed by landing" as the climb begins
        while c.state.supervisor.phase != "takeoff":
            time.sleep(0.01)
        time.sleep(0.2)
        disarm["sent"] = len(ap.setpoints)
        ap.armed = False
        disarm["at_s"] = time.monotonic()

    threading.Thread(target=land_detector, daemon=True).start()
    assert c.loop(threading.Event()) == EXIT_HANDED_BACK
    assert time.monotonic() - disarm["at_s"] < 0.5  # not the take-off timeout
    assert c.state.supervisor.reason.startswith("the autopilot disarmed on its own in takeoff")
    assert ap.commands == [("mode", False), ("arm", True)]  # never re-armed, nor disarmed
    assert len(ap.setpoints) <= disarm["sent"] + 2  # stopped commanding


def test_the_own_mocap_position_leaving_the_geofence_in_flight_lands_and_says_so():
    ap = ScriptedAutopilot()
    cfg = load_config(CONFIG, ("team.teammates=[]", "mission.takeoff_altitude_m=0.3",
                               "mission.climb_speed_mps=1.0"))
    team = Team()
    c = on_fakes(cfg, ap, Mocap(cfg.bodies, ap), team)
    stop = threading.Event()

    def reached(phase: str) -> bool:
        end = time.monotonic() + 5.0
        while time.monotonic() < end and c.state.supervisor.phase != phase:
            time.sleep(0.01)
        return c.state.supervisor.phase == phase

    def fly() -> None:  # climbs, drifts 0.7 m past the fence's +x side, then comes down
        reached("takeoff")
        ap.position_enu_m = (0.0, 0.0, 0.3)
        reached("active")
        ap.position_enu_m = (3.7, 0.0, 0.3)
        if not reached("landing"):
            stop.set()  # the operator's land: the fence did not act
        ap.position_enu_m = (3.7, 0.0, 0.0)

    threading.Thread(target=fly, daemon=True).start()
    assert c.loop(stop) == EXIT_CUT_SHORT  # the fence's landing: a fail-safe's, not the mission's
    said = ("own position (3.70, 0.00, 0.30) m outside the geofence (-3.00, -3.00, 0.00).."
            "(3.00, 3.00, 2.50) m by more than 0.5 m: landing")
    assert c.state.supervisor.failsafe == said
    assert [(e.kind, e.code) for e in team.statuses if e.reason.endswith(said)] == [
        ("failsafe", "landing")]


class Motive(Mocap):
    """The own body as the SITL's emulated Motive streams it with its Up Axis `served`, read
    through the companion's `mocap.up_axis` (`configured`): the vehicle at `position_enu_m`,
    level at `heading_rad`."""

    def __init__(self, bodies: tuple[str, ...], ap: ScriptedAutopilot, served: UpAxis,
                 configured: UpAxis, position_enu_m: Vec3, heading_rad: float) -> None:
        super().__init__(bodies, ap)
        w, x, y, z = q_motive(quat.from_yaw(heading_rad), served)
        self._pose = to_enu(enu_to_motive(position_enu_m, served),
                            (x, y, z, w), configured)

    def sample(self, body: str) -> MocapSample:
        if body != "leader":
            return super().sample(body)
        now = time.monotonic()
        return MocapSample(body, *self._pose, 0, now, now, None, True)


START = (0.0, -0.5, 0.08)  # the thesis leader's place, resting on its legs


@pytest.mark.parametrize(
    ("served", "position_enu_m", "heading_rad", "refusal"),
    [
        ("z", START, 0.0, "own body at height -0.50 m on the ground"),
        ("z", (0.0, 0.0, 0.08), math.pi / 2, "own body tilted 90° (1.57 rad) on the ground"),
        ("y", START, 0.0, "own body at height 0.50 m on the ground"),
        ("y", (0.0, 0.0, 0.08), math.pi / 2, "own body tilted 90° (1.57 rad) on the ground"),
    ],
    ids=["z-up served, y read", "z-up served, y read, heading 90°", "y-up served, z read",
         "y-up served, z read, heading 90°"],
)
def test_a_mocap_up_axis_that_is_not_motive_s_refuses_the_take_off(
    served, position_enu_m, heading_rad, refusal
):
    configured: UpAxis = "y" if served == "z" else "z"
    ap = ScriptedAutopilot()
    cfg = load_config(CONFIG, ("team.teammates=[]", f'mocap.up_axis="{configured}"',
                               "supervisor.preflight_timeout_s=0.3"))
    mocap = Motive(cfg.bodies, ap, served, configured, position_enu_m, heading_rad)
    c = on_fakes(cfg, ap, mocap)
    assert c.loop(threading.Event()) == EXIT_REFUSED
    assert refusal in c.state.supervisor.reason
    assert "check mocap.up_axis against Motive's Up Axis setting" in c.state.supervisor.reason
    assert ap.commands == []


@pytest.mark.parametrize("axis", ["y", "z"])
def test_a_mocap_up_axis_that_is_motive_s_passes_the_ground_checks_at_any_heading(axis):
    ap = ScriptedAutopilot()
    cfg = load_config(CONFIG, ("team.teammates=[]", f'mocap.up_axis="{axis}"'))
    ap.position_enu_m = START  # the autopilot's fused estimate: where the mocap sees it
    mocap = Motive(cfg.bodies, ap, axis, axis, START, 2.5)
    c = on_fakes(cfg, ap, mocap)
    c.tick(time.monotonic())  # forwards the first pose: the autopilot's heading from then on
    assert c.tick(time.monotonic()).phase == "streaming"


def _pilot_takes_over_in_flight(
    c: Companion, ap: ScriptedAutopilot, seen: dict[str, int], after_hand_back: Callable[[], None]
) -> None:
    """Fly to `active`, switch the autopilot to POSCTL, count what is sent after the hand-back,
    then call `after_hand_back` (the pilot's landing, or the link going)."""
    while c.state.supervisor.phase != "takeoff":
        time.sleep(0.01)
    ap.position_enu_m = (0.0, 0.0, 0.3)
    while c.state.supervisor.phase != "active":
        time.sleep(0.01)
    ap.mode = 3 << 16  # POSCTL
    while c.state.supervisor.phase != "handed_back":
        time.sleep(0.01)
    seen["setpoints"], seen["mocap"] = len(ap.setpoints), len(ap.mocap_sent)
    time.sleep(0.5)
    seen["mocap_later"] = len(ap.mocap_sent)
    after_hand_back()


def test_a_pilot_taking_the_vehicle_in_flight_is_handed_back_and_fed_mocap_until_it_lands(caplog):
    """A mode change in flight (a pilot's Position mode, the autopilot's fail-safe): no more
    setpoints, but the mocap goes on, or the autopilot's position estimate goes with it."""
    ap = ScriptedAutopilot()
    c = companion(ap, "mission.takeoff_altitude_m=0.3", "mission.climb_speed_mps=1.0")
    seen: dict[str, int] = {}

    def landed_by_the_pilot() -> None:
        ap.armed = False

    threading.Thread(
        target=_pilot_takes_over_in_flight, args=(c, ap, seen, landed_by_the_pilot), daemon=True
    ).start()
    with caplog.at_level("INFO"):
        assert c.loop(threading.Event()) == EXIT_HANDED_BACK
    assert c.state.supervisor.reason.startswith("the autopilot left the companion control mode")
    assert seen["mocap_later"] >= seen["mocap"] + 10
    assert len(ap.setpoints) <= seen["setpoints"] + 1
    assert ap.setpoints_ended == 1  # the link told: no stall to watch for (MAVSDK's watchdog)
    assert ("disarm", False) not in ap.commands
    assert "the autopilot disarmed: mocap forwarding ends" in caplog.text
    # Which mode it went to is said: a pilot's POSCTL here, not a fail-safe's AUTO.LAND.
    assert "autopilot mode: OFFBOARD (393216) → POSCTL (196608)" in caplog.text


def test_a_link_lost_after_a_hand_back_ends_the_forwarding_and_says_the_vehicle_was_armed(
    monkeypatch, caplog
):
    """The autopilot's heartbeat stopping while it flies on its own: the forwarding ends, and
    the line says the link went with the vehicle last seen armed (not that it disarmed)."""
    ap = ScriptedAutopilot()
    c = companion(ap, "mission.takeoff_altitude_m=0.3", "mission.climb_speed_mps=1.0")
    seen: dict[str, int] = {}
    live = ap.telemetry
    silent_since: list[float] = []

    def telemetry() -> Telemetry:
        tel = live()
        if not silent_since:
            return tel
        return dataclasses.replace(tel, heartbeat_s=silent_since[0])

    monkeypatch.setattr(ap, "telemetry", telemetry)

    def link_goes() -> None:
        silent_since.append(time.monotonic())

    threading.Thread(
        target=_pilot_takes_over_in_flight, args=(c, ap, seen, link_goes), daemon=True
    ).start()
    with caplog.at_level("INFO"):
        assert c.loop(threading.Event()) == EXIT_HANDED_BACK
    assert ap.armed
    assert (
        "no autopilot heartbeat for 3 s after the hand-back: mocap forwarding ends "
        "(its last state: armed)"
    ) in caplog.text
    assert "the autopilot disarmed" not in caplog.text



def test_a_take_off_that_stalls_says_the_height_and_thrust_against_the_models_hover_and_exits_3(
    caplog,
):
    """The thrust model says 34 N (the vehicle's is 29.44 N): the vehicle hangs below the
    take-off altitude. The reason gives the tick's own figures; landed, it is no flight flown."""
    ap = ScriptedAutopilot()
    c = companion(ap, "vehicle.thrust_model.max_thrust_n=34.0", "mission.takeoff_altitude_m=1.0",
                  "mission.climb_speed_mps=1.0", "supervisor.takeoff_timeout_s=1.5")
    hanging: list[float] = []  # the thrust of each setpoint sent at the stall

    def stall() -> None:
        while c.state.supervisor.phase != "takeoff":
            time.sleep(0.01)
        ap.position_enu_m = (0.0, 0.0, 0.5)
        while c.state.supervisor.phase == "takeoff":
            time.sleep(0.01)
        hanging.extend(thrust for height_m, thrust in ap.setpoints if height_m == 0.5)
        ap.position_enu_m = (0.0, 0.0, 0.0)  # the landing comes down

    pilot = threading.Thread(target=stall, daemon=True)
    pilot.start()
    with caplog.at_level("INFO", logger="coop_fc.companion"):
        assert c.loop(threading.Event()) == EXIT_REFUSED
    pilot.join(timeout=5.0)
    said = re.search(
        r"takeoff → landing: take-off timed out after 1\.5 s at 0\.50 m of 1\.00 m, commanding "
        r"(\d\.\d\d) of full thrust against the model's hover 0\.48: check "
        r"vehicle\.thrust_model and the load share \(vehicle\.mass_kg, vehicle\.load_share_kg\)",
        caplog.text,
    )
    assert said is not None, caplog.text
    assert said[1] in {f"{thrust:.2f}" for thrust in hanging}  # a thrust it did send
    assert float(said[1]) > 0.48  # more than the model's hover: the model is off
    assert ap.commands == [("mode", False), ("arm", True), ("disarm", False)]
    assert "disarming → refused: disarmed" in caplog.text


class EchoingAutopilot(ScriptedAutopilot):
    """Sends ATTITUDE_TARGET (at every read) unless `echoing` is off; `mismatch_s` is the stamp
    the echo check gives a persistently disagreeing echo (None: none yet)."""

    def __init__(self, echoing: bool = True) -> None:
        super().__init__()
        self.echoing = echoing
        self.mismatch_s: float | None = None

    def telemetry(self) -> Telemetry:
        tel = super().telemetry()
        return dataclasses.replace(
            tel, attitude_target_s=tel.heartbeat_s if self.echoing else None,
            echo_mismatch_s=self.mismatch_s,
        )


class RecordingTeam(Team):
    """The bus with no teammates; keeps the states the companion publishes too."""

    def __init__(self) -> None:
        super().__init__()
        self.states: list[AgentState] = []

    def publish_state(self, state: AgentState) -> None:
        self.states.append(state)


def fly_until_active_then(ap: ScriptedAutopilot, team: Team,
                          in_flight: Callable[[Companion], None]) -> Companion:
    """A companion with no teammates that climbs to 0.3 m, runs `in_flight(companion)` once
    active, then lands on the operator's stop."""
    cfg = load_config(CONFIG, ("team.teammates=[]", "mission.takeoff_altitude_m=0.3",
                               "mission.climb_speed_mps=1.0"))
    c = on_fakes(cfg, ap, Mocap(cfg.bodies, ap), team)
    stop = threading.Event()

    def fly() -> None:
        while c.state.supervisor.phase != "takeoff":
            time.sleep(0.01)
        ap.position_enu_m = (0.0, 0.0, 0.3)
        while c.state.supervisor.phase != "active":
            time.sleep(0.01)
        in_flight(c)
        stop.set()
        while c.state.supervisor.phase != "landing":
            time.sleep(0.01)
        ap.position_enu_m = (0.0, 0.0, 0.0)

    threading.Thread(target=fly, daemon=True).start()
    assert c.loop(stop) == EXIT_LANDED
    return c


def test_an_echo_mismatch_is_said_on_the_bus_and_degrades_health_while_it_goes_on():
    """A second program sent SET_ATTITUDE_TARGET for 1.5 s and pushed the leader 0.86 m off:
    once only a local line, "(1 times)", and health nominal."""
    ap = EchoingAutopilot()
    team = RecordingTeam()

    def second_program(_c: Companion) -> None:  # its echoes mismatch at 10 Hz for 1.5 s
        end_s = time.monotonic() + 1.5
        while time.monotonic() < end_s:
            ap.mismatch_s = time.monotonic()
            time.sleep(0.1)
        time.sleep(2.5)  # the hold (2 s) runs out

    fly_until_active_then(ap, team, second_program)
    echo = [(e.kind, e.code, e.reason) for e in team.statuses if "ATTITUDE_TARGET" in e.reason]
    assert echo == [
        ("mode", "active", "the autopilot's ATTITUDE_TARGET differs from every recent setpoint "
         "sent, echo after echo: another program may be sending it setpoints, or it flies "
         "something else (check what else talks to it, and its mode); flying on, health "
         "degraded"),
        ("mode", "active", "the autopilot's ATTITUDE_TARGET has not differed from the setpoints "
         "sent for 2 s: the echo warning is over"),
    ]
    degraded = [s.stamp_s for s in team.states if s.health == "degraded"]
    assert degraded and all(s.mode == "active" for s in team.states if s.health == "degraded")
    # Degraded from the first mismatch to the hold's end, published at the state rate (20 Hz):
    # the wall-clock stamps span the 1.5 s of mismatches and the 2 s hold.
    assert 3.0 < degraded[-1] - degraded[0] < 4.0
    assert team.states[-1].health == "ok"


@pytest.mark.parametrize("echoing", [False, True], ids=["stream_off", "streamed"])
def test_an_echo_that_never_comes_is_said_once_to_leave_the_check_blind(echoing):
    ap = EchoingAutopilot(echoing=echoing)
    team = RecordingTeam()
    fly_until_active_then(ap, team, lambda c: time.sleep(1.5))
    blind = [e.reason for e in team.statuses if "echo check is blind" in e.reason]
    assert blind == ([
        "no ATTITUDE_TARGET from the autopilot for 1 s, armed in the control mode: the setpoint "
        "echo check is blind (another program's setpoints would go unseen); PX4 sends it at 10 "
        "Hz on a MAVLink instance in Onboard mode: set MAV_n_MODE of the companion's link to "
        "Onboard (2)"
    ] if not echoing else [])


def test_a_line_of_the_links_setpoint_watchdog_is_logged_and_published(monkeypatch, caplog):
    """MAVSDK's watchdog acts on its own thread (the loop may be the one stalled); the loop
    logs its line in the flight log and on the bus when it ticks."""
    ap = ScriptedAutopilot()
    c = companion(ap)
    live = ap.telemetry
    monkeypatch.setattr(ap, "telemetry", lambda: dataclasses.replace(
        live(), setpoint_watchdog="no setpoint from the control loop for 1.0 s in OFFBOARD …"))
    with caplog.at_level("INFO"):
        c.tick(time.monotonic())
        c.tick(time.monotonic())
    said = [r.getMessage() for r in caplog.records if "setpoint watchdog" in r.getMessage()
            or "no setpoint from the control loop" in r.getMessage()]
    assert said == ["[leader] link: no setpoint from the control loop for 1.0 s in OFFBOARD …"]


def test_a_pause_between_two_ticks_is_said(monkeypatch, caplog):
    """A process stopped (SIGSTOP) or starved of the CPU: what follows (stale mocap, a lost
    heartbeat, a teammate's landing) may be the gap's doing, and the log says there was one."""
    from coop_fc.app import companion as companion_module

    ap = ScriptedAutopilot()
    c = companion(ap)
    waits = [0]
    real = companion_module.sleep_until

    def sleep_until(deadline_s, spin_s, clock):
        waits[0] += 1
        if waits[0] == 20:
            time.sleep(0.7)
        real(deadline_s, spin_s, clock)

    monkeypatch.setattr(companion_module, "sleep_until", sleep_until)
    stop = threading.Event()
    loop = threading.Thread(target=c.loop, args=(stop,))
    with caplog.at_level("INFO"):
        loop.start()
        time.sleep(1.2)
        stop.set()
        loop.join(timeout=10.0)
    assert not loop.is_alive()
    gaps = [r.getMessage() for r in caplog.records if "did not run for" in r.getMessage()]
    assert len(gaps) == 1 and gaps[0].startswith("[leader] the control loop did not run for 0.7")


class StampedMocap(Mocap):
    """`Mocap` from a server that stamps its frames: the latency in seconds once measured."""

    latency_s: float | None = None

    def sample(self, body: str) -> MocapSample:
        return dataclasses.replace(
            super().sample(body), server_latency_ticks=2000, server_latency_s=self.latency_s
        )


def test_pre_flight_passes_only_once_the_servers_latency_is_measured():
    ap = ScriptedAutopilot()
    cfg = load_config(CONFIG, ("team.teammates=[]",))
    mocap = StampedMocap(cfg.bodies, ap)
    c = on_fakes(cfg, ap, mocap)
    assert c.tick(time.monotonic()).phase == "preflight"
    assert c.state.last_observation is not None
    assert c.state.last_observation.own_mocap_latency_unmeasured
    mocap.latency_s = 0.004
    assert c.tick(time.monotonic()).phase == "streaming"
    assert c.state.last_observation is not None
    assert not c.state.last_observation.own_mocap_latency_unmeasured


class LateMocap(StampedMocap):
    """`StampedMocap` of a server 4 ms late, each pose read 6 ms after it came."""

    latency_s = 0.004
    age_s = 0.006

    def sample(self, body: str) -> MocapSample:
        s = super().sample(body)
        return dataclasses.replace(
            s, received_s=s.received_s - self.age_s, frame_s=s.frame_s - self.age_s
        )


@pytest.mark.parametrize(("autopilot", "parameter"), [
    ("px4", "EKF2_EV_DELAY"), ("ardupilot", "VISO_DELAY_MS")])
def test_log_info_gives_the_vision_delay_its_log_measured_and_where_to_set_it(
    tmp_path, capsys, autopilot, parameter
):
    """Of the companion's own log: the server's latency and the pose's age at forwarding (what
    the estimator's vision delay parameter covers; the docs once named EKF2_EV_DELAY without a
    value and VISO_DELAY_MS nowhere), with the parameter of the log's autopilot."""
    from coop_fc.cli import main
    from coop_fc.typed_config import to_dict

    ap = ScriptedAutopilot()
    cfg = load_config(CONFIG)
    path = tmp_path / "leader.mcap"
    # The autopilot's flavour as the log's configuration names it (this loop flies PX4's).
    logged = to_dict(cfg)
    logged["link"]["autopilot"] = autopilot
    writer = LogWriter(path, LogHeader("leader", config=logged), fsync=False)
    c = on_fakes(cfg, ap, LateMocap(cfg.bodies, ap), TeamWithFollower("0" * 12), writer)
    assert c.loop(threading.Event()) == EXIT_REFUSED
    writer.close()
    assert main(["log", "info", str(path)]) == 0
    line = next(ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("vision"))
    assert line.startswith("vision     delay ~10 ms measured (mocap server latency + pose age at "
                           "forwarding, median over ")
    assert line.endswith(f" ticks): set {parameter} ≈ 10")


class ConnectingAutopilot(ScriptedAutopilot):
    """The scripted PX4 reached through `connect`, board uid `uid`."""

    def __init__(self, uid: int) -> None:
        super().__init__()
        self.identity = dataclasses.replace(self.identity, uid=uid, flight_sw_version=0x010F0000)

    def command(self, command: int, params: Sequence[float]) -> CommandResult:
        if command == MAV_CMD_SET_MESSAGE_INTERVAL:  # the telemetry asked for at connect
            return CommandResult(command, 0, 1)
        return super().command(command, params)


class TeamWithFollowerOn(TeamWithFollower):
    """The follower, armed and waiting, publishing that its companion flies `autopilot_id`."""

    def __init__(self, digest: str, autopilot_id: str) -> None:
        super().__init__(digest)
        self.autopilot_id = autopilot_id

    def poll_states(self) -> list[AgentState]:
        return [replace(s, autopilot_id=self.autopilot_id)
                for s in super().poll_states()]


def test_a_follower_whose_companion_flies_our_autopilot_is_refused_naming_it_and_the_fix():
    # Two configurations reaching one autopilot: each companion passes its own checks.
    ap = ConnectingAutopilot(uid=0x5349544C00000001)
    cfg = load_config(CONFIG)
    ours = "system 1, uid 0x5349544c00000001"
    team = TeamWithFollowerOn(settings_digest(cfg), ours)
    c = on_fakes(cfg, ap, Mocap(cfg.bodies, ap), team)
    assert c.run(threading.Event()) == EXIT_REFUSED
    reason = c.state.supervisor.reason
    assert reason == (
        f"same autopilot as teammate follower ({ours}): its companion and this one would both "
        "stream setpoints to one vehicle, and another vehicle under the load would get none; "
        "check link.url and vehicle.sysid in each companion's configuration (each must reach "
        "its own vehicle's autopilot)"
    )
    assert c.connect_problems == () and not ap.armed
    assert not any(name in ("mode", "arm") for name, _ in ap.commands)
    assert [e.reason for e in team.statuses if e.code == "refused"] == [
        f"preflight → refused: {reason}"]
    # What the follower's companion compares: every state we publish carries our autopilot.
    assert team.states and {s.autopilot_id for s in team.states} == {ours}


def test_a_follower_on_its_own_autopilot_takes_off_with_us():
    ap = ConnectingAutopilot(uid=0x5349544C00000001)
    cfg = load_config(CONFIG)
    team = TeamWithFollowerOn(settings_digest(cfg), FOLLOWER_AUTOPILOT)
    c = on_fakes(cfg, ap, Mocap(cfg.bodies, ap), team)
    c.connect_problems = c.connect()
    assert c.connect_problems == ()
    assert fly_until_takeoff_then_land(c) == EXIT_CUT_SHORT
    assert ("arm", True) in ap.commands


class HeightOffAutopilot(ConnectingAutopilot):
    """The scripted PX4 whose fused position is 0.5 m above where the mocap sees the vehicle,
    as if another vehicle's pose (or another height reference) fed its estimate."""

    def __init__(self, height_ref: int) -> None:
        super().__init__(uid=0x5349544C00000001)
        self.params.set("EKF2_HGT_REF", height_ref)

    def telemetry(self) -> Telemetry:
        tel = super().telemetry()
        x, y, z = tel.position_enu_m
        return dataclasses.replace(tel, position_enu_m=(x, y, z + 0.5))


HORIZONTAL_ONLY = "pre-flight compares the autopilot's fused position with the mocap's horizontally"


def test_an_estimate_whose_height_is_the_mocaps_and_is_off_refuses_naming_the_parameter(caplog):
    ap = HeightOffAutopilot(height_ref=3)  # vision
    c = companion(ap)
    with caplog.at_level("INFO", logger="coop_fc.companion"):
        assert c.run(threading.Event()) == EXIT_REFUSED
    assert (
        "the autopilot's fused height (LOCAL_POSITION_NED) 0.50 m is 0.50 m from our mocap "
        "height 0.00 m, more than supervisor.max_estimate_offset_m 0.3 m: its height comes from "
        "the mocap (EKF2_HGT_REF 3 (vision)), so it fuses another pose than the one we forward "
        "(another vehicle's pose on this link"
    ) in c.state.supervisor.reason
    assert not ap.armed and HORIZONTAL_ONLY not in caplog.text


def test_an_estimate_on_another_height_reference_is_compared_horizontally_and_says_so(caplog):
    ap = HeightOffAutopilot(height_ref=1)  # GNSS: its own datum, not the mocap's
    c = companion(ap)
    with caplog.at_level("INFO", logger="coop_fc.companion"):
        c.connect_problems = c.connect()
        assert c.connect_problems == ()
        assert fly_until_takeoff_then_land(c) == EXIT_CUT_SHORT
    assert ("arm", True) in ap.commands
    said = [r.getMessage() for r in caplog.records if HORIZONTAL_ONLY in r.getMessage()]
    assert said == [
        "[leader] pre-flight compares the autopilot's fused position with the mocap's "
        "horizontally only: EKF2_HGT_REF is 1 (GNSS), not 3 (vision), so its height follows "
        "another reference than the mocap"
    ]

"""The companion runtime: one process per drone, wiring ports to the pure core and supervisor.

Ports (constructor): the autopilot link, the mocap source, the team bus, the flight log, the
clock. `run(stop)` connects and checks, then ticks at `control.rate_hz` on the monotonic clock:

    read ports → supervisor.step → agent_controller.step → final_guard → SET_ATTITUDE_TARGET
              → mocap forwarding → state / status publishing → log records

The team's messages (teammates' states, leader commands) are read with the ports on the ground
and, in flight, right after SET_ATTITUDE_TARGET (the next tick takes them).

The controller is `coop_fc.core.agent_controller.step`, the tick every part shares. The
supervisor's fail-safes reach it only through its inputs and params: a stale neighbour's body is
None in `TickInputs.bodies` (the core drops exactly the terms that need it), own mocap lost means
the fail-safe params with no terms (ψ = 0) and the autopilot's velocity as the damped velocity.
Each flying tick's params (on change), inputs and outputs are enqueued on the flight log's
controller channels, so `coop-fc log replay` reproduces every setpoint bit for bit.

Commands to the autopilot (mode, arm, disarm) block on their ACK, so a worker thread runs them
while the loop keeps streaming; their results come back as observations.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import math
import queue
import socket
import sys
import threading
import time
from collections.abc import Callable

from coop_fc.adapters.autopilot import (
    FLAVOURS,
    Flavour,
    arm,
    check_vehicle_type,
    disarm,
    land,
)
from coop_fc.adapters.link import (
    MAV_LANDED_STATE_ON_GROUND,
    AutopilotLink,
    CommandResult,
    LinkError,
    Telemetry,
    autopilot_text,
    report_due,
    uid_text,
)
from coop_fc.adapters.mocap import MocapError, MocapSample, MocapSource
from coop_fc.adapters.team import TeamChannel
from coop_fc.app import records, supervisor
from coop_fc.app.config import CompanionConfig, describe_team_settings, settings_digest
from coop_fc.app.control import (
    agent_params,
    failsafe_params,
    final_guard,
    hover_thrust,
    idle_setpoint,
)
from coop_fc.app.supervisor import (
    Decision,
    EstimateComparison,
    Observation,
    Phase,
    PoseJumps,
    SupervisorState,
    TeamAutopilots,
    armed_by_another,
)
from coop_fc.bus.command_check import GateState, Geofence, Verdict, altitude_in_force
from coop_fc.bus.command_gate import CommandGate
from coop_fc.bus.schema import AgentState, LeaderCommand, SchemaError, StatusEvent
from coop_fc.bus.text import number
from coop_fc.core import agent_controller, pose_jump, quat, velocity_filter
from coop_fc.core.agent_controller import AgentParams, ControllerState, TickOutputs
from coop_fc.core.landing import (
    LandingLeader,
    landing_altitude_m,
    landing_leader,
    landing_params,
    landing_start_reference,
    load_is_down,
    own_landing_axes,
    without_load_share,
)
from coop_fc.core.quat import Quat
from coop_fc.core.records import record
from coop_fc.core.reference import RampLimits, ramp_toward, ramp_velocity
from coop_fc.core.vec import ZERO, Vec3, add
from coop_fc.flightlog import records as log_records
from coop_fc.flightlog.writer import LogChannel, LogWriter

log = logging.getLogger("coop_fc.companion")

EXIT_LANDED = 0
EXIT_REFUSED = 3
EXIT_LINK_LOST = 4
EXIT_HANDED_BACK = 5
EXIT_CUT_SHORT = 6  # landed, but by a fail-safe or from a take-off cut short: no mission flown
# Aim the landing reference this far below the take-off point: once the load rests, the
# objective must outweigh the load share still in the gravity term for the vehicle to settle.
LAND_REFERENCE_DEPTH_M = 0.3
_FAILED_TICKS_LOGGED = 5
# The receive and log threads hold the interpreter lock for up to the switch interval (5 ms by
# default) when the loop wakes. A short interval bounds that wait; of 200, 50 and 20 µs, 50 µs
# made the fewest late periods at 500 Hz (docs/companion.md, Timing).
LOOP_SWITCH_INTERVAL_S = 0.00005
MOCAP_RATE_PERIOD_S = 0.5
# Armed in the control mode with no ATTITUDE_TARGET for this long, the echo check is blind (PX4
# and ArduCopter, as asked, send it at 10 Hz).
ECHO_BLIND_S = 1.0
LOOP_GAP_S = 0.5  # a pause between two ticks this long (or ten periods) is said
ECHO_WATCH_PERIOD_S = 0.1  # how often the loop looks for that silence (a tenth of it)
# The flight log's writer thread stays off the interpreter from this long before each periodic
# deadline (the loop wakes `control.spin_s` before it) to this long after (the tick's ~0.1 ms),
# each at most a quarter of the period: the writer keeps at least half of every period.
LOG_PAUSE_BEFORE_S = 0.0005
LOG_PAUSE_AFTER_S = 0.0005
# Spinning periodic loop: no warm-up of the pure core (~25 µs) closer than this to a deadline.
WARM_UP_MARGIN_S = 0.0001
_UNKNOWN = itertools.repeat(supervisor.NO_STATE)  # a teammate's phase before its first state
# Before announcing itself, a companion listens this long after opening the team link for
# another session's claim on its id (a second companion for one vehicle); on loopback the claims
# of peers arrive within milliseconds, and connecting takes longer than this anyway.
TEAM_SETTLE_S = 1.0
# Terminal phases in which the autopilot gets no mocap from us: not ours (refused), on the
# ground (landed), or unreachable. A handed-back vehicle still flies on it.
_NOT_FED = supervisor.TERMINAL - {Phase.HANDED_BACK}


class CommandWorker:
    """Runs one blocking autopilot command at a time off the control thread."""

    def __init__(self, link: AutopilotLink, flavour: Flavour) -> None:
        self._link = link
        self._flavour = flavour
        self._jobs: queue.Queue[str | None] = queue.Queue()
        self.pending = False
        self.last: str | None = None
        self.last_result: CommandResult | None = None
        self._thread = threading.Thread(target=self._run, name="autopilot-commands", daemon=True)
        self._thread.start()

    def submit(self, command: str) -> None:
        self.pending = True
        self.last = command
        self.last_result = None
        self._jobs.put(command)

    def close(self) -> None:
        self._jobs.put(None)
        self._thread.join(timeout=3.0)

    def _run(self) -> None:
        while (job := self._jobs.get()) is not None:
            run: Callable[[], CommandResult] = {
                "engage": lambda: self._flavour.engage(self._link),
                "arm": lambda: arm(self._link),
                "disarm": lambda: disarm(self._link),
                "land": lambda: land(self._link),
            }[job]
            try:
                self.last_result = run()
            except LinkError as e:
                log.warning("command %s failed: %s", job, e)
            self.pending = False


@dataclasses.dataclass
class _Loop:
    """Mutable runtime state of the loop (everything pure lives in the supervisor)."""

    # The mission ramp in force: the configured speeds, or a goto's lower horizontal speed.
    ramp: RampLimits
    supervisor: SupervisorState = dataclasses.field(default_factory=SupervisorState)
    filter: velocity_filter.VelocityFilterState = dataclasses.field(
        default_factory=velocity_filter.VelocityFilterState
    )
    controller: ControllerState = dataclasses.field(default_factory=ControllerState)
    last_sample_s: float | None = None
    home_enu_m: Vec3 | None = None
    reference_enu_m: Vec3 | None = None
    mission_altitude_m: float = 0.0
    goto_xy_m: tuple[float, float] | None = None
    land_requested: bool = False
    land_reason: str = ""
    teammate_phases: dict[str, str] = dataclasses.field(default_factory=dict)
    leader_reference_enu_m: Vec3 | None = None  # the leader's, as it last published it
    teammate_digests: dict[str, str | None] = dataclasses.field(default_factory=dict)
    teammate_autopilots: dict[str, str | None] = dataclasses.field(default_factory=dict)
    teammate_state_s: dict[str, float] = dataclasses.field(default_factory=dict)  # state came
    forward_due_s: float = -math.inf  # when the next mocap sample may be forwarded
    last_forwarded_sample_s: float | None = None
    # The own pose's breaks seen (its `pose_epoch` + the velocity filter's restarts; None before
    # the first sample), its epoch then, and the reset_counter forwarded with it (`_pose_broke`).
    pose_breaks: int | None = None
    pose_epoch: int = 0
    reset_counter: int = 0
    state_due_s: float = -math.inf  # when the next agent state is due
    published_phase: str = ""  # the phase of the last agent state published
    mocap_rates_hz: tuple[tuple[str, float], ...] = ()
    rates_measured_s: float = -math.inf
    load_rest_z_m: float | None = None  # the load body's height before take-off
    load_down: bool = False  # landing: the load rests on the floor again
    # Landing: the leader a formation follower follows down (`landing.landing_leader`).
    landing_leader: LandingLeader | None = None
    failed_ticks: int = 0
    thrust: float | None = None  # the collective thrust (0..1) of the last setpoint sent
    # Armed in the control mode, commanding: since when (None otherwise), for the echo watch.
    commanding_since_s: float | None = None
    echo_blind_said: bool = False
    echo_watch_due_s: float = -math.inf  # the next look at the echo stream
    sending: bool = False  # setpoints are going out (the last one did)
    watchdog_said: str = ""  # the link's setpoint watchdog's latest line, once logged
    autopilot_mode: int | None = None  # the heartbeat's custom_mode, once said
    timesync_converged: bool = False
    # The last tick's inputs to the pure core, for `Companion._warm_up`.
    last_observation: Observation | None = None
    last_inputs: agent_controller.TickInputs | None = None
    warming: bool = True  # False once a warm-up has failed (said once)
    feeding_after_hand_back: bool = False  # handed back, still forwarding mocap (said once)
    # In flight, the teammates whose token was gone when their states were last read before
    # the setpoint (`Companion._observation`): read so again only when that set changes.
    tokens_gone: frozenset[str] = frozenset()
    loop_gap_s: float = 0.0  # how long the loop did not run before this tick
    # The mocap bodies (own, neighbours) seen jumping at a new pose epoch, latched for the rest
    # of the run (`Companion._take_pose_breaks`; None: none).
    pose_jumps: PoseJumps | None = None


class _FaultsSaid:
    """How far each repeating fault of the mocap input had grown when it was last said."""

    __slots__ = ("datagrams", "rejected", "samples")

    def __init__(self) -> None:
        self.datagrams = self.samples = self.rejected = 0


class Companion:
    """One drone's companion. `run()` returns the process exit code."""

    def __init__(
        self,
        cfg: CompanionConfig,
        *,
        link: AutopilotLink,
        mocap: MocapSource,
        team: TeamChannel | None,
        log_writer: LogWriter | None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.cfg = cfg
        self.link = link
        self.mocap = mocap
        self.team = team
        self.clock = clock
        self.flavour = FLAVOURS[cfg.link.autopilot]
        takeoff_z = cfg.mission.takeoff_altitude_m
        # The gate measures the first commands from what is in force before any command: the
        # team's spacing and take-off altitude, for every agent ("*"), so that each agent's gate
        # (the leader's, a follower's) starts from the same state and gives the same verdicts.
        self.gate = None if team is None else CommandGate(
            team.poll_commands, team, cfg.vehicle.id, cfg.commands,
            leader_id=cfg.control.objective.leader,
            state=GateState(spacing_m=cfg.control.objective.spacing_m,
                            altitudes_m={"*": takeoff_z}),
            objective_kind=cfg.control.objective.kind,
            members=(cfg.vehicle.id, *cfg.team.teammates),
            phase=lambda: self.state.supervisor.phase,
            absent=self._absent_teammates,
            leases=team.leases,
        )
        if team is not None:
            team.say_undecodable_states(self._say_undecodable_state)
        self.watch_fence = watch_fence(cfg, cfg.control.objective.spacing_m)
        self.ramp = RampLimits(cfg.control.reference_speed_mps, cfg.mission.climb_speed_mps)
        self.state = _Loop(ramp=self.ramp, mission_altitude_m=takeoff_z)
        self._writer = log_writer
        self._period_s = 1.0 / cfg.control.rate_hz
        self._set_params(agent_params(cfg, cfg.control.objective.spacing_m))
        self._logged_params: AgentParams | None = None
        self._tick_ch: LogChannel | None = None
        self._event_ch: LogChannel | None = None
        self._command_ch: LogChannel | None = None
        self._params_ch: LogChannel | None = None
        self._inputs_ch: LogChannel | None = None
        self._outputs_ch: LogChannel | None = None
        if log_writer is not None:
            self._tick_ch = log_writer.channel(log_records.TOPIC_TICK, records.TickRecord)
            self._event_ch = log_writer.channel(log_records.TOPIC_EVENTS, log_records.LogEvent)
            self._command_ch = log_writer.channel(log_records.TOPIC_COMMAND, records.CommandRecord)
            self._params_ch = log_writer.channel(log_records.TOPIC_PARAMS, AgentParams)
            self._inputs_ch = log_writer.channel(
                log_records.TOPIC_INPUTS, agent_controller.TickInputs
            )
            self._outputs_ch = log_writer.channel(log_records.TOPIC_OUTPUTS, TickOutputs)
            log_writer.channel(log_records.TOPIC_STATE, ControllerState).write(
                _us(clock()), self.state.controller
            )
        self.filter_params = velocity_filter.VelocityFilterParams()
        # The configured ones; `connect` lowers max_loop_gap_s to the autopilot's own timeout.
        self.supervisor_params = cfg.supervisor
        self.settings_digest = settings_digest(cfg)
        # Published, and compared with the teammates' before take-off; "" until connected.
        self.autopilot_id = ""
        self.connect_problems: tuple[str, ...] = ()
        # The autopilot's height parameter as read at connect when its height is the mocap's:
        # the pre-flight estimate check compares the heights too (None: horizontally only).
        self.height_source: str | None = None
        # Connecting and checking (before `loop`): nothing engaged or armed by us yet.
        self.connecting = True
        self.worker: CommandWorker | None = None

    # -- set-up ----------------------------------------------------------------------------------

    def connect(self) -> tuple[str, ...]:
        """Link, identity, autopilot parameters, mocap bodies: the problems found (empty = ok)."""
        cfg = self.cfg
        problems: list[str] = []
        # What teammates compare (by digest) before take-off: the operator's diff of two.
        if self._writer is not None:
            self.event(f"flight log {self._writer.path}")
        self.event(f"team settings {self.settings_digest}: {describe_team_settings(cfg)}")
        self.event(f"connecting to the autopilot on {cfg.link.url}")
        try:
            identity = self.link.connect(cfg.link.connect_timeout_s)
        except LinkError as e:
            return (str(e),)
        self.event(identity.describe())
        self.autopilot_id = identity.autopilot_id(socket.gethostname())
        wanted_uid = cfg.link.expected_uid
        if wanted_uid is not None and identity.uid != wanted_uid:
            found = (
                "no AUTOPILOT_VERSION" if identity.uid is None else f"uid {uid_text(identity.uid)}"
            )
            return (
                f"the autopilot on {cfg.link.url} answers with {found}, not link.autopilot_uid "
                f"{uid_text(wanted_uid)}: this link reaches another vehicle (or the uid is "
                "wrong)",
            )
        tel = self.link.telemetry()
        if tel.armed:  # someone else's vehicle: no parameter read or written, no request
            return (armed_by_another(tel.landed_state == MAV_LANDED_STATE_ON_GROUND, "engaged"),)
        if identity.autopilot != self.flavour.mav_autopilot:
            problems.append(
                f"link.autopilot is {cfg.link.autopilot!r} but the heartbeat says "
                f"{autopilot_text(identity.autopilot)}"
            )
        elif wrong_type := check_vehicle_type(self.flavour, identity.vehicle_type):
            problems.extend(wrong_type)
        else:
            written: list[str] = []
            try:
                param_problems = self.flavour.check_params(self.link, cfg.checks, written)
            finally:  # also when a stop signal ends the connecting: every write is logged
                for change in written:
                    self.event(f"autopilot parameter written (checks.set_params): {change}")
            problems.extend(param_problems)
            if not param_problems:
                self.event(
                    "autopilot fail-safe parameters match the profile: "
                    + self.flavour.describe_profile(cfg.checks)
                )
                problems.extend(self._bound_loop_gap())
                self.height_source = self._height_from_mocap()
            problems.extend(self.flavour.request_telemetry(self.link))
        self.event(f"connecting to the mocap server at {cfg.mocap.server}")
        try:
            self.mocap.start(cfg.mocap.connect_timeout_s)
        except MocapError as e:
            problems.append(str(e))
        return tuple(problems)

    def _bound_loop_gap(self) -> list[str]:
        """A pause of the loop longer than the autopilot's own setpoint-loss timeout has had
        its fail-safe take the vehicle: the loop-pause rule acts at that timeout when it is
        shorter than `supervisor.max_loop_gap_s` (the profile bounds it from above only)."""
        name = self.flavour.setpoint_loss_param
        try:
            timeout_s = self.link.read_param(name)
        except LinkError as e:
            return [str(e)]
        configured_s = self.supervisor_params.max_loop_gap_s
        if timeout_s < configured_s:
            self.supervisor_params = dataclasses.replace(
                self.supervisor_params, max_loop_gap_s=timeout_s
            )
            self.event(
                f"supervisor.max_loop_gap_s {configured_s:g} s lowered to the autopilot's {name} "
                f"{timeout_s:g} s: a longer pause of the loop has had its fail-safe take the "
                "vehicle"
            )
        return []

    def _height_from_mocap(self) -> str | None:
        """The autopilot's height parameter as read ("EKF2_HGT_REF 3 (vision)") when it says
        the estimate's height is the mocap we forward; else None, said once, and the pre-flight
        estimate check leaves the height alone (a barometer's drifts while the vehicle waits, a
        GNSS one has its own datum)."""
        source = self.flavour.height_source
        unchecked = (
            "pre-flight compares the autopilot's fused position with the mocap's horizontally "
            "only"
        )
        try:
            value = self.link.read_param(source.param)
        except LinkError as e:
            self.event(f"{unchecked}: {e}, so its height source is unknown")
            return None
        if source.from_mocap(value):
            return f"{source.param} {source.value_text(value)}"
        self.event(
            f"{unchecked}: {source.param} is {source.value_text(value)}, not "
            f"{source.value_text(source.mocap)}, so its height follows another reference than "
            "the mocap"
        )
        return None

    def _join_team(self) -> tuple[str, ...]:
        """Announce this agent on the team bus, unless another companion claims its id too:
        then refuse, and stay off the bus (no token, state or status that teammates would take
        for the flying one's)."""
        team = self.team
        if team is None:
            return ()
        if team.others_claim(TEAM_SETTLE_S):
            self.team = self.gate = None
            return (
                f"another companion of vehicle {self.cfg.vehicle.id!r} is already on team "
                f"{self.cfg.bus.team!r} (another session claims its id): one companion per "
                "vehicle; this one stays off the team bus",
            )
        team.announce()
        return ()

    # -- the loop --------------------------------------------------------------------------------

    def run(self, stop: threading.Event) -> int:
        """Connect and check, then fly until a terminal phase; returns the exit code."""
        self.connect_problems = self.connect() + self._join_team()
        for p in self.connect_problems:
            self.event(f"refusing to fly: {p}")
        return self.loop(stop)

    def loop(self, stop: threading.Event) -> int:
        """The control loop (after `connect`): tick until a terminal phase."""
        self.connecting = False
        self.worker = CommandWorker(self.link, self.flavour)
        period = self._period_s
        spin_s = self.cfg.control.spin_s
        pause_before_s = min(LOG_PAUSE_BEFORE_S, period / 4.0)
        pause_duration_s = pause_before_s + min(LOG_PAUSE_AFTER_S, period / 4.0)
        on_frames = self.cfg.control.trigger == "mocap"
        # Spinning the whole period, this thread reads the mocap and the autopilot's messages
        # itself between ticks: no receive thread then takes the interpreter from it.
        reads_here = self.cfg.control.spin_whole_period
        writer = None if on_frames else self._writer
        if on_frames or reads_here:  # a frame starts the tick with no thread hand-off
            self.mocap.receive_on_caller()
        if reads_here:
            self.link.receive_on_caller()
        next_s = self.clock()
        said = _FaultsSaid()
        log_watch = self._writer  # None once its first error is said
        switch_interval_s = sys.getswitchinterval()
        sys.setswitchinterval(min(switch_interval_s, LOOP_SWITCH_INTERVAL_S))
        last_tick_s = next_s
        gap_said_s = max(LOOP_GAP_S, 10.0 * period)
        try:
            while True:
                now = self.clock()
                if now - last_tick_s > gap_said_s:  # what follows may be the gap's doing
                    self.event(f"the control loop did not run for {now - last_tick_s:.1f} s (the "
                               "process was stopped, or starved of the CPU)", publish=True)
                self.state.loop_gap_s = now - last_tick_s
                last_tick_s = now
                if self.mocap.pose_breaks:  # rare: a body's stream broke (a new pose epoch)
                    self._take_pose_breaks()
                if stop.is_set() and not self.state.land_requested:
                    self.state.land_requested = True
                    self.state.land_reason = "stop signal"
                decision = self.tick(now)
                if decision.phase in supervisor.TERMINAL and not self._feeds_the_autopilot():
                    break
                next_s += period
                delay = next_s - self.clock()
                self._say_input_faults(said)
                if log_watch is not None and log_watch.error is not None:
                    self.event(f"flight log error: {log_watch.error} (the flight goes on; the "
                               "log may miss records)", publish=True)
                    log_watch = None
                if on_frames:  # read the frames even after an overrun: nobody else does
                    arrived = (
                        self._read_until(next_s, on_frame=True) if reads_here
                        else self.mocap.wait_frame(delay)
                    )
                    if arrived or delay <= 0.0:
                        next_s = self.clock()  # the frame starts the tick; the period restarts
                elif delay <= 0.0:
                    if reads_here:
                        self._read_until(next_s, on_frame=False)  # once: nobody else reads
                    next_s = self.clock()  # overran: do not try to catch up with a burst
                else:
                    if writer is not None:  # the time around the next tick is the loop's
                        writer.pause_in(delay - pause_before_s, pause_duration_s)
                    if reads_here:
                        self._read_until(next_s, on_frame=False)
                    else:
                        sleep_until(next_s, spin_s, self.clock)
        finally:
            sys.setswitchinterval(switch_interval_s)
            if reads_here:  # the last command's ACK, if one is pending, needs a reader
                self.link.receive_on_thread()
            self.worker.close()
        phase = self.state.supervisor.phase
        if phase == Phase.LANDED and self.state.supervisor.cut_short:
            return EXIT_CUT_SHORT
        return {
            Phase.LANDED: EXIT_LANDED,
            Phase.LINK_LOST: EXIT_LINK_LOST,
            Phase.HANDED_BACK: EXIT_HANDED_BACK,
        }.get(phase, EXIT_REFUSED)

    def _say_input_faults(self, said: _FaultsSaid) -> None:
        """Between two ticks: the mocap stream's rare events, and each repeating fault of the
        mocap input at its first and then every REPORT_EVERY more (`report_due`)."""
        mocap = self.mocap
        bad = mocap.bad_datagrams
        if report_due(bad, said.datagrams):
            said.datagrams = bad
            self.event(f"mocap datagrams skipped, unreadable ({bad} so far); last: "
                       f"{mocap.last_bad_datagram}")
        mocap_events = mocap.events
        while mocap_events:  # the stream restarted, the rigid bodies changed: rare
            self.event(f"mocap: {mocap_events.popleft()}", publish=True)
        bad = mocap.bad_samples
        if report_due(bad, said.samples):
            said.samples = bad
            self.event(f"mocap rigid-body samples skipped, no pose ({bad} so far; each a "
                       f"missing sample); last: {mocap.last_bad_sample}", publish=True)
        rejected = self.state.filter.rejected_samples
        if report_due(rejected, said.rejected):
            said.rejected = rejected
            self.event(
                "own mocap samples rejected, too far from the velocity filter's prediction (a "
                f"glitch of the mocap; neither flown nor forwarded): {rejected} so far",
                publish=True)

    def _take_pose_breaks(self) -> None:
        """Between two ticks: measure each own or neighbour body's jump across a break of its
        stream (`coop_fc.core.pose_jump`). One beyond `supervisor.max_pose_jump_m` is latched
        for the supervisor (in the air the team lands, before take-off none); a neighbour's
        terms are dropped; our own reference and home shift by our jump, so that the vehicle
        stays where it is in the world rather than flying the jump out. A break within the
        threshold changes nothing."""
        st = self.state
        own_id = self.cfg.vehicle.id
        breaks = self.mocap.pose_breaks
        while breaks:
            brk = breaks.popleft()
            if brk.body != own_id and brk.body not in self.cfg.mocap.neighbours:
                continue
            jump = pose_jump.jump_beyond_enu_m(brk, self.supervisor_params.max_pose_jump_m)
            if jump is None:
                continue
            text = supervisor.describe_pose_jump(brk.body, jump, brk.cause)
            seen = st.pose_jumps
            neighbours = frozenset() if brk.body == own_id else frozenset({brk.body})
            st.pose_jumps = PoseJumps(text, neighbours) if seen is None else (
                PoseJumps(f"{seen.text}; {text}", seen.neighbours | neighbours)
            )
            if neighbours:
                continue
            if st.reference_enu_m is not None:
                st.reference_enu_m = add(st.reference_enu_m, jump)
            if st.home_enu_m is not None:
                st.home_enu_m = add(st.home_enu_m, jump)

    def _feeds_the_autopilot(self) -> bool:
        """After a hand-back the loop goes on forwarding mocap (no setpoint; no command but the
        land of a hand-back of ours) while the autopilot is armed and its link alive: a pilot's
        position mode or the autopilot's own landing fly on that estimate. It ends at the disarm
        or a lost link (a second stop signal ends the process at once)."""
        st = self.state
        obs = st.last_observation  # this tick's
        if st.supervisor.phase != Phase.HANDED_BACK or obs is None:
            return False
        link_lost = supervisor.link_silent(st.supervisor, obs, self.supervisor_params)
        feeding = obs.armed and not link_lost
        if feeding != st.feeding_after_hand_back:
            st.feeding_after_hand_back = feeding
            self.event(
                "handed back: forwarding mocap to the autopilot until it disarms" if feeding
                else (
                    f"no autopilot heartbeat for {self.cfg.supervisor.heartbeat_timeout_s:g} s "
                    "after the hand-back: mocap forwarding ends (its last state: armed)"
                    if link_lost and obs.armed
                    else "the autopilot disarmed: mocap forwarding ends"
                )
            )
        return feeding

    def _read_until(self, deadline_s: float, *, on_frame: bool) -> bool:
        """Poll the autopilot link's and the mocap's sockets on this thread, handling what comes,
        until `deadline_s` (at least once) or, with `on_frame`, a frame with a configured body
        (True); in between, keep the pure core warm (`_warm_up`)."""
        while True:
            self.link.read_waiting()
            if self.mocap.wait_frame(0.0) and on_frame:
                return True
            left_s = deadline_s - self.clock()
            if left_s <= 0.0:
                return False
            if left_s > WARM_UP_MARGIN_S and self.state.warming:
                self._warm_up()

    def _warm_up(self) -> None:
        """Run the supervisor and the controller (its nominal params) on the last tick's inputs,
        results dropped (pure functions: nothing changes). On a core that polls between frames
        the host still evicts the tick's code and data from its caches; this keeps them there,
        and the next tick reaches `sendto` ~60 µs sooner on the development VM
        (docs/companion.md)."""
        st = self.state
        try:
            if st.last_observation is not None:
                supervisor.step(st.supervisor, st.last_observation, self.supervisor_params)
            if st.last_inputs is not None:
                agent_controller.step(st.controller, st.last_inputs, self.params)
        except Exception as e:  # never the loop's end: the inputs were a tick's own
            st.warming = False
            self.event(f"warm-up of the control core stopped: {type(e).__name__}: {e}")

    def tick(self, now: float) -> Decision:
        st = self.state
        t0 = time.perf_counter()
        tel = self.link.telemetry()
        own = self.mocap.latest(self.cfg.vehicle.id)
        if tel.timesync_converged != st.timesync_converged:
            st.timesync_converged = tel.timesync_converged
            self._timesync_event(tel)
        if tel.setpoint_watchdog != st.watchdog_said:  # said on its own thread at once; logged here
            st.watchdog_said = tel.setpoint_watchdog
            self.event(f"link: {tel.setpoint_watchdog}", publish=True)
        if tel.custom_mode != st.autopilot_mode and tel.heartbeat_s is not None:
            self._mode_event(st.autopilot_mode, tel.custom_mode)
            st.autopilot_mode = tel.custom_mode
        self._update_velocity(own)
        bodies, neighbour_ages = self._neighbours(now)
        # The team's messages come at `team.state_rate_hz` and commands seldom. On the ground
        # the checks before take-off read them first; in flight they are read after the
        # setpoint is out (the next tick takes them, ≤ one period later), off the mocap frame
        # → setpoint path.
        flying = st.supervisor.phase in supervisor.AIRBORNE
        if not flying:
            self._poll_team(now, own)
        obs = self._observation(now, tel, own, neighbour_ages)
        before = st.supervisor.phase
        st.supervisor, decision = supervisor.step(st.supervisor, obs, self.supervisor_params)
        st.last_observation = obs
        if decision.events:
            entered = f"{before} → {decision.phase}: "
            for text in decision.events:
                self.event(text, phase=decision.phase, publish=True,
                           failsafe=st.supervisor.failsafe, transition=text.startswith(entered))
            if decision.phase is Phase.LANDING and before is not Phase.LANDING:
                self._begin_landing()
        if decision.command is not None and self.worker is not None:
            self.worker.submit(decision.command)
        if not st.echo_blind_said and now >= st.echo_watch_due_s:
            st.echo_watch_due_s = now + ECHO_WATCH_PERIOD_S
            self._watch_echo_stream(now, obs, decision, tel)
        self._watch_load(now, decision.phase)
        velocity, source = self._damping_velocity(decision, tel.velocity_enu_mps)
        out: TickOutputs | None = None
        setpoint: tuple[Quat, float] | None = None
        if decision.control == "fly":
            out = self._control(decision, velocity, bodies, now)
            if out is not None:
                setpoint = out.q_enu_flu, out.thrust_norm
        else:
            st.reference_enu_m = None
            setpoint = idle_setpoint(self.cfg.vehicle.yaw_rad)
        compute_us = (time.perf_counter() - t0) * 1e6
        sent = False
        if setpoint is not None and decision.control != "none":
            guarded = final_guard(*setpoint, self.cfg.control.max_tilt_rad)
            if guarded is None:
                self._failed_tick(f"setpoint withheld by the final guard: q={setpoint[0]}, "
                                  f"thrust={setpoint[1]}")
            else:
                # time_boot_ms: the tick's time in ms, wrapped to 32 bits as the field.
                self.link.send_attitude_target(
                    guarded[0], guarded[1], int(now * 1000.0) & 0xFFFFFFFF
                )
                sent = True
                st.thrust = guarded[1]
                st.sending = True
        elif st.sending and decision.control == "none":  # on purpose: no stall to watch for
            st.sending = False
            self.link.end_setpoints()
        if flying:
            self._poll_team(now, own)
        if decision.phase not in _NOT_FED:  # a refused vehicle gets nothing from us
            self._forward_mocap(now, own)
        self._publish_state(now, decision, velocity, out, tel)
        self._record(now, decision, obs, tel, own, source, setpoint, sent, compute_us)
        return decision

    # -- pieces of a tick ------------------------------------------------------------------------

    def _watch_echo_stream(
        self, now: float, obs: Observation, decision: Decision, tel: Telemetry
    ) -> None:
        """Say once (logged and published) that the echo check is blind: armed in the control
        mode, commanding, with no ATTITUDE_TARGET for more than ECHO_BLIND_S. A second program
        sending setpoints (what the check sees) would go unseen; the line says how to have the
        autopilot send it."""
        st = self.state
        if not (obs.armed and obs.in_control_mode and decision.control != "none"):
            st.commanding_since_s = None
            return
        if st.commanding_since_s is None:
            st.commanding_since_s = now
        last_s = tel.attitude_target_s
        quiet_since_s = st.commanding_since_s if last_s is None else max(
            last_s, st.commanding_since_s
        )
        if now - quiet_since_s > ECHO_BLIND_S:
            st.echo_blind_said = True
            self.event(
                f"no ATTITUDE_TARGET from the autopilot for {ECHO_BLIND_S:g} s, armed in the "
                "control mode: the setpoint echo check is blind (another program's setpoints "
                f"would go unseen); {self.flavour.echo_stream_fix}",
                publish=True,
            )

    def _timesync_event(self, tel: Telemetry) -> None:
        if tel.timesync_converged and tel.timesync_offset_ns is not None:
            self.event(
                f"TIMESYNC converged: autopilot clock = companion clock "
                f"{number(tel.timesync_offset_ns / 1e9, '+.6f')} s (round trip "
                f"{(tel.timesync_rtt_ns or 0) / 1e6:.2f} ms); mocap now stamped in its clock"
            )
        else:
            self.event("TIMESYNC restarted (autopilot clock jumped): mocap stamped in the "
                       "companion's clock until it converges again")

    def _update_velocity(self, own: MocapSample | None) -> None:
        st = self.state
        if own is None or own.received_s == st.last_sample_s:
            return
        st.last_sample_s = own.received_s
        st.filter = velocity_filter.update(  # on the frame's time: its receive time jitters
            st.filter, own.frame_s, own.position_enu_m, self.filter_params
        )
        if own.pose_epoch + st.filter.restarts != st.pose_breaks:  # rare: the first, a jump
            self._pose_broke(own)
        if st.home_enu_m is None:
            st.home_enu_m = own.position_enu_m

    def _pose_broke(self, own: MocapSample) -> None:
        """The own pose does not continue the last one forwarded: the mocap server restarted or
        described the body anew (`pose_epoch`), or the velocity filter restarted (a gap longer
        than `filter.max_gap_s`, or the body far from its prediction `max_rejected_in_row` times
        in a row). The reset_counter forwarded from this sample on is one more (wrapped as the
        field's uint8), so the autopilot's estimator resets its position to the pose rather
        than fusing, or gating out, the jump; said. The first sample is no break."""
        st = self.state
        first = st.pose_breaks is None
        epoch_changed = own.pose_epoch != st.pose_epoch
        if epoch_changed and not first:
            # A velocity across the break is none, and the pose may be anywhere: the filter
            # starts at it (its gate would have rejected a jump, and the forwarding with it).
            st.filter = velocity_filter.restart(
                st.filter, own.frame_s, own.position_enu_m, self.filter_params
            )
        st.pose_breaks = own.pose_epoch + st.filter.restarts
        st.pose_epoch = own.pose_epoch
        if first:
            return
        st.reset_counter = (st.reset_counter + 1) & 0xFF
        cause = (
            "the mocap server restarted or described the body anew" if epoch_changed
            else "the velocity filter restarted on it (a gap in the poses, or the body seen far "
            "from its prediction several times in a row)"
        )
        self.event(f"own mocap pose jumped ({cause}): forwarded from now with reset_counter "
                   f"{st.reset_counter}, for the autopilot's estimator to reset to it")

    def _neighbours(
        self, now: float
    ) -> tuple[dict[str, Vec3 | None], tuple[tuple[str, float | None], ...]]:
        """The neighbours' positions (None when stale) and their samples' ages (None: never)."""
        stale_s = self.cfg.supervisor.neighbour_stale_s
        positions: dict[str, Vec3 | None] = {}
        ages: list[tuple[str, float | None]] = []
        for name in self.cfg.mocap.neighbours:
            s = self.mocap.latest(name)
            if s is None:
                positions[name] = None
                ages.append((name, None))
                continue
            age = now - s.received_s
            positions[name] = s.position_enu_m if age <= stale_s else None
            ages.append((name, age))
        return positions, tuple(ages)

    def _poll_team(self, now: float, own: MocapSample | None) -> None:
        if self.team is None:
            return
        self._read_states(now)
        if self.gate is not None:
            self.gate.poll(
                current_enu_m=self._leader_position(own),
                on_verdict=lambda verdict: self._on_verdict(now, verdict),
            )

    def _read_states(self, now: float) -> None:
        """The teammates' states received since the last read: phase, digest, autopilot, when,
        and the leader's reference."""
        if self.team is None:
            return
        st = self.state
        leader = self.cfg.control.objective.leader
        for state in self.team.poll_states():
            if state.agent_id != self.cfg.vehicle.id:
                st.teammate_phases[state.agent_id] = state.mode
                st.teammate_digests[state.agent_id] = state.settings_digest
                st.teammate_autopilots[state.agent_id] = state.autopilot_id
                st.teammate_state_s[state.agent_id] = now
                if state.agent_id == leader:
                    st.leader_reference_enu_m = state.reference_enu_m

    def _say_undecodable_state(self, sender: str, error: SchemaError) -> None:
        """The first agent state of `sender` that cannot be decoded, said once, on the bus too
        (its later ones are counted silently): a teammate of another coop-fc version otherwise
        shows only as "(no state yet)" in the refusal it leads to."""
        why = (" (a coop-fc of another version: upgrade every computer of the team together)"
               if error.code == "unknown_version" else "")
        self.event(f"agent state of {sender} not decoded ({error.code}): {error}; skipped, and so "
                   f"are its next ones that do not decode, without a word{why}", publish=True)

    def _on_verdict(self, now: float, verdict: Verdict) -> None:
        """Log a command's verdict (its status event is out; the record stamped with the tick's
        time `now`) and apply it if accepted."""
        kind = verdict.command.kind if verdict.command is not None else None
        if self._command_ch is not None:
            self._command_ch.write(
                _us(now),
                records.CommandRecord(verdict.accepted, verdict.code, verdict.reason, kind),
            )
        outcome = verdict.reason if verdict.accepted else (
            f"{kind or 'command'} rejected ({verdict.code}): {verdict.reason}")
        who = (f"{verdict.sender}#{verdict.seq}" if verdict.sender is not None
               else "(sender unreadable)")
        self.event(f"leader command {who}: {outcome}")
        if verdict.accepted and verdict.command is not None:
            self._apply_command(verdict.command, verdict.state)

    def _absent_teammates(self) -> list[str]:
        """The teammates whose alive token is not up (read as a command is checked)."""
        alive = self.team.poll_alive() if self.team is not None else ()
        return [t for t in self.cfg.team.teammates if t not in alive]

    def _leader_position(self, own: MocapSample | None) -> Vec3 | None:
        """Where the gate measures a first goto from: the leader's reference while it flies one
        (the leader's own, or as it last published it: the same numbers on every agent), else
        the leader's mocap body (on the ground, before take-off)."""
        leader = self.cfg.control.objective.leader
        st = self.state
        if leader == self.cfg.vehicle.id:
            if st.reference_enu_m is not None:
                return st.reference_enu_m
            return own.position_enu_m if own is not None else None
        if st.leader_reference_enu_m is not None:
            return st.leader_reference_enu_m
        s = self.mocap.latest(leader)
        return s.position_enu_m if s is not None else None

    def _apply_command(self, cmd: LeaderCommand, gate: GateState) -> None:
        """Take an accepted command's references (`gate`, the state after it) into the loop."""
        st, kind = self.state, cmd.kind
        if kind == "goto" and gate.target_enu_m is not None:
            st.goto_xy_m = (gate.target_enu_m[0], gate.target_enu_m[1])
            if self.cfg.is_leader:  # a follower's reference ignores the goto
                st.mission_altitude_m = gate.target_enu_m[2]
                st.ramp = self._goto_ramp(cmd.speed_mps)
        elif kind == "spacing" and gate.spacing_m is not None:
            self._set_params(agent_params(self.cfg, gate.spacing_m))
            self.watch_fence = watch_fence(self.cfg, gate.spacing_m)
        elif kind == "altitude":
            alt = altitude_in_force(gate, self.cfg.vehicle.id)
            if alt is not None:
                st.mission_altitude_m = alt
        elif kind == "hold" and st.reference_enu_m is not None:
            st.goto_xy_m = (st.reference_enu_m[0], st.reference_enu_m[1])
        elif kind in ("land", "abort"):
            st.land_requested = True
            st.land_reason = f"operator {kind}"

    def _goto_ramp(self, speed_mps: float | None) -> RampLimits:
        """The mission ramp toward a goto: its speed, if lower, caps the horizontal one."""
        if speed_mps is None or speed_mps >= self.ramp.max_horizontal_speed_m_s:
            return self.ramp
        return dataclasses.replace(self.ramp, max_horizontal_speed_m_s=speed_mps)

    def _observation(
        self,
        now: float,
        tel: Telemetry,
        own: MocapSample | None,
        neighbour_ages: tuple[tuple[str, float | None], ...],
    ) -> Observation:
        st = self.state
        airborne = st.supervisor.phase in supervisor.AIRBORNE
        home_z = st.home_enu_m[2] if st.home_enu_m is not None else 0.0
        own_age = now - own.received_s if own is not None else None
        position = (
            # A sample the velocity filter rejected (a glitch) is no position: its estimate is.
            (st.filter.position_enu_m if st.filter.rejected_in_row else own.position_enu_m)
            if own is not None
            and own_age is not None
            and own_age <= self.cfg.supervisor.own_mocap_stale_s
            else None
        )
        estimate_age = None if tel.local_position_s is None else now - tel.local_position_s
        if position is not None:
            altitude: float | None = position[2]
        elif (
            estimate_age is not None
            and estimate_age <= self.cfg.supervisor.autopilot_velocity_stale_s
        ):  # a height frozen with a stopped estimate would read as flying, or as touched down
            altitude = tel.position_enu_m[2]
        else:
            altitude = None
        height = None if altitude is None else altitude - home_z
        ref = st.reference_enu_m
        takeoff_done = (
            ref is not None
            and abs(ref[2] - st.mission_altitude_m) < 1e-9
            and height is not None
            and abs(height + home_z - st.mission_altitude_m) < self.cfg.mission.takeoff_tolerance_m
        )
        teammates = self.cfg.team.teammates
        alive = self.team.poll_alive() if self.team is not None else set(teammates)
        if airborne and not alive.issuperset(teammates):
            # A teammate's token is gone. In flight its states are read after the setpoint, so
            # the last ones it sent before its exit may still wait: read them first, they say
            # whether it ended its flight (`landed`) or was lost. Only on the tick the token
            # goes: the supervisor latches its verdict then, and on the later ticks the other
            # teammates' states are decoded after the setpoint again, as in any flight.
            gone = frozenset(teammates).difference(alive)
            if gone != st.tokens_gone:
                st.tokens_gone = gone
                self._read_states(now)
        elif st.tokens_gone:  # every token back: the next that goes is read for again
            st.tokens_gone = frozenset()
        worker = self.worker
        result = worker.last_result if worker is not None else None
        # `record`: a large frozen dataclass's __init__ costs more than the rest of the tick.
        return record(
            Observation,
            {
                "now_s": now,
                "heartbeat_age_s": None if tel.heartbeat_s is None else now - tel.heartbeat_s,
                "armed": tel.armed,
                "in_control_mode": tel.custom_mode == self.flavour.control_custom_mode,
                "landed_state_on_ground": tel.landed_state == MAV_LANDED_STATE_ON_GROUND,
                "fused_estimate_age_s": estimate_age,
                "own_mocap_age_s": own_age,
                "height_m": height,
                # Checked before take-off only: not read on the flying ticks.
                "own_mocap_latency_s": (
                    None if airborne or own is None else own.server_latency_s
                ),
                "own_mocap_latency_unmeasured": (
                    not airborne and own is not None and own.server_latency_s is None
                    and own.server_latency_ticks is not None
                ),
                "altitude_m": altitude,
                "takeoff_altitude_m": st.mission_altitude_m,
                "thrust": st.thrust,
                "hover_thrust": self.hover_thrust,
                "own_position_enu_m": position,
                "geofence": self.watch_fence,
                # On the ground a level vehicle reads level unless mocap.up_axis is wrong.
                "own_tilt_rad": (
                    None if airborne or own is None or position is None
                    else quat.tilt_rad(own.q_enu_flu)
                ),
                # Compared before take-off only, with own mocap fresh: not built on the flying
                # ticks.
                "estimate": (
                    None if airborne or position is None
                    else self._estimate(now, tel, own, position, estimate_age)
                ),
                "own_velocity_valid": st.filter.velocity_valid,
                "takeoff_complete": takeoff_done,
                # The body check gates the take-off; the rates gate it and are watched in flight.
                "mocap_missing": () if airborne else self.mocap.missing_bodies(),
                "mocap_rates_hz": self._mocap_rates(now, airborne),
                "neighbour_ages_s": neighbour_ages,
                # zip and map: no comprehension's frame per tick.
                "teammates_alive": tuple(
                    zip(teammates, map(alive.__contains__, teammates), strict=True)
                ),
                "teammate_phases": tuple(
                    zip(teammates, map(st.teammate_phases.get, teammates, _UNKNOWN), strict=True)
                ),
                # In flight a silent teammate is lost; before take-off it is not ready.
                "teammate_state_s": tuple(
                    zip(teammates, map(st.teammate_state_s.get, teammates), strict=True)
                ),
                "settings_digest": self.settings_digest,
                # Compared before take-off only: not built on the flying ticks.
                "teammate_digests": () if airborne else tuple(
                    zip(teammates, map(st.teammate_digests.get, teammates), strict=True)
                ),
                "autopilots": None if airborne else TeamAutopilots(self.autopilot_id, tuple(
                    zip(teammates, map(st.teammate_autopilots.get, teammates), strict=True)
                )),
                "echo_mismatch_age_s": (
                    None if tel.echo_mismatch_s is None else now - tel.echo_mismatch_s
                ),
                "loop_gap_s": st.loop_gap_s,
                "connect_problems": self.connect_problems,
                "link_problem": tel.identity_conflict,
                "command_pending": worker.pending if worker is not None else False,
                "last_command": worker.last if worker is not None else None,
                "last_command_accepted": None if result is None else result.accepted,
                "land_requested": st.land_requested,
                "land_reason": st.land_reason,
                "battery_pct": tel.battery_remaining_pct,
                "pose_jumps": st.pose_jumps,
            },
        )

    def _estimate(
        self, now: float, tel: Telemetry, own: MocapSample | None, position: Vec3,
        estimate_age: float | None,
    ) -> EstimateComparison:
        """Our mocap pose beside the autopilot's fused one, each of its parts while fresh (no
        older than `autopilot_velocity_stale_s`), for the check before take-off."""
        assert own is not None  # a fresh own position comes from an own sample
        fresh_s = self.cfg.supervisor.autopilot_velocity_stale_s
        attitude_age = None if tel.attitude_s is None else now - tel.attitude_s
        return EstimateComparison(
            own_position_enu_m=position,
            own_q_enu_flu=own.q_enu_flu,
            fused_position_enu_m=(
                tel.position_enu_m if estimate_age is not None and estimate_age <= fresh_s
                else None
            ),
            fused_q_enu_flu=(
                tel.attitude_q_enu_flu if attitude_age is not None and attitude_age <= fresh_s
                else None
            ),
            fused_attitude_age_s=attitude_age,
            height_source=self.height_source,
        )

    def _watch_load(self, now: float, phase: Phase) -> None:
        """Before take-off, note where the load rests; while landing, drop the load share once
        mocap sees it back there (`coop_fc.core.landing`)."""
        body = self.cfg.mocap.load_body
        st = self.state
        on_ground = phase not in supervisor.AIRBORNE and phase not in supervisor.TERMINAL
        landing = phase == Phase.LANDING and st.load_rest_z_m is not None
        if body is None or st.load_down or not (on_ground or landing):
            return  # nothing to watch in cruise: no lookup on the flying tick
        load = self._load_position(now)
        if load is None:
            return
        z = load[2]
        if on_ground:
            st.load_rest_z_m = z
        elif st.load_rest_z_m is not None and load_is_down(z, st.load_rest_z_m):
            st.load_down = True
            self._set_params(self.params)
            self.event(
                f"the load (mocap body {body}) is back on the floor at {number(z)} m (rested at "
                f"{number(st.load_rest_z_m)} m): load share dropped from the gravity term"
            )

    def _begin_landing(self) -> None:
        """The landing begins (the operator's, or a fail-safe's): from this tick the landing
        params fly (`coop_fc.core.landing`), the reference starting where
        `landing_start_reference` says: a formation follower's altitude from its own height,
        whatever the leader then does, and going down no slower than its own ramp, with a
        leader that descends faster (`landing_altitude_m`, its leader and offset z noted here
        once, off the flying tick)."""
        st = self.state
        own = own_landing_axes(self.params)
        if own and st.reference_enu_m is not None:
            st.reference_enu_m = landing_start_reference(
                st.reference_enu_m, st.filter.position_enu_m, self.params
            )
            st.landing_leader = landing_leader(self.params)
            leader = self.cfg.control.objective.leader
            mission = self.cfg.mission
            self.event(
                f"landing on a reference of its own from {number(st.reference_enu_m[2])} m at "
                f"{mission.land_speed_mps:g} m/s, faster with {leader} up to "
                f"{mission.land_follow_max_speed_mps:g} m/s: the offset from {leader} held "
                "horizontally only"
            )
        self._set_params(self.params)

    def _set_params(self, params: AgentParams) -> None:
        """The controller's params and their fail-safe variant: while landing their landing
        variant, without the load share once the load is down (`coop_fc.core.landing`)."""
        if self.state.supervisor.phase is Phase.LANDING:
            params = landing_params(params)
        self.params = without_load_share(params) if self.state.load_down else params
        self.failsafe_params = failsafe_params(self.params)
        self.hover_thrust = hover_thrust(self.params)

    def _mocap_rates(self, now: float, airborne: bool) -> tuple[tuple[str, float], ...]:
        """Receive rates per body: every tick before take-off, in flight every
        MOCAP_RATE_PERIOD_S (a rate over a one-second window changes slowly)."""
        st = self.state
        if not airborne or now - st.rates_measured_s >= MOCAP_RATE_PERIOD_S:
            st.mocap_rates_hz = self.mocap.rates_hz(now)
            st.rates_measured_s = now
        return st.mocap_rates_hz

    def _damping_velocity(self, decision: Decision, ap_velocity: Vec3) -> tuple[Vec3, str]:
        if not decision.use_autopilot_velocity:
            return self.state.filter.velocity_enu_m_s, "mocap"
        if decision.vertical == "blind_descent":
            # Damping about a slow descent: the law holds v = (0, 0, -blind_descent_speed).
            s = self.cfg.mission.blind_descent_speed_mps
            return (ap_velocity[0], ap_velocity[1], ap_velocity[2] + s), "autopilot"
        return ap_velocity, "autopilot"

    def _control(
        self, decision: Decision, velocity: Vec3, bodies: dict[str, Vec3 | None], now: float
    ) -> TickOutputs | None:
        """Ramp the reference, run `agent_controller.step`, log its params, inputs and outputs;
        None (and a logged line) when no setpoint can be made from the inputs."""
        st = self.state
        f = st.filter
        position = f.position_enu_m
        if st.reference_enu_m is None:
            st.reference_enu_m = position  # take-off starts from where the vehicle rests
        home = st.home_enu_m or position
        xy = st.goto_xy_m if st.goto_xy_m is not None and self.cfg.is_leader else home[:2]
        reference_velocity = ZERO
        if decision.vertical == "mission":
            st.reference_enu_m, _ = ramp_toward(
                st.reference_enu_m, (xy[0], xy[1], st.mission_altitude_m), st.ramp,
                self._period_s,
            )
        else:
            # The landing reference moves: the law damps the velocity relative to its rate
            # (the blind descent's fail-safe law, with no terms, damps its own way).
            before = st.reference_enu_m
            st.reference_enu_m = self._landing_reference(before, home[2], bodies,
                                                         decision.stale_neighbours)
            reference_velocity = ramp_velocity(before, st.reference_enu_m, self._period_s)
        stale = decision.stale_neighbours
        reference = record(agent_controller.Reference, {
            "position_enu_m": st.reference_enu_m, "yaw_rad": self.cfg.vehicle.yaw_rad,
            "velocity_enu_m_s": reference_velocity,
        })
        inputs = record(agent_controller.TickInputs, {
            "time_s": now,
            "position_enu_m": position if f.stamp_s is not None else None,
            "velocity_enu_m_s": velocity,
            "pose_age_s": now - f.stamp_s if f.stamp_s is not None else math.inf,
            "reference": reference,
            # `bodies` is this tick's own dict: passed on as it is unless a neighbour is stale.
            "bodies": {n: (None if n in stale else p) for n, p in bodies.items()}
            if stale else bodies,
        })
        # Own mocap lost: the fail-safe law, no objective terms (damping on the autopilot's
        # velocity, gravity compensation).
        params = self.failsafe_params if decision.failsafe_law else self.params
        try:
            st.controller, out = agent_controller.step(st.controller, inputs, params)
        except ValueError as e:  # non-finite inputs (e.g. an invalid autopilot velocity)
            self._failed_tick(f"setpoint withheld: {e}")
            return None
        st.last_inputs = inputs
        if self._inputs_ch is not None and self._outputs_ch is not None:
            stamp = _us(now)
            if params is not self._logged_params and self._params_ch is not None:
                self._params_ch.write(stamp, params)
                self._logged_params = params
            self._inputs_ch.write(stamp, inputs)
            self._outputs_ch.write(stamp, out)
        return out

    def _landing_reference(
        self, reference: Vec3, home_z_m: float, bodies: dict[str, Vec3 | None],
        stale: frozenset[str],
    ) -> Vec3:
        """The landing reference one period on (`landing.landing_altitude_m`): down toward
        LAND_REFERENCE_DEPTH_M below the take-off point, a formation follower's lower where its
        leader's fresh mocap height plus its offset z is (none while that pose is stale)."""
        mission = self.cfg.mission
        lead = self.state.landing_leader
        target_z: float | None = None
        if lead is not None and lead.body not in stale:
            leader_p = bodies.get(lead.body)
            if leader_p is not None:
                target_z = leader_p[2] + lead.offset_z_m
        z = landing_altitude_m(
            reference[2], home_z_m - LAND_REFERENCE_DEPTH_M, mission.land_speed_mps,
            self._period_s, target_z, mission.land_follow_max_speed_mps,
        )
        return reference[0], reference[1], z

    def _failed_tick(self, text: str) -> None:
        st = self.state
        st.failed_ticks += 1
        if st.failed_ticks <= _FAILED_TICKS_LOGGED:
            self.event(text)

    def _forward_mocap(self, now: float, own: MocapSample | None) -> None:
        st = self.state
        if own is None or own.received_s == st.last_forwarded_sample_s:
            return
        if st.filter.rejected_in_row:  # the velocity filter's gate rejected it: a glitch
            return
        if now < st.forward_due_s or now - own.received_s > self.cfg.supervisor.own_mocap_stale_s:
            return
        period_s = 1.0 / self.cfg.link.mocap_forward_rate_hz
        st.forward_due_s = next_due(st.forward_due_s, now, period_s)
        st.last_forwarded_sample_s = own.received_s
        f = st.filter
        # After a restart (a mocap gap) the filter's zero is no velocity: forward none.
        velocity = f.velocity_enu_m_s if f.velocity_valid else None
        # Stamped with the frame's time (`frame_s`), the velocity's own: a frame held up on the
        # way keeps its place, as the estimator's delay compensation expects of a sample time.
        self.link.send_mocap(
            own.position_enu_m, own.q_enu_flu, velocity, _us(own.frame_s), st.reset_counter
        )

    def _publish_state(
        self,
        now: float,
        decision: Decision,
        velocity: Vec3,
        out: TickOutputs | None,
        tel: Telemetry,
    ) -> None:
        st = self.state
        # A new phase goes out on the tick it is entered, between the periodic states: the
        # teammates gate on it, and the last one, terminal, would otherwise often not go out
        # before the process exits (the team then saw only the token go, with an older phase).
        new_phase = decision.phase != st.published_phase
        if self.team is None or (now < st.state_due_s and not new_phase):
            return
        if now >= st.state_due_s:
            st.state_due_s = next_due(st.state_due_s, now, 1.0 / self.cfg.team.state_rate_hz)
        st.published_phase = decision.phase
        self.team.publish_state(
            AgentState(
                agent_id=self.cfg.vehicle.id,
                seq=self.team.next_seq("state"),
                stamp_s=time.time(),
                role="leader" if self.cfg.is_leader else "follower",
                mode=str(decision.phase),
                health=decision.health,
                position_enu_m=st.filter.position_enu_m,
                velocity_enu_mps=velocity,
                force_enu_n=out.force_enu_n if out is not None else (0.0, 0.0, 0.0),
                reference_enu_m=st.reference_enu_m,
                load_position_enu_m=self._load_position(now),
                settings_digest=self.settings_digest,
                autopilot_id=self.autopilot_id or None,
                battery_remaining_pct=tel.battery_remaining_pct,
            )
        )

    def _load_position(self, now: float) -> Vec3 | None:
        """The load body's mocap position for the team's view (None when not configured, not
        seen or stale)."""
        body = self.cfg.mocap.load_body
        load = self.mocap.latest(body) if body is not None else None
        if load is None or now - load.received_s > self.cfg.supervisor.neighbour_stale_s:
            return None
        return load.position_enu_m

    def _record(
        self,
        now: float,
        decision: Decision,
        obs: Observation,
        tel: Telemetry,
        own: MocapSample | None,
        source: str,
        setpoint: tuple[Quat, float] | None,
        sent: bool,
        compute_us: float,
    ) -> None:
        if self._tick_ch is None:
            return
        q, thrust = setpoint if setpoint is not None else ((1.0, 0.0, 0.0, 0.0), 0.0)
        rec = record(records.TickRecord, {
            "phase": str(decision.phase),
            "control": decision.control,
            "vertical": decision.vertical,
            "health": decision.health,
            "failsafe": self.state.supervisor.failsafe,
            "own_mocap_enu_m": own.position_enu_m if own is not None else None,
            "own_mocap_age_s": obs.own_mocap_age_s,
            "mocap_server_latency_s": own.server_latency_s if own is not None else None,
            "velocity_source": source,
            "heartbeat_age_s": obs.heartbeat_age_s,
            "armed": tel.armed,
            "custom_mode": tel.custom_mode,
            "autopilot_velocity_enu_mps": tel.velocity_enu_mps,
            "sent": sent,
            "q_enu_flu": q,
            "thrust": thrust,
            "compute_us": compute_us,
            "timesync_offset_ns": tel.timesync_offset_ns,
            "timesync_rtt_ns": tel.timesync_rtt_ns,
            "timesync_converged": tel.timesync_converged,
            "fused_estimate_age_s": obs.fused_estimate_age_s,
            "battery_pct": obs.battery_pct,
            "own_mocap_frame_number": own.frame_number if own is not None else None,
        })
        self._tick_ch.write(_us(now), rec)

    def _mode_event(self, before: int | None, now: int) -> None:
        """Every change of the autopilot's mode, in its own names: a hand-back on a mode
        change ("left the companion control mode") then shows which mode, a pilot's switch
        (ALT_HOLD, LOITER, POSCTL) or a fail-safe's (LAND, RTL)."""
        name = self.flavour.mode_name
        if before is None:
            self.event(f"autopilot mode: {name(now)}")
        else:
            self.event(f"autopilot mode: {name(before)} → {name(now)}")

    def event(
        self,
        text: str,
        *,
        phase: Phase | None = None,
        publish: bool = False,
        failsafe: str = "",
        transition: bool = False,
    ) -> None:
        """One readable line: to the console, the flight log and (transitions, warnings) the
        bus."""
        phase = phase or self.state.supervisor.phase
        log.info("[%s] %s", self.cfg.vehicle.id, text)
        is_failsafe = bool(failsafe) and text.endswith(failsafe)
        if self._event_ch is not None:
            # Transitions carry the state entered; other lines (checks, commands, warnings: a
            # rate outside the band, a pause of the loop) none, published or not.
            category, state = (
                ("failsafe", failsafe) if is_failsafe
                else ("lifecycle", str(phase)) if transition
                else ("note", "")
            )
            self._event_ch.write(_us(self.clock()), log_records.LogEvent(category, text, state))
        if publish and self.team is not None:
            self.team.publish_status(
                StatusEvent(
                    source=self.cfg.vehicle.id,
                    seq=self.team.next_seq("status"),
                    stamp_s=time.time(),
                    kind="failsafe" if is_failsafe else "mode",
                    code=str(phase),
                    reason=text,
                )
            )


def watch_fence(cfg: CompanionConfig, spacing_m: float) -> Geofence:
    """The box the own position is watched against: the command geofence, which bounds the
    leader's targets, grown horizontally by the spacing in force for every other agent (a
    follower flies that far from the leader, so an accepted goto can put it outside); in a
    formation, by the follower's own offset from the leader instead (and its top by the
    offset's height above the leader), which is where it flies."""
    fence = cfg.commands.geofence
    if cfg.is_leader:
        return fence
    (x0, y0, z0), (x1, y1, z1) = fence.min_enu_m, fence.max_enu_m
    d, up = spacing_m, 0.0
    objective = cfg.control.objective
    if objective.kind == "formation":
        ox, oy, oz = objective.offsets_enu_m[cfg.vehicle.id]
        d, up = math.hypot(ox, oy), max(0.0, oz)
    return Geofence((x0 - d, y0 - d, z0), (x1 + d, y1 + d, z1 + up))


def next_due(due_s: float, now_s: float, period_s: float) -> float:
    """The deadline after one due at `due_s` and met at `now_s`: a period after the last, so
    that a rate kept on ticks holds on average whatever their jitter (a "period since the last
    one" test waits a whole extra tick whenever a tick comes a little early); after a gap, a
    period from now, not a burst to catch up."""
    following = due_s + period_s
    return following if following > now_s else now_s + period_s


def sleep_until(deadline_s: float, spin_s: float, clock: Callable[[], float]) -> None:
    """Sleep to `spin_s` before the deadline, then poll the clock up to it (the periodic loop's
    wait: the kernel wakes a sleeper up to ~1 ms late on a loaded machine)."""
    early_s = deadline_s - spin_s - clock()
    if early_s > 0.0:
        time.sleep(early_s)
    while clock() < deadline_s:
        pass


def _us(t_s: float) -> int:
    return int(t_s * 1e6)

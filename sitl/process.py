"""The SITL as one real-time process: the 3D world, an emulated PX4 or ArduCopter per vehicle over
MAVLink/UDP, and an emulated OptiTrack Motive over NatNet, until stopped.

Scheduling: the physics runs at its fixed step (1 kHz) in catch-up batches against
`time.monotonic()` (scaled by `speed`); between batches the process sleeps in `select` on every
socket, so input is served within one batch period and no core is busy-waited. Everything inside
runs on simulated time: the emulated autopilots' timeouts, the mocap timestamps.

Ground truth never leaves the process except in its own MCAP log (`--out DIR`).
"""

from __future__ import annotations

import math
import select
import signal
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, TextIO

from coop_fc.adapters import mavlink_signing
from coop_fc.core import quat
from coop_fc.core.checks import KeyedValueError
from coop_fc.flightlog.writer import LogHeader, LogWriter, TimeAnchor, git_revision
from coop_fc.typed_config import to_dict
from sitl.autopilot import ned
from sitl.autopilot.ardu_emulator import ArduCopterEmulator
from sitl.autopilot.attitude_control import AttitudeController, Command
from sitl.autopilot.battery import Battery
from sitl.autopilot.mavlink_endpoint import (
    LINK_API,
    LINK_GCS,
    MavlinkEndpoint,
    Outgoing,
    Signing,
)
from sitl.autopilot.px4_emulator import Px4Emulator
from sitl.autopilot.px4_estimator import Estimator, InertialSample, inertial_from_truth
from sitl.autopilot.px4_params import ParamTable
from sitl.mocap.natnet_server import EVERY_BODY, NatNetConfig, NatNetServer
from sitl.physics import BodyState, World
from sitl.scenario import LoadedScenario, VehicleEntry, autopilot_param_table
from sitl.truth_log import PROCESS_TRUTH_TOPIC

G_M_S2 = 9.80665
TRUTH_TOPIC = PROCESS_TRUTH_TOPIC
LOAD_BODY_NAME = "load"


@dataclass(frozen=True)
class Ports:
    """UDP ports, PX4 SITL's convention by default; a bind port of 0 means "any free port"."""

    api_remote_base: int = 14540
    api_bind_base: int = 14580
    gcs_remote: int = 14550
    gcs_bind_base: int = 18570

    def bind(self, base: int, i: int) -> int:
        return 0 if base == 0 else base + i

    def validate(self) -> None:
        for name, lowest in (("api_remote_base", 1), ("gcs_remote", 1), ("api_bind_base", 0),
                             ("gcs_bind_base", 0)):
            port = getattr(self, name)
            if not lowest <= port <= 65519:  # room for 16 vehicles above a base
                what = "a UDP port" if lowest else "0 (any) or a UDP port"
                raise KeyedValueError(name, f"must be {what} in [{lowest}, 65519], got {port}")


@dataclass(frozen=True)
class ProcessOptions:
    speed: float = 1.0
    batch_period_s: float = 0.002
    truth_rate_hz: float = 100.0
    ports: Ports = field(default_factory=Ports)
    natnet: NatNetConfig = field(default_factory=NatNetConfig)
    out_dir: Path | None = None
    duration_s: float | None = None

    def validate(self, served: Sequence[str]) -> None:
        """Refuse values out of range; `served` are the NatNet rigid bodies (`served_bodies`)."""
        if not 0.05 <= self.speed <= 20.0:
            raise KeyedValueError("speed", f"must be in [0.05, 20], got {self.speed}")
        if not 0.0005 <= self.batch_period_s <= 0.02:
            raise KeyedValueError("batch_period_s",
                                  f"must be in [0.0005, 0.02], got {self.batch_period_s}")
        self.ports.validate()
        self.natnet.validate(served)


@dataclass(frozen=True)
class TruthSample:
    """Ground truth of every body (ENU, FLU, w-first quaternions body→world) and of the cables
    (tension N per cable, 0 when slack; slack flag per cable), in the scenario's cable order."""

    t_s: float
    vehicles: tuple[BodyState, ...]
    load: BodyState
    armed: tuple[bool, ...]
    modes: tuple[str, ...]
    cable_tensions_n: tuple[float, ...]
    cable_slack: tuple[bool, ...]


@dataclass
class RunStats:
    """Figures of one run: how well it held real time."""

    sim_time_s: float = 0.0
    wall_time_s: float = 0.0
    cpu_time_s: float = 0.0
    worst_lag_s: float = 0.0
    batches: int = 0

    @property
    def cpu_fraction(self) -> float:
        return self.cpu_time_s / self.wall_time_s if self.wall_time_s > 0 else 0.0


def served_bodies(loaded: LoadedScenario) -> list[str]:
    """The NatNet rigid bodies' names, in id order: the vehicles in scenario order, the load."""
    return [v.name for v in loaded.scenario.vehicles] + [LOAD_BODY_NAME]


class Autopilot(Protocol):
    """What the process needs of an emulated autopilot (`Px4Emulator`, `ArduCopterEmulator`)."""

    sysid: int
    armed: bool
    counters: Any
    estimator: Estimator

    @property
    def mode(self) -> Any: ...

    def handle(self, msg: Any, now_s: float, link: int) -> list[Outgoing]: ...

    def update(self, now_s: float, sensors: InertialSample, on_ground: bool) -> list[Outgoing]: ...

    def telemetry(self, now_s: float, link: int) -> list[Any]: ...

    def command(self) -> Command | None: ...


class _Vehicle:
    """One vehicle's autopilot: protocol state machine, endpoint and inner loop."""

    def __init__(self, i: int, loaded: LoadedScenario, options: ProcessOptions) -> None:
        entry = loaded.scenario.vehicles[i]
        spec = loaded.vehicle_specs[i]
        fac = entry.autopilot_thr_mdl_fac
        thr_mdl_fac = spec.thrust_curve_factor if fac is None else fac
        hover = round(spec.mass_kg * G_M_S2 / spec.max_thrust_n, 3)
        self.name = entry.name
        self.emulator: Autopilot
        battery = Battery(entry.battery_start_pct, entry.battery_drain_pct_per_min)
        if entry.autopilot == "ardupilot":
            # MOT_THST_EXPO is ArduCopter's thrust curve, the same form as PX4's THR_MDL_FAC.
            params = autopilot_param_table(
                entry, {"SYSID_THISMAV": i + 1, "MOT_THST_EXPO": thr_mdl_fac,
                        "MOT_THST_HOVER": hover}
            )
            self.emulator = ArduCopterEmulator(params, boot_s=0.0, battery=battery)
            thr_mdl_fac = params["MOT_THST_EXPO"]
        else:
            params = autopilot_param_table(
                entry, {"MAV_SYS_ID": i + 1, "THR_MDL_FAC": thr_mdl_fac, "MPC_THR_HOVER": hover}
            )
            self.emulator = Px4Emulator(params, boot_s=0.0, battery=battery)
            thr_mdl_fac = params["THR_MDL_FAC"]
        p = options.ports
        self.endpoint = MavlinkEndpoint(
            i + 1, p.bind(p.api_bind_base, i), p.api_remote_base + i,
            p.bind(p.gcs_bind_base, i), p.gcs_remote, signing=_signing(entry, params),
        )
        # The fault of the fused estimate (`VehicleEntry.autopilot_estimate_offset_m`,
        # `autopilot_heading_offset_rad`): the autopilot senses, reports and flies its attitude
        # turned about the vertical, and fuses every position shifted.
        self.emulator.estimator.offset_ned_m = ned.enu_to_ned(entry.autopilot_estimate_offset_m)
        self.heading_turn = quat.from_yaw(entry.autopilot_heading_offset_rad)
        self.inner = AttitudeController(spec, loaded.scenario.sim.inner_loop, thr_mdl_fac)
        self.motors: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
        self._rate_attitude: tuple[float, float, float, float] | None = None

    def control(self, truth: BodyState, dt_s: float) -> None:
        """Run the inner loop on the emulator's current command."""
        cmd = self.emulator.command()
        if cmd is None:
            self.motors = (0.0, 0.0, 0.0, 0.0)
            self._rate_attitude = None
            return
        q_meas = ned.q_ned_frd_from_enu_flu(self.sensed_attitude(truth))
        rates = ned.flu_to_frd(truth.omega_flu_rad_s)
        q_sp = self._attitude_for(cmd, q_meas, dt_s)
        self.motors = self.inner.update(q_sp, cmd.collective, q_meas, rates)

    def sensed_attitude(self, truth: BodyState) -> quat.Quat:
        """The body's attitude (ENU←FLU) as the autopilot's estimator has it."""
        return quat.mul(self.heading_turn, truth.q_enu_flu)

    def _attitude_for(self, cmd: Command, q_meas: ned.Quat, dt_s: float) -> ned.Quat:
        """Attitude setpoint; a body-rate setpoint is integrated into one (see the docs)."""
        if cmd.q_ned_frd is not None:
            self._rate_attitude = None
            return cmd.q_ned_frd
        assert cmd.rates_frd_rad_s is not None
        q = self._rate_attitude if self._rate_attitude is not None else q_meas
        w = cmd.rates_frd_rad_s
        angle = math.sqrt(w[0] ** 2 + w[1] ** 2 + w[2] ** 2) * dt_s
        if angle > 0.0:
            q = quat.normalize(quat.mul(q, quat.from_axis_angle(w, angle)))
        self._rate_attitude = q
        return q


class SitlProcess:
    """Owns the world, the vehicles' autopilots, the mocap server and the truth log."""

    def __init__(
        self, loaded: LoadedScenario, options: ProcessOptions, clock: Callable[[], float]
    ) -> None:
        names = served_bodies(loaded)
        options.validate(names)
        self.loaded = loaded
        self.options = options
        self.clock = clock
        self.world = World(loaded.world)
        self.dt_s = loaded.scenario.sim.step_s
        self.inner_every = max(1, round(1.0 / (loaded.scenario.sim.inner_loop.rate_hz * self.dt_s)))
        self.vehicles: list[_Vehicle] = []
        try:
            for i in range(self.world.n_vehicles):
                self.vehicles.append(_Vehicle(i, loaded, options))
            self.natnet = NatNetServer(options.natnet, names, start_s=0.0)
        except BaseException:
            self.close()
            raise
        self.log: LogWriter | None = None
        self._truth_channel: Any = None
        header = self._log_header() if options.out_dir is not None else None
        # Simulated time 0, read once on `clock` (run() paces the physics from it) and on the wall
        # clock (the truth log's anchor), so the truth lines up with the companions' logs.
        self.t0_s = clock()
        anchor = TimeAnchor.zero_now()
        if options.out_dir is not None and header is not None:
            self._open_log(options.out_dir, header, anchor)
        self.stats = RunStats()
        self._step = 0
        self._next_truth_s = 0.0
        self._stop = False
        self.handler_errors = 0

    def _log_header(self) -> LogHeader:
        """The truth log's header (made before time 0: asking git for the revision takes ms)."""
        config = {"scenario": to_dict(self.loaded.scenario), "options": {
            "speed": self.options.speed, "natnet": to_dict(self.options.natnet)}}
        return LogHeader(
            vehicle_id="sitl", role="sitl-truth", config=config, git_revision=git_revision(),
            clock="simulated",
        )

    def _open_log(self, out_dir: Path, header: LogHeader, anchor: TimeAnchor) -> None:
        """Open the truth log; records are stamped in simulated µs, `anchor` is its time 0."""
        out_dir.mkdir(parents=True, exist_ok=True)
        self.log = LogWriter(out_dir / "sitl-truth.mcap", header, anchor=anchor)
        self._truth_channel = self.log.channel(TRUTH_TOPIC, TruthSample)

    def describe(self) -> list[str]:
        """One line per served port."""
        lines = []
        for v in self.vehicles:
            api, gcs = v.endpoint.links[LINK_API], v.endpoint.links[LINK_GCS]
            lines.append(
                f"vehicle {v.name} sysid {v.emulator.sysid}: MAVLink API udp 127.0.0.1:{api.port}"
                f" -> {api.remote[1]}, GCS udp 127.0.0.1:{gcs.port} -> {gcs.remote[1]}"
            )
        n = self.natnet
        mode = f"multicast 239.255.42.99:{n.config.data_port}" if n.config.multicast else "unicast"
        bodies = ", ".join(f"{i}={name}" for i, name in n.bodies)
        lines.append(
            f"NatNet 4.0 command udp 127.0.0.1:{n.command_port}, {n.config.rate_hz:g} Hz, "
            f"up axis {n.config.up_axis.upper()}, {mode}; rigid bodies {bodies}"
        )
        for r in n.config.restarts:  # a fault: Motive restarts
            then = "re-numbered in reverse" if r.bodies == "reversed" else "as before"
            shifted = "".join(
                f", {'every body' if s.body == EVERY_BODY else s.body} shifted "
                f"({', '.join(f'{c:g}' for c in s.enu_m)}) m ENU" for s in r.shifts
            )
            lines.append(f"NatNet restarts at {r.at_s:g} s: silent {r.down_s:g} s, then frames "
                         f"from {r.first_frame}, rigid bodies {then}{shifted}")
        return lines

    def request_stop(self, *_: object) -> None:
        self._stop = True

    def run(self, on_ready: Callable[[], None] | None = None) -> RunStats:
        """Serve in real time until `request_stop` (or `duration_s` of simulated time), paced
        from the time 0 taken at set-up (any time spent before this call is caught up at once)."""
        speed = self.options.speed
        t0_s = self.t0_s
        cpu0 = time.process_time()
        sockets = self._sockets()
        if on_ready is not None:
            on_ready()
        try:
            while not self._stop:
                target_s = (self.clock() - t0_s) * speed
                lag_s = (target_s - self.world.time_s) / speed
                self.stats.worst_lag_s = max(self.stats.worst_lag_s, lag_s)
                self.advance_to(target_s)
                self._serve(sockets)
                end_s = self.options.duration_s
                if end_s is not None and self.world.time_s >= end_s:
                    break
                wake = t0_s + (self.world.time_s + self.options.batch_period_s * speed) / speed
                timeout = max(0.0, wake - self.clock())
                select.select(list(sockets), [], [], timeout)
                self.stats.batches += 1
        finally:
            self.stats.sim_time_s = self.world.time_s
            self.stats.wall_time_s = self.clock() - t0_s
            self.stats.cpu_time_s = time.process_time() - cpu0
        return self.stats

    def _sockets(self) -> dict[Any, Callable[[], None]]:
        table: dict[Any, Callable[[], None]] = {}
        for v in self.vehicles:
            for link_id, sock in v.endpoint.sockets():
                table[sock] = _receiver(v, link_id, self)
        table[self.natnet.sock] = lambda: self.natnet.receive(self.world.time_s)
        return table

    def advance_to(self, target_s: float) -> None:
        """Step the physics (and at the inner-loop rate the autopilots) up to `target_s`."""
        world, dt = self.world, self.dt_s
        while world.time_s + 0.5 * dt <= target_s:
            if self._step % self.inner_every == 0:
                t = world.time_s
                for i, v in enumerate(self.vehicles):
                    s = world.vehicle(i)
                    sensors = inertial_from_truth(
                        s.position_enu_m, s.velocity_enu_m_s, v.sensed_attitude(s),
                        s.omega_flu_rad_s,
                    )
                    v.endpoint.send(v.emulator.update(t, sensors, world.vehicle_on_ground(i)))
                    v.control(s, dt * self.inner_every)
            world.step(dt, [v.motors for v in self.vehicles])
            world.check_finite(dt)  # before anything reads the state: no NaN leaves the process
            self._step += 1
            t = world.time_s
            if self.natnet.restart_due(t):  # a fault: Motive restarts
                self.natnet.restart(t)
            if self.natnet.frame_due(t):
                poses = [(s.position_enu_m, s.q_enu_flu) for s in world.vehicles()]
                load = world.load()
                poses.append((load.position_enu_m, load.q_enu_flu))
                self.natnet.capture(t, poses)
            if self._truth_channel is not None and t >= self._next_truth_s:
                self._next_truth_s += 1.0 / self.options.truth_rate_hz
                self._write_truth(t)

    def _serve(self, sockets: dict[Any, Callable[[], None]]) -> None:
        """Answer every waiting packet, then send the telemetry and mocap frames now due."""
        ready, _, _ = select.select(list(sockets), [], [], 0.0)
        for sock in ready:
            sockets[sock]()
        t = self.world.time_s
        for v in self.vehicles:
            for link_id in (LINK_API, LINK_GCS):
                v.endpoint.send_on(link_id, v.emulator.telemetry(t, link_id))
        self.natnet.flush(t)

    def _write_truth(self, t: float) -> None:
        sample = TruthSample(
            t_s=t,
            vehicles=tuple(self.world.vehicles()),
            load=self.world.load(),
            armed=tuple(v.emulator.armed for v in self.vehicles),
            modes=tuple(v.emulator.mode.name for v in self.vehicles),
            cable_tensions_n=self.world.cable_tensions_n,
            cable_slack=self.world.cable_slack,
        )
        self._truth_channel.write(int(t * 1e6), sample)

    def counters(self) -> dict[str, Any]:
        """Receive statistics per vehicle link (and what its estimator made of the vision poses)
        and of the NatNet server."""
        out: dict[str, Any] = {
            v.name: {**v.endpoint.counters(), "autopilot": v.emulator.counters,
                     "vision": v.emulator.estimator.vision}
            for v in self.vehicles
        }
        out["natnet"] = self.natnet.counters
        out["handler_errors"] = self.handler_errors
        return out

    def close(self) -> None:
        for v in self.vehicles:
            v.endpoint.close()
        natnet = getattr(self, "natnet", None)
        if natnet is not None:
            natnet.close()
        log = getattr(self, "log", None)
        if log is not None:
            log.close()


def _signing(entry: VehicleEntry, params: ParamTable) -> Signing | None:
    """The vehicle's signing (None without a key): the links are UDP, never USB, so PX4
    requires signed frames unless MAV_SIGN_CFG is 0, ArduPilot always."""
    if entry.autopilot_signing_key_file is None:
        return None
    key = mavlink_signing.read_key_file(entry.autopilot_signing_key_file)  # checked at load
    required = entry.autopilot == "ardupilot" or params.get_int("MAV_SIGN_CFG") != 0
    return Signing(key, required)


def _receiver(v: _Vehicle, link_id: int, proc: SitlProcess) -> Callable[[], None]:
    def receive() -> None:
        t = proc.world.time_s
        for msg in v.endpoint.receive(link_id):
            try:
                v.endpoint.send(v.emulator.handle(msg, t, link_id))
            except Exception as e:  # a message the emulator cannot digest must not stop the SITL
                proc.handler_errors += 1
                print(f"sitl: {v.name}: error handling {msg.get_type()}: {e!r}", file=sys.stderr)

    return receive


def serve(
    loaded: LoadedScenario, options: ProcessOptions, out: TextIO = sys.stdout
) -> RunStats:
    """Run the SITL until SIGINT/SIGTERM (or `duration_s`); prints its ports, then its figures.
    A world whose state stops being finite ends it, closed, with SimulationDivergedError."""
    proc = SitlProcess(loaded, options, time.monotonic)
    previous = {s: signal.signal(s, proc.request_stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        for line in proc.describe():
            print(f"sitl: {line}", file=out)

        def ready() -> None:
            print(f"sitl: running {loaded.scenario.name} at {options.speed:g}x real time",
                  file=out, flush=True)

        stats = proc.run(ready)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        counters = proc.counters()
        proc.close()
    print(
        f"sitl: stopped after {stats.sim_time_s:.2f} s simulated in {stats.wall_time_s:.2f} s, cpu "
        f"{100 * stats.cpu_fraction:.0f}% of one core, worst lag {1000 * stats.worst_lag_s:.1f} ms",
        file=out,
    )
    for name, value in counters.items():
        print(f"sitl: counters {name}: {value}", file=out, flush=True)
    return stats

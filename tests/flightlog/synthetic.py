"""Companion-style flight logs made by driving `agent_controller.step` with synthetic inputs
through the flight-log writer: the same calls, in the same order, as the companion makes."""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from mcap.reader import make_reader
from mcap.writer import Writer
from pymavlink.dialects.v20 import common as mavlink

from coop_fc.app.control import failsafe_params
from coop_fc.core import frames, quat
from coop_fc.core.agent_controller import (
    AgentParams,
    ControllerState,
    Reference,
    TickInputs,
    TickOutputs,
    step,
)
from coop_fc.core.force_law import ForceLawParams
from coop_fc.core.landing import without_load_share
from coop_fc.core.objective_catalogue import ObjectiveSpec, build_terms
from coop_fc.core.thrust_limits import ThrustLimits
from coop_fc.core.thrust_model import ThrustModel, normalized_to_thrust_n
from coop_fc.core.vec import Vec3
from coop_fc.flightlog import records
from coop_fc.flightlog.records import TOPIC_TICK, LogEvent, MavlinkFrame
from coop_fc.flightlog.writer import HEADER_METADATA, LogHeader, LogWriter, TimeAnchor

SPEC = ObjectiveSpec("leader_follower", leader_gain_n_per_m=3.16, follower_gain_n_per_m=3.16,
                     spacing_m=1.0)
ANCHOR_WALL_US = 1_765_000_000_000_000
MOCAP_FRAME_0 = 52_000
"""The mocap frame of a synthetic log's first tick, by default."""


def agent_params(agent: str, damping: float = 2.7) -> AgentParams:
    params = AgentParams(
        agent=agent,
        force_law=ForceLawParams(mass_kg=1.5, load_share_kg=0.435, damping_n_s_per_m=damping,
                                 damping_limit_n=5.0),
        terms=build_terms(SPEC, agent),
        limits=ThrustLimits(min_thrust_n=2.0, max_thrust_n=38.0, max_tilt_rad=math.radians(35)),
        thrust_model=ThrustModel(max_thrust_n=40.0, quadratic_factor=0.3),
    )
    params.validate()
    return params


def positions(t: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """Leader and follower positions: climbing, then moving east, with a sway."""
    z = min(1.5, 0.2 + 0.5 * t)
    x = 0.3 * max(0.0, t - 2.0)
    sway = 0.05 * math.sin(2.0 * t)
    return (x, sway, z), (x - 0.1 * sway, 1.0 + sway, z - 0.02)


def write_agent_log(
    path: Path, agent: str, *, duration_s: float = 4.0, rate_hz: float = 100.0,
    damping: float = 2.7, gain_change_at_s: float | None = None, tick_clock_s: float = 0.0,
    failsafe_in_dropout: bool = False, load_down_at_s: float | None = None,
    team: str | None = None, start_wall_us: int = ANCHOR_WALL_US, attitude: str = "quaternion",
    battery: bool = False, backend: str = "pymavlink", config: Mapping[str, object] | None = None,
    other_senders: bool = False, sender_unlogged: bool = False, ticks: type | None = None,
    mocap_frame_0: int = MOCAP_FRAME_0,
) -> Path:
    """One agent's log. The leader's mocap drops out for 0.3 s at t = 2.5 s; the follower loses
    the leader's pose for 0.5 s from t = 1.5 s. `gain_change_at_s` logs new damping mid-flight.
    As the companion does, `failsafe_in_dropout` flies the dropout with the fail-safe params (no
    terms) and `load_down_at_s` drops the load share from then on; params are logged where they
    change. The ticks' own clock (`TickInputs.time_s`, a companion's monotonic one) reads
    `tick_clock_s` at the log's start; the log starts at `start_wall_us` (UNIX µs); its
    configuration names `team` as the companion's `bus.team`, when given. The autopilot's
    attitude comes back as ATTITUDE_QUATERNION (PX4), or as ATTITUDE with `attitude="euler"`
    (ArduCopter). With `battery` the autopilot sends SYS_STATUS every 0.5 s from the start:
    the first not knowing the charge or the voltage (-1 %, UINT16_MAX mV), then 90 % and 16.0 V
    draining evenly to 71 % and 15.2 V in the last. The raw channel holds MAVLink frames, or with
    `backend="mavsdk"` the received messages' fields as JSON text, as the MAVSDK backend logs
    them, each with its sender (`"source"`), or without it as before the backend logged it with
    `sender_unlogged`. The vehicle is system 1 (`vehicle.sysid`); with `other_senders`, each
    SYS_STATUS and attitude of its autopilot (component 1) comes after one of its gimbal
    (component 154) and one of another system's autopilot (system 2, which the MAVSDK backend
    does not log), both at 50 % and 11.1 V, and rolled 0.5 rad further with body rates of
    0.5 rad/s. `config` adds its tables to the logged configuration. With `ticks`, the companion's
tick record type (`TickRecord`, or one as an older schema wrote it), a record of it per tick on
`companion/tick`, its `battery_pct` (where the type has it) `tick_charge_pct(t)` and its own
mocap frame (where the type has it) `mocap_frame_0` + the tick's index, received 4 ms before the
tick."""
    params = agent_params(agent, damping)
    logged_config: dict[str, object] = {"agent": agent, "damping_n_s_per_m": damping,
                                        "vehicle": {"sysid": 1}, **(config or {})}
    if team is not None:
        logged_config["bus"] = {"team": team}
    header = LogHeader(agent, config=logged_config, git_revision="test")
    dt_us = round(1e6 / rate_hz)
    # the MAVSDK backend logs its own system's messages only
    others = [o for o in ([(2, 1), (1, 154)] if other_senders else [])
              if backend == "pymavlink" or o[0] == 1]
    with LogWriter(path, header, anchor=TimeAnchor(start_wall_us, 0), fsync=False) as log:
        ch_params = log.channel(records.TOPIC_PARAMS, AgentParams)
        ch_state = log.channel(records.TOPIC_STATE, ControllerState)
        ch_in = log.channel(records.TOPIC_INPUTS, TickInputs)
        ch_out = log.channel(records.TOPIC_OUTPUTS, TickOutputs)
        ch_mav = log.channel(records.TOPIC_MAVLINK, MavlinkFrame)
        ch_ev = log.channel(records.TOPIC_EVENTS, LogEvent)
        ch_tick = log.channel(TOPIC_TICK, ticks) if ticks is not None else None
        state = ControllerState()
        ch_params.write(0, params)
        logged_params = params
        ch_state.write(0, state)
        last_p = None
        was_stale = False
        for k in range(int(duration_s * rate_hz)):
            t_us = k * dt_us
            t = t_us * 1e-6
            if gain_change_at_s is not None and k == round(gain_change_at_s * rate_hz):
                params = agent_params(agent, damping * 2.0)
            if load_down_at_s is not None and k == round(load_down_at_s * rate_hz):
                params = without_load_share(params)
            lead, foll = positions(t)
            own = lead if agent == "leader" else foll
            v = ((own[0] - last_p[0]) * rate_hz, (own[1] - last_p[1]) * rate_hz,
                 (own[2] - last_p[2]) * rate_hz) if last_p else (0.0, 0.0, 0.0)
            last_p = own
            dropout = agent == "leader" and 2.5 <= t < 2.8
            flown = failsafe_params(params) if failsafe_in_dropout and dropout else params
            if flown != logged_params:
                ch_params.write(t_us, flown)
                logged_params = flown
            leader_lost = agent != "leader" and 1.5 <= t < 2.0
            bodies = {} if agent == "leader" else {"leader": None if leader_lost else lead}
            inputs = TickInputs(
                time_s=tick_clock_s + t, position_enu_m=None if dropout else own,
                velocity_enu_m_s=v,
                pose_age_s=0.2 if dropout else 0.004,
                reference=Reference((0.3 * max(0.0, t - 2.0), 0.0 if agent == "leader" else 1.0,
                                     1.5), 0.0),
                bodies=bodies,
            )
            ch_in.write(t_us, inputs)
            state, out = step(state, inputs, flown)
            ch_out.write(t_us, out)
            if ch_tick is not None:
                ch_tick.write(t_us, _tick_record(ticks, own, out.q_enu_flu, out.thrust_norm, t,
                                                 mocap_frame_0 + k))
            if out.terms_changed or (k > 0 and out.own_position_stale != was_stale):
                kind = "failsafe"
                text = f"dropped {', '.join(out.dropped_terms) or 'nothing'}"
                ch_ev.write(t_us, LogEvent(kind, text, "damping_only" if out.dropped_terms
                                           else "nominal"))
            was_stale = out.own_position_stale
            if battery and k % 50 == 0:
                known = k > 0
                drained = (k - 50) / (int(duration_s * rate_hz) - 100) if known else 0.0
                pct = round(90 - 19 * drained) if known else -1
                mv = round(16000 - 800 * drained) if known else 0xFFFF
                for sender, charge in [*((o, (50, 11100)) for o in others), ((1, 1), (pct, mv))]:
                    status = mavlink.MAVLink_sys_status_message(
                        0, 0, 0, 100, charge[1], 500, charge[0], 0, 0, 0, 0, 0, 0)
                    ch_mav.write(t_us, MavlinkFrame("rx", _as_logged(
                        status, sender, backend, logs_sender=not sender_unlogged)))
            if k % 2 == 0:
                q = frames.q_enu_flu_to_ned_frd(out.q_enu_flu)
                roll, pitch, yaw = quat.to_euler_zyx(q)
                rolled = quat.from_euler_zyx(roll + 0.5, pitch, yaw)
                for sender, q_sent, rates in [*((o, rolled, (0.5, 0.5, 0.5)) for o in others),
                                              ((1, 1), q, (0.01, -0.02, 0.03))]:
                    msg = mavlink.MAVLink_attitude_quaternion_message(
                        k * 10, *q_sent, *rates, [0.0] * 4
                    ) if attitude == "quaternion" else mavlink.MAVLink_attitude_message(
                        k * 10, *quat.to_euler_zyx(q_sent), *rates)
                    ch_mav.write(t_us, MavlinkFrame("rx", _as_logged(
                        msg, sender, backend, logs_sender=not sender_unlogged)))
    return path


def tick_charge_pct(t_s: float) -> int | None:
    """The charge a synthetic log's tick records carry at `t_s`: none reported for the first
    0.2 s, then 60 % less 1 % a second (not the SYS_STATUS' 90 % → 71 %)."""
    return None if t_s < 0.2 else 60 - int(t_s)


def write_hover_log(path: Path, *, vehicle_max_thrust_n: float, duration_s: float = 12.0,
                    takeoff_s: float = 3.0, rate_hz: float = 100.0,
                    cut_after_inputs: bool = False) -> Path:
    """The leader's log of a hover over its take-off point, 1.5 m up, flown with `agent_params`'
    thrust model by a vehicle whose thrust is `vehicle_max_thrust_n` · ((1 − f) u + f u²) (the
    model's f): the vehicle and its load share, one point mass (m + w), starts at the reference
    at rest and settles where the objective makes up for the model's error. Its tick records
    (`TickRecord`) say "takeoff" for `takeoff_s`, then "active". With `cut_after_inputs` the log
    ends with a tick's inputs, as a companion's killed before it logged the outputs."""
    from coop_fc.app.records import TickRecord

    params = agent_params("leader")
    law = params.force_law
    mass_kg = law.mass_kg + law.load_share_kg
    truth = dataclasses.replace(params.thrust_model, max_thrust_n=vehicle_max_thrust_n)
    header = LogHeader("leader", config={"vehicle": {"sysid": 1}}, git_revision="test")
    dt = 1.0 / rate_hz
    z, vz = 1.5, 0.0
    with LogWriter(path, header, anchor=TimeAnchor(ANCHOR_WALL_US, 0), fsync=False) as log:
        log.channel(records.TOPIC_PARAMS, AgentParams).write(0, params)
        state = ControllerState()
        log.channel(records.TOPIC_STATE, ControllerState).write(0, state)
        ch_in = log.channel(records.TOPIC_INPUTS, TickInputs)
        ch_out = log.channel(records.TOPIC_OUTPUTS, TickOutputs)
        ch_tick = log.channel(TOPIC_TICK, TickRecord)
        for k in range(round(duration_s * rate_hz)):
            t_us = round(k * dt * 1e6)
            own = (0.0, 0.0, z)
            inputs = TickInputs(time_s=k * dt, position_enu_m=own, velocity_enu_m_s=(0.0, 0.0, vz),
                                pose_age_s=0.004, reference=Reference((0.0, 0.0, 1.5), 0.0))
            ch_in.write(t_us, inputs)
            if cut_after_inputs and k == round(duration_s * rate_hz) - 1:
                break
            state, out = step(state, inputs, params)
            ch_out.write(t_us, out)
            phase = "takeoff" if k * dt < takeoff_s else "active"
            ch_tick.write(t_us, _tick_record(TickRecord, own, out.q_enu_flu, out.thrust_norm,
                                             k * dt, k, phase))
            accel = normalized_to_thrust_n(out.thrust_norm, truth) / mass_kg - law.gravity_m_s2
            vz += accel * dt
            z += vz * dt
    return path


def _tick_record(cls: Any, own: Vec3, q: quat.Quat, thrust: float, t_s: float,
                 frame: int, phase: str = "active") -> Any:
    values = {
        "phase": phase, "control": "fly", "vertical": "mission", "health": "ok",
        "failsafe": "", "own_mocap_enu_m": own, "own_mocap_age_s": 0.004,
        "mocap_server_latency_s": None, "velocity_source": "mocap", "heartbeat_age_s": 0.1,
        "armed": True, "custom_mode": 6 << 16, "autopilot_velocity_enu_mps": (0.0, 0.0, 0.0),
        "sent": True, "q_enu_flu": q, "thrust": thrust, "compute_us": 20.0,
        "timesync_offset_ns": None, "timesync_rtt_ns": None, "timesync_converged": False,
        "fused_estimate_age_s": 0.01, "battery_pct": tick_charge_pct(t_s),
        "own_mocap_frame_number": frame,
    }
    return cls(**{f.name: values[f.name] for f in dataclasses.fields(cls)})


def _as_logged(msg: Any, sender: tuple[int, int], backend: str, *, logs_sender: bool) -> bytes:
    """The pymavlink message `msg` from `sender` (system id, component id) as the `backend`
    logs it: its frame, or its fields as JSON text, with the sender if `logs_sender`."""
    if backend == "pymavlink":
        return bytes(msg.pack(mavlink.MAVLink(None, srcSystem=sender[0], srcComponent=sender[1])))
    fields = {n: v for n, v in msg.to_dict().items() if n != "mavpackettype"}
    text: dict[str, object] = {msg.get_type(): fields}
    if logs_sender:
        text["source"] = list(sender)
    return json.dumps(text).encode()


def shifted_copy(path: Path, out: Path, shift_us: int, stretch_ppm: float = 0.0) -> Path:
    """A copy of the log at `path` as written on another clock: `shift_us` ahead at the log's
    time anchor and running `stretch_ppm` faster (every message's log time t later by
    shift_us + stretch_ppm · 1e-6 · (t − anchor), the header's anchor later by `shift_us`), all
    else as it was."""
    with path.open("rb") as f, out.open("wb") as g:
        reader = make_reader(f)
        writer = Writer(g)
        writer.start(profile=reader.get_header().profile, library=reader.get_header().library)
        anchor_ns = 0
        for meta in reader.iter_metadata():
            values = dict(meta.metadata)
            if meta.name == HEADER_METADATA:
                anchor_ns = int(values["anchor_wall_us"]) * 1000
                values["anchor_wall_us"] = str(int(values["anchor_wall_us"]) + shift_us)
            writer.add_metadata(meta.name, values)
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if channel.id not in channels:
                if schema is not None and schema.id not in schemas:
                    schemas[schema.id] = writer.register_schema(schema.name, schema.encoding,
                                                                schema.data)
                channels[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding,
                    schemas[schema.id] if schema is not None else 0, channel.metadata)
            stretch_ns = round(stretch_ppm * 1e-6 * (message.log_time - anchor_ns))
            writer.add_message(channels[channel.id],
                               message.log_time + shift_us * 1000 + stretch_ns,
                               message.data, message.publish_time, message.sequence)
        writer.finish()
    return out

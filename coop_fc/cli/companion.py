"""`coop-fc companion --config FILE.toml [--set KEY=VALUE ...]`: one drone's companion process.

`DESCRIPTION` is its `--help`: what it runs, how a signal stops it, its exit codes. A second
signal exits at once (the log is still closed); once the companion is closing down, further
signals are said and wait for the log to be closed. A flight log that lost records is one line
on stderr at exit, not a change of the exit code; one that cannot be made or written at start
(a read-only folder, a full disk) is exit 2, `run_verb` naming the path and the reason.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import logging
import os
import signal
import sys
import textwrap
import threading
import time
from pathlib import Path
from typing import Any

from coop_fc.adapters.link import AutopilotLink
from coop_fc.adapters.mocap import MocapError
from coop_fc.adapters.motioncapture_source import MotioncaptureSource
from coop_fc.adapters.natnet_source import NatNetSource
from coop_fc.adapters.team_link import TeamLink
from coop_fc.app.companion import EXIT_CUT_SHORT, EXIT_REFUSED, Companion
from coop_fc.app.config import CompanionConfig, LinkSection, load_config, signing_key
from coop_fc.bus.session import BusError
from coop_fc.cli.options import add_overrides
from coop_fc.extras import require
from coop_fc.flightlog.output import output_folder
from coop_fc.flightlog.records import TOPIC_EVENTS, TOPIC_MAVLINK, LogEvent, MavlinkFrame
from coop_fc.flightlog.writer import LogHeader, LogWriter, LogWriterError, git_revision
from coop_fc.typed_config import to_dict

_PARAGRAPHS = (
    "One drone's companion: its mocap over NatNet (or libmotioncapture), the cooperative force "
    "law to its autopilot over MAVLink, its team over Zenoh, an MCAP flight log. One process per "
    "vehicle, started "
    "once its autopilot (or `coop-fc sitl`) runs: it waits link.connect_timeout_s "
    f"({LinkSection.connect_timeout_s:g} s by default) for the heartbeat, then refuses. It "
    "checks, arms, takes off with its team and flies the leader's commands until told to land.",
    "SIGINT (Ctrl-C) or SIGTERM: land if airborne, hand the vehicle back if still on the "
    "ground, close the flight log, exit. A second one: exit at once (130); the autopilot's "
    "offboard-loss fail-safe then has the vehicle. While still connecting and checking "
    "(nothing engaged yet) the first one exits at once (130); one that comes while the ports "
    "open is taken once they are open (the team bus's open, up to bus.connect_timeout_s, "
    "cannot be interrupted).",
    "exit codes: 0 landed (or handed back before take-off), 2 configuration error or a flight "
    "log that cannot be written, 3 refused to fly (the reason is printed; also a take-off that "
    "timed out and landed), 4 autopilot link lost, 5 handed back in the air (a landing that "
    "timed out, own mocap and the autopilot's estimate both lost, or the loop paused past "
    "supervisor.max_loop_gap_s: its land mode commanded; or the autopilot disarmed on its own "
    "or left the control mode in flight), 6 landed cut short (a fail-safe landing: a teammate "
    "lost, own mocap lost, the autopilot's estimate lost, a second autopilot with our system "
    "id, outside the geofence, the battery at its landing charge; or a take-off aborted: the "
    "mission was not flown; a descent in step with a teammate's landing is 0, that teammate's "
    "code tells), 130 interrupted twice (or once while connecting). See docs/companion.md.",
)
DESCRIPTION = "\n\n".join(textwrap.fill(p, 79) for p in _PARAGRAPHS) + "\n"


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "companion",
        help="run one drone's companion (MAVLink, mocap, bus)",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--config", required=True, type=Path, metavar="FILE.toml",
                   help="the companion's configuration (configs/companions/)")
    add_overrides(p, "a configuration value")
    p.add_argument(
        "--log-file",
        type=Path,
        default=None,
        metavar="FILE.mcap",
        help="flight log path (default: <log.folder>/<vehicle.id>-<time>.mcap)",
    )
    p.set_defaults(func=main)


def make_link(cfg: CompanionConfig, on_raw: Any) -> AutopilotLink:
    """The configured link backend (`link.backend`)."""
    flavour_mode = {"px4": 6 << 16, "ardupilot": 20}[cfg.link.autopilot]
    common = dict(
        sysid=cfg.vehicle.sysid,
        autopilot=cfg.link.autopilot,
        mocap_message=cfg.link.forwarded_mocap_message,
        commanding_mode=flavour_mode,
        command_timeout_s=cfg.link.command_timeout_s,
        command_retries=cfg.link.command_retries,
        identity_window_s=cfg.link.identity_window_s,
        on_raw=on_raw,
        on_statustext=lambda text: logging.getLogger("coop_fc.autopilot").info(
            "[%s] autopilot says: %s", cfg.vehicle.id, text
        ),
    )
    if cfg.link.backend == "mavsdk":
        from coop_fc.adapters.mavsdk_link import MavsdkLink

        # A stalled loop is landed once PX4 would have noticed a dead stream (the profile's
        # COM_OF_LOSS_T bound).
        return MavsdkLink(
            cfg.link.url, setpoint_stall_s=cfg.checks.offboard_loss_timeout_max_s, **common
        )
    from coop_fc.adapters.mavlink_link import MavlinkLink

    return MavlinkLink(
        cfg.link.url, timesync_rate_hz=cfg.link.timesync_rate_hz,
        signing_key=signing_key(cfg.link, warn=False),  # said at load
        on_fault=lambda text: logging.getLogger("coop_fc.link").warning(
            "[%s] %s", cfg.vehicle.id, text
        ),
        **common,
    )


def make_mocap(cfg: CompanionConfig) -> NatNetSource | MotioncaptureSource:
    """The configured mocap source (`mocap.source`); `MissingExtraError` if its package is
    missing."""
    m = cfg.mocap
    if m.source == "motioncapture":
        assert m.motioncapture_type is not None and m.motioncapture_host is not None  # validated
        return MotioncaptureSource(
            cfg.bodies, system=m.motioncapture_type, host=m.motioncapture_host,
            port=m.motioncapture_port, local_ip=m.local_ip, up_axis=m.up_axis,
        )
    return NatNetSource(
        cfg.bodies,
        server_ip=m.server_ip,
        local_ip=m.local_ip,
        command_port=m.command_port,
        data_port=m.data_port,
        multicast=m.multicast,
        multicast_address=m.multicast_address,
        up_axis=m.up_axis,
    )


def refuse(cfg: CompanionConfig, writer: LogWriter | None, text: str) -> int:
    """A refusal before the companion exists: said on stderr and in the flight log."""
    logging.getLogger("coop_fc.companion").error("[%s] %s", cfg.vehicle.id, text)
    if writer is not None:
        events = writer.channel(TOPIC_EVENTS, LogEvent)
        events.write(int(time.monotonic() * 1e6), LogEvent("lifecycle", text, "refused"))
    return EXIT_REFUSED


def close_log(writer: LogWriter) -> None:
    """Close the flight log; what it lost is one line on stderr (the flight's exit code stays)."""
    try:
        writer.close()
    except LogWriterError as e:
        print(f"coop-fc companion: flight log: {e}", file=sys.stderr)


def main(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    cfg = load_config(args.config, tuple(args.overrides))
    return run(cfg, log_file=args.log_file)


def reserve_log_file(path: Path) -> None:
    """Create `path` if nobody has (atomic: of two companions started together one gets it);
    another flight's log is never overwritten. A device (/dev/full, a FIFO) is written as is."""
    if path.exists() and not path.is_file():
        return
    try:
        os.close(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644))
    except FileExistsError:
        raise FileExistsError(errno.EEXIST, "it exists (a flight log is not overwritten)",
                              str(path)) from None


def run(cfg: CompanionConfig, *, log_file: Path | None = None) -> int:
    """Run the companion until it has landed, refused or lost its link; returns the exit code."""
    # An extra a setting needs: refused before the log is made and the team joined.
    if cfg.link.backend == "mavsdk":
        require("mavsdk")
    if cfg.mocap.source == "motioncapture":
        require("motioncapture")
    stop = threading.Event()
    signals = {"count": 0, "closing": False}  # closing: the flight is over, ports are closing
    companions: list[Companion] = []

    def on_signal(signum: int, _frame: Any) -> None:
        signals["count"] += 1
        # Connecting and checking, nothing is engaged or armed by us: nothing to land or hand
        # back, and the waits there (heartbeat, parameters, mocap) need not be sat out. Before
        # the companion exists (the ports opening) the stop is taken once they are open.
        setting_up = not companions
        connecting = not setting_up and companions[0].connecting
        exit_now = (signals["count"] > 1 or connecting) and not signals["closing"]
        logging.getLogger("coop_fc.companion").info(
            "[%s] %s: %s",
            cfg.vehicle.id,
            signal.Signals(signum).name,
            "closing down, the flight log first" if signals["closing"]
            else "exiting once the ports are open (nothing engaged)" if setting_up
            else "exiting now (still connecting, nothing engaged)" if connecting
            else "exiting now" if exit_now
            else "landing / handing back",
        )
        stop.set()
        if exit_now and not setting_up:
            raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    with contextlib.ExitStack() as stack:
        writer = None
        raw_sink = None
        if cfg.log.enabled:
            path = log_file or Path(cfg.log.folder) / (
                f"{cfg.vehicle.id}-{time.strftime('%Y%m%d-%H%M%S')}.mcap"
            )
            # a file where its folder would be: refused naming it, before any port is opened
            output_folder(path.parent, give="--log-file a path in a folder" if log_file
                          else "log.folder a folder")
            reserve_log_file(path)
            writer = LogWriter(
                path,
                LogHeader(
                    vehicle_id=cfg.vehicle.id, config=to_dict(cfg), git_revision=git_revision()
                ),
                flush_interval_s=cfg.log.flush_interval_s,
            )
            stack.callback(close_log, writer)
            if cfg.log.raw_mavlink:
                raw = writer.channel(TOPIC_MAVLINK, MavlinkFrame)

                def raw_sink(direction: str, t_s: float, data: bytes) -> None:
                    frame = MavlinkFrame("rx" if direction == "in" else "tx", data)
                    raw.write(int(t_s * 1e6), frame)
        try:  # before the autopilot and mocap: no team (e.g. its router not up), no flight
            team = stack.enter_context(TeamLink(cfg.bus, cfg.vehicle.id))
        except BusError as e:
            return refuse(cfg, writer, f"refused to fly: cannot join team {cfg.bus.team!r}: {e}")
        link = make_link(cfg, raw_sink)
        stack.callback(link.close)
        try:
            mocap = make_mocap(cfg)
        except MocapError as e:  # the optional package missing
            return refuse(cfg, writer, f"refused to fly: {e}")
        stack.callback(mocap.close)
        companion = Companion(cfg, link=link, mocap=mocap, team=team, log_writer=writer)
        if stop.is_set():  # stopped while the ports opened (the bus open is waited out)
            companion.event("stop signal before connecting: exiting, nothing engaged")
            return 130
        companions.append(companion)
        try:
            code = companion.run(stop)
        except KeyboardInterrupt:
            code = 130
        finally:
            signals["closing"] = True  # from here on a signal cannot stop the log being closed
        sup = companion.state.supervisor
        why = f" (cut short: {sup.cut_short})" if code == EXIT_CUT_SHORT else ""
        companion.event(f"companion exits with code {code} in phase {sup.phase}{why}")
        return code

"""`coop-fc sitl SCENARIO` (also `python -m sitl SCENARIO`): run the simulator in real time as one
process until stopped."""

from __future__ import annotations

import argparse
import errno
import sys
from pathlib import Path
from typing import Any

from coop_fc.cli.options import add_overrides, seconds
from coop_fc.core.checks import KeyedValueError
from sitl import SimulationDivergedError
from sitl.mocap.mocap_model import MocapNoise
from sitl.mocap.natnet_server import (
    EVERY_BODY,
    MAX_LATENCY_S,
    NatNetConfig,
    NatNetRestart,
    PoseShift,
)
from sitl.process import Ports, ProcessOptions, serve, served_bodies
from sitl.scenario import load_scenario

# --bind-ports any alone moves the local MAVLink ports only: the vehicles would still send to
# the other SITL's companions and the NatNet port would still clash.
PORT_CLASH_HINT = (
    "another SITL running? stop it, or give this one ports of its own: --bind-ports any, "
    "--mavlink-base-port, --gcs-port, --natnet-port (its companions: link.url, "
    "mocap.command_port)"
)


DESCRIPTION = (
    "The scenario's 3D world in real time, until SIGINT/SIGTERM: one emulated autopilot per "
    "vehicle over MAVLink 2/UDP (PX4 on PX4 SITL's ports, or ArduCopter where the scenario's "
    "vehicle says autopilot = \"ardupilot\") and an emulated OptiTrack Motive over NatNet. "
    "Companions connect to it as to a lab's vehicles (configs/companions/)."
)


# The option each key `ProcessOptions.validate` refuses is set by, for its refusal.
_OPTION_OF = {
    "speed": "--speed",
    "api_remote_base": "--mavlink-base-port",
    "gcs_remote": "--gcs-port",
    "rate_hz": "--natnet-rate-hz",
    "latency_s": "--natnet-latency-ms",
    "command_port": "--natnet-port",
    "data_port": "--natnet-data-port",
    "position_std_m": "--mocap-noise-m",
    "rotation_std_rad": "--mocap-rot-noise-rad",
    "dropout_probability": "--mocap-dropout",
    "restart_at_s": "--natnet-restart",
    "restart_down_s": "--natnet-restart-down-s",
    "restart_first_frame": "--natnet-restart-first-frame",
    "restart_shift_m": "--natnet-restart-shift-m",
}


def pose_shift(text: str) -> PoseShift:
    """`[BODY=]E,N,U` (m, ENU): that body's poses shifted from a restart on, every body's
    without a name."""
    body, _, values = text.rpartition("=")
    try:
        e, n, u = (float(v) for v in values.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"must be [BODY=]E,N,U (three numbers, m ENU), got {text!r}"
        ) from None
    return PoseShift(body or EVERY_BODY, (e, n, u))


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", metavar="SCENARIO", help="name in configs/scenarios or a .toml path")
    add_overrides(p, "a scenario value, e.g. --set vehicles[1].yaw_rad=0.5")
    p.add_argument("--speed", type=float, default=1.0,
                   help="simulated seconds per wall second (default %(default)s)")
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="DIR",
        help="write the ground truth to DIR/sitl-truth.mcap",
    )
    p.add_argument(
        "--duration-s",
        type=seconds,
        default=None,
        metavar="S",
        help="stop after this much simulated time (default: run until stopped)",
    )
    p.add_argument(
        "--mavlink-base-port",
        type=int,
        default=14540,
        metavar="PORT",
        help="vehicle i's API/offboard link sends to this port + i (default %(default)s, PX4's)",
    )
    p.add_argument(
        "--gcs-port",
        type=int,
        default=14550,
        metavar="PORT",
        help="every vehicle's GCS link sends to this port (default %(default)s, PX4's)",
    )
    p.add_argument(
        "--bind-ports",
        choices=("px4", "any"),
        default="px4",
        help="local ports: PX4 SITL's (14580+i API, 18570+i GCS; the default) or any free ones",
    )
    p.add_argument("--natnet-port", type=int, default=1510, metavar="PORT",
                   help="NatNet command port (default %(default)s, Motive's; 0: any free one)")
    p.add_argument("--natnet-data-port", type=int, default=1511, metavar="PORT",
                   help="NatNet multicast data port (default %(default)s, Motive's)")
    p.add_argument("--natnet-rate-hz", type=float, default=120.0, metavar="HZ",
                   help="mocap frame rate (default %(default)s)")
    p.add_argument("--natnet-latency-ms", type=float, default=5.0, metavar="MS",
                   help=f"each frame is held back this long before it is sent (ms, 0.."
                   f"{MAX_LATENCY_S * 1000:g}; default %(default)s)")
    p.add_argument("--up-axis", choices=("y", "z"), default="y",
                   help="Motive's up-axis setting (default %(default)s, Motive's)")
    p.add_argument("--mocap-noise-m", type=float, default=0.0005, metavar="M",
                   help="position noise standard deviation (default %(default)s)")
    p.add_argument("--mocap-rot-noise-rad", type=float, default=0.002, metavar="RAD",
                   help="rotation noise standard deviation (default %(default)s)")
    p.add_argument(
        "--mocap-dropout",
        type=float,
        default=0.0,
        metavar="P",
        help="probability a body is untracked in a frame (default %(default)s)",
    )
    p.add_argument(
        "--natnet-restart",
        type=seconds,
        action="append",
        default=None,
        metavar="S",
        help="a fault: the emulated Motive restarts S simulated seconds in (repeatable): silent "
        "--natnet-restart-down-s, then a new frame numbering, its frame clock from 0, its rigid "
        "bodies as --natnet-restart-bodies says; clients get frames again once they keep alive "
        "(default: never)",
    )
    p.add_argument("--natnet-restart-down-s", type=float, default=0.5, metavar="S",
                   help="how long a restarting Motive is silent (default %(default)s)")
    p.add_argument("--natnet-restart-first-frame", type=int, default=1, metavar="N",
                   help="the first frame number after a restart; above the last one sent, the "
                   "numbering does not go back (default %(default)s)")
    p.add_argument("--natnet-restart-bodies", choices=("reversed", "same"), default="reversed",
                   help="the rigid bodies' ids after a restart: in reverse order (new ids) or "
                   "as before (default %(default)s)")
    p.add_argument(
        "--natnet-restart-shift-m",
        type=pose_shift,
        action="append",
        default=None,
        metavar="[BODY=]E,N,U",
        help="from each restart on, stream BODY's poses (every body's without BODY=) this far "
        "off the truth, m ENU (repeatable, one per body): Motive re-calibrated or the body "
        "re-created about another pivot; the bodies do not move (default: none)",
    )
    p.add_argument("--multicast", action="store_true",
                   help="NatNet multicast transmission (Motive's default) instead of unicast")


def run(args: argparse.Namespace) -> int:
    loaded = load_scenario(args.scenario, tuple(args.overrides))
    bind_api, bind_gcs = (14580, 18570) if args.bind_ports == "px4" else (0, 0)
    options = ProcessOptions(
        speed=args.speed,
        ports=Ports(args.mavlink_base_port, bind_api, args.gcs_port, bind_gcs),
        natnet=NatNetConfig(
            rate_hz=args.natnet_rate_hz,
            latency_s=args.natnet_latency_ms / 1000.0,
            up_axis=args.up_axis,
            command_port=args.natnet_port,
            data_port=args.natnet_data_port,
            multicast=args.multicast,
            noise=MocapNoise(args.mocap_noise_m, args.mocap_rot_noise_rad, args.mocap_dropout),
            seed=loaded.scenario.seed,
            restarts=tuple(
                NatNetRestart(at_s, args.natnet_restart_down_s, args.natnet_restart_first_frame,
                              args.natnet_restart_bodies, tuple(args.natnet_restart_shift_m or ()))
                for at_s in sorted(args.natnet_restart or ())
            ),
        ),
        out_dir=args.out,
        duration_s=args.duration_s,
    )
    if args.natnet_restart_shift_m and not args.natnet_restart:
        print("sitl: argument --natnet-restart-shift-m: shifts the poses from a restart on: "
              "give --natnet-restart too", file=sys.stderr)
        return 2
    try:
        options.validate(served_bodies(loaded))
    except KeyedValueError as e:
        reason = e.reason
        if e.key == "latency_s":  # the setting is in s, the option in ms: say it as given
            reason = f"must be in [0, {MAX_LATENCY_S * 1000:g}] ms, got {args.natnet_latency_ms:g}"
        print(f"sitl: argument {_OPTION_OF.get(e.key, e.key)}: {reason}", file=sys.stderr)
        return 2
    try:
        serve(loaded, options)
    except SimulationDivergedError as e:  # one line and exit 1, as `coop-fc sim`
        raise SystemExit(f"sitl: {loaded.scenario.name}: the simulation diverged: {e}") from None
    except OSError as e:  # a port in use, multicast refused: say which, do not trace back
        if e.filename is not None:
            raise  # the output folder: `coop-fc` names the path
        cause = e.__cause__  # the socket's own error, under the one naming the port
        in_use = isinstance(cause, OSError) and cause.errno == errno.EADDRINUSE
        raise SystemExit(f"sitl: {e}" + (f" ({PORT_CLASH_HINT})" if in_use else "")) from None
    return 0


def register(subparsers: Any) -> None:
    p: argparse.ArgumentParser = subparsers.add_parser(
        "sitl",
        help="run the SITL in real time (emulated PX4s or ArduCopters, emulated Motive)",
        description=DESCRIPTION,
    )
    add_arguments(p)
    p.set_defaults(func=run)


def parser() -> argparse.ArgumentParser:
    """The parser of `python -m sitl` (the same options as `coop-fc sitl`)."""
    p = argparse.ArgumentParser(prog="python -m sitl", description=DESCRIPTION)
    add_arguments(p)
    return p

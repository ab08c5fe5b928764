"""`coop-fc demo`: SITL + one companion per vehicle + a transport mission, one command."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from coop_fc.extras import require
from coop_fc.ops.demo import DemoOptions, run_demo


def register(subparsers: Any) -> None:
    defaults = DemoOptions()
    p: argparse.ArgumentParser = subparsers.add_parser(
        "demo", help="fly a transport mission in the SITL, end to end (the thesis' by default)",
        description="Start the SITL, one companion process per mission agent and the leader "
                    "mission over real sockets (embedded Zenoh, no router); write a run folder "
                    "with logs, ground truth, figures and summary.json; exit 0 only on success. "
                    "Another shipped team: coop-fc demo --scenario three-agents-plate --mission "
                    "configs/missions/plate_transport.toml (its companions, "
                    "configs/companions/plate-*.toml, are found by themselves).")
    p.add_argument("--scenario", default=defaults.scenario,
                   help="the SITL scenario: a name in configs/scenarios/ or a TOML path "
                        "(default: %(default)s)")
    p.add_argument("--mission", type=Path, default=defaults.mission,
                   help="the mission TOML to fly (default: configs/missions/thesis_transport.toml)")
    p.add_argument("--out", type=Path, default=defaults.out_root, metavar="DIR",
                   help="parent of the run folder, DIR/demo-<time>/ (default: %(default)s)")
    p.add_argument("--companions", default="", metavar="PREFIX",
                   help="the companion configs, PREFIX-<agent>.toml per mission agent "
                        "(PREFIX-<agent>-ardupilot.toml for a vehicle on ArduCopter): a name in "
                        "configs/companions/ (plate: configs/companions/plate-left.toml ...) or, "
                        "with a /, a path prefix (default: thesis when it has a config for every "
                        "agent, else the one name in configs/companions/ that has)")
    p.add_argument("--team", default="", help="Zenoh team name (default: unique per run)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    require("sim")  # before the flight: its figures need matplotlib at the end
    code, _run_dir = run_demo(DemoOptions(scenario=args.scenario, mission=args.mission,
                                          out_root=args.out, team=args.team,
                                          companions=args.companions))
    return code

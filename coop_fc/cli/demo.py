"""`coop-fc demo`: SITL + one companion per vehicle + the thesis mission, one command."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from coop_fc.ops.demo import DemoOptions, run_demo


def register(subparsers: Any) -> None:
    defaults = DemoOptions()
    p: argparse.ArgumentParser = subparsers.add_parser(
        "demo", help="fly the thesis transport mission in the SITL, end to end",
        description="Start the SITL, one companion process per vehicle and the leader mission "
                    "over real sockets (embedded Zenoh, no router); write a run folder with logs, "
                    "ground truth, figures and summary.json; exit 0 only on success.")
    p.add_argument("--scenario", default=defaults.scenario,
                   help="the SITL scenario: a name in configs/scenarios/ or a TOML path "
                        "(default: %(default)s)")
    p.add_argument("--mission", type=Path, default=defaults.mission,
                   help="the mission TOML to fly (default: configs/missions/thesis_transport.toml)")
    p.add_argument("--out", type=Path, default=defaults.out_root,
                   help="parent of the run folder (default: %(default)s)")
    p.add_argument("--team", default="", help="Zenoh team name (default: unique per run)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    code, _run_dir = run_demo(DemoOptions(scenario=args.scenario, mission=args.mission,
                                          out_root=args.out, team=args.team))
    return code

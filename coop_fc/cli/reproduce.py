"""`coop-fc reproduce TARGET`: re-run the thesis' academic examples, write figures and summary.

`DESCRIPTION` is its `--help`: the targets and the exit codes.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from coop_fc.cli.options import add_overrides
from coop_fc.extras import require
from coop_fc.flightlog.output import check_output_folder
from sitl import SimulationDivergedError
from sitl.thesis.reproduce import TARGETS, reproduce

DESCRIPTION = (
    "Re-run the thesis' academic examples in the planar models and write their figures and "
    "summary.json into DIR/TARGET/. Targets: pvtol (chapter 3), cooperative (chapter 4, "
    "proposed and impedance laws), cooperative-pvtol (chapter 4 with PVTOL agents), all. Exit "
    "0 when every done-criterion holds, 1 when one fails (each failure is printed with its "
    "numbers) or a run diverges (one line on stderr), 2 on a configuration error (one line "
    "naming the file, a --params file as given and the shipped table as "
    "configs/reproduce/<table>.toml, the dotted key and the reason)."
)


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "reproduce",
        help="re-run the thesis' academic examples (figures + summary.json)",
        description=DESCRIPTION,
    )
    p.add_argument("target", choices=(*TARGETS, "all"), metavar="TARGET",
                   help=f"what to re-run: {', '.join(TARGETS)}, or all")
    p.add_argument(
        "--out",
        type=Path,
        default=Path("runs/reproduce"),
        metavar="DIR",
        help="output folder; each target writes into DIR/TARGET/ (default: runs/reproduce)",
    )
    p.add_argument(
        "--params",
        type=Path,
        default=None,
        metavar="FILE.toml",
        help="TOML merged over the target's shipped table (configs/reproduce/)",
    )
    add_overrides(p, "one table entry, e.g. --set load.mass_kg=1.2")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    require("sim")
    targets = TARGETS if args.target == "all" else (args.target,)
    if args.target == "all" and (args.params is not None or args.overrides):
        print(
            "coop-fc reproduce: --params/--set apply to one target's table; "
            "name the target instead of 'all'",
            file=sys.stderr,
        )
        return 2
    for target in targets:  # a file where a target's folder would be: refused before any run
        check_output_folder(args.out / target)
    failed = 0
    for target in targets:
        try:
            result = reproduce(
                target,
                out_dir=args.out,
                params_file=args.params,
                overrides=tuple(args.overrides),
                progress=not args.no_progress,
            )
        except SimulationDivergedError as e:
            print(f"coop-fc reproduce: {target}: the simulation diverged: {e}", file=sys.stderr)
            failed += 1
            continue
        for check in result.checks:
            mark = "ok  " if check.passed else "FAIL"
            print(f"{target}: {mark} {check.name}: {check.detail}")
        print(
            f"{target}: wrote {result.out_dir}/summary.json and "
            f"{len(result.summary.get('figures', []))} figures"
        )
        failed += len(result.failed)
    if failed:
        print(f"coop-fc reproduce: {failed} done-criteria failed")
        return 1
    return 0

"""`coop-fc sim SCENARIO --out DIR`: fly a scenario in lockstep and judge it.

No autopilot is emulated: a scenario's `autopilot` and `autopilot_params` (for `coop-fc sitl`)
are named in a note on stderr and in summary.json, and do not change the run.
Writes summary.json (top-level `success` and its criteria), truth.mcap (the simulator's ground
truth) and PNG figures into DIR. Exit 0 only when every criterion holds, 1 otherwise (also when
the world's state stops being finite: one line on stderr, nothing written).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from coop_fc.cli.options import add_overrides
from coop_fc.extras import require
from sitl import SimulationDivergedError


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "sim", help="fly a scenario in lockstep SITL and judge it",
        description="Fly SCENARIO in lockstep (faster than real time, no sockets), judge it by "
        "its success criteria on the ground truth and write summary.json, truth.mcap and the "
        "figures into --out. Exit 0 when every criterion holds, 1 when one fails or the world "
        "diverges (one line on stderr), 2 on a bad scenario or option.",
    )
    p.add_argument("scenario", metavar="SCENARIO",
                   help="scenario name in configs/scenarios, or a path to a TOML file")
    p.add_argument("--out", required=True, type=Path, metavar="DIR",
                   help="output folder, made if missing")
    add_overrides(p, "a scenario key, e.g. --set seed=3 or --set cables[0].length_m=1.2")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--no-progress", action="store_true",
                   help="hide the progress bar (simulated seconds flown)")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    require("sim")
    from tqdm import tqdm

    from coop_fc.flightlog.output import output_folder
    from coop_fc.flightlog.writer import TimeAnchor
    from sitl.figures import write_figures
    from sitl.lockstep import INNER_LOOP, autopilot_settings_not_applied, run
    from sitl.outcome import criterion_text, summarize
    from sitl.scenario import load_scenario
    from sitl.truth_log import write_truth_log

    loaded = load_scenario(args.scenario, tuple(args.overrides))
    unapplied = autopilot_settings_not_applied(loaded.scenario)
    if unapplied:
        print(f"coop-fc sim: note: lockstep emulates no autopilot, the setpoints go straight to "
              f"the simulator's inner loop ({INNER_LOOP}); not applied here, only by coop-fc "
              f"sitl: {', '.join(unapplied)}", file=sys.stderr)
    out = output_folder(args.out)  # a file there is refused before the run
    with tqdm(desc=loaded.scenario.name, unit=" sim s", leave=False,
              disable=args.no_progress) as bar:
        def progress(t_s: float) -> None:
            bar.update(round(t_s) - bar.n)

        started = TimeAnchor.zero_now()  # the truth log's simulated time 0
        try:
            result = run(loaded, progress=progress)
        except SimulationDivergedError as e:
            bar.close()
            print(f"coop-fc sim: {loaded.scenario.name}: the simulation diverged: {e}",
                  file=sys.stderr)
            return 1
    summary = summarize(result)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    write_truth_log(result, out / "truth.mcap", started)
    if not args.no_figures:
        write_figures(result, out)
    failed = [f"{k}: {criterion_text(c)}" for k, c in summary["criteria"].items() if not c["ok"]]
    verdict = "success" if summary["success"] else f"FAILED ({'; '.join(failed)})"
    print(f"{loaded.scenario.name}: {verdict}; {result.duration_s:.1f} s simulated; "
          f"results in {out}")
    return 0 if summary["success"] else 1


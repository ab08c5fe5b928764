"""`coop-fc demo`: the thesis transport mission, end to end, on one machine.

Starts the SITL process (emulated PX4s over MAVLink/UDP, emulated Motive over NatNet), one
companion process per agent of the mission, and flies the mission from this process over the
embedded Zenoh bus (peer mode on loopback). Progress (mission phase, load position, errors) is
shown while it flies. The run folder gets every process's log, the SITL ground truth, a figure of
the load's track and `summary.json` with a top-level `success` and the criteria behind it. Every
child is stopped on success, failure and Ctrl-C.
"""

from __future__ import annotations

import importlib.util
import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from coop_fc.bus.session import BusSettings, open_session
from coop_fc.bus.team_bus import TeamBus
from coop_fc.core.vec import norm, sub
from coop_fc.ops.mission import Mission, load_mission
from coop_fc.ops.process_group import COOP_FC, ProcessGroup
from coop_fc.ops.progress_line import ProgressLine
from coop_fc.ops.runner import MissionResult, MissionRunner, Progress

REPO_CONFIGS = Path(__file__).resolve().parents[2] / "configs"
TRUTH_FILE = "sitl-truth.mcap"
TRUTH_TOPIC = "/sitl/truth"


@dataclass(frozen=True)
class DemoOptions:
    """What to fly and where to write it. `companion_args` is the companion command line per
    agent; `{agent}`, `{index}`, `{team}`, `{scenario}`, `{configs}`, `{run_dir}` are filled."""

    scenario: str = "thesis-experiment"
    mission: Path = REPO_CONFIGS / "missions" / "thesis_transport.toml"
    out_root: Path = Path("runs")
    team: str = ""
    load_target_xy_m: tuple[float, float] = (1.0, 0.0)  # the scenario's [success] target
    delivery_tolerance_m: float = 0.3
    landing_wait_s: float = 60.0  # how long companions may take to land and exit after the end
    companion_args: tuple[str, ...] = (
        "companion", "--config", "{configs}/companions/thesis-{agent}.toml",
        "--set", 'bus.team="{team}"', "--log-file", "{run_dir}/flight-logs/{agent}.mcap")


def run_demo(opts: DemoOptions, out: Callable[[str], None] = print) -> tuple[int, Path]:
    """Fly the demo; return (exit code, run folder). 0 only when every criterion holds."""
    mission = load_mission(opts.mission)
    team = opts.team or f"demo-{int(time.time())}"
    run_dir = opts.out_root / f"demo-{time.strftime('%Y%m%d-%H%M%S')}"
    run_dir.mkdir(parents=True, exist_ok=True)
    out(f"demo: run folder {run_dir}")
    missing = _missing_parts()
    if missing:
        reason = f"cannot fly the demo: {missing}"
        _write_summary(run_dir, mission, None, {}, reason, opts)
        out(f"demo: FAILED: {reason}")
        return 1, run_dir
    result: MissionResult | None = None
    with ProcessGroup(run_dir / "logs") as group:
        group.start("sitl", [*COOP_FC, "sitl", opts.scenario, "--out", str(run_dir / "sitl")])
        for index, agent in enumerate(mission.agents):
            fill = {"agent": agent, "index": str(index), "team": team, "scenario": opts.scenario,
                    "configs": str(REPO_CONFIGS), "run_dir": str(run_dir)}
            group.start(f"companion-{agent}",
                        [*COOP_FC, *(a.format(**fill) for a in opts.companion_args)])
        with open_session(BusSettings(team=team)) as session, ProgressLine(mission) as line:

            def children_alive() -> str | None:
                # a companion exits 0 once landed; any other exit fails the run at once
                for c in group.children:
                    code = c.exit_code()
                    if code is not None and not (c.name.startswith("companion-") and code == 0):
                        return f"{c.name} exited with code {code}: {c.log_tail()}"
                return None

            def show(progress: Progress) -> None:
                line.update(progress, _load_text(progress))

            result = MissionRunner(mission, TeamBus(session, team), on_progress=show,
                                   check=children_alive).run()
        # after land or abort the companions land and exit by themselves; give them the time
        companions = [c for c in group.children if c.name.startswith("companion-")]
        deadline = time.monotonic() + opts.landing_wait_s
        while time.monotonic() < deadline and any(c.exit_code() is None for c in companions):
            time.sleep(0.1)
    codes = {c.name: c.popen.returncode for c in group.children}
    summary = _write_summary(run_dir, mission, result, codes, result.reason, opts)
    verdict = "success" if summary["success"] else "FAILED"
    out(f"demo: {verdict}: {result.reason}")
    for name, crit in summary["criteria"].items():
        out(f"demo:   {'ok  ' if crit['ok'] else 'FAIL'} {name}: {crit['detail']}")
    return (0 if summary["success"] else 1), run_dir


def _missing_parts() -> str:
    needed = {"coop_fc.cli.companion": "the companion process (`coop-fc companion`)",
              "coop_fc.cli.sitl": "the SITL process (`coop-fc sitl`)"}
    gone = [what for module, what in needed.items() if importlib.util.find_spec(module) is None]
    return ", ".join(gone) + " not in this build" if gone else ""


def _load_text(progress: Progress) -> str:
    for state in progress.states.values():
        if state.load_position_enu_m is not None:
            x, y, z = state.load_position_enu_m
            return f" | load ({x:.2f}, {y:.2f}, {z:.2f}) m"
    return ""


def _write_summary(run_dir: Path, mission: Mission, result: MissionResult | None,
                   exit_codes: dict[str, int], reason: str, opts: DemoOptions) -> dict[str, Any]:
    criteria: dict[str, dict[str, Any]] = {
        "mission_complete": {"ok": bool(result and result.success), "detail": reason},
        "no_command_rejected": {
            "ok": result is not None and not result.rejections,
            "detail": "; ".join(e.reason for e in result.rejections) if result else "not flown"},
        "children_stopped_cleanly": {
            "ok": bool(exit_codes) and all(c in (0, -2, 130) for c in exit_codes.values()),
            "detail": ", ".join(f"{k}: {v}" for k, v in exit_codes.items()) or "none started"},
    }
    criteria["load_delivered"] = _delivery(run_dir, mission, opts)
    summary = {
        "success": all(c["ok"] for c in criteria.values()),
        "reason": reason,
        "mission": mission.name,
        "scenario": opts.scenario,
        "steps_done": result.steps_done if result else 0,
        "duration_s": round(result.duration_s, 2) if result else 0.0,
        "criteria": criteria,
    }
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def _delivery(run_dir: Path, mission: Mission, opts: DemoOptions) -> dict[str, Any]:
    """The load's final position (SITL ground truth): on the floor at the delivery point."""
    targets = [s.target_enu_m for s in mission.steps if s.action == "goto" and s.target_enu_m]
    truth = run_dir / "sitl" / TRUTH_FILE
    if not targets:
        return {"ok": False, "detail": "the mission has no goto target to deliver to"}
    if not truth.is_file():
        return {"ok": False, "detail": f"no ground truth at {truth}"}
    from coop_fc.flightlog.reader import open_log

    samples = open_log(truth).payloads(TRUTH_TOPIC)
    if not samples:
        return {"ok": False, "detail": "the ground truth log is empty"}
    load_track = [tuple(s["load"]["position_enu_m"]) for s in samples]
    _write_figure(run_dir, load_track, targets)
    final = load_track[-1]
    gx, gy = opts.load_target_xy_m
    error_m = norm(sub((final[0], final[1], 0.0), (gx, gy, 0.0)))
    tol = opts.delivery_tolerance_m
    return {"ok": error_m <= tol and final[2] < 0.2,
            "detail": f"load rests at ({final[0]:.2f}, {final[1]:.2f}, {final[2]:.2f}) m, "
                      f"{error_m:.2f} m from the delivery point ({gx}, {gy}) (tolerance {tol})"}


def _write_figure(run_dir: Path, track: list[Any], targets: list[Any]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 5))
    ax.plot([p[0] for p in track], [p[1] for p in track], label="load (ground truth)")
    ax.plot([t[0] for t in targets], [t[1] for t in targets], "x", label="leader targets")
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend()
    fig.savefig(run_dir / "load_track.png", dpi=120)
    plt.close(fig)

"""`coop-fc demo`: a transport mission (the thesis' by default), end to end, on one machine.

Starts the SITL process (emulated PX4s over MAVLink/UDP, emulated Motive over NatNet), one
companion process per agent of the mission (from `configs/companions/<team>-<agent>.toml`, the
team's configs found by `companion_configs`), and flies the mission from this process over the
embedded Zenoh bus (peer mode on loopback). Progress (mission phase, load position, errors) is
shown while it flies. The run folder gets every process's log, the SITL ground truth, the
chapter-5 figures (`figures/`, from the companions' flight logs and the truth log), a figure of the
load's track and `summary.json` with a top-level `success` and the criteria behind it: the
mission's own (complete, nothing rejected, children stopped, load delivered) and the scenario's
flight-quality criteria judged on the ground truth by `sitl.outcome.flight_criteria`, the same rules
as `coop-fc sim`. Every child is stopped on success, failure, Ctrl-C, SIGINT and SIGTERM.
"""

from __future__ import annotations

import importlib.util
import json
import math
import random
import socket
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from coop_fc.app.config import load_config
from coop_fc.bus.keys import check_chunk
from coop_fc.bus.session import BusSettings, open_session
from coop_fc.bus.team_bus import TeamBus
from coop_fc.bus.text import point
from coop_fc.core.objective_catalogue import ObjectiveSpec
from coop_fc.extras import needs
from coop_fc.flightlog.output import output_folder
from coop_fc.ops.mission import Mission, load_mission
from coop_fc.ops.process_group import COOP_FC, Child, ProcessGroup
from coop_fc.ops.progress_line import ProgressLine
from coop_fc.ops.runner import MissionResult, MissionRunner, Progress, stop_signals_interrupt
from coop_fc.typed_config import PROJECT_DIR, ConfigError, KeyedValueError, shipped_name

REPO_CONFIGS = PROJECT_DIR / "configs"
DEFAULT_MISSION = REPO_CONFIGS / "missions" / "thesis_transport.toml"
TRUTH_FILE = "sitl-truth.mcap"
# The companion configs' suffix per autopilot: configs/companions/<prefix>-<agent><suffix>.toml.
FLAVOUR_SUFFIX = {"px4": "", "ardupilot": "-ardupilot"}
DEFAULT_COMPANIONS = "thesis"  # the prefix preferred when it has a config for every agent
EPHEMERAL_PORTS_FROM = 32768  # Linux's default ip_local_port_range starts here


@dataclass(frozen=True)
class DemoOptions:
    """What to fly and where to write it. `companion_args` is the companion command line per
    agent; `{agent}`, `{index}`, `{team}`, `{scenario}`, `{configs}`, `{run_dir}`, the run's
    own ports `{mavlink_port}` (the agent's vehicle's) and `{natnet_port}`, `{flavour}` (the
    suffix of the companion configs for the autopilot the scenario gives the agent's vehicle:
    "" for PX4, "-ardupilot" for ArduCopter) and `{companion_config}` (the agent's companion
    config, `companion_configs`) are filled. `companions` is the configs' prefix (a name in
    configs/companions/ or a path prefix); "" picks it (`companion_configs`)."""

    scenario: str = "thesis-experiment"
    mission: Path = DEFAULT_MISSION
    out_root: Path = Path("runs")
    team: str = ""
    companions: str = ""
    delivery_tolerance_m: float = 0.3  # final rest of the load vs the scenario's target
    landing_wait_s: float = 60.0  # how long companions may take to land and exit after the end
    companion_args: tuple[str, ...] = (
        "companion", "--config", "{companion_config}",
        "--set", 'bus.team="{team}"', "--log-file", "{run_dir}/flight-logs/{agent}.mcap",
        "--set", 'link.url="udpin:127.0.0.1:{mavlink_port}"',
        "--set", "mocap.command_port={natnet_port}")


@dataclass(frozen=True)
class DemoPorts:
    """The run's own UDP ports, free when chosen, so that a demo flies beside another SITL
    session (the PX4 SITL ports of a manual one, another demo): vehicle i's companion listens
    on `mavlink_base + i`, the SITL's GCS link sends to `gcs`, its NatNet server listens on
    `natnet`; the SITL binds its own ports wherever the system puts them."""

    mavlink_base: int
    gcs: int
    natnet: int

    def sitl_args(self) -> list[str]:
        return ["--bind-ports", "any", "--mavlink-base-port", str(self.mavlink_base),
                "--gcs-port", str(self.gcs), "--natnet-port", str(self.natnet)]


def free_ports(vehicles: int, rng: random.Random | None = None) -> DemoPorts:
    """A run of `vehicles` consecutive free UDP ports on loopback, and two more, below Linux's
    ephemeral range (32768 up), where the sockets bound to port 0 meanwhile (the SITL's, with
    `--bind-ports any`) cannot take them."""
    rng = rng or random.Random()
    for _ in range(100):
        base = rng.randrange(20000, EPHEMERAL_PORTS_FROM - vehicles - 2)
        ports = range(base, base + vehicles + 2)
        if all(_udp_free(p) for p in ports):
            return DemoPorts(base, base + vehicles, base + vehicles + 1)
    raise OSError("no run of free UDP ports on 127.0.0.1 for the demo")


def _udp_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def run_demo(opts: DemoOptions, out: Callable[[str], None] = print) -> tuple[int, Path]:
    """Fly the demo; return (exit code, run folder). 0 only when every criterion holds. A bad
    mission, scenario or team name is a ConfigError before anything starts."""
    from sitl.scenario import load_scenario

    # the shipped default named from the project's folder, a file given as typed
    mission_name = (shipped_name(opts.mission) if opts.mission == DEFAULT_MISSION
                    else str(opts.mission))
    mission = load_mission(opts.mission, name=mission_name)
    scenario = load_scenario(opts.scenario).scenario
    scenario_vehicles = scenario.vehicles
    vehicles = [v.name for v in scenario_vehicles]
    autopilots = {v.name: v.autopilot for v in scenario_vehicles}
    unserved = [a for a in mission.agents if a not in vehicles]
    if unserved:
        raise ConfigError(mission_name, "agents", (
            f"{', '.join(unserved)}: not a vehicle of scenario {opts.scenario!r} "
            f"(its vehicles: {', '.join(vehicles)})"))
    team = opts.team or f"demo-{int(time.time())}"
    try:
        check_chunk("team", team)
    except KeyedValueError as e:
        raise ConfigError("--team", "", e.reason) from None
    configs = companion_configs(opts, mission, autopilots, scenario.controller.objective)
    run_dir = opts.out_root / f"demo-{time.strftime('%Y%m%d-%H%M%S')}"
    output_folder(run_dir)  # a file where it would be: refused before anything starts
    out(f"demo: run folder {run_dir}")
    missing = _missing_parts()
    if missing:
        reason = f"cannot fly the demo: {missing}"
        _write_summary(run_dir, mission, None, [], reason, opts)
        out(f"demo: FAILED: {reason}")
        return 1, run_dir
    result: MissionResult | None = None
    step_start_us: dict[int, int] = {}  # wall-clock µs (the logs' time base) each step began
    ports = free_ports(len(vehicles))
    out(f"demo: ports: MAVLink {ports.mavlink_base}..{ports.mavlink_base + len(vehicles) - 1}, "
        f"GCS {ports.gcs}, NatNet {ports.natnet}")
    with stop_signals_interrupt(), ProcessGroup(run_dir / "logs") as group:
        group.start("sitl", [*COOP_FC, "sitl", opts.scenario, "--out", str(run_dir / "sitl"),
                             *ports.sitl_args()])
        for index, agent in enumerate(mission.agents):
            fill = {"agent": agent, "index": str(index), "team": team, "scenario": opts.scenario,
                    "configs": str(REPO_CONFIGS), "run_dir": str(run_dir),
                    "mavlink_port": str(ports.mavlink_base + vehicles.index(agent)),
                    "natnet_port": str(ports.natnet), "flavour": FLAVOUR_SUFFIX[autopilots[agent]],
                    "companion_config": str(configs[agent])}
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
                step_start_us.setdefault(progress.step_index, time.time_ns() // 1000)
                line.update(progress, _load_text(progress))

            result = MissionRunner(mission, TeamBus(session, team), on_progress=show,
                                   check=children_alive).run()
            step_start_us.setdefault(len(mission.steps), time.time_ns() // 1000)
        # after land or abort the companions land and exit by themselves; give them the time
        companions = [c for c in group.children if c.name.startswith("companion-")]
        deadline = time.monotonic() + opts.landing_wait_s
        while time.monotonic() < deadline and any(c.exit_code() is None for c in companions):
            time.sleep(0.1)
    summary = _write_summary(run_dir, mission, result, group.children, result.reason, opts,
                             _cruise_window_us(mission, step_start_us))
    verdict = "success" if summary["success"] else "FAILED"
    out(f"demo: {verdict}: {result.reason}")
    from sitl.outcome import criterion_text

    for name, crit in summary["criteria"].items():
        out(f"demo:   {'ok  ' if crit['ok'] else 'FAIL'} {name}: {criterion_text(crit)}")
    return (0 if summary["success"] else 1), run_dir


def companion_configs(opts: DemoOptions, mission: Mission, autopilots: Mapping[str, str],
                      objective: ObjectiveSpec) -> dict[str, Path]:
    """The companion config of each mission agent: `<prefix>-<agent><flavour>.toml`, the
    flavour that of the autopilot the scenario gives the agent's vehicle. The prefix is
    `opts.companions` (a name in configs/companions/, or a path prefix when it holds a `/`);
    unset, it is `thesis` when configs/companions/ has a config for every agent, else the one
    prefix there that has. A missing file, a config of another vehicle or autopilot, one whose
    objective differs from the scenario's `objective` where the demo's criteria judge it, or a
    choice the files do not make is a ConfigError naming the file and the fix, before
    anything starts."""
    folder = REPO_CONFIGS / "companions"
    names = {a: f"-{a}{FLAVOUR_SUFFIX[autopilots[a]]}.toml" for a in mission.agents}
    # the prefixes of configs/companions/ with a config for every agent
    found = [{p.name.removesuffix(end) for p in folder.glob(f"*{end}")} for end in names.values()]
    covering = sorted(set.intersection(*found)) if found else []
    hint = (f"--companions {' or '.join(covering)} has a config for each of them"
            if covering else "add the missing files, or name their prefix with --companions PREFIX")
    if opts.companions:
        prefix = opts.companions if "/" in opts.companions else str(folder / opts.companions)
    elif DEFAULT_COMPANIONS in covering or len(covering) == 1:
        prefix = str(folder / (DEFAULT_COMPANIONS if DEFAULT_COMPANIONS in covering
                               else covering[0]))
    elif covering:
        raise ConfigError("--companions", "", (
            f"configs/companions/ has configs for every agent of mission {mission.name!r} "
            f"({', '.join(mission.agents)}) under several prefixes: {', '.join(covering)}; "
            "name one with --companions PREFIX"))
    else:
        prefix = str(folder / DEFAULT_COMPANIONS)
    paths = {a: Path(prefix + end) for a, end in names.items()}
    # a shipped config named from the project's folder, one under a prefix given as typed
    shown = {a: str(p) if "/" in opts.companions else shipped_name(p) for a, p in paths.items()}
    missing = [a for a, p in paths.items() if not p.is_file()]
    if missing:
        chosen = (f"--companions {opts.companions}" if opts.companions
                  else f"the default prefix {DEFAULT_COMPANIONS!r}")
        raise ConfigError(shown[missing[0]], "", (
            f"no such companion config for agent {missing[0]!r} of mission {mission.name!r} "
            f"(the demo starts each agent's companion from PREFIX-<agent>.toml, "
            f"PREFIX-<agent>-ardupilot.toml on ArduCopter; {chosen} has none for "
            f"{', '.join(missing)}); {hint}"))
    for agent, path in paths.items():
        cfg = load_config(path, name=shown[agent])
        if cfg.vehicle.id != agent:
            raise ConfigError(shown[agent], "vehicle.id", (
                f"{cfg.vehicle.id!r} is not the agent {agent!r} this config is started for; "
                f"{hint}"))
        if cfg.link.autopilot != autopilots[agent]:
            raise ConfigError(shown[agent], "link.autopilot", (
                f"{cfg.link.autopilot!r}, but the scenario puts {agent!r} on "
                f"{autopilots[agent]!r}"))
        if differs := _judged_difference(cfg.control.objective, objective):
            key, flown, judged = differs
            raise ConfigError(shown[agent], f"control.objective.{key}", (
                f"{flown!r}, but the scenario's controller.objective.{key} is {judged!r}: the "
                "demo judges the flight by the scenario's (its spacing or formation criteria)"))
    return paths


def _judged_difference(
    flown: ObjectiveSpec, judged: ObjectiveSpec
) -> tuple[str, object, object] | None:
    """The first objective setting the demo's criteria judge by (kind, leader, a
    `leader_follower`'s spacing, a `formation`'s offsets) that differs: (key, flown, judged)."""
    keys = ["kind", "leader"]
    if judged.kind == "leader_follower":
        keys.append("spacing_m")
    elif judged.kind == "formation":
        keys.append("offsets_enu_m")
    for key in keys:
        if getattr(flown, key) != getattr(judged, key):
            return key, getattr(flown, key), getattr(judged, key)
    return None


def _missing_parts() -> str:
    needed = {"coop_fc.cli.companion": "the companion process (`coop-fc companion`)",
              "coop_fc.cli.sitl": "the SITL process (`coop-fc sitl`)"}
    gone = [what for module, what in needed.items() if importlib.util.find_spec(module) is None]
    return ", ".join(gone) + " not in this build" if gone else ""


def _load_text(progress: Progress) -> str:
    for state in progress.states.values():
        if state.load_position_enu_m is not None:
            return f" | load {point(state.load_position_enu_m)} m"
    return ""


def _cruise_window_us(mission: Mission, step_start_us: dict[int, int]) -> tuple[int, int] | None:
    """The cruise on the logs' time base: from the first goto's start to the start of the step
    after the last goto (or the mission's end); None when the mission did not get that far."""
    gotos = [i for i, s in enumerate(mission.steps) if s.action == "goto"]
    if not gotos or gotos[0] not in step_start_us or gotos[-1] + 1 not in step_start_us:
        return None
    return step_start_us[gotos[0]], step_start_us[gotos[-1] + 1]


def _clean(child: Child) -> bool:
    """Exited by itself (0) or on the demo's SIGINT (-2, or 130 from the interrupt handler)."""
    return child.popen.returncode in (0, -2, 130)


def _exit_text(child: Child) -> str:
    """A child's exit code, with its last log lines when it did not stop cleanly."""
    text = f"{child.name}: {child.popen.returncode}"
    return text if _clean(child) else f"{text} ({child.log_tail(2)})"


def _write_summary(run_dir: Path, mission: Mission, result: MissionResult | None,
                   children: list[Child], reason: str, opts: DemoOptions,
                   cruise_us: tuple[int, int] | None = None) -> dict[str, Any]:
    criteria: dict[str, dict[str, Any]] = {
        "mission_complete": {"ok": bool(result and result.success), "detail": reason},
        "no_command_rejected": {
            "ok": result is not None and not result.rejections,
            "detail": ("; ".join(e.reason for e in result.rejections) or "every command accepted")
            if result else "not flown"},
        "children_stopped_cleanly": {
            "ok": bool(children) and all(_clean(c) for c in children),
            "detail": ", ".join(map(_exit_text, children)) or "none started"},
    }
    truth = run_dir / "sitl" / TRUTH_FILE
    if result is None:
        pass
    elif not truth.is_file():
        criteria["ground_truth"] = {"ok": False, "detail": f"no ground truth at {truth}"}
    else:
        criteria.update(_truth_criteria(truth, mission, opts, cruise_us))
        _write_figures(run_dir, truth, criteria)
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


def _truth_criteria(truth: Path, mission: Mission, opts: DemoOptions,
                    cruise_us: tuple[int, int] | None) -> dict[str, dict[str, Any]]:
    """The scenario's flight-quality criteria and the load's delivery, on the SITL's truth log."""
    import numpy as np

    from coop_fc.flightlog.reader import open_log
    from sitl.outcome import flight_criteria
    from sitl.scenario import load_scenario
    from sitl.truth_log import read_truth

    scenario = load_scenario(opts.scenario).scenario
    try:
        series = read_truth(open_log(truth))
    except ValueError as e:
        return {"ground_truth": {"ok": False, "detail": str(e)}}
    t_us = series.t_us
    a = series.arrays()
    targets = [s.target_enu_m for s in mission.steps if s.action == "goto" and s.target_enu_m]
    _write_load_track(truth.parent.parent, a["load_p"], targets)
    criteria = {"load_delivered": _delivery(a["load_p"][-1], scenario.success.load_target_xy_m,
                                            opts.delivery_tolerance_m)}
    cruise = (np.zeros(len(t_us), dtype=bool) if cruise_us is None
              else (t_us >= cruise_us[0]) & (t_us <= cruise_us[1]))
    if not cruise.any():
        criteria["cruise_flown"] = {"ok": False, "detail": "the mission did not fly its gotos"
                                    " to the end, so the cruise cannot be judged"}
        return criteria
    end = int(np.flatnonzero(cruise)[-1])
    dt_s = float(np.median(np.diff(t_us))) * 1e-6
    names = [v.name for v in scenario.vehicles]
    flight, _, _ = flight_criteria(scenario.success, scenario.controller.objective, names, a,
                                   end, cruise, dt_s)
    return {**criteria, **flight}


def _delivery(final: Any, target_xy_m: tuple[float, float], tol_m: float) -> dict[str, Any]:
    """The load's final position: on the floor at the delivery point."""
    gx, gy = target_xy_m
    error_m = float(math.hypot(final[0] - gx, final[1] - gy))
    return {"ok": bool(error_m <= tol_m and final[2] < 0.2),
            "detail": f"load rests at {point(final)} m, "
                      f"{error_m:.2f} m from the delivery point ({gx}, {gy}) (tolerance {tol_m})"}


def _write_figures(run_dir: Path, truth: Path, criteria: dict[str, dict[str, Any]]) -> None:
    """The chapter-5 figures of the companions' flight logs and the truth log into figures/;
    a plotting failure is a failed criterion, not a crash of the demo."""
    from coop_fc.flightlog.plot import plot_logs
    from coop_fc.flightlog.reader import open_log

    paths = [*sorted((run_dir / "flight-logs").glob("*.mcap")), truth]
    try:
        written = plot_logs([open_log(p) for p in paths], run_dir / "figures")
    except Exception as e:
        criteria["figures_written"] = {"ok": False, "detail": f"plotting failed: {e!r}"}
        return
    criteria["figures_written"] = {
        "ok": bool(written), "detail": f"{len(written)} figures in {run_dir / 'figures'}"}


def _write_load_track(run_dir: Path, track: Any, targets: list[Any]) -> None:
    """load_track.png: the load's ground-truth track seen from above, with the leader's targets
    (the chapter-5 figures do not show the load)."""
    with needs("plot"):
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 5))
    ax.plot(track[:, 0], track[:, 1], label="load (ground truth)")
    ax.plot([t[0] for t in targets], [t[1] for t in targets], "x", label="leader targets")
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend()
    fig.savefig(run_dir / "load_track.png", dpi=120)
    plt.close(fig)

"""How a lockstep run ends: a run cut off by its time limit is no success, and a long run's
truth log keeps every sample."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from coop_fc.cli import main as cli_main
from coop_fc.flightlog.reader import open_log
from sitl.lockstep import RunResult, Trace, run
from sitl.outcome import summarize
from sitl.scenario import load_scenario
from sitl.truth_log import read_truth, write_truth_log

UNFINISHED = ("mission.land=false",
              "mission.waypoints=[{position_enu_m=[1.0,-0.5,1.6],hold_s=1000.0}]")


def test_a_run_cut_off_in_the_transport_is_not_a_success() -> None:
    result = run(load_scenario("thesis-experiment", UNFINISHED), max_duration_s=12.0)
    summary = summarize(result)
    assert result.completed is False
    assert summary["criteria"]["mission_completed"] == {
        "value": False, "limit": True, "op": "==", "ok": False}
    assert summary["success"] is False


def test_a_run_cut_off_before_the_transport_is_judged_not_raised() -> None:
    result = run(load_scenario("thesis-experiment"), max_duration_s=2.0)
    summary = summarize(result)
    assert summary["success"] is False
    assert summary["criteria"]["mission_completed"]["ok"] is False


def test_a_finished_mission_reports_completed() -> None:
    loaded = load_scenario("thesis-experiment", ("mission.land=false", "mission.hover_s=0.0",
                                                 "mission.waypoints=[{position_enu_m="
                                                 "[0.0,-0.5,1.6],hold_s=0.5}]"))
    result = run(loaded, max_duration_s=60.0)
    assert result.completed is True
    assert summarize(result)["criteria"]["mission_completed"]["ok"] is True


def test_a_long_run_writes_every_sample_to_the_truth_log(tmp_path: Path) -> None:
    # 2 vehicles + load + cables: four records a sample, 20 000 samples (200 s at 100 Hz) is
    # beyond the writer's default queue of 50 000 records.
    short = run(load_scenario("thesis-experiment"), max_duration_s=0.05)
    tr = short.trace
    n = 20_000
    long_trace = Trace(tr.names)
    for name in ("phase", "vehicle_p", "vehicle_v", "vehicle_tilt_rad", "reference_p",
                 "load_p", "load_v", "load_q", "tension_n", "slack", "load_on_ground",
                 "dropped_terms", "thrust_sp"):
        setattr(long_trace, name, getattr(tr, name)[:1] * n)
    long_trace.t_s = [0.01 * k for k in range(n)]
    result = replace(short, trace=long_trace, duration_s=0.01 * n)
    assert isinstance(result, RunResult)
    path = write_truth_log(result, tmp_path / "truth.mcap")
    assert len(read_truth(open_log(path)).t_us) == n


def test_a_diverging_world_is_one_line_and_exit_1(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    # A 10 g bar on the default floor: the 1 ms step is far too long for its contact.
    argv = ["sim", "thesis-experiment", "--out", str(tmp_path), "--no-figures",
            "--set", "load.spec.mass_kg=0.01"]
    assert cli_main(argv) == 1
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines[-1].startswith("coop-fc sim: thesis-experiment: the simulation diverged: "
                                "non-finite state at t = ")
    assert "sim.step_s" in lines[-1] and not (tmp_path / "summary.json").exists()

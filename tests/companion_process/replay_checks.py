"""Checks of a companion's flight log through the log verbs: bit-exact replay, a changed gain,
`log info` and `log plot` (shared by the process tests that fly missions)."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from coop_fc.cli import main
from coop_fc.core import quat
from coop_fc.flightlog.info import format_summary, summarize
from coop_fc.flightlog.plot import _companion_series, align_logs
from coop_fc.flightlog.reader import open_log
from coop_fc.flightlog.replay import ParamChanges, replay_log
from tests.companion_process.harness import CompanionRun
from tests.flightlog.synthetic import shifted_copy


def assert_replays_bit_for_bit(run: CompanionRun) -> int:
    """Every setpoint the companion logged comes back bit for bit from `log replay`."""
    log = run.flight_log()
    result = replay_log(log)
    logged = log.payloads("/tick/outputs")
    assert result.ticks == len(logged) > 500, (result.ticks, len(logged))
    assert result.first_mismatch is None and result.matched == result.ticks, result.first_mismatch
    # The setpoints on the wire are those outputs: every sent flying tick has one.
    flying = [t for t in log.payloads("companion/tick") if t["control"] == "fly" and t["sent"]]
    assert len(flying) == len(logged)
    assert all(t["q_enu_flu"] == o["q_enu_flu"] and t["thrust"] == o["thrust_norm"]
               for t, o in zip(flying, logged, strict=True))
    return result.ticks


def assert_changed_damping_limit_shows_at_first_affected_tick(run: CompanionRun) -> None:
    """Half the largest damping force flown as the new limit: replay differs first exactly at
    the first tick whose logged damping exceeded it, and the replayed damping there is clamped."""
    log = run.flight_log()
    (params,) = log.payloads("/agent/params")[:1]
    assert params["force_law"]["saturation"] == "norm"
    outs = log.payloads("/tick/outputs")
    norms = [math.sqrt(sum(c * c for c in o["damping_n"])) for o in outs]
    new_limit = 0.5 * max(norms)
    expected = next(i for i, n in enumerate(norms) if n > new_limit)
    assert expected > 0
    result = replay_log(log, ParamChanges(overrides=(f"force_law.damping_limit_n={new_limit!r}",)))
    m = result.first_mismatch
    assert m is not None and m.tick == expected, (m, expected)
    assert m.field.startswith(("force_request_enu_n", "damping_n")), m
    replayed = result.replayed[expected]
    assert math.sqrt(sum(c * c for c in replayed.damping_n)) <= new_limit * (1 + 1e-12)
    assert "damping_saturation" in replayed.limits_active


def assert_changed_damping_gain_via_the_verb(run: CompanionRun, out_dir: Path, capsys) -> None:
    """`log replay --set force_law.damping_n_s_per_m=…` names the first tick with a non-zero
    velocity (where k v changes) and writes the comparison files."""
    log = run.flight_log()
    inputs = log.payloads("/tick/inputs")
    expected = next(i for i, x in enumerate(inputs) if any(c != 0.0 for c in x["velocity_enu_m_s"]))
    k = log.payloads("/agent/params")[0]["force_law"]["damping_n_s_per_m"]
    capsys.readouterr()
    code = main(["log", "replay", str(run.log_path), "--set",
                 f"force_law.damping_n_s_per_m={k + 1.0!r}", "--out", str(out_dir)])
    text = capsys.readouterr().out
    assert code == 0, text
    assert f"first changed command at tick {expected} " in text, (expected, text)
    assert (out_dir / "replay_comparison.csv").stat().st_size > 0
    assert (out_dir / "replay_comparison.png").stat().st_size > 0


def assert_info_and_plot(runs: list[CompanionRun], out_dir: Path) -> None:
    """`log info` reports the setpoint rate and the transitions; `log plot` draws both agents.
    The report's text is the verb's, `format_summary` of the summary (the verb prints it): the
    summary, read from the log's MAVLink traffic, is made once."""
    for run in runs:
        s = summarize(run.flight_log())
        assert s.vehicle_id == run.name.removeprefix("thesis-")
        assert s.setpoint_rate_hz is not None
        assert 90.0 < s.setpoint_rate_hz < 110.0  # control.rate_hz = 100
        states = [e.state for e in s.events if e.kind == "lifecycle"]
        assert "active" in states and "landed" in states
        thrust = next(x for x in s.signals if x.name == "out.thrust_norm")
        assert 0.0 <= thrust.minimum < thrust.maximum <= 1.0
        text = format_summary(s)
        assert "/tick/outputs" in text and "lifecycle -> active" in text
        # the emulated autopilot's SYS_STATUS: 90 % at the start (its battery drains only as
        # a scenario asks), of either backend's raw channel
        assert any(line.startswith("battery    90 % → ") for line in text.splitlines()), text
        assert_measured_attitude_follows_the_commanded(run)
    assert main(["log", "plot", *(str(r.log_path) for r in runs), "--out", str(out_dir)]) == 0
    names = {p.stem for p in out_dir.glob("*.png")}
    assert {"positions", "spacing", "altitudes", "speeds", "attitude", "angular_speed",
            "trajectory_3d", "force", "limits", "battery"} <= names


def assert_measured_attitude_follows_the_commanded(run: CompanionRun) -> None:
    """The attitude figure's is the autopilot's measured attitude (PX4's ATTITUDE_QUATERNION, of
    either backend's raw channel), in the world ENU: in flight it stays within a degree of the
    attitude commanded last before it, and its pitch goes the commanded way (a world frame
    mixed up shows as a yaw 90° off, a body frame as a pitch of the opposite sense)."""
    log = run.flight_log()
    series = _companion_series(log)
    assert series.rpy_label == "measured"
    assert series.rpy_rad is not None and series.rpy_t_us is not None
    t_out = np.array([r.log_time_us for r in log.topic_records("/tick/outputs")])
    commanded = np.array([quat.to_euler_zyx(tuple(o["q_enu_flu"]))
                          for o in log.payloads("/tick/outputs")])
    flying = (series.rpy_t_us > t_out[0]) & (series.rpy_t_us < t_out[-1])
    measured = series.rpy_rad[flying]
    before = commanded[np.searchsorted(t_out, series.rpy_t_us[flying]) - 1]
    off = measured - before
    off[:, 2] = np.angle(np.exp(1j * off[:, 2]))  # yaw difference wrapped to (-π, π]
    assert len(off) > 100
    assert np.median(np.abs(off), axis=0) == pytest.approx(0.0, abs=math.radians(1.0))
    assert np.corrcoef(measured[:, 1], before[:, 1])[0, 1] > 0.0


def assert_plot_aligns_a_log_on_a_clock_ahead(runs: list[CompanionRun], out_dir: Path,
                                              capsys) -> None:
    """The companions' logs on one clock (one computer's), the last copied as if its clock were
    a quarter second ahead and 400 ppm fast: `log plot` puts it back by the mocap frames both
    received, by that shift and drift more than the logs as written, and says so. The offset of
    the logs as written is the two receive paths' difference: under a millisecond on a quiet
    machine, a few on a loaded one (a companion reading mocap on its loop thread waits for its
    tick); their drift is none but what those delays' scatter makes of the line."""
    shift_us, stretch_ppm = 253_700, 400.0
    paths = [r.log_path for r in runs]
    shifted = shifted_copy(paths[-1], out_dir.with_name(f"{paths[-1].stem}-ahead.mcap"),
                           shift_us, stretch_ppm)
    as_written = align_logs([open_log(p) for p in paths])
    assert as_written is not None
    written = as_written[-1].clock
    # 12 s and more of flight: the drift is estimated
    assert written is not None and written.drift_ppm is not None, as_written[-1].text
    assert abs(written.offset_us) < 10_000 and abs(written.drift_ppm) < 250.0, as_written[-1].text
    capsys.readouterr()
    assert main(["log", "plot", *map(str, paths[:-1]), str(shifted), "--out", str(out_dir)]) == 0
    said = capsys.readouterr().err.splitlines()
    line = next(ln for ln in said if ln.startswith(f"coop-fc log plot: {shifted}: "))
    m = re.fullmatch(rf"coop-fc log plot: {re.escape(str(shifted))}: clock offset \+([0-9.]+) "
                     rf"ms, drift ([+−][0-9.]+) ppm against {re.escape(str(paths[0]))} "
                     r"\(([0-9]+) shared mocap frames, spread ([0-9.]+) ms\): aligned", line)
    assert m is not None, said
    offset_ms, drift_ppm = float(m[1]), float(m[2].replace("−", "-"))
    shared, spread_ms = int(m[3]), float(m[4])
    # every stamp t of the copy later by shift + stretch · (t − the log's anchor): the offset
    # (at the middle of the shared frames) and the drift move by that, within what the copy's
    # stretch does to each span's median (µs) and the line's rounding
    anchor_us = int(open_log(paths[-1]).header["anchor_wall_us"])
    expected_us = (written.offset_us + shift_us
                   + stretch_ppm * 1e-6 * (written.at_us + written.offset_us - anchor_us))
    assert offset_ms == pytest.approx(expected_us * 1e-3, abs=0.05), line
    assert drift_ppm == pytest.approx(written.drift_ppm + stretch_ppm, abs=10.0), line
    # a loaded machine's late ticks skip frames, each companion its own
    assert shared > 500 and spread_ms < 10.0, line
    aligned = align_logs([*(open_log(p) for p in paths[:-1]), open_log(shifted)])
    assert aligned is not None  # what the figures took off the copy's stamps
    copy = aligned[-1].clock
    assert copy is not None and copy.at_us == written.at_us, aligned[-1].text
    assert copy.offset_us == pytest.approx(expected_us, abs=50.0), aligned[-1].text
    assert not any("do not overlap" in ln for ln in said), said

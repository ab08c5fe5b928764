"""Thrust-model calibration from a flight log, against the SITL's vehicle of known thrust: the
thesis leader flown alone with a `vehicle.thrust_model` that overstates its motors hovers low,
and `coop-fc log info` on its log names the max thrust its hover fits (real SITL process)."""

from __future__ import annotations

import re
import signal
import time

import pytest

from coop_fc.cli import main
from sitl.scenario import load_scenario
from tests.companion_process.harness import kill_all, start_companion
from tests.netutil import unique_team
from tests.sitl_process.conftest import start_sitl

pytestmark = [pytest.mark.process, pytest.mark.slow]

WRONG_MAX_THRUST_N = 33.0


def test_log_info_says_the_max_thrust_a_hover_with_a_wrong_model_fits(tmp_path, capsys):
    loaded = load_scenario("thesis-experiment")
    true_max_n = loaded.vehicle_specs[0].max_thrust_n  # the leader's motors, 29.44 N
    sitl = start_sitl(tmp_path)
    # The model's 12 % too much leaves the leader 0.5 m under its reference, where the objective
    # makes up for it: within a take-off tolerance that wide, the take-off ends (its stall shows
    # in docs/companion.md) and the active phase hovers.
    leader = start_companion(
        tmp_path, "thesis-leader.toml", api_port=sitl.api_base, natnet_port=sitl.natnet_port,
        team=unique_team("thrustfit"),
        extra=("--set", "team.teammates=[]",
               "--set", f"vehicle.thrust_model.max_thrust_n={WRONG_MAX_THRUST_N}",
               "--set", "mission.takeoff_tolerance_m=0.6"))
    try:
        leader.wait_for("takeoff → active", 60.0)
        time.sleep(8.0)
        leader.proc.send_signal(signal.SIGTERM)
        assert leader.wait_exit(40.0) == 0, leader.output()
    finally:
        kill_all(leader)
        sitl.stop()
    capsys.readouterr()
    assert main(["log", "info", str(leader.log_path)]) == 0
    (line,) = (ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("hover "))
    found = re.fullmatch(
        r"hover      (0\.\d\d) of full thrust over (\d+\.\d) s of steady hover holding \(m \+ w\) "
        r"g = (\d+\.\d\d) N, the model's hover (0\.\d\d) \(vehicle\.thrust_model\.max_thrust_n "
        rf"{WRONG_MAX_THRUST_N:g} N\); the hover fits max_thrust_n ≈ (\d+\.\d) N", line)
    assert found is not None, line
    thrust, seconds, _, model_hover, fitted = map(float, found.groups())
    assert seconds >= 4.0, line
    assert thrust > model_hover  # it took more thrust than the model said
    assert fitted == pytest.approx(true_max_n, rel=0.03), (line, true_max_n)

"""Replay: bit-exact reproduction of logged setpoints, the first tick a changed gain affects, and
real single-vehicle flights replayed against independently computed commands."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import pytest

from coop_fc.cli import main
from coop_fc.core import quat
from coop_fc.flightlog.reader import open_log
from coop_fc.flightlog.replay import (
    ParamChanges,
    ParamsRecord,
    ReplayError,
    ReplayResult,
    change_report,
    first_difference,
    load_import_settings,
    replay_log,
)
from coop_fc.typed_config import ConfigError
from tests.flightlog.flights import circle_flight, write_tlog, write_ulog
from tests.flightlog.synthetic import write_agent_log


@pytest.fixture(scope="module")
def follower_log(tmp_path_factory):
    return write_agent_log(tmp_path_factory.mktemp("logs") / "follower.mcap", "follower")


def test_unchanged_replay_reproduces_every_setpoint_bit_for_bit(follower_log):
    result = replay_log(open_log(follower_log))
    assert result.ticks == 400 and result.matched == 400 and result.identical


def test_replay_follows_a_gain_change_logged_mid_flight(tmp_path):
    path = write_agent_log(tmp_path / "l.mcap", "leader", duration_s=2.0, gain_change_at_s=1.0)
    assert replay_log(open_log(path)).identical


def test_changed_damping_differs_first_at_the_first_moving_tick(follower_log):
    # Tick 0 has zero velocity, so damping has no effect there; tick 1 is the first that moves.
    result = replay_log(open_log(follower_log),
                        ParamChanges(overrides=("force_law.damping_n_s_per_m=3.0",)))
    m = result.first_mismatch
    assert m is not None and m.tick == 1 and m.time_s == 0.01
    assert m.field == "force_request_enu_n[0]"
    # Independent check: the damping force on x changes by Δk · v_x (no saturation here).
    inputs = open_log(follower_log).payloads("/tick/inputs")[1]
    assert m.logged - m.replayed == pytest.approx((3.0 - 2.7) * inputs["velocity_enu_m_s"][0])


def test_changed_term_gain_by_list_index(follower_log):
    terms = open_log(follower_log).payloads("/agent/params")[0]["terms"]
    i = next(k for k, t in enumerate(terms) if t["type"].endswith(":AltitudeHold"))
    result = replay_log(open_log(follower_log),
                        ParamChanges(overrides=(f"terms[{i}].value.gain_n_per_m=5.0",)))
    assert result.first_mismatch is not None and result.first_mismatch.tick == 0
    # The index syntax of every other --set; a dotted index points at it.
    with pytest.raises(ReplayError, match=rf"'terms' is not a table \(an array: index it, "
                                          rf"e.g. terms\[{i}\]\)"):
        replay_log(open_log(follower_log),
                   ParamChanges(overrides=(f"terms.{i}.value.gain_n_per_m=5.0",)))


def test_cli_replay_refuses_an_index_out_of_range_as_a_missing_field(follower_log, capsys):
    """Both name the key the same way: `--set KEY: why`, after the verb."""
    params = open_log(follower_log).payloads("/agent/params")[0]
    n = len(params["terms"])
    code = main(["log", "replay", str(follower_log), "--set", f"terms[{n}].value.gain_n_per_m=1"])
    assert code == 2
    last = f"[0] to [{n - 1}]" if n > 1 else "[0]"
    assert capsys.readouterr() == ("",
        f"coop-fc log replay: --set terms[{n}].value.gain_n_per_m: index [{n}] out of range: "
        f"'terms' has {n} entr{'ies' if n > 1 else 'y'}, {last}\n")
    assert main(["log", "replay", str(follower_log), "--set", "force_law.dampign=1"]) == 2
    assert capsys.readouterr() == ("",
        "coop-fc log replay: --set force_law.dampign: no field 'dampign' (fields: "
        f"{', '.join(sorted(params['force_law']))})\n")
    assert main(["log", "replay", str(follower_log), "--set", "force_law.damping_n_s_perm=1"]) == 2
    assert capsys.readouterr().err.endswith(
        "); did you mean 'damping_n_s_per_m'?\n")
    assert main(["log", "replay", str(follower_log), "--set", "terms[x]=1"]) == 2
    assert capsys.readouterr() == (
        "", "coop-fc log replay: --set terms[x]: index [x] of 'terms' is not an integer\n")


def test_cli_replay_refuses_a_key_set_twice_however_written(tmp_path, follower_log, capsys):
    """The last one winning would replay a value the user may not have meant."""
    code = main(["log", "replay", str(follower_log), "--set", "terms[0].value.gain_n_per_m=3",
                 "--set", "terms[+0].value.gain_n_per_m=4", "--out", str(tmp_path / "out")])
    assert code == 2
    assert capsys.readouterr() == ("", "coop-fc log replay: --set terms[+0].value.gain_n_per_m: "
                                   "given twice (terms[0].value.gain_n_per_m=3, then "
                                   "terms[+0].value.gain_n_per_m=4): give each key once\n")
    assert not (tmp_path / "out").exists()
    _, _, code = _replay_flight(tmp_path, ".tlog", 5, "--set", "force_law.mass_kg=2",
                                "--set", "force_law.mass_kg=3")
    assert code == 2
    assert "--set force_law.mass_kg: given twice" in capsys.readouterr().err


def test_bad_override_names_the_field(follower_log):
    with pytest.raises(ReplayError, match="no field 'dampign' \\(fields: damping_limit_n"):
        replay_log(open_log(follower_log), ParamChanges(overrides=("force_law.dampign=1",)))
    with pytest.raises(ReplayError, match="must be >= 0"):
        replay_log(open_log(follower_log),
                   ParamChanges(overrides=("force_law.damping_n_s_per_m=-1.0",)))


def test_first_difference_names_an_emptied_list_by_its_own_key():
    logged = {"thrust_norm": 0.5, "limits_active": [], "q": [1.0, -0.0]}
    assert first_difference(logged, {**logged, "limits_active": ["tilt"]}) == (
        "limits_active", "[]", "<absent>")
    assert first_difference({**logged, "limits_active": ["tilt"]}, logged) == (
        "limits_active[0]", "tilt", "<absent>")
    assert first_difference(logged, {**logged, "q": [1.0, 0.0]}) == ("q[1]", -0.0, 0.0)
    assert first_difference(logged, dict(logged)) == ("", None, None)


def test_tampered_log_reports_first_tick_and_field(tmp_path, follower_log):
    data = follower_log.read_bytes()
    # Re-write the log with one output changed: replay must point at it.
    from coop_fc.flightlog import codec
    from coop_fc.flightlog.writer import LogHeader, LogWriter

    log = open_log(follower_log)
    out = tmp_path / "tampered.mcap"
    with LogWriter(out, LogHeader("follower"), fsync=False) as w:
        chans = {}
        n_out = 0
        for r in log.records(order="write"):
            if r.topic not in chans:
                info = log.channels[r.topic]
                module, _, name = info.python_type.partition(":")
                cls = codec._resolve_tag(f"{module}:{name}")
                chans[r.topic] = (w.channel(r.topic, cls), cls)
            ch, cls = chans[r.topic]
            obj = codec.decode(cls, r.data)
            if r.topic == "/tick/outputs":
                if n_out == 123:
                    import dataclasses

                    obj = dataclasses.replace(obj, thrust_norm=math.nextafter(obj.thrust_norm, 2))
                n_out += 1
            ch.write(r.mono_us, obj)
    assert len(data) > 0
    result = replay_log(open_log(out))
    assert result.matched == 399
    assert result.first_mismatch is not None
    assert (result.first_mismatch.tick, result.first_mismatch.field) == (123, "thrust_norm")


def test_cli_replay_exit_codes_and_comparison(tmp_path, follower_log, capsys):
    assert main(["log", "replay", str(follower_log)]) == 0
    assert "all 400 ticks reproduced bit for bit" in capsys.readouterr().out
    out = tmp_path / "cmp"
    code = main(["log", "replay", str(follower_log), "--set",
                 "force_law.damping_n_s_per_m=3.0", "--out", str(out)])
    assert code == 0
    text = capsys.readouterr().out
    assert "first changed command at tick 1" in text
    assert (out / "replay_comparison.csv").stat().st_size > 0
    assert (out / "replay_comparison.png").stat().st_size > 0


@pytest.fixture(scope="module")
def landed_log(tmp_path_factory):
    """A leader flying its nominal params, the fail-safe ones in its mocap dropout (ticks
    250-279) and, from tick 350, the load share dropped as at touchdown."""
    path = tmp_path_factory.mktemp("logs") / "landed.mcap"
    return write_agent_log(path, "leader", failsafe_in_dropout=True, load_down_at_s=3.5)


def test_the_replay_says_what_each_change_did_to_each_logged_params_record(
    tmp_path, landed_log, capsys
):
    """Every record takes the change, the one the companion dropped the load share in too:
    the report shows it there, before the first changed command it explains."""
    assert replay_log(open_log(landed_log)).identical
    out = tmp_path / "cmp"
    code = main(["log", "replay", str(landed_log), "--set", "force_law.load_share_kg=0.435",
                 "--out", str(out)])
    assert code == 0
    assert capsys.readouterr().out.splitlines()[2:] == [
        "--set force_law.load_share_kg: 0.435 → 0.435 (unchanged) in record 1 (320 ticks: "
        "0–249, 280–349); 0.435 → 0.435 (unchanged) in record 2 (ticks 250–279); 0.0 → 0.435 in "
        "record 3 (ticks 350–399)",
        f"{landed_log}: 400 ticks replayed with changed parameters; first changed command at "
        "tick 350 (t = 3.5 s) in force_request_enu_n[2]",
    ]
    from PIL import Image, PngImagePlugin

    with Image.open(out / "replay_comparison.png") as figure:  # its title, as the file says it
        assert isinstance(figure, PngImagePlugin.PngImageFile)
        assert figure.text["Description"] == "--set force_law.load_share_kg = 0.435"


def test_the_report_names_a_config_files_changes_and_leaves_a_key_set_again_to_the_set(
    tmp_path, landed_log, capsys
):
    config = tmp_path / "gains.toml"
    config.write_text("[force_law]\ndamping_n_s_per_m = 3.0\nload_share_kg = 0.2\n")
    assert main(["log", "replay", str(landed_log), "--config", str(config),
                 "--set", "force_law.load_share_kg=0.3", "--out", str(tmp_path / "cmp")]) == 0
    assert capsys.readouterr().out.splitlines()[2:4] == [
        f"{config}: force_law.damping_n_s_per_m: 2.7 → 3.0 in record 1 (320 ticks: 0–249, "
        "280–349); 2.7 → 3.0 in record 2 (ticks 250–279); 2.7 → 3.0 in record 3 (ticks 350–399)",
        "--set force_law.load_share_kg: 0.435 → 0.3 in record 1 (320 ticks: 0–249, 280–349); "
        "0.435 → 0.3 in record 2 (ticks 250–279); 0.0 → 0.3 in record 3 (ticks 350–399)",
    ]


def test_the_report_counts_a_record_flown_in_many_stretches_and_one_never_flown():
    many = ParamsRecord(((0, 9), (12, 12), (20, 29), (40, 41), (50, 50)), ((2.7, 3.0),))
    result = ReplayResult("v", 51, 0, None, (), (), (), ("--set force_law.damping_n_s_per_m",),
                          (many, ParamsRecord((), ((5.4, 3.0),))))
    assert change_report(result) == [
        "--set force_law.damping_n_s_per_m: 2.7 → 3.0 in record 1 (24 ticks: 0–9, 12, 20–29, "
        "40–41, … (5 stretches)); 5.4 → 3.0 in record 2 (no ticks)"]


def test_replay_times_are_seconds_into_the_log_as_info_and_plot_count(tmp_path, capsys):
    # once the companion's monotonic clock (thousands of seconds since its host booted)
    log = write_agent_log(tmp_path / "f.mcap", "follower", tick_clock_s=6843.0)
    out = tmp_path / "cmp"
    assert main(["log", "replay", str(log), "--set", "force_law.damping_n_s_per_m=3.0",
                 "--out", str(out)]) == 0
    assert "first changed command at tick 1 (t = 0.01 s)" in capsys.readouterr().out
    rows = list(csv.DictReader((out / "replay_comparison.csv").open()))
    assert [float(r["time_s"]) for r in rows[:3]] == [0.0, 0.01, 0.02]


SETTINGS = """
pose_age_s = 0.0
[reference]
position_enu_m = [0.0, 0.0, 1.2]
yaw_rad = 0.0
[params]
agent = "solo"
max_own_pose_age_s = 0.1
zero_force_n = 0.001
[params.force_law]
mass_kg = 1.5
load_share_kg = 0.0
damping_n_s_per_m = 2.0
damping_limit_n = 100.0
saturation = "norm"
gravity_m_s2 = 9.81
[params.limits]
min_thrust_n = 1.0
max_thrust_n = 38.0
max_tilt_rad = 0.6
[params.thrust_model]
max_thrust_n = 40.0
quadratic_factor = 0.0
[[params.terms]]
type = "coop_fc.core.objectives:PositionHold"
value = { gain_n_per_m = 3.0 }
"""


def _replay_flight(tmp_path, suffix: str, n: int, *args: str) -> tuple[list, list[dict], int]:
    """A synthetic real flight of `n` samples as `suffix`, replayed by the verb with SETTINGS
    and `args`: the truth, the comparison rows and the exit code."""
    import csv

    truth = circle_flight(n=n)
    flight = tmp_path / f"flight{suffix}"
    (write_tlog if suffix == ".tlog" else write_ulog)(flight, truth)
    cfg = tmp_path / "solo.toml"
    cfg.write_text(SETTINGS)
    out = tmp_path / "out"
    code = main(["log", "replay", str(flight), "--config", str(cfg), "--out", str(out), *args])
    if code != 0:
        return truth, [], code
    return truth, list(csv.DictReader((out / "replay_comparison.csv").open())), code


def _hand_force(s, damping: float, gain: float) -> list[float]:
    """F = m g e_z − k_v v − k_p (p − p_ref), in ENU (NED: e, n, −d), m = 1.5 kg, p_ref 1.2 m up."""
    p = (s.p_ned_m[1], s.p_ned_m[0], -s.p_ned_m[2])
    v = (s.v_ned_m_s[1], s.v_ned_m_s[0], -s.v_ned_m_s[2])
    ref = (0.0, 0.0, 1.2)
    f = [-damping * v[i] - gain * (p[i] - ref[i]) for i in range(3)]
    f[2] += 1.5 * 9.81
    return f


@pytest.mark.parametrize("suffix", [".tlog", ".ulg"])
def test_real_flight_replay_commands_match_hand_computed_law(tmp_path, suffix, capsys):
    import json

    truth, rows, code = _replay_flight(tmp_path, suffix, 100)
    assert code == 0
    assert "replayed 100 samples" in capsys.readouterr().out
    assert len(rows) == 100
    for row, s in zip(rows, truth, strict=True):
        f = _hand_force(s, 2.0, 3.0)
        got = json.loads(row["force_enu_n:replayed"])
        assert got == pytest.approx(f, abs=1e-9)
        thrust = math.sqrt(sum(x * x for x in f))
        assert float(row["thrust_norm:replayed"]) == pytest.approx(thrust / 40.0, abs=1e-12)
        q = tuple(json.loads(row["q_enu_flu:replayed"]))
        body_z = quat.rotate(q, (0.0, 0.0, 1.0))
        assert body_z == pytest.approx([x / thrust for x in f], abs=1e-9)


@pytest.mark.parametrize("suffix", [".tlog", ".ulg"])
def test_real_flight_replay_applies_set_to_the_params(tmp_path, suffix, capsys):
    """`--set` changes the settings' [params] by the paths it takes for a coop-fc log: the
    damping and the term's gain replayed here are the overridden ones, not the file's."""
    import json

    changes = ("--set", "force_law.damping_n_s_per_m=0.5", "--set", "terms[0].value.gain_n_per_m=7")
    truth, rows, code = _replay_flight(tmp_path, suffix, 20, *changes)
    assert code == 0 and len(rows) == 20
    for row, s in zip(rows, truth, strict=True):
        f = _hand_force(s, 0.5, 7.0)
        assert json.loads(row["force_enu_n:replayed"]) == pytest.approx(f, abs=1e-9)
    from PIL import Image, PngImagePlugin

    # its figure names the settings and changes it was replayed with (once untitled)
    with Image.open(tmp_path / "out" / "replay_comparison.png") as figure:
        assert isinstance(figure, PngImagePlugin.PngImageFile)
        assert figure.text["Description"] == (
            f"{tmp_path / 'solo.toml'}; --set force_law.damping_n_s_per_m = 0.5; "
            "--set terms[0].value.gain_n_per_m = 7")
    capsys.readouterr()
    _, _, code = _replay_flight(tmp_path, suffix, 20, "--set", "force_law.dampin=0.5")
    assert code == 2
    assert capsys.readouterr().err.startswith(
        "coop-fc log replay: --set force_law.dampin: no field 'dampin' (fields: ")


def test_the_shipped_single_vehicle_settings_replay_a_tlog(tmp_path, capsys):
    # the example users start from: every field AgentParams needs is in it
    flight = tmp_path / "flight.tlog"
    write_tlog(flight, circle_flight(n=30))
    settings = Path(__file__).parents[2] / "configs" / "replay" / "single-vehicle.toml"
    code = main(["log", "replay", str(flight), "--config", str(settings),
                 "--out", str(tmp_path / "out")])
    assert code == 0, capsys.readouterr().err
    assert "replayed 30 samples" in capsys.readouterr().out


def test_real_flight_settings_name_a_refused_term_gain_by_its_key_in_the_file(tmp_path, capsys):
    """The settings' [params] write a term's gains under its `value`: a refusal names that key,
    whether the file or a --set gave the value."""
    flight = tmp_path / "f.tlog"
    write_tlog(flight, circle_flight(n=5))
    shipped = Path(__file__).parents[2] / "configs" / "replay" / "single-vehicle.toml"
    why = "params.terms[0].value.gain_n_per_m (PositionHold): must be positive and finite, got -2.0"
    assert main(["log", "replay", str(flight), "--config", str(shipped),
                 "--set", "terms[0].value.gain_n_per_m=-2.0"]) == 2
    assert capsys.readouterr().err == (
        f"coop-fc: configuration error: {shipped} (with --set): {why}\n")
    settings = tmp_path / "settings.toml"
    text = shipped.read_text()
    assert "value = { gain_n_per_m = 4.0 }" in text
    settings.write_text(text.replace("value = { gain_n_per_m = 4.0 }",
                                     "value = { gain_n_per_m = -2.0 }"))
    assert main(["log", "replay", str(flight), "--config", str(settings)]) == 2
    assert capsys.readouterr().err == f"coop-fc: configuration error: {settings}: {why}\n"


def test_real_flight_replay_needs_settings(tmp_path, capsys):
    flight = tmp_path / "f.ulg"
    write_ulog(flight, circle_flight(n=5))
    assert main(["log", "replay", str(flight)]) == 2
    assert "needs --config" in capsys.readouterr().err


def test_cli_replay_names_a_config_file_that_is_not_utf8(tmp_path, follower_log, capsys):
    config = tmp_path / "gains.toml"
    config.write_bytes(b"\xff\xfe")
    assert main(["log", "replay", str(follower_log), "--config", str(config)]) == 2
    assert capsys.readouterr().err == (
        f"coop-fc: configuration error: {config}: not UTF-8 text (byte 0: invalid start byte)\n")


def test_cli_replay_names_the_key_of_a_value_of_the_wrong_kind(tmp_path, follower_log, capsys):
    code = main(["log", "replay", str(follower_log), "--set", "force_law.damping_n_s_per_m=abc"])
    assert code == 2
    assert capsys.readouterr().err == (
        "coop-fc log replay: --set force_law.damping_n_s_per_m: expected a number, got 'abc'\n")
    config = tmp_path / "gains.toml"
    config.write_text('[force_law]\ndamping_n_s_per_m = "abc"\n')
    assert main(["log", "replay", str(follower_log), "--config", str(config)]) == 2
    assert "force_law.damping_n_s_per_m: expected a number, got 'abc'" in capsys.readouterr().err


@pytest.mark.parametrize(("override", "why"), [
    # the key as --set writes it, the term's kind beside it (once "terms[0].gain_n_per_m: must be
    # positive and finite, got -2.0 (AlignWith)")
    ("terms[0].value.gain_n_per_m=-2.0",
     "changed parameters are invalid: terms[0].value.gain_n_per_m (AlignWith): must be positive "
     "and finite, got -2.0"),
    ("force_law.damping_n_s_per_m=inf", "changed parameters are invalid: "
     "force_law.damping_n_s_per_m: must be >= 0 and finite, got inf"),
    ("force_law.mass_kg=inf",
     "changed parameters are invalid: force_law.mass_kg: must be positive and finite, got inf"),
    ("thrust_model.max_thrust_n=inf", "changed parameters are invalid: "
     "thrust_model.max_thrust_n: must be positive and finite, got inf"),
    ("zero_force_n=inf",
     "changed parameters are invalid: zero_force_n: must be positive and finite, got inf"),
    ("agent=3", "--set agent: expected a string, got 3"),
    ("terms[0].value.body=7", "--set terms[0].value.body: expected a string, got 7"),
])
def test_cli_replay_refuses_a_gain_or_name_the_companion_would_refuse(
    follower_log, capsys, override, why
):
    """A replay flies the changed law on logged inputs: a value no companion configuration
    could give is refused, naming the key, rather than replayed."""
    assert main(["log", "replay", str(follower_log), "--set", override]) == 2
    assert capsys.readouterr() == ("", f"coop-fc log replay: {why}\n")


def test_a_term_gain_changes_the_records_that_have_the_term_and_leaves_the_fail_safe_one(
    landed_log, capsys
):
    """The fail-safe law's params have no objective terms: a term's gain changes every record
    that has it, the fail-safe one stays as logged, and the report says so."""
    assert main(["log", "replay", str(landed_log), "--set",
                 "terms[0].value.gain_n_per_m=3.0"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[2] == (
        "--set terms[0].value.gain_n_per_m: 3.16 → 3.0 in record 1 (320 ticks: 0–249, 280–349); "
        "not in record 2 (ticks 250–279): left as logged; 3.16 → 3.0 in record 3 (ticks 350–399)"
    )


def test_a_term_no_record_has_is_refused_naming_the_key(landed_log, capsys):
    assert main(["log", "replay", str(landed_log), "--set",
                 "terms[5].value.gain_n_per_m=3.0"]) == 2
    assert capsys.readouterr().err == (
        "coop-fc log replay: --set terms[5].value.gain_n_per_m: index [5] out of range: 'terms' "
        "has 1 entry, [0]\n"
    )


def test_import_settings_refuse_a_misspelt_table_naming_the_one_meant(tmp_path):
    path = tmp_path / "solo.toml"
    path.write_text("[param]\nmass_kg = 1.5\n")
    with pytest.raises(ConfigError) as e:
        load_import_settings(path)
    assert str(e.value) == (f"{path}: param: unknown key (known: params, pose_age_s, reference); "
                            "did you mean 'params'?")


@pytest.mark.parametrize(("old", "new", "message"), [
    # once "params: AgentParams: missing field 'zero_force_n'": the field the record missed,
    # not the key written
    ("zero_force_n = 1e-6", "zero_force = 1e-6", "params.zero_force: unknown key (known: agent, "
     "force_law, limits, max_own_pose_age_s, terms, thrust_model, zero_force_n); did you mean "
     "'zero_force_n'?"),
    ("zero_force_n = 1e-6", "", "params.zero_force_n: missing required key"),
    # once keyed params
    ("yaw_rad = 0.0", "", "reference.yaw_rad: missing required key"),
    # once "could not convert string to float: 'soon'", naming no key
    ("pose_age_s = 0.0", 'pose_age_s = "soon"', "pose_age_s: expected a number, got 'soon'"),
])
def test_import_settings_refuse_a_key_in_any_table_naming_it_as_written(tmp_path, old, new,
                                                                         message):
    text = Path("configs/replay/single-vehicle.toml").read_text()
    assert old in text
    path = tmp_path / "solo.toml"
    path.write_text(text.replace(old, new, 1))
    with pytest.raises(ConfigError) as e:
        load_import_settings(path)
    assert str(e.value) == f"{path}: {message}"

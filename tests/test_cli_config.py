"""`coop-fc config show`: the effective configuration, overrides applied, errors as at start; and
the one line any verb prints for an output path it cannot make."""

from __future__ import annotations

import dataclasses
import json
import tomllib
from pathlib import Path

import pytest

from coop_fc.cli import main


def test_show_prints_defaults_and_overrides(capsys):
    code = main(["config", "show", "companion", "configs/companions/thesis-leader.toml",
                 "--set", "control.rate_hz=250.0"])
    assert code == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["control"]["rate_hz"] == 250.0
    assert shown["vehicle"]["id"] == "leader"
    # A value the file leaves to its default is shown too.
    assert shown["link"]["timesync_rate_hz"] == 2.0


def test_show_resolves_a_scenario_by_name_with_its_vehicle_types(capsys):
    assert main(["config", "show", "scenario", "thesis-experiment", "--set", "seed=7"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["scenario"]["seed"] == 7
    assert len(shown["vehicle_types"]) == len(shown["scenario"]["vehicles"])


def _toml(table: dict) -> str:
    """JSON data `config show` printed, as a TOML file: tables inline, a null (not set) left
    out."""
    def value(v):
        if isinstance(v, dict):
            return "{" + ", ".join(f"{json.dumps(k)} = {value(x)}" for k, x in v.items()
                                   if x is not None) + "}"
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return json.dumps(v)

    return "".join(f"{json.dumps(k)} = {value(v)}\n" for k, v in table.items() if v is not None)


def test_show_prints_a_reproduce_table_with_the_shipped_values_the_params_file_leaves(
        tmp_path, capsys):
    # once no kind for them: what `coop-fc reproduce cooperative --params` ran with was nowhere
    from sitl.thesis.params import CONFIG_DIR, load_params

    mine = tmp_path / "mine.toml"
    mine.write_text("[sim]\nt_final_s = 12.0\n")
    assert main(["config", "show", "reproduce", "cooperative", "--params", str(mine),
                 "--set", "load.mass_kg=0.9"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["sim"]["t_final_s"] == 12.0 and shown["load"]["mass_kg"] == 0.9
    shipped = tomllib.loads((CONFIG_DIR / "cooperative.toml").read_text())
    assert shown["gains"] == shipped["gains"]  # the file set none: the shipped table's
    # every value printed, read back by the loader, is the same table
    everything = tmp_path / "everything.toml"
    everything.write_text(_toml(shown))
    assert load_params("cooperative", everything) == load_params(
        "cooperative", mine, ("load.mass_kg=0.9",))


def test_a_bad_key_of_a_reproduce_params_file_is_refused_naming_it(tmp_path, capsys):
    mine = tmp_path / "mine.toml"
    mine.write_text("[sim]\nt_final = 12.0\n")
    assert main(["config", "show", "reproduce", "pvtol", "--params", str(mine)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"coop-fc: configuration error: {mine}: sim.t_final: unknown key "
                          "(known: ") and err.endswith("; did you mean 't_final_s'?\n")


def test_show_prints_the_replay_settings_with_their_defaults(tmp_path, capsys):
    # once no kind for them: the settings a .tlog/.ulg is replayed with could not be shown
    from coop_fc.flightlog.replay import ImportReplaySettings, load_import_settings

    shipped = Path("configs/replay/single-vehicle.toml")
    text = shipped.read_text()
    assert "\npose_age_s =" in text
    settings = tmp_path / "settings.toml"
    settings.write_text("\n".join(line for line in text.splitlines()
                                  if not line.startswith("pose_age_s")))
    assert main(["config", "show", "replay", str(settings),
                 "--set", "force_law.damping_n_s_per_m=3.0"]) == 0
    shown = json.loads(capsys.readouterr().out)
    default = next(f.default for f in dataclasses.fields(ImportReplaySettings)
                   if f.name == "pose_age_s")
    assert shown["pose_age_s"] == default  # the file did not set it
    assert shown["params"]["force_law"]["damping_n_s_per_m"] == 3.0
    assert shown["params"]["terms"][0]["type"] == "coop_fc.core.objectives:PositionHold"
    everything = tmp_path / "everything.toml"
    everything.write_text(_toml(shown))
    assert load_import_settings(everything) == load_import_settings(
        settings, ("force_law.damping_n_s_per_m=3.0",))


@pytest.mark.parametrize(("old", "new", "key", "meant"), [
    ("gain_n_per_m = 4.0", "gain_n_m = 4.0", "params.terms[0].value.gain_n_m", "gain_n_per_m"),
    ("mass_kg = 1.5", "mass = 1.5", "params.force_law.mass", "mass_kg"),
    ("yaw_rad = 0.0", "yaw = 0.0", "reference.yaw", "yaw_rad"),
])
def test_a_bad_key_of_the_replay_settings_is_refused_naming_it(tmp_path, capsys, old, new, key,
                                                               meant):
    # once "params: AgentParams: PositionHold: missing field 'gain_n_per_m'": the field the
    # record missed, not the key written, and a [reference] error named params
    text = Path("configs/replay/single-vehicle.toml").read_text()
    assert old in text
    settings = tmp_path / "settings.toml"
    settings.write_text(text.replace(old, new, 1))
    assert main(["config", "show", "replay", str(settings)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"coop-fc: configuration error: {settings}: {key}: unknown key "
                          "(known: ") and err.endswith(f"; did you mean {meant!r}?\n")
    assert main(["config", "show", "replay", "configs/replay/single-vehicle.toml",
                 "--set", "force_law.mass=2.0"]) == 2
    assert capsys.readouterr().err.startswith(
        "coop-fc: configuration error: configs/replay/single-vehicle.toml (with --set): --set "
        "force_law.mass: no field 'mass'")


def test_params_is_refused_for_a_kind_other_than_reproduce(capsys):
    assert main(["config", "show", "replay", "configs/replay/single-vehicle.toml",
                 "--params", "x.toml"]) == 2
    assert "--params is for reproduce" in capsys.readouterr().err


def test_bad_value_is_refused_with_file_key_and_reason(capsys):
    code = main(["config", "show", "companion", "configs/companions/thesis-leader.toml",
                 "--set", "control.rate_hz=5.0"])
    assert code == 2
    err = capsys.readouterr().err
    assert err == ("coop-fc: configuration error: configs/companions/thesis-leader.toml (with "
                   "--set): control.rate_hz: must be in 20..1000, got 5.0\n")


def test_a_controller_limit_the_core_refuses_stops_show_and_start_alike(capsys):
    for verb in (["config", "show", "companion"], ["companion", "--config"]):
        code = main([*verb, "configs/companions/thesis-leader.toml",
                     "--set", "control.max_tilt_rad=3.0"])
        assert code == 2
        assert capsys.readouterr().err == (
            "coop-fc: configuration error: configs/companions/thesis-leader.toml (with --set): "
            "control.max_tilt_rad: must be in (0, π/2), got 3.0\n")


@pytest.mark.parametrize("below", [False, True])
@pytest.mark.parametrize("given", ["--log-file", "log.folder"])
def test_a_file_where_the_flight_logs_folder_would_be_is_refused_naming_it(
        tmp_path, capsys, monkeypatch, given, below):
    # once "cannot write PATH: Not a directory" (below the file) or "File exists" (the file
    # itself where the folder would be): an OSError's words, the file in the way not named
    import coop_fc.cli.companion as cli

    for port in ("TeamLink", "NatNetSource", "make_link"):  # refused before any port opens
        monkeypatch.setattr(cli, port, lambda *_a, _port=port, **_k: pytest.fail(f"{_port}"))
    blocker = tmp_path / "a-file"
    blocker.write_text("mine")
    folder = blocker / "log" if below else blocker
    args = ["companion", "--config", "configs/companions/thesis-leader.toml",
            *(["--log-file", str(folder / "leader.mcap")] if given == "--log-file" else
              ["--set", f"log.folder={folder}"])]
    assert main(args) == 2
    give = "--log-file a path in a folder" if given == "--log-file" else "log.folder a folder"
    what = f"{blocker} is" if below else "it is"
    assert capsys.readouterr().err == (
        f"coop-fc: cannot write {folder}: {what} a file, not a folder (give {give}, or move the "
        "file away)\n")
    assert blocker.read_text() == "mine"


@pytest.mark.parametrize("below", [False, True])
def test_an_output_folder_that_is_a_file_is_refused_naming_it_before_any_run(tmp_path, capsys,
                                                                             below):
    # once "coop-fc: cannot write PATH: File exists" (or "Not a directory" below a file), and
    # reproduce all ran pvtol before it found the file where cooperative's folder would be
    file = tmp_path / "notes.txt"
    file.write_text("mine")
    out = file / "run" if below else file
    why = "a file, not a folder (give --out a folder, or move the file away)"
    for args, path in (
        (["sim", "thesis-experiment", "--no-progress"], out),
        (["reproduce", "pvtol", "--no-progress"], out / "pvtol"),
    ):
        assert main([*args, "--out", str(out)]) == 2, args
        what = "it is" if path == file else f"{file} is"
        assert capsys.readouterr() == ("", f"coop-fc: cannot write {path}: {what} {why}\n")
    assert main(["demo", "--out", str(out)]) == 2
    std = capsys.readouterr()
    assert std.out == "" and std.err.startswith(f"coop-fc: cannot write {out}/demo-")
    assert std.err.endswith(f": {file} is {why}\n") and std.err.count("\n") == 1
    assert file.read_text() == "mine"  # the demo's run folder lies below --out: below the file


def test_reproduce_all_refuses_a_file_where_a_targets_folder_would_be_before_any_run(
        tmp_path, capsys):
    out = tmp_path / "repro"
    out.mkdir()
    (out / "cooperative").write_text("mine")
    assert main(["reproduce", "all", "--out", str(out), "--no-progress"]) == 2
    assert capsys.readouterr() == ("", (
        f"coop-fc: cannot write {out / 'cooperative'}: it is a file, not a folder (give --out a "
        "folder, or move the file away)\n"))
    assert not list(out.rglob("summary.json"))  # no target ran
    assert (out / "cooperative").read_text() == "mine"


def test_an_existing_flight_log_is_not_overwritten(tmp_path, capsys):
    # once replaced without a word by the new flight's
    earlier = tmp_path / "leader.mcap"
    earlier.write_bytes(b"an earlier flight")
    args = ["companion", "--config", "configs/companions/thesis-leader.toml",
            "--log-file", str(earlier)]
    assert main(args) == 2
    assert capsys.readouterr().err == (
        f"coop-fc: cannot write {earlier}: it exists (a flight log is not overwritten)\n")
    assert earlier.read_bytes() == b"an earlier flight"


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full (a disk always full)")
def test_a_flight_log_the_disk_refuses_at_open_is_one_line_and_exit_2(capsys):
    args = ["companion", "--config", "configs/companions/thesis-leader.toml",
            "--log-file", "/dev/full"]
    assert main(args) == 2
    assert capsys.readouterr().err == "coop-fc: cannot write /dev/full: No space left on device\n"


def test_a_config_path_that_cannot_be_read_is_a_configuration_error(tmp_path, capsys):
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\x00\xff\xfe garbage")
    for path, reason in ((binary, "not UTF-8 text (byte 1: invalid start byte)"),
                         (tmp_path, "cannot read: is a directory")):
        for args in (["config", "show", "companion", str(path)],
                     ["companion", "--config", str(path)]):
            assert main(args) == 2, args
            err = capsys.readouterr().err
            assert err == f"coop-fc: configuration error: {path}: {reason}\n", args


def test_demo_refuses_a_bad_scenario_or_mission_before_starting_anything(tmp_path, capsys):
    bad_mission = tmp_path / "m.toml"
    bad_mission.write_text("schema_version = 1\n")
    for args, reason in ((["--scenario", "nope"], "nope: no such scenario"),
                         (["--mission", str(bad_mission)], f"{bad_mission}: name: missing"),
                         (["--team", "a/b"], "--team: 'a/b' is not a valid key chunk"),
                         (["--scenario", "three-agents-plate"],
                          "agents: follower: not a vehicle of scenario 'three-agents-plate'")):
        assert main(["demo", *args, "--out", str(tmp_path / "runs")]) == 2
        assert reason in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()


SCENARIO = "configs/scenarios/thesis-experiment.toml"


def test_set_reaches_one_entry_of_an_array_and_one_value_inside_it(capsys):
    code = main(["config", "show", "scenario", SCENARIO, "--set", "cables[1].length_m=1.2",
                 "--set", "vehicles[0].start_xy_m[1]=-0.6", "--set", "vehicles[+1].yaw_rad=0.5"])
    assert code == 0
    shown = json.loads(capsys.readouterr().out)["scenario"]
    assert [c["length_m"] for c in shown["cables"]] == [1.0, 1.2]
    assert [v["start_xy_m"] for v in shown["vehicles"]] == [[0.0, -0.6], [0.0, 0.5]]
    assert [v["yaw_rad"] for v in shown["vehicles"]] == [0.0, 0.5]


@pytest.mark.parametrize(("override", "reason"), [
    ("cables[2].length_m=1.2",
     "--set: cables[2].length_m: index [2] out of range: 'cables' has 2 entries, [0] to [1]"),
    ("vehicles[0].start_xy_m[2]=1.0", "--set: vehicles[0].start_xy_m[2]: index [2] out of "
     "range: 'vehicles[0].start_xy_m' has 2 entries, [0] to [1]"),
    ("cables[-1].length_m=1.2",
     "--set: cables[-1].length_m: index [-1] of 'cables' is negative (entries count from 0)"),
    ("cables[one].length_m=1.2",
     "--set: cables[one].length_m: index [one] of 'cables' is not an integer"),
    ("cables[1.5].length_m=1.2",
     "--set: cables[1.5].length_m: index [1.5] of 'cables' is not an integer"),
    ("cables[].length_m=1.2", "--set: cables[].length_m: index [] of 'cables' is not an integer"),
    ("load[0].mass_kg=1.2", "--set: load[0].mass_kg: 'load' is not an array, it has no [0]"),
    ("seed[0]=2", "--set: seed[0]: 'seed' is not an array, it has no [0]"),
    ("load.spec.mass_kg.x=2", "--set: load.spec.mass_kg.x: 'load.spec.mass_kg' is not a table"),
    ("cables.length_m=1.2", "--set: cables.length_m: 'cables' is not a table "
     "(an array: index it, e.g. cables[0].length_m)"),
    ("cables.1.length_m=1.2", "--set: cables.1.length_m: 'cables' is not a table "
     "(an array: index it, e.g. cables[1])"),
    ("cables[0.length_m=1", "--set: cables[0.length_m: malformed part 'cables[0' "
     "(expected NAME or NAME[INDEX]...)"),
    ("[0].length_m=1", "--set: [0].length_m: malformed part '[0]' "
     "(expected NAME or NAME[INDEX]...)"),
    ("mission.faults[0].kind=x", "--set: mission.faults[0].kind: 'mission.faults' is not set, "
     "so it has no [0] (set the whole array)"),
])
def test_a_bad_index_is_refused_naming_the_key(override, reason, capsys):
    assert main(["config", "show", "scenario", SCENARIO, "--set", override]) == 2
    assert capsys.readouterr().err == f"coop-fc: configuration error: {reason}\n"


@pytest.mark.parametrize(("override", "reason"), [
    ("cables[0].length_m=long", "cables[0].length_m: expected a number, got str 'long'"),
    ("vehicles[1].start_xy_m[0]=true",
     "vehicles[1].start_xy_m[0]: expected a number, got bool True"),
    ("cables[1].lenght_m=1.2",
     "cables[1].lenght_m: unknown key (known: anchor, damping_n_s_m, length_m, model, "
     "smoothing_band_m, stiffness_n_m, vehicle); did you mean 'length_m'?"),
])
def test_an_indexed_value_is_checked_as_any_other(override, reason, capsys):
    assert main(["config", "show", "scenario", SCENARIO, "--set", override]) == 2
    assert capsys.readouterr().err == (
        f"coop-fc: configuration error: {SCENARIO} (with --set): {reason}\n")


SET = ["--set", "nope[3].x=1"]


@pytest.mark.parametrize("args", [
    ["config", "show", "companion", "configs/companions/thesis-leader.toml", *SET],
    ["companion", "--config", "configs/companions/thesis-leader.toml", *SET],
    ["config", "show", "scenario", SCENARIO, *SET],
    ["config", "show", "mission", "configs/missions/thesis_transport.toml", *SET],
    ["config", "show", "bus", "configs/zenoh/embedded.toml", *SET],
    ["sim", SCENARIO, "--out", "OUT", *SET],
    ["sitl", SCENARIO, "--out", "OUT", *SET],
    ["reproduce", "cooperative", "--out", "OUT", *SET],
    ["leader", *SET, "hold"],
])
def test_every_verb_with_set_reads_indices_alike(args, tmp_path, capsys):
    out = tmp_path / "out"
    assert main([str(out) if a == "OUT" else a for a in args]) == 2
    assert capsys.readouterr().err == (
        "coop-fc: configuration error: --set: nope[3].x: "
        "'nope' is not set, so it has no [3] (set the whole array)\n")
    assert not out.exists()


TWICE = ["--set", "seed=1", "--set", "seed = 2"]


@pytest.mark.parametrize("args", [
    ["config", "show", "companion", "configs/companions/thesis-leader.toml", *TWICE],
    ["companion", "--config", "configs/companions/thesis-leader.toml", *TWICE],
    ["config", "show", "scenario", SCENARIO, *TWICE],
    ["config", "show", "mission", "configs/missions/thesis_transport.toml", *TWICE],
    ["config", "show", "bus", "configs/zenoh/embedded.toml", *TWICE],
    ["sim", SCENARIO, "--out", "OUT", *TWICE],
    ["sitl", SCENARIO, "--out", "OUT", *TWICE],
    ["reproduce", "cooperative", "--out", "OUT", *TWICE],
    ["leader", *TWICE, "hold"],
])
def test_every_verb_refuses_a_key_set_twice(args, tmp_path, capsys):
    """Which of the two values was meant is the user's to say: no verb lets the last one win."""
    out = tmp_path / "out"
    assert main([str(out) if a == "OUT" else a for a in args]) == 2
    assert capsys.readouterr().err == (
        "coop-fc: configuration error: --set: seed: given twice (seed=1, then seed = 2): "
        "give each key once\n")
    assert not out.exists()


def test_show_help_says_what_each_kind_is_read_by_and_the_exit_codes(capsys):
    # `config --help` and `config show --help` once said nothing but their arguments' names
    for argv in (["config", "--help"], ["config", "show", "--help"]):
        with pytest.raises(SystemExit) as shown:
            main(argv)
        assert shown.value.code == 0
    out = " ".join(capsys.readouterr().out.split())
    assert "coop-fc config show KIND FILE" in out
    for kind, verb in (("companion", "coop-fc companion --config"),
                       ("scenario", "coop-fc sim, sitl and demo --scenario"),
                       ("mission", "coop-fc leader mission and demo --mission"),
                       ("bus", "coop-fc leader --bus")):
        assert f"{kind}, read by {verb}" in out
    assert "Exit 0 with the JSON on stdout, or 2 with one line naming the file, the key" in out


def test_show_names_the_signing_key_file_never_the_key(tmp_path, capsys):
    key = tmp_path / "lab.key"
    key.write_text("5a" * 32)
    key.chmod(0o600)
    code = main(["config", "show", "companion", "configs/companions/thesis-leader.toml",
                 "--set", f'link.signing_key_file="{key}"'])
    assert code == 0
    out = capsys.readouterr().out
    assert json.loads(out)["link"]["signing_key_file"] == str(key)
    assert "5a5a" not in out.lower()

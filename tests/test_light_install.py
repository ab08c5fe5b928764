"""A bare `pip install coop-fc` (no extras) runs what a companion computer needs; a command that
needs an extra stops with one line naming it. Each case runs the real CLI entry in a fresh Python
whose imports of the extras' packages are refused, as on a computer without them."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from coop_fc.extras import EXTRAS
from tests.flightlog.synthetic import write_agent_log

PROJECT = Path(__file__).resolve().parents[1]
NOT_INSTALLED = ("matplotlib", "mavsdk", "motioncapture", "scipy", "pyulog", "tqdm")

# Refuses the packages of NOT_INSTALLED as a missing one is refused, then runs `coop-fc ARGV`.
LIGHT_PYTHON = """
import importlib.abc, sys
REFUSED = set(sys.argv[1].split(","))
class NotInstalled(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] in REFUSED:
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None
sys.meta_path.insert(0, NotInstalled())
import coop_fc.app.companion, coop_fc.cli.companion  # the companion process's modules
from coop_fc.cli import main
code = main(sys.argv[2:])
loaded = sorted(REFUSED & {m.partition(".")[0] for m in sys.modules})
assert not loaded, f"imported {loaded}"
sys.exit(code)
"""


def coop_fc_light(*argv: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", LIGHT_PYTHON, ",".join(NOT_INSTALLED), *map(str, argv)],
        capture_output=True, text=True, cwd=PROJECT, timeout=60, check=False)


@pytest.fixture(scope="module")
def agent_log(tmp_path_factory):
    return write_agent_log(tmp_path_factory.mktemp("light") / "leader.mcap", "leader")


def test_the_refused_packages_are_every_extras():  # the cases below cover each extra's packages
    assert set(NOT_INSTALLED) == {p for packages in EXTRAS.values() for p in packages}


def test_config_show_of_a_companion_config_needs_no_extra():
    done = coop_fc_light("config", "show", "companion", "configs/companions/thesis-leader.toml")
    assert done.returncode == 0, done.stderr
    assert '"backend": "pymavlink"' in done.stdout


def test_log_info_and_export_need_no_extra(agent_log, tmp_path):
    done = coop_fc_light("log", "info", agent_log)
    assert done.returncode == 0, done.stderr
    assert "companion flight log of vehicle 'leader'" in done.stdout
    done = coop_fc_light("log", "export", agent_log, "--out", tmp_path / "csv")
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "csv" / "metadata.json").is_file()


def test_log_plot_names_the_plot_extra(agent_log, tmp_path):
    done = coop_fc_light("log", "plot", agent_log, "--out", tmp_path / "figures")
    assert (done.returncode, done.stderr) == (
        2, "coop-fc log plot: needs matplotlib: pip install 'coop-fc[plot]'\n")
    assert not (tmp_path / "figures").exists()


def test_the_mavsdk_backend_names_its_extra_before_the_log_is_made(tmp_path):
    log = tmp_path / "leader.mcap"
    done = coop_fc_light("companion", "--config", "configs/companions/thesis-leader.toml",
                         "--set", "link.backend=mavsdk", "--log-file", log)
    assert (done.returncode, done.stderr) == (
        2, "coop-fc companion: needs mavsdk: pip install 'coop-fc[mavsdk]'\n")
    assert not log.exists()


def test_the_motioncapture_source_names_its_extra_before_the_log_is_made(tmp_path):
    log = tmp_path / "leader.mcap"
    done = coop_fc_light("companion", "--config", "configs/companions/thesis-leader.toml",
                         "--set", 'mocap.source="motioncapture"',
                         "--set", 'mocap.motioncapture_type="vicon"',
                         "--set", 'mocap.motioncapture_host="vicon-pc"',
                         "--set", 'mocap.up_axis="z"', "--log-file", log)
    assert (done.returncode, done.stderr) == (
        2, "coop-fc companion: needs motioncapture: pip install 'coop-fc[motioncapture]'\n")
    assert not log.exists()


def test_replaying_a_ulog_names_the_ulog_extra(tmp_path):
    done = coop_fc_light("log", "replay", tmp_path / "flight.ulg",
                         "--config", "configs/replay/single-vehicle.toml")
    assert (done.returncode, done.stderr) == (
        2, "coop-fc log replay: needs pyulog: pip install 'coop-fc[ulog]'\n")


@pytest.mark.parametrize("argv", [
    ["sim", "thesis-experiment", "--out", "{out}"],
    ["reproduce", "pvtol", "--out", "{out}"],
    ["demo", "--out", "{out}"],
], ids=lambda argv: argv[0])
def test_the_simulator_verbs_name_the_sim_extra_before_any_work(argv, tmp_path):
    out = tmp_path / "out"
    done = coop_fc_light(*(a.format(out=out) for a in argv))
    assert (done.returncode, done.stderr) == (
        2, f"coop-fc {argv[0]}: needs matplotlib: pip install 'coop-fc[sim]'\n")
    assert not out.exists()


def test_every_extra_is_pyprojects():
    # EXTRAS names by import name what pyproject.toml's optional-dependencies install
    table = tomllib.loads((PROJECT / "pyproject.toml").read_text())["project"]
    extras = table["optional-dependencies"]

    def packages(extra: str) -> set[str]:
        names = set()
        for requirement in extras[extra]:
            name = requirement.split(">")[0].split("<")[0].split("=")[0].strip()
            if name.startswith("coop-fc["):
                for inner in name.removeprefix("coop-fc[").removesuffix("]").split(","):
                    names |= packages(inner)
            else:
                names.add(name)
        return names

    assert {e: set(p) for e, p in EXTRAS.items()} == {e: packages(e) for e in EXTRAS}
    assert packages("all") >= set(NOT_INSTALLED) and packages("dev") >= packages("all")
    assert not set(NOT_INSTALLED) & {d.split(">")[0] for d in table["dependencies"]}

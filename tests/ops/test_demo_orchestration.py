"""Demo orchestration with real child processes: failures are readable, nothing is left behind."""

from __future__ import annotations

import contextlib
import json
import os
import random
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from coop_fc.ops.demo import DemoOptions, free_ports, run_demo
from coop_fc.ops.process_group import ProcessGroup
from coop_fc.ops.runner import stop_signals_interrupt
from tests.netutil import unique_team

pytestmark = pytest.mark.process

STUBBORN = ("import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); "
            "print('ready', flush=True); time.sleep(60)")
# Handles SIGINT as the project's processes do, by installing its handler: a child inherits an
# ignored SIGINT (as a shell's background job has it) and Python then installs none of its own.
POLITE = ("import signal, time; signal.signal(signal.SIGINT, signal.default_int_handler); "
          "print('ready', flush=True); time.sleep(60)")


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def test_stop_all_escalates_until_every_child_is_gone(tmp_path: Path) -> None:
    with ProcessGroup(tmp_path, grace_s=0.5) as group:
        polite = group.start("polite", [sys.executable, "-c", POLITE])
        stubborn = group.start("stubborn", [sys.executable, "-c", STUBBORN])
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and not all(
            "ready" in c.log_path.read_text() for c in (polite, stubborn)
        ):
            time.sleep(0.02)
        assert group.first_exited() is None
    assert polite.popen.returncode == -2          # SIGINT was enough
    assert stubborn.popen.returncode == -15       # ignored SIGINT, stopped by SIGTERM
    assert _gone(polite.popen.pid) and _gone(stubborn.popen.pid)
    assert (tmp_path / "polite.log").is_file()


def test_a_stop_signal_while_a_child_starts_is_taken_once_the_group_holds_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # the demo SIGTERMed as its last companion was being started: raised inside Popen, after
    # the child's exec, the interrupt left that child out of the group, running on
    real_popen = subprocess.Popen

    def popen_then_signal(*args, **kwargs):
        child = real_popen(*args, **kwargs)
        os.kill(os.getpid(), signal.SIGINT)  # before Popen has returned
        time.sleep(0.05)  # where Python would run the handler, inside Popen
        return child

    monkeypatch.setattr(subprocess, "Popen", popen_then_signal)
    # as the demo takes the stop signals (also where its parent left SIGINT ignored)
    with pytest.raises(KeyboardInterrupt), stop_signals_interrupt(), \
            ProcessGroup(tmp_path, grace_s=0.5) as group:
        group.start("polite", [sys.executable, "-c", POLITE])
    (child,) = group.children  # held, and stopped as the group's context ended
    assert child.popen.returncode is not None and _gone(child.popen.pid)


def test_a_child_that_dies_fails_the_demo_with_its_reason(tmp_path: Path) -> None:
    opts = DemoOptions(out_root=tmp_path, team=unique_team("demo"),
                       companion_args=("no-such-verb", "{agent}"))
    code, run_dir = run_demo(opts, out=lambda _line: None)
    assert code == 1
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["success"] is False
    assert re.search(r"companion-(leader|follower) exited with code 2", summary["reason"])
    assert "invalid choice: 'no-such-verb'" in summary["reason"]
    crit = summary["criteria"]
    assert crit["mission_complete"]["ok"] is False
    stopped = crit["children_stopped_cleanly"]["detail"]
    assert "sitl: " in stopped
    # a child that did not stop cleanly is shown with its last words, not only its code
    assert re.search(r"companion-leader: 2 \(.*invalid choice: 'no-such-verb'", stopped)
    logs = {p.name for p in (run_dir / "logs").iterdir()}
    assert logs == {"sitl.log", "companion-leader.log", "companion-follower.log"}


def _processes_naming(text: str, but: int) -> list[int]:
    """Pids of the processes whose command line contains `text`, this test's and `but` aside."""
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and int(entry.name) not in (os.getpid(), but):
            try:
                cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            except OSError:
                continue
            if text in cmdline:
                pids.append(int(entry.name))
    return pids


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_demo_stopped_by_a_signal_stops_every_child(tmp_path: Path, sig: signal.Signals) -> None:
    team = unique_team("stopdemo")
    # companions that wait quietly for a team that never comes, in the run folder's name
    args = ("leader", "--team", f"{team}-none", "--wait-s", "60", "--set", "mode=peer", "hold")
    script = ("from pathlib import Path; from coop_fc.ops.demo import DemoOptions, run_demo; "
              f"run_demo(DemoOptions(out_root=Path({str(tmp_path)!r}), team={team!r}, "
              f"companion_args={args!r}))")
    # SIGINT ignored, as a shell's background job has it: the demo must still stop on it
    demo = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    def children() -> list[int]:  # each leads its own process group
        return sorted({*_processes_naming(f"{team}-none", demo.pid),
                       *_processes_naming(str(tmp_path), demo.pid)})

    try:
        deadline = time.monotonic() + 20.0
        while len(children()) < 3 and time.monotonic() < deadline:
            time.sleep(0.1)
        assert len(children()) == 3  # the SITL and two companions
        demo.send_signal(sig)
        demo.wait(timeout=30.0)
        assert children() == []
    finally:
        demo.kill()
        for pid in children():
            with contextlib.suppress(ProcessLookupError):
                os.killpg(pid, signal.SIGKILL)


def test_the_demo_ports_are_free_and_a_taken_run_is_passed_over() -> None:
    first = free_ports(2, random.Random(7))
    held = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    held.bind(("127.0.0.1", first.mavlink_base + 1))  # the second vehicle's port of that run
    try:
        ports = free_ports(2, random.Random(7))
    finally:
        held.close()
    assert ports.mavlink_base != first.mavlink_base
    assert (ports.gcs, ports.natnet) == (ports.mavlink_base + 2, ports.mavlink_base + 3)
    assert ports.sitl_args() == [
        "--bind-ports", "any", "--mavlink-base-port", str(ports.mavlink_base),
        "--gcs-port", str(ports.gcs), "--natnet-port", str(ports.natnet)]


def test_a_second_stop_signal_while_the_children_stop_does_not_leave_them_running(tmp_path):
    """A Ctrl-C (or SIGTERM) while the group stops its children: the stop goes on to the end."""
    with stop_signals_interrupt():
        group = ProcessGroup(tmp_path, grace_s=0.5)
        stubborn = group.start("stubborn", [sys.executable, "-c", STUBBORN])
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and "ready" not in stubborn.log_path.read_text():
            time.sleep(0.02)
        again = threading.Timer(0.2, os.kill, (os.getpid(), signal.SIGINT))
        again.start()  # while SIGINT is ignored by the child and the group waits its grace
        codes = group.stop_all()
        again.join()
    assert codes == {"stubborn": -15} and _gone(stubborn.popen.pid)


def test_an_ardupilot_scenarios_agents_get_the_ardupilot_companion_configs(tmp_path):
    """The demo's companions for `thesis-experiment-ardupilot` are started with the ArduCopter
    flavour's configs (a PX4 config refuses the emulated ArduCopter's heartbeat): the config
    each was given, shown back by a check made to fail, names them."""
    opts = DemoOptions(
        out_root=tmp_path, team=unique_team("demo"), scenario="thesis-experiment-ardupilot",
        companion_args=("config", "show", "companion",
                        "{configs}/companions/thesis-{agent}{flavour}.toml",
                        "--set", "link.autopilot=1"))
    code, run_dir = run_demo(opts, out=lambda _line: None)
    assert code == 1
    reason = json.loads((run_dir / "summary.json").read_text())["reason"]
    agent = re.search(r"companion-(leader|follower) exited with code 2", reason)
    assert agent is not None, reason
    assert f"thesis-{agent.group(1)}-ardupilot.toml (with --set): link.autopilot" in reason

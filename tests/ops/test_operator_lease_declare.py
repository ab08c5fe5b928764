"""An operator whose lease token the bus would not declare (a zenoh error, its session closed)
holds no lease: every check of it says so, naming the error, and no goto, spacing or altitude
is sent. Over a real zenoh session, in this process, its `declare_lease` failing."""

from __future__ import annotations

import io
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from coop_fc.bus import keys
from coop_fc.bus.session import BusSettings, open_session
from coop_fc.bus.team_bus import Inbox, TeamBus
from coop_fc.ops.leader import interactive, send_once
from coop_fc.ops.lease import OperatorLease
from coop_fc.ops.mission import load_mission
from coop_fc.ops.runner import MissionRunner
from tests.netutil import unique_team


@pytest.fixture
def refused(monkeypatch: pytest.MonkeyPatch) -> Iterator[tuple[TeamBus, Inbox, list[str]]]:
    """An operator's bus whose lease token is refused as a closed session refuses it, an agent
    of its team alive, the samples put on the team's keys, and the exceptions raised on a
    thread meanwhile."""
    team = unique_team("lease-refused")
    raised: list[str] = []
    monkeypatch.setattr(threading, "excepthook",
                        lambda args: raised.append(f"{args.thread}: {args.exc_value!r}"))
    with open_session(BusSettings(team=team)) as session:
        bus = TeamBus(session, team, sender="op")

        def declare_lease(taken_ns: int) -> zenoh.LivelinessToken:
            raise zenoh.ZError("session closed")

        monkeypatch.setattr(bus, "declare_lease", declare_lease)
        token = bus.declare_alive("1")
        put = Inbox(session.declare_subscriber(f"{keys.team_prefix(team)}/**",
                                               zenoh.handlers.FifoChannel(256)))
        try:
            yield bus, put, raised
        finally:
            put.close()
            token.undeclare()


def _why(bus: TeamBus) -> str:
    return (f"this operator ('op') could not declare its lease of team '{bus.team}' on the bus: "
            "ZError: session closed; no goto, spacing or altitude is sent from here again "
            "(start the operator again to take a lease anew); hold, land and abort are still "
            "taken from here")


def test_every_check_of_a_lease_not_declared_says_why_and_refuses_a_reference(
        refused: tuple[TeamBus, Inbox, list[str]]) -> None:
    # the error was printed on the lease's thread, and the checks went on with no lease: a
    # goto was sent, and `status` failed on an assertion
    bus, put, raised = refused
    with OperatorLease(bus) as lease:
        lease.settle()
        assert lease.lost() is not None and lease.lost_line() == _why(bus)
        for kind in ("goto", "spacing", "altitude"):
            assert lease.refusal(kind) == lease.one_shot_refusal(kind) == (
                f"{kind} not sent: {_why(bus)}")
        assert lease.refusal("land") is None and lease.one_shot_refusal("abort") is None
        assert lease.notice() == _why(bus)
        assert lease.not_run("mission 'm' not flown") == f"mission 'm' not flown: {_why(bus)}"
        assert lease.holder_line() == (
            f"lease of team '{bus.team}': no operator holds it now; {_why(bus)}")
    assert raised == [] and put.drain_raw() == []


def test_a_one_shot_reference_is_not_sent_and_exits_1(
        refused: tuple[TeamBus, Inbox, list[str]]) -> None:
    bus, put, raised = refused
    said: list[str] = []
    assert send_once(bus, ["altitude", "1.5"], wait_s=2.0, ack_timeout_s=0.2,
                     out=said.append) == 1
    assert said == [f"refused: altitude not sent: {_why(bus)}"]
    assert raised == [] and put.drain_raw() == []


def test_the_prompt_says_it_once_and_refuses_a_reference(
        refused: tuple[TeamBus, Inbox, list[str]]) -> None:
    bus, put, raised = refused
    said: list[str] = []
    assert interactive(bus, stdin=io.StringIO("altitude 1.5\nstatus\n"), out=said.append,
                       ack_timeout_s=0.2) == 0
    assert said[0] == _why(bus) and said.count(_why(bus)) == 1, said  # at the start, once
    assert f"refused: altitude not sent: {_why(bus)}" in said
    assert said[-1] == f"lease of team '{bus.team}': no operator holds it now; {_why(bus)}"
    assert raised == [] and put.drain_raw() == []


def test_a_mission_is_not_flown_and_sends_no_abort(
        refused: tuple[TeamBus, Inbox, list[str]], tmp_path: Path) -> None:
    bus, put, raised = refused
    path = tmp_path / "m.toml"
    path.write_text('schema_version = 1\nname = "m"\nagents = ["1"]\nleader_id = "1"\n'
                    'start_timeout_s = 10.0\n[[steps]]\naction = "altitude"\n'
                    'altitudes_m = { "1" = 1.2 }\nhold_s = 0.2\ntimeout_s = 5.0\n')
    result = MissionRunner(load_mission(path), bus).run()
    assert not result.success and result.steps_done == 0
    assert result.reason == f"mission 'm' not flown: {_why(bus)}"
    assert raised == [] and put.drain_raw() == []


@pytest.mark.parametrize("failing", [1, 2], ids=["first renewal", "a later renewal"])
def test_a_renewal_the_bus_would_not_put_loses_the_lease_at_once(
        monkeypatch: pytest.MonkeyPatch, failing: int) -> None:
    # a renewal that raised ended the lease's thread with a traceback, and the lease, no longer
    # renewed, was still counted as held: a goto was sent until the companions took it as gone
    team = unique_team("lease-renewal-refused")
    raised: list[str] = []
    monkeypatch.setattr(threading, "excepthook",
                        lambda args: raised.append(f"{args.thread}: {args.exc_value!r}"))
    with open_session(BusSettings(team=team)) as session:
        bus = TeamBus(session, team, sender="op", lease_timeout_s=0.5)
        renewals: list[int] = []
        renew = bus.renew_lease

        def renew_lease(taken_ns: int) -> None:
            renewals.append(taken_ns)
            if len(renewals) == failing:
                raise zenoh.ZError("session closed")
            renew(taken_ns)

        monkeypatch.setattr(bus, "renew_lease", renew_lease)
        with OperatorLease(bus, settle_s=0.1) as lease:
            lease.settle()
            deadline = time.monotonic() + 2.0
            while lease.lost() is None and time.monotonic() < deadline:
                time.sleep(0.02)
            why = (f"this operator ('op') lost the lease of team '{team}': a renewal could not "
                   "be put on the bus: ZError: session closed")
            assert (lease.lost() or "").startswith(why)
            assert (lease.refusal("goto") or "").startswith(f"goto not sent: {why}")
            assert lease.refusal("hold") is None
            count = len(renewals)
            time.sleep(0.3)  # three renewal periods: no renewal tried after the failed one
            assert len(renewals) == count == failing
    assert raised == []

"""The companion beside a teammate of another coop-fc version, over its real team link (zenoh):
the teammate's states do not decode, which the companion says once, in its log and on the bus,
before the refusal that follows ("(no state yet)"). Its autopilot and mocap are scripted
(`test_companion_loop`)."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import pytest

from coop_fc.adapters.team_link import TeamLink
from coop_fc.app.companion import EXIT_REFUSED
from coop_fc.app.config import load_config
from coop_fc.bus import keys
from coop_fc.bus.schema import AgentState, StatusEvent, encode
from coop_fc.bus.session import open_session
from coop_fc.bus.team_bus import TeamBus
from coop_fc.flightlog.reader import open_log
from coop_fc.flightlog.writer import LogHeader, LogWriter
from tests.app.test_companion_loop import Mocap, ScriptedAutopilot, on_fakes
from tests.netutil import unique_team

pytestmark = pytest.mark.process

CONFIG = Path(__file__).parents[2] / "configs" / "companions" / "thesis-leader.toml"
SAID = "agent state of follower not decoded (unknown_version): unknown schema_version 4"


def newer_state(seq: int) -> bytes:
    """A follower's state as a newer coop-fc would publish it: version 4."""
    state = AgentState("follower", seq, time.time(), "follower", "streaming", "ok",
                       (1.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 14.7))
    return json.dumps({**json.loads(encode(state)), "schema_version": 4}).encode()


def test_a_teammates_undecodable_states_are_said_once(tmp_path: Path) -> None:
    # once only counted: the refusal's "follower (no state yet)" was all a mixed-version team
    # showed of why
    cfg = load_config(CONFIG, (f'bus.team="{unique_team("versions")}"',
                               "supervisor.team_ready_timeout_s=2.0"))
    ap = ScriptedAutopilot()
    writer = LogWriter(tmp_path / "f.mcap", LogHeader("leader"), fsync=False)
    stop = threading.Event()
    with TeamLink(cfg.bus, "leader") as link, open_session(cfg.bus) as newer_s:
        newer = TeamBus(newer_s, cfg.bus.team, sender="follower")
        statuses = newer.status_inbox()
        token = newer.declare_alive("follower")

        def publish_newer_states() -> None:
            seq = 0
            while not stop.is_set():
                seq += 1
                newer.publish_raw(keys.agent_state(cfg.bus.team, "follower"), newer_state(seq))
                stop.wait(0.1)

        publisher = threading.Thread(target=publish_newer_states, daemon=True)
        publisher.start()
        c = on_fakes(cfg, ap, Mocap(cfg.bodies, ap), link, writer)
        try:
            assert c.loop(threading.Event()) == EXIT_REFUSED  # 2 s of its states: some 20
        finally:
            stop.set()
            publisher.join()
            writer.close()
        time.sleep(0.3)  # the last status on its way
        heard = [e for e in statuses.drain() if isinstance(e, StatusEvent)]
        token.undeclare()
    said = [e["text"] for e in open_log(tmp_path / "f.mcap").payloads("/events")
            if e["text"].startswith("agent state of")]
    assert said == [
        f"{SAID} (supported: 1, 2, 3); skipped, and so are its next ones that do not decode, "
        "without a word (a coop-fc of another version: upgrade every computer of the team "
        "together)"]
    assert [(e.source, e.reason) for e in heard if e.reason.startswith("agent state of")] == [
        ("leader", said[0])]
    assert "follower (no state yet)" in c.state.supervisor.reason
    assert ap.commands == [] and not ap.armed

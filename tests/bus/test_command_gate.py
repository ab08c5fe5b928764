"""The command gate with two operators: it takes references from the holder of the team's
lease alone, stops from both, and reads the leases only when a command arrives."""

from __future__ import annotations

import time

from coop_fc.bus.command_check import CommandLimits, Geofence, Lease
from coop_fc.bus.command_gate import CommandGate
from coop_fc.bus.schema import LeaderCommand, StatusEvent, encode

LIMITS = CommandLimits(Geofence((-3.0, -3.0, 0.0), (3.0, 3.0, 2.5)), max_step_m=2.0)
A, B = Lease(100, "operator-a"), Lease(200, "operator-b")


class _Bus:
    """The payloads the next poll receives, and the status events the gate publishes."""

    def __init__(self) -> None:
        self.payloads: list[tuple[str, bytes]] = []
        self.events: list[StatusEvent] = []
        self._seq: dict[str, int] = {}

    def send(self, sender: str, kind: str, **fields: object) -> None:
        self._seq[sender] = self._seq.get(sender, 0) + 1
        # kind and fields as a test gives them, checked by LeaderCommand itself
        cmd = LeaderCommand(kind, self._seq[sender], time.time(), sender, **fields)  # type: ignore[arg-type]
        self.payloads.append(("leader/cmd", encode(cmd)))

    def receive(self) -> list[tuple[str, bytes]]:
        payloads, self.payloads = self.payloads, []
        return payloads

    def next_seq(self, _stream: str) -> int:
        return len(self.events)

    def publish_status(self, event: StatusEvent) -> None:
        self.events.append(event)


def test_the_gate_takes_references_from_the_lease_holder_alone_and_stops_from_both() -> None:
    bus = _Bus()
    leases = {A, B}
    reads: list[int] = []

    def up() -> frozenset[Lease]:
        reads.append(1)
        return frozenset(leases)

    gate = CommandGate(bus.receive, bus, "1", LIMITS, leader_id="1", leases=up)
    for _ in range(3):
        assert gate.poll(current_enu_m=(0.0, 0.0, 1.0)) == []
    assert reads == []  # no command, no read of the leases

    bus.send("operator-a", "altitude", altitudes_m={"*": 1.2})
    bus.send("operator-b", "altitude", altitudes_m={"*": 1.5})
    bus.send("operator-b", "spacing", spacing_m=1.4)
    bus.send("operator-b", "land")
    taken = gate.poll(current_enu_m=(0.0, 0.0, 1.0))
    assert [(c.sender, c.kind) for c in taken] == [("operator-a", "altitude"),
                                                   ("operator-b", "land")]
    assert [(e.command_sender, e.code) for e in bus.events] == [
        ("operator-a", "accepted"), ("operator-b", "another_operator"),
        ("operator-b", "another_operator"), ("operator-b", "accepted")]
    assert bus.events[1].reason.startswith("operator 'operator-a' holds the team's lease")
    assert gate.state.altitudes_m == {"*": 1.2}  # A's, not B's
    assert len(reads) == 4  # once per command

    leases.discard(A)  # A has exited: B holds the lease now, and A no longer moves the team
    bus.events.clear()
    bus.send("operator-b", "altitude", altitudes_m={"*": 1.5})
    bus.send("operator-a", "altitude", altitudes_m={"*": 1.2})
    assert [c.sender for c in gate.poll(current_enu_m=(0.0, 0.0, 1.0))] == ["operator-b"]
    assert [e.code for e in bus.events] == ["accepted", "another_operator"]
    assert gate.state.altitudes_m == {"*": 1.5}

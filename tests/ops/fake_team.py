"""A stand-in team for runner tests: kinematic agents behind real CommandGates on real zenoh.

Each agent starts in mode `mode` ("active"), moves its position towards its reference at a fixed
speed, publishes its AgentState at 20 Hz (with its battery's charge in `batteries`, else none) and
its verdicts on its status key; land → mode "landed".
`leave(agent, mode, reason)` makes an agent change mode on its own, telling why on its status key
first, as a companion does; with `then_exit` it then exits before its next state, as a companion
that ends does when its state is not due. `kill(agent)` ends an agent's process without a word:
its liveliness token goes and its states stop.
"""

from __future__ import annotations

import threading
import time

from coop_fc.bus.command_check import CommandLimits, Geofence
from coop_fc.bus.command_gate import CommandGate
from coop_fc.bus.schema import AgentState, StatusEvent
from coop_fc.bus.session import BusSettings, open_session
from coop_fc.bus.team_bus import TeamBus
from coop_fc.core.vec import Vec3, add, norm, scale, sub

LIMITS = CommandLimits(Geofence((-3.0, -3.0, 0.0), (3.0, 3.0, 2.5)), max_step_m=2.5,
                       max_speed_mps=1.0)


class FakeTeam:
    def __init__(self, team: str, agents: dict[str, Vec3], speed_mps: float = 2.0,
                 mode: str = "active", batteries: dict[str, int] | None = None) -> None:
        self.team = team
        self.batteries = dict(batteries or {})
        self.positions = dict(agents)
        self.refs = dict(agents)
        self.modes = dict.fromkeys(agents, mode)
        self.received: list[str] = []
        self.speed_mps = speed_mps
        self._leaving: dict[str, tuple[str, str, bool]] = {}
        self._killed: set[str] = set()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> FakeTeam:
        self._thread.start()
        return self

    def __exit__(self, *_exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)

    def leave(self, agent: str, mode: str, reason: str, *, then_exit: bool = False) -> None:
        self._leaving[agent] = (mode, reason, then_exit)

    def kill(self, agent: str) -> None:
        self._killed.add(agent)

    def _run(self) -> None:
        with open_session(BusSettings(team=self.team)) as session:
            buses = {a: TeamBus(session, self.team, sender=a) for a in self.positions}
            gates = {a: CommandGate(buses[a].command_inbox().drain_raw, buses[a], a, LIMITS,
                                    leader_id="1") for a in self.positions}
            tokens = {a: buses[a].declare_alive(a) for a in self.positions}
            dt = 0.05
            while not self._stop.is_set():
                for a, (mode, reason, exits) in list(self._leaving.items()):
                    del self._leaving[a]
                    self.modes[a] = mode
                    buses[a].publish_status(StatusEvent(
                        a, buses[a].next_seq("status"), time.time(), "mode", mode, reason))
                    if exits:
                        self._killed.add(a)
                for a in self._killed & set(gates):
                    del gates[a]
                    tokens.pop(a).undeclare()
                for a, gate in gates.items():
                    for cmd in gate.poll(current_enu_m=self.positions["1"]):
                        self.received.append(f"{a}:{cmd.kind}")
                        if cmd.kind == "goto" and a == "1" and cmd.target_enu_m:
                            self.refs[a] = cmd.target_enu_m
                        elif cmd.kind == "altitude":
                            z = cmd.altitudes_m.get(a, cmd.altitudes_m.get("*"))
                            if z is not None:
                                p = self.refs[a]
                                self.refs[a] = (p[0], p[1], z)
                        elif cmd.kind in ("land", "abort"):
                            self.modes[a] = "landed"
                    step = sub(self.refs[a], self.positions[a])
                    dist = norm(step)
                    move = min(dist, self.speed_mps * dt)
                    if dist > 0.0:
                        self.positions[a] = add(self.positions[a], scale(move / dist, step))
                    buses[a].publish_state(AgentState(
                        a, buses[a].next_seq("state"), time.time(),
                        "leader" if a == "1" else "follower", self.modes[a], "ok",
                        self.positions[a], (0.0, 0.0, 0.0), (0.0, 0.0, 9.8),
                        battery_remaining_pct=self.batteries.get(a)))
                time.sleep(dt)
            for t in tokens.values():
                t.undeclare()

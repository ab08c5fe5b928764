"""What the team bus offers the companion (Zenoh, `team_link`, is the one): commands in,
teammates' states and liveliness in, our state and status out, all polled from the control loop.
"""

from __future__ import annotations

from collections.abc import Callable, Collection
from typing import Protocol

from coop_fc.bus.command_check import Lease
from coop_fc.bus.command_gate import StatusPublisher
from coop_fc.bus.schema import AgentState, SchemaError


class TeamChannel(StatusPublisher, Protocol):
    """The team port: each poll returns what was received since the last, without blocking;
    verdicts and status go out through it too (a `StatusPublisher` to the command gate)."""

    def others_claim(self, settle_s: float) -> bool:
        """Whether another session claims our agent id, once `settle_s` have passed since the
        channel opened. Before `announce`."""

    def announce(self) -> None:
        """Show us alive to the teammates, from now until the channel closes."""

    def poll_commands(self) -> list[tuple[str, bytes]]:
        """The (key, payload) pairs of the commands received, for the command gate."""

    def poll_states(self) -> list[AgentState]: ...

    def say_undecodable_states(self, say: Callable[[str, SchemaError], None]) -> None:
        """Have `say(sender, error)` called with each sender's first state that does not
        decode, as `poll_states` reads it."""

    def poll_alive(self) -> set[str]:
        """The agent ids whose liveliness is up."""

    def leases(self) -> Collection[Lease]:
        """The operators' leases that count (read as a command is checked)."""

    def publish_state(self, state: AgentState) -> None: ...

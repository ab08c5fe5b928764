"""A mocap body that comes back shifted after a break of its stream (a Motive restart, a body
re-created): the companion lands the team, dropping a neighbour's terms, or shifting its own
reference by its own jump so that the vehicle stays where it is (`Companion._take_pose_breaks`)."""

from __future__ import annotations

import collections
import time

import pytest

from coop_fc.adapters.mocap import MocapSample
from coop_fc.app.companion import Companion
from coop_fc.app.supervisor import Phase
from coop_fc.core import quat, vec
from coop_fc.core.pose_jump import PoseBreak
from coop_fc.core.vec import Vec3
from tests.app import test_companion_landing as landing

RESTART = "at a mocap server restart"


class EpochMocap(landing.Mocap):
    """The plate team's bodies, each of its `epochs` (0 until set), with breaks queued."""

    def __init__(self, bodies: tuple[str, ...], positions: dict[str, Vec3]) -> None:
        super().__init__(bodies, positions)
        self.epochs: dict[str, int] = {}
        self.breaks: collections.deque[PoseBreak] = collections.deque()

    @property
    def pose_breaks(self) -> collections.deque[PoseBreak]:
        return self.breaks

    def sample(self, body: str) -> MocapSample:
        now = time.monotonic()
        return MocapSample(body, self.positions[body], quat.IDENTITY, 0, now, now, None, True,
                           pose_epoch=self.epochs.get(body, 0))


def flying_left() -> tuple[Companion, EpochMocap]:
    c, _ = landing.flying("left")
    old = c.mocap
    assert isinstance(old, landing.Mocap)
    mocap = EpochMocap(old.bodies, old.positions)
    c.mocap = mocap
    landing.tick(c, 3)
    return c, mocap


def shift(c: Companion, mocap: EpochMocap, body: str, jump: Vec3) -> None:
    """`body` streamed `jump` off after a restart; the loop takes the break between ticks."""
    before = mocap.positions[body]
    mocap.positions[body] = vec.add(before, jump)
    mocap.epochs[body] = mocap.epochs.get(body, 0) + 1
    now = time.monotonic()
    mocap.breaks.append(PoseBreak(body, before, now - 0.2, before, now - 0.1,
                                       mocap.positions[body], now, RESTART))
    c._take_pose_breaks()


def test_the_leaders_jump_in_flight_lands_the_team_without_the_leaders_terms():
    c, mocap = flying_left()
    shift(c, mocap, "leader", (0.0, -0.6, 0.0))
    d = landing.tick(c)
    said = ("mocap body leader jumped 0.60 m (0.00, -0.60, 0.00) at a mocap server restart: the "
            "frame it is seen in moved; landing with the team")
    assert (d.phase, d.health, c.state.supervisor.failsafe) == (Phase.LANDING, "failsafe", said)
    assert d.stale_neighbours == {"leader"}
    assert c.state.last_inputs is not None and c.state.last_inputs.bodies["leader"] is None
    d = landing.tick(c, 50)  # its poses fresh all along: its terms stay dropped
    assert (d.phase, d.stale_neighbours) == (Phase.LANDING, {"leader"})


def test_our_own_jump_in_flight_shifts_our_reference_by_it_and_lands():
    c, mocap = flying_left()
    st = c.state
    assert st.reference_enu_m is not None and st.home_enu_m is not None
    ref, home = st.reference_enu_m, st.home_enu_m
    error = vec.sub(ref, mocap.positions["left"])
    shift(c, mocap, "left", (0.0, -0.6, 0.0))
    assert st.reference_enu_m == pytest.approx(vec.add(ref, (0.0, -0.6, 0.0)))
    assert st.home_enu_m == pytest.approx(vec.add(home, (0.0, -0.6, 0.0)))
    d = landing.tick(c)
    assert d.phase == Phase.LANDING and d.stale_neighbours == frozenset()
    assert st.supervisor.failsafe.startswith("mocap body left jumped 0.60 m (0.00, -0.60, 0.00)")
    # Where the reference is from the vehicle horizontally: as before the jump, not 0.6 m off.
    after = vec.sub(st.reference_enu_m, st.filter.position_enu_m)
    assert after[:2] == pytest.approx(error[:2], abs=1e-6)


def test_a_restart_without_a_jump_changes_nothing():
    c, mocap = flying_left()
    ref = c.state.reference_enu_m
    shift(c, mocap, "leader", (0.0, -0.1, 0.0))
    shift(c, mocap, "left", (0.1, 0.0, 0.0))
    shift(c, mocap, "load", (0.0, 0.0, 0.5))  # a body that is no neighbour of ours
    assert c.state.pose_jumps is None
    assert c.state.reference_enu_m == ref
    d = landing.tick(c, 3)
    assert (d.phase, d.stale_neighbours) == (Phase.ACTIVE, frozenset())


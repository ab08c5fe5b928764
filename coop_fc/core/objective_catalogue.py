"""The catalogue of objectives: which terms each agent runs, built from one typed spec.

Kinds (thesis equation numbers):

- `failsafe`: ψ = 0 (§4.2.4); only damping and gravity compensation remain.
- `bounded_altitude`: k s ln cosh((z − z_d)/s) for every agent (4.41).
- `passive_formation`: the leader holds its reference position (4.44); others run ψ = 0.
- `academic`: chapter-4 example (4.46): agent 1 (the leader) holds its reference position,
  agent 2 its reference altitude (the text of (4.51) writes y_1 there; (4.46)–(4.47) give y_2).
- `leader_follower`: Theorem 5.2.1 in 3D. Leader: k_p1 (p_1 − p_1,d). Follower: align x with the
  leader (k_p2 (x_2 − x_1)), keep spacing d on y with the barrier of (5.6), hold altitude z_2,d.
- `formation`: n agents. The leader holds its reference; each follower holds its offset from the
  leader; every pair keeps a one-sided spacing barrier of radius `separation_radius_m`.

While landing an agent runs `landing_terms` of its terms: the same for every kind but
`formation`, whose followers keep their offset from the leader horizontally only and hold their
altitude on a landing ramp of their own, as the leader and the two-drone follower do already.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from coop_fc.core.checks import KeyedValueError, require_positive
from coop_fc.core.objectives import (
    AlignWith,
    AltitudeHold,
    BoundedAltitude,
    HorizontalOffsetFrom,
    OffsetFrom,
    PositionHold,
    SeparationBarrier,
    SpacingBarrier,
    Term,
)
from coop_fc.core.vec import Vec3

ObjectiveKind = Literal[
    "failsafe", "bounded_altitude", "passive_formation", "academic", "leader_follower", "formation"
]


@dataclass(frozen=True)
class ObjectiveSpec:
    """Team-wide objective choice and gains; each agent builds its own terms from it."""

    kind: ObjectiveKind
    leader: str = "leader"
    """Body (agent) name of the leader, as tracked by mocap/zenoh."""
    leader_gain_n_per_m: float = 2.0
    """k_p1 (or k_y for `bounded_altitude`, in N)."""
    follower_gain_n_per_m: float = 2.0
    """k_p2: follower alignment, altitude and spacing-barrier gain."""
    spacing_m: float = 1.0
    """d: leader–follower spacing on y (`leader_follower`)."""
    barrier_max_gradient_n: float = 5.0
    """Bound on any barrier gradient near contact (keeps the law finite and bounded)."""
    altitude_scale_m: float = 1.0
    """s of `bounded_altitude`."""
    offsets_enu_m: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    """`formation`: each follower's offset from the leader, ENU, m."""
    separation_radius_m: float = 0.8
    """`formation`: pairwise barrier radius (must not exceed any pair's formation distance)."""
    separation_gain_n: float = 1.0

    def validate(self) -> None:
        require_positive(
            self, "leader_gain_n_per_m", "follower_gain_n_per_m", "spacing_m",
            "barrier_max_gradient_n", "altitude_scale_m", "separation_radius_m",
            "separation_gain_n",
        )
        if self.kind == "formation":
            self._validate_formation()

    def _validate_formation(self) -> None:
        if self.leader in self.offsets_enu_m:
            raise KeyedValueError("offsets_enu_m", f"must not list the leader {self.leader!r}")
        points = {self.leader: (0.0, 0.0, 0.0), **self.offsets_enu_m}
        names = sorted(points)
        for i, a in enumerate(names):
            for b in names[i + 1:]:
                gap = math.dist(points[a], points[b])
                if gap < self.separation_radius_m:
                    raise KeyedValueError(
                        "separation_radius_m",
                        f"the formation places {a!r} and {b!r} {gap:.3g} m apart, inside "
                        f"separation_radius_m = {self.separation_radius_m:g} m: the barrier "
                        "would never let the formation be reached"
                    )


def build_terms(spec: ObjectiveSpec, agent: str) -> tuple[Term, ...]:
    """The terms agent `agent` evaluates under `spec` (validated first)."""
    spec.validate()
    is_leader = agent == spec.leader
    k1, k2 = spec.leader_gain_n_per_m, spec.follower_gain_n_per_m
    if spec.kind == "failsafe":
        return ()
    if spec.kind == "bounded_altitude":
        gain = k1 if is_leader else k2
        return (BoundedAltitude(gain, spec.altitude_scale_m),)
    if spec.kind == "passive_formation":
        return (PositionHold(k1),) if is_leader else ()
    if spec.kind == "academic":
        return (PositionHold(k1),) if is_leader else (AltitudeHold(k2),)
    if spec.kind == "leader_follower":
        if is_leader:
            return (PositionHold(k1),)
        return (
            AlignWith(spec.leader, k2, "x"),
            SpacingBarrier(spec.leader, k2, spec.spacing_m, spec.barrier_max_gradient_n, "y"),
            AltitudeHold(k2),
        )
    if spec.kind == "formation":
        return _formation_terms(spec, agent)
    raise KeyedValueError("kind", f"unknown objective kind {spec.kind!r}")


def _formation_terms(spec: ObjectiveSpec, agent: str) -> tuple[Term, ...]:
    points: dict[str, Vec3] = {spec.leader: (0.0, 0.0, 0.0), **spec.offsets_enu_m}
    if agent not in points:
        known = ", ".join(sorted(points))
        raise KeyedValueError("offsets_enu_m", f"agent {agent!r} is not in the formation "
                              f"(members: {known})")
    own = points[agent]
    terms: list[Term] = []
    if agent == spec.leader:
        terms.append(PositionHold(spec.leader_gain_n_per_m))
    else:
        terms.append(OffsetFrom(spec.leader, own, spec.follower_gain_n_per_m))
    for other in sorted(points):
        if other == agent:
            continue
        o = points[other]
        escape = (own[0] - o[0], own[1] - o[1], own[2] - o[2])
        terms.append(
            SeparationBarrier(
                other, spec.separation_gain_n, spec.separation_radius_m,
                spec.barrier_max_gradient_n, escape,
            )
        )
    return tuple(terms)


def landing_terms(terms: tuple[Term, ...]) -> tuple[Term, ...]:
    """The terms an agent runs while landing, from those it flies with (idempotent).

    Each offset from a body (a formation follower's from the leader) is held horizontally only,
    and an altitude term of the same gain holds the agent on its own landing reference, as the
    two-drone follower's altitude term of Th. 5.2.1 does: a leader that does not descend (taken
    by its pilot, or hovering on its autopilot after its companion was lost) no longer holds its
    followers up. Every other term is kept as it is; with no offset the terms are returned
    unchanged (the same tuple).
    """
    if not any(isinstance(term, OffsetFrom) for term in terms):
        return terms
    out: list[Term] = []
    for term in terms:
        if isinstance(term, OffsetFrom):
            o, k = term.offset_enu_m, term.gain_n_per_m
            out += [HorizontalOffsetFrom(term.body, (o[0], o[1]), k), AltitudeHold(k)]
        else:
            out.append(term)
    return tuple(out)

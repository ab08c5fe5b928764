"""Objective terms ψ_i: value, gradient ∂ψ_i/∂p_i, and the bodies each term needs.

Each agent descends the gradient of **its own** objective ψ_i with respect to its own position p_i.
This is how the thesis' chapter-5 law works: (5.5)/(5.6) list per-agent gradients that are not the
gradient of one joint function (the follower's k_p2 (x_2 − x_1) has no counterpart −k_p2 (x_2 − x_1)
in the leader's row), so a term here is a per-agent potential, evaluated by that agent alone.

A term is a frozen dataclass with `name`, `needs` (names of the tracked bodies whose positions it
reads, besides the agent's own), `reference_axes` (the ENU axes of `p_ref` it reads: a flight
log's plot draws only those as the agent's reference) and `evaluate(p, bodies, p_ref) → (ψ,
∂ψ/∂p)`. `p_ref` is the agent's current reference position (ENU, m) from the operator or
mission. Positions in metres (ENU), ψ in joules (N·m), gradients in newtons. Every term
satisfies ψ ≥ 0, ψ = 0 exactly on its desired set, and returns finite values for every finite
input.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal, Protocol

from coop_fc.core.checks import KeyedValueError, require_positive
from coop_fc.core.vec import Vec3

Axis = Literal["x", "y", "z"]
_AXIS_INDEX: dict[str, int] = {"x": 0, "y": 1, "z": 2}


class Term(Protocol):
    """One additive part ψ_i of an agent's objective."""

    @property
    def name(self) -> str: ...

    @property
    def needs(self) -> tuple[str, ...]: ...

    @property
    def reference_axes(self) -> tuple[int, ...]: ...

    def evaluate(
        self, p: Vec3, bodies: Mapping[str, Vec3], p_ref: Vec3
    ) -> tuple[float, Vec3]: ...

    def validate(self) -> None:
        """Raise ValueError naming the first field out of its range (a gain or length not
        positive and finite, an empty body name)."""
        ...


def _unit(axis: int, value: float) -> Vec3:
    if axis == 0:
        return (value, 0.0, 0.0)
    if axis == 1:
        return (0.0, value, 0.0)
    return (0.0, 0.0, value)


def _require_body(body: str) -> None:
    if not body:
        raise KeyedValueError("body", "must name a mocap body, got ''")


def log_cosh(x: float) -> float:
    """ln cosh x without overflow for large |x|."""
    a = abs(x)
    return a + math.log1p(math.exp(-2.0 * a)) - math.log(2.0)


@dataclass(frozen=True)
class PositionHold:
    """ψ = k/2 ‖p − p_ref‖²: the leader's term of the passive formation (4.44) and of Th. 5.2.1."""

    gain_n_per_m: float

    def validate(self) -> None:
        require_positive(self, "gain_n_per_m")

    @property
    def name(self) -> str:
        return "position_hold"

    @property
    def needs(self) -> tuple[str, ...]:
        return ()

    @property
    def reference_axes(self) -> tuple[int, ...]:
        return (0, 1, 2)

    def evaluate(self, p: Vec3, bodies: Mapping[str, Vec3], p_ref: Vec3) -> tuple[float, Vec3]:
        k = self.gain_n_per_m
        e = (p[0] - p_ref[0], p[1] - p_ref[1], p[2] - p_ref[2])
        return 0.5 * k * (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]), (k * e[0], k * e[1], k * e[2])


@dataclass(frozen=True)
class AltitudeHold:
    """ψ = k/2 (z − z_ref)²: agent 2's term of (4.46) and the follower's altitude in Th. 5.2.1."""

    gain_n_per_m: float

    def validate(self) -> None:
        require_positive(self, "gain_n_per_m")

    @property
    def name(self) -> str:
        return "altitude_hold"

    @property
    def needs(self) -> tuple[str, ...]:
        return ()

    @property
    def reference_axes(self) -> tuple[int, ...]:
        return (2,)

    def evaluate(self, p: Vec3, bodies: Mapping[str, Vec3], p_ref: Vec3) -> tuple[float, Vec3]:
        e = p[2] - p_ref[2]
        return 0.5 * self.gain_n_per_m * e * e, (0.0, 0.0, self.gain_n_per_m * e)


@dataclass(frozen=True)
class BoundedAltitude:
    """ψ = k s ln cosh((z − z_ref)/s), the bounded altitude objective (4.41).

    Gradient k tanh((z − z_ref)/s): bounded by k (property (4.28) with ρ = k), slope k/s at the
    reference. The thesis has s = 1 m.
    """

    gain_n: float
    length_scale_m: float = 1.0

    def validate(self) -> None:
        require_positive(self, "gain_n", "length_scale_m")

    @property
    def name(self) -> str:
        return "bounded_altitude"

    @property
    def needs(self) -> tuple[str, ...]:
        return ()

    @property
    def reference_axes(self) -> tuple[int, ...]:
        return (2,)

    def evaluate(self, p: Vec3, bodies: Mapping[str, Vec3], p_ref: Vec3) -> tuple[float, Vec3]:
        s = self.length_scale_m
        a = (p[2] - p_ref[2]) / s
        return self.gain_n * s * log_cosh(a), (0.0, 0.0, self.gain_n * math.tanh(a))


@dataclass(frozen=True)
class AlignWith:
    """ψ = k/2 (p_axis − b_axis)²: share one coordinate with body b (Th. 5.2.1: x_2 → x_1)."""

    body: str
    gain_n_per_m: float
    axis: Axis = "x"

    def validate(self) -> None:
        _require_body(self.body)
        require_positive(self, "gain_n_per_m")

    @property
    def name(self) -> str:
        return f"align_{self.axis}:{self.body}"

    @property
    def needs(self) -> tuple[str, ...]:
        return (self.body,)

    @property
    def reference_axes(self) -> tuple[int, ...]:
        return ()

    def evaluate(self, p: Vec3, bodies: Mapping[str, Vec3], p_ref: Vec3) -> tuple[float, Vec3]:
        i = _AXIS_INDEX[self.axis]
        e = p[i] - bodies[self.body][i]
        return 0.5 * self.gain_n_per_m * e * e, _unit(i, self.gain_n_per_m * e)


@dataclass(frozen=True)
class OffsetFrom:
    """ψ = k/2 ‖p − (b + o)‖²: hold offset o (ENU, m) from body b (n-agent formation)."""

    body: str
    offset_enu_m: Vec3
    gain_n_per_m: float

    def validate(self) -> None:
        _require_body(self.body)
        require_positive(self, "gain_n_per_m")
        if not all(map(math.isfinite, self.offset_enu_m)):
            raise KeyedValueError("offset_enu_m", f"must be finite, got {self.offset_enu_m}")

    @property
    def name(self) -> str:
        return f"offset_from:{self.body}"

    @property
    def needs(self) -> tuple[str, ...]:
        return (self.body,)

    @property
    def reference_axes(self) -> tuple[int, ...]:
        return ()

    def evaluate(self, p: Vec3, bodies: Mapping[str, Vec3], p_ref: Vec3) -> tuple[float, Vec3]:
        b, o, k = bodies[self.body], self.offset_enu_m, self.gain_n_per_m
        e = (p[0] - b[0] - o[0], p[1] - b[1] - o[1], p[2] - b[2] - o[2])
        return 0.5 * k * (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]), (k * e[0], k * e[1], k * e[2])


@dataclass(frozen=True)
class HorizontalOffsetFrom:
    """ψ = k/2 ‖(p − (b + o))_xy‖²: hold offset o (ENU, m) from body b horizontally only.

    A formation follower's offset while landing (`objective_catalogue.landing_terms`): its
    altitude then follows a ramp of its own, not the leader's height."""

    body: str
    offset_xy_m: tuple[float, float]
    gain_n_per_m: float

    def validate(self) -> None:
        _require_body(self.body)
        require_positive(self, "gain_n_per_m")
        if not all(map(math.isfinite, self.offset_xy_m)):
            raise KeyedValueError("offset_xy_m", f"must be finite, got {self.offset_xy_m}")

    @property
    def name(self) -> str:
        return f"offset_xy_from:{self.body}"

    @property
    def needs(self) -> tuple[str, ...]:
        return (self.body,)

    @property
    def reference_axes(self) -> tuple[int, ...]:
        return ()

    def evaluate(self, p: Vec3, bodies: Mapping[str, Vec3], p_ref: Vec3) -> tuple[float, Vec3]:
        b, o, k = bodies[self.body], self.offset_xy_m, self.gain_n_per_m
        ex, ey = p[0] - b[0] - o[0], p[1] - b[1] - o[1]
        return 0.5 * k * (ex * ex + ey * ey), (k * ex, k * ey, 0.0)


def _clamp_radius(gain: float, spacing_m: float, max_gradient_n: float) -> float:
    """Separation below which the barrier gradient k(1/r − 1/d) would exceed max_gradient_n."""
    return 1.0 / (max_gradient_n / gain + 1.0 / spacing_m)


def _barrier(gain: float, spacing_m: float, max_gradient_n: float, r: float) -> tuple[float, float]:
    """Potential k(r/d − ln(r/d) − 1) and its derivative k(1/d − 1/r) for separation r ≥ 0.

    Below r_c the derivative is held at −max_gradient_n and the potential continued linearly,
    so value and gradient stay consistent, finite and bounded down to r = 0.
    """
    d = spacing_m
    r_c = _clamp_radius(gain, d, max_gradient_n)
    if r >= r_c:
        return gain * (r / d - math.log(r / d) - 1.0), gain * (1.0 / d - 1.0 / r)
    value_c = gain * (r_c / d - math.log(r_c / d) - 1.0)
    return value_c + max_gradient_n * (r_c - r), -max_gradient_n


@dataclass(frozen=True)
class SpacingBarrier:
    """The spacing term of Th. 5.2.1 (5.6) on one axis, Δ = p_axis − b_axis:

        ψ = k (|Δ|/d − ln|Δ| + ln d − 1) ≥ 0,   ∂ψ/∂Δ = k (Δ/(d|Δ|) − 1/Δ)

    zero at |Δ| = d, repelling as Δ → 0. Near Δ = 0 the gradient magnitude is clamped to
    `max_gradient_n` (reached at |Δ| = 1/(max_gradient_n/k + 1/d)); at Δ = 0 exactly it pushes
    toward the configured side (+Δ, as in (5.2): y_2 − y_1 = d).
    """

    body: str
    gain_n: float
    spacing_m: float
    max_gradient_n: float
    axis: Axis = "y"

    def validate(self) -> None:
        _require_body(self.body)
        require_positive(self, "gain_n", "spacing_m", "max_gradient_n")

    @property
    def name(self) -> str:
        return f"spacing_{self.axis}:{self.body}"

    @property
    def needs(self) -> tuple[str, ...]:
        return (self.body,)

    @property
    def reference_axes(self) -> tuple[int, ...]:
        return ()

    def evaluate(self, p: Vec3, bodies: Mapping[str, Vec3], p_ref: Vec3) -> tuple[float, Vec3]:
        i = _AXIS_INDEX[self.axis]
        delta = p[i] - bodies[self.body][i]
        value, slope = _barrier(self.gain_n, self.spacing_m, self.max_gradient_n, abs(delta))
        side = -1.0 if delta < 0.0 else 1.0
        return value, _unit(i, side * slope)


@dataclass(frozen=True)
class SeparationBarrier:
    """One-sided 3D spacing barrier to body b, r = ‖p − b‖:

        ψ = k (r/d − ln(r/d) − 1) for r < d, 0 beyond (C¹ at r = d)

    repelling when closer than d. Gradient magnitude clamped to `max_gradient_n` near r = 0; at
    r = 0 exactly it pushes along `escape_direction_enu` (the intended relative position).
    """

    body: str
    gain_n: float
    radius_m: float
    max_gradient_n: float
    escape_direction_enu: Vec3 = (1.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        _require_body(self.body)
        require_positive(self, "gain_n", "radius_m", "max_gradient_n")
        n = math.hypot(*self.escape_direction_enu)
        if not (n > 0.0 and math.isfinite(n)):
            raise KeyedValueError("escape_direction_enu", f"the separation barrier to "
                                  f"{self.body!r} needs a finite, non-zero escape direction")

    @property
    def name(self) -> str:
        return f"separation:{self.body}"

    @property
    def needs(self) -> tuple[str, ...]:
        return (self.body,)

    @property
    def reference_axes(self) -> tuple[int, ...]:
        return ()

    def evaluate(self, p: Vec3, bodies: Mapping[str, Vec3], p_ref: Vec3) -> tuple[float, Vec3]:
        b = bodies[self.body]
        e = (p[0] - b[0], p[1] - b[1], p[2] - b[2])
        r = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
        if r >= self.radius_m:
            return 0.0, (0.0, 0.0, 0.0)
        value, slope = _barrier(self.gain_n, self.radius_m, self.max_gradient_n, r)
        if r > 0.0:
            u = (e[0] / r, e[1] / r, e[2] / r)
        else:
            d = self.escape_direction_enu
            n = math.hypot(*d)
            u = (d[0] / n, d[1] / n, d[2] / n)
        return value, (slope * u[0], slope * u[1], slope * u[2])


@dataclass(frozen=True)
class ObjectiveValue:
    """An agent's objective evaluated at one instant."""

    gradient_n: Vec3
    """Σ ∂ψ_i/∂p_i over the terms evaluated, N (ENU)."""
    psi: float
    """Σ ψ_i over the terms evaluated, J."""
    terms: tuple[tuple[str, float], ...]
    """(name, ψ) of each term evaluated, in order."""
    dropped: tuple[str, ...]
    """Names of the terms left out because a body they need had no position."""


ObjectiveSum = tuple[Vec3, float, tuple[tuple[str, float], ...], tuple[str, ...], tuple[str, ...]]
"""(Σ ∂ψ_i/∂p_i, Σ ψ_i, (name, ψ_i) of the terms evaluated, their names, the names dropped)."""


class Objective:
    """`evaluate_objective` for fixed terms (the per-tick form): each term's name, needs and
    evaluate method are looked up once; calling it returns an `ObjectiveSum`."""

    __slots__ = ("_entries", "names")

    def __init__(self, terms: tuple[Term, ...]) -> None:
        self._entries = tuple((term.name, term.needs, term.evaluate) for term in terms)
        self.names = tuple(name for name, _, _ in self._entries)
        """Names of all the terms, in order."""

    def __call__(
        self, p: Vec3, bodies: Mapping[str, Vec3 | None], p_ref: Vec3
    ) -> ObjectiveSum:
        gx = gy = gz = psi = 0.0
        values: list[tuple[str, float]] = []
        dropped: list[str] | None = None
        present: dict[str, Vec3] = {}
        get = bodies.get
        for name, needs, evaluate in self._entries:
            for body in needs:
                pos = get(body)
                if pos is None:
                    if dropped is None:
                        dropped = []
                    dropped.append(name)
                    break
                present[body] = pos
            else:
                value, grad = evaluate(p, present, p_ref)
                gx += grad[0]
                gy += grad[1]
                gz += grad[2]
                psi += value
                values.append((name, value))
        if dropped is None:
            return (gx, gy, gz), psi, tuple(values), self.names, ()
        active = tuple(name for name, _ in values)
        return (gx, gy, gz), psi, tuple(values), active, tuple(dropped)


def evaluate_objective(
    terms: tuple[Term, ...],
    p: Vec3,
    bodies: Mapping[str, Vec3 | None],
    p_ref: Vec3,
) -> ObjectiveValue:
    """Sum the terms whose bodies are all present; drop (and report) exactly the others.

    A body given as None (stale) or absent from `bodies` counts as missing.
    """
    gradient, psi, values, _, dropped = Objective(terms)(p, bodies, p_ref)
    return ObjectiveValue(gradient, psi, values, dropped)

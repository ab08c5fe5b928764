"""Typed description of a 3D world: vehicles, load, cables, ground, wind (loaded from TOML).

World frame ENU (z up), body frames FLU, SI units. Inertias are principal (diagonal in the body
frame): a quadrotor X frame, a thin cylinder and a flat plate all are.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from coop_fc.core.checks import KeyedValueError

Vec3T = tuple[float, float, float]


@dataclass(frozen=True)
class RotorSpec:
    """One rotor: hub position in the body frame and spin sense."""

    position_flu_m: Vec3T
    # +1: spins counter-clockwise seen from above (its drag torque yaws the body clockwise).
    spin: int

    def validate(self) -> None:
        if self.spin not in (-1, 1):
            raise KeyedValueError("spin", f"must be +1 or -1, got {self.spin}")


def quad_x_rotors(arm_length_m: float) -> tuple[RotorSpec, ...]:
    """PX4's quad-X order: 1 front-right CCW, 2 rear-left CCW, 3 front-left CW, 4 rear-right CW."""
    a = arm_length_m * math.sqrt(0.5)
    return (
        RotorSpec((a, -a, 0.0), 1),
        RotorSpec((-a, a, 0.0), 1),
        RotorSpec((a, a, 0.0), -1),
        RotorSpec((-a, -a, 0.0), -1),
    )


@dataclass(frozen=True)
class VehicleSpec:
    """A quadrotor airframe and its motors.

    Rotor thrust is `max_thrust_per_rotor_n * ((1 - f) c + f c²)` for motor command c in [0, 1]
    and f = `thrust_curve_factor` (0: linear, 1: quadratic; PX4 calls the autopilot's belief of
    it THR_MDL_FAC). The rotor's thrust follows its command with a first-order lag.
    """

    mass_kg: float = 1.5
    inertia_kg_m2: Vec3T = (0.015, 0.015, 0.027)
    arm_length_m: float = 0.225
    max_thrust_per_rotor_n: float = 7.36
    thrust_curve_factor: float = 0.0
    motor_time_constant_s: float = 0.03
    # Rotor drag torque per newton of thrust (m), sets yaw authority.
    yaw_torque_per_thrust_m: float = 0.016
    # Linear aerodynamic drag on the airspeed (N per m/s), world axes.
    linear_drag_n_s_m: float = 0.25
    # Cable attachment point, body frame (below the centre of mass).
    cable_attach_flu_m: Vec3T = (0.0, 0.0, -0.05)
    # Height of the landing feet below the centre of mass (feet under the rotor hubs).
    leg_height_m: float = 0.08
    # Safety radius used for the minimum-distance criterion (m).
    radius_m: float = 0.3

    def validate(self) -> None:
        _positive(self.mass_kg, "mass_kg")
        for i, j in enumerate(self.inertia_kg_m2):
            _positive(j, f"inertia_kg_m2[{i}]")
        _positive(self.arm_length_m, "arm_length_m")
        _positive(self.max_thrust_per_rotor_n, "max_thrust_per_rotor_n")
        if not 0.0 <= self.thrust_curve_factor <= 1.0:
            raise KeyedValueError(
                "thrust_curve_factor", f"must be in [0, 1], got {self.thrust_curve_factor}"
            )
        _positive(self.motor_time_constant_s, "motor_time_constant_s")
        _non_negative(self.yaw_torque_per_thrust_m, "yaw_torque_per_thrust_m")
        _non_negative(self.linear_drag_n_s_m, "linear_drag_n_s_m")
        _non_negative(self.leg_height_m, "leg_height_m")
        _positive(self.radius_m, "radius_m")

    @property
    def rotors(self) -> tuple[RotorSpec, ...]:
        return quad_x_rotors(self.arm_length_m)

    @property
    def max_thrust_n(self) -> float:
        return 4.0 * self.max_thrust_per_rotor_n


@dataclass(frozen=True)
class LoadSpec:
    """The carried rigid body.

    `bar`: a thin solid cylinder of `length_m` and `radius_m` along body x, anchors at its ends.
    `plate`: an equilateral triangular plate of side `length_m` in the body x-y plane, anchors at
    its corners (the first on +x). `custom`: `inertia_kg_m2`, `anchors_flu_m` and
    `contact_points_flu_m` given explicitly. Anchors are relative to the centre of mass.
    """

    kind: Literal["bar", "plate", "custom"] = "bar"
    mass_kg: float = 0.3
    length_m: float = 1.0
    radius_m: float = 0.01
    inertia_kg_m2: Vec3T | None = None
    anchors_flu_m: tuple[Vec3T, ...] = ()
    contact_points_flu_m: tuple[Vec3T, ...] = ()
    linear_drag_n_s_m: float = 0.05

    def validate(self) -> None:
        _positive(self.mass_kg, "mass_kg")
        _positive(self.length_m, "length_m")
        _positive(self.radius_m, "radius_m")
        _non_negative(self.linear_drag_n_s_m, "linear_drag_n_s_m")
        if self.kind == "custom":
            for key in ("inertia_kg_m2", "anchors_flu_m", "contact_points_flu_m"):
                if not getattr(self, key):
                    raise KeyedValueError(key, "a custom load needs inertia_kg_m2, anchors_flu_m "
                                          "and contact_points_flu_m")
        else:
            for key in ("inertia_kg_m2", "anchors_flu_m", "contact_points_flu_m"):
                if getattr(self, key):
                    raise KeyedValueError(key, f"a {self.kind} load derives inertia, anchors and "
                                          "contacts itself: leave it out")
        for i, j in enumerate(self.inertia):
            _positive(j, f"inertia_kg_m2[{i}]")

    @property
    def inertia(self) -> Vec3T:
        m, length, r = self.mass_kg, self.length_m, self.radius_m
        if self.kind == "bar":
            transverse = m * (3.0 * r * r + length * length) / 12.0
            return (0.5 * m * r * r, transverse, transverse)
        if self.kind == "plate":
            # Thin equilateral triangle of side a: m a²/24 in plane, m a²/12 normal (centroid)
            return (m * length**2 / 24.0, m * length**2 / 24.0, m * length**2 / 12.0)
        assert self.inertia_kg_m2 is not None
        return self.inertia_kg_m2

    @property
    def anchors(self) -> tuple[Vec3T, ...]:
        if self.kind == "bar":
            h = 0.5 * self.length_m
            return ((h, 0.0, 0.0), (-h, 0.0, 0.0))
        if self.kind == "plate":
            rc = self.length_m / math.sqrt(3.0)
            return tuple(
                (rc * math.cos(a), rc * math.sin(a), 0.0)
                for a in (0.0, 2.0 * math.pi / 3.0, -2.0 * math.pi / 3.0)
            )
        return self.anchors_flu_m

    @property
    def contact_points(self) -> tuple[Vec3T, ...]:
        if self.kind == "bar":
            # On the axis: a round bar has no preferred roll, an off-axis point would roll it.
            h = 0.5 * self.length_m
            return ((h, 0.0, 0.0), (-h, 0.0, 0.0))
        if self.kind == "plate":
            return tuple((x, y, -self.radius_m) for x, y, _ in self.anchors)
        return self.contact_points_flu_m


CableModel = Literal["spring_damper", "smoothed", "inelastic"]

# ArduPilot's SITL slung payload ramps its line's tension in over 10 cm.
DEFAULT_SMOOTHING_BAND_M = 0.1


@dataclass(frozen=True)
class CableSpec:
    """A massless tension-only cable from a vehicle's attach point to a load anchor.

    Every model carries nothing while slack (stretch s <= 0) and clamps its tension at zero (the
    damping term alone never pushes: a cable cannot). `model`:

    - `spring_damper`: tension `stiffness s + damping ds/dt`.
    - `smoothed`: the same law on an effective stretch e(s) that ramps in over
      `smoothing_band_m` (`smoothed_stretch`): tension `stiffness e + damping de/dt`, C¹ in s at
      both ends of the band, the spring-damper shifted by half the band beyond it.
    - `inelastic`: the spring-damper while taut; on the step the cable turns taut while its ends
      separate, an impulse along it removes their separation velocity at once (a perfectly
      inelastic jerk, `World.cable_jerks`).
    """

    vehicle: int
    anchor: int
    length_m: float = 1.0
    stiffness_n_m: float = 2000.0
    damping_n_s_m: float = 4.0
    model: CableModel = "spring_damper"
    # A `smoothed` cable's transition band of stretch (m); None: DEFAULT_SMOOTHING_BAND_M.
    smoothing_band_m: float | None = None

    def validate(self) -> None:
        for key in ("vehicle", "anchor"):
            if getattr(self, key) < 0:
                raise KeyedValueError(key, f"is an index, from 0, got {getattr(self, key)}")
        _positive(self.length_m, "length_m")
        _positive(self.stiffness_n_m, "stiffness_n_m")
        _non_negative(self.damping_n_s_m, "damping_n_s_m")
        if self.smoothing_band_m is not None:
            if self.model != "smoothed":
                raise KeyedValueError("smoothing_band_m", f"only a smoothed cable has a band "
                                      f"(model = 'smoothed'), this one is {self.model!r}: leave "
                                      "it out")
            _positive(self.smoothing_band_m, "smoothing_band_m")

    @property
    def band_m(self) -> float:
        """The transition band of a `smoothed` cable (m), 0 for the other models."""
        if self.model != "smoothed":
            return 0.0
        return DEFAULT_SMOOTHING_BAND_M if self.smoothing_band_m is None else self.smoothing_band_m


def smoothed_stretch(stretch_m: float, band_m: float) -> tuple[float, float]:
    """A `smoothed` cable's effective stretch e(s) and its slope de/ds at stretch s > 0.

    e = s²/(2 b) inside the band 0 < s < b, s − b/2 beyond: e and de/ds = min(s/b, 1) are
    continuous at both ends, so the tension k e + c (de/ds) ds/dt rises from zero with zero
    slope and joins the spring-damper (shifted by b/2) with its slope. Its elastic energy is
    k `smoothed_energy`.
    """
    if stretch_m < band_m:
        w = stretch_m / band_m
        return 0.5 * w * stretch_m, w
    return stretch_m - 0.5 * band_m, 1.0


def smoothed_energy(stretch_m: float, band_m: float) -> float:
    """∫ e ds from 0 to stretch s > 0 (m²): a smoothed cable of stiffness k stores k times this.
    s³/(6 b) inside the band, ½ (s − b/2)² + b²/24 beyond."""
    if stretch_m < band_m:
        return stretch_m**3 / (6.0 * band_m)
    return 0.5 * (stretch_m - 0.5 * band_m) ** 2 + band_m**2 / 24.0


@dataclass(frozen=True)
class GroundSpec:
    """A flat floor at `height_m`: penalty spring-damper contact with regularised Coulomb friction.

    Stiffness and damping are per contact point. Friction is μN·v/max(|v|, `friction_slip_m_s`):
    exact Coulomb above the slip speed, viscous below it (keeps the explicit step stable).
    """

    enabled: bool = True
    height_m: float = 0.0
    stiffness_n_m: float = 20000.0
    damping_n_s_m: float = 60.0
    friction_coefficient: float = 0.6
    friction_slip_m_s: float = 0.02

    def validate(self) -> None:
        _positive(self.stiffness_n_m, "stiffness_n_m")
        _non_negative(self.damping_n_s_m, "damping_n_s_m")
        _non_negative(self.friction_coefficient, "friction_coefficient")
        _positive(self.friction_slip_m_s, "friction_slip_m_s")


@dataclass(frozen=True)
class GustSpec:
    """A (1 - cos) gust: wind rises from zero to `velocity_enu_m_s` and back over `duration_s`."""

    start_s: float
    duration_s: float
    velocity_enu_m_s: Vec3T

    def validate(self) -> None:
        _non_negative(self.start_s, "start_s")
        _positive(self.duration_s, "duration_s")


@dataclass(frozen=True)
class CrosswindSpec:
    """The thesis' bounded random crosswind (3.55)-(3.56), generalised to 3D.

    Every `hold_s` each vehicle draws a horizontal force with components ~ U(-force_n, force_n)
    (the thesis' w_1) and a body torque with components ~ U(-torque_n_m, torque_n_m) (its w_2),
    held until the next draw. Seeded from the scenario seed.
    """

    force_n: float = 0.0
    torque_n_m: float = 0.0
    hold_s: float = 0.1

    def validate(self) -> None:
        _non_negative(self.force_n, "force_n")
        _non_negative(self.torque_n_m, "torque_n_m")
        _positive(self.hold_s, "hold_s")


@dataclass(frozen=True)
class WindSpec:
    """Air velocity = steady + gusts; drag acts on each body's airspeed. Crosswind adds forces."""

    steady_enu_m_s: Vec3T = (0.0, 0.0, 0.0)
    gusts: tuple[GustSpec, ...] = ()
    crosswind: CrosswindSpec = field(default_factory=CrosswindSpec)


@dataclass(frozen=True)
class WorldSpec:
    """Everything the physics needs; `vehicles[i]` starts at `start_enu_m[i]`."""

    vehicles: tuple[VehicleSpec, ...]
    start_enu_m: tuple[Vec3T, ...]
    start_yaw_rad: tuple[float, ...]
    load: LoadSpec
    load_start_enu_m: Vec3T
    load_start_yaw_rad: float
    cables: tuple[CableSpec, ...]
    ground: GroundSpec = field(default_factory=GroundSpec)
    wind: WindSpec = field(default_factory=WindSpec)
    gravity_m_s2: float = 9.81
    seed: int = 0

    def validate(self) -> None:
        n = len(self.vehicles)
        if n == 0:
            raise KeyedValueError("vehicles", "at least one vehicle is needed")
        for key in ("start_enu_m", "start_yaw_rad"):
            if len(getattr(self, key)) != n:
                raise KeyedValueError(key, f"needs one entry per vehicle ({n})")
        anchors = len(self.load.anchors)
        for k, c in enumerate(self.cables):
            if c.vehicle >= n:
                raise KeyedValueError(f"cables[{k}].vehicle", f"must be below {n} (there are "
                                      f"{n} vehicles, indexed from 0), got {c.vehicle}")
            if c.anchor >= anchors:
                raise KeyedValueError(f"cables[{k}].anchor", f"must be below {anchors} (the load "
                                      f"has {anchors} anchors, indexed from 0), got {c.anchor}")
        _positive(self.gravity_m_s2, "gravity_m_s2")


def _positive(value: float, name: str) -> None:
    if not value > 0.0:
        raise KeyedValueError(name, f"must be > 0, got {value}")


def _non_negative(value: float, name: str) -> None:
    if not value >= 0.0:
        raise KeyedValueError(name, f"must be >= 0, got {value}")

"""The 3D world: N quadrotors, one rigid load, tension-only cables, a floor with friction, wind.

Pure and deterministic: `World.step(dt_s, motor_commands)` advances the state by one fixed step;
no clock, no I/O. Randomness (the crosswind) comes from a numpy Generator seeded by the spec.

Integrator: semi-implicit (symplectic) Euler — velocities and body rates from this step's forces,
then positions and attitudes from the new velocities. It costs one force evaluation per step
(RK4 costs four, and the real-time target needs the step to be a few tens of µs in CPython), and,
being symplectic, it has no secular energy drift on the conservative part (springs, gravity).
The gyroscopic term ω × Jω of Euler's equations is taken at the step's midpoint rate (an explicit
half-step predictor, then the full step): taken at the step's start it is explicit Euler on a
rotation, which multiplies the rotational energy and angular momentum by about 1 + (h ω)² every
step (a thin bar spinning at 20 rad/s about its axis while it tumbles gained 50 times its energy
in 10 s, the plate 2 % at 4 rad/s); at the midpoint a torque-free body keeps both (test_physics).
Stability of the stiff parts at step h: a cable of stiffness k pulling a mass m needs
h·√(k/m) < 2 and the viscous terms h·c/m < 1; the defaults (k = 2000 N/m, c = 4 N s/m, a 0.15 kg
half-load, h = 1 ms) give 0.12 and 0.03. See docs/simulator.md for the numbers.

The hot path works on Python floats in local variables on purpose: small numpy arrays cost more
in call overhead than the arithmetic they do.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from coop_fc.core import quat, vec
from coop_fc.core.quat import Quat
from coop_fc.core.vec import Vec3
from sitl import SimulationDivergedError
from sitl.physics.spec import WorldSpec, smoothed_energy, smoothed_stretch

# A state component (m, m/s, rad/s; quaternions stay within 1) beyond this has diverged: no lab
# flight comes near it, and a diverging state passes it long before the values MAVLink's float32
# fields cannot carry (beyond 3.4e38), which the SITL would otherwise try to send.
DIVERGED_BEYOND = 1e6
_DIVERGED_SQ = DIVERGED_BEYOND**2


@dataclass(frozen=True)
class BodyState:
    """True state of one rigid body: ENU world, FLU body, q rotates body→world (w, x, y, z)."""

    position_enu_m: Vec3
    velocity_enu_m_s: Vec3
    q_enu_flu: Quat
    omega_flu_rad_s: Vec3


@dataclass(frozen=True)
class CableJerk:
    """An inelastic cable `cable` turning taut at `time_s` (the step's start) while its ends
    separated at `rate_m_s`: the impulse `impulse_n_s` along it, pulling vehicle and load
    together, removed that separation at once."""

    time_s: float
    cable: int
    rate_m_s: float
    impulse_n_s: float

    @property
    def energy_lost_j(self) -> float:
        """The kinetic energy the jerk took: ½ impulse × rate = ½ m_eff rate², m_eff the ends'
        effective mass along the cable."""
        return 0.5 * self.impulse_n_s * self.rate_m_s


class World:
    """Simulated bodies 0..n-1 are the vehicles, body n is the load."""

    def __init__(self, spec: WorldSpec) -> None:
        spec.validate()
        self.spec = spec
        self.n_vehicles = len(spec.vehicles)
        self._time_s = 0.0
        self._g = spec.gravity_m_s2
        self._rng = np.random.default_rng(spec.seed)
        n = self.n_vehicles
        load = spec.load
        self._mass = [v.mass_kg for v in spec.vehicles] + [load.mass_kg]
        self._inertia = [tuple(v.inertia_kg_m2) for v in spec.vehicles] + [tuple(load.inertia)]
        self._drag = [v.linear_drag_n_s_m for v in spec.vehicles] + [load.linear_drag_n_s_m]
        self._state: list[list[float]] = []
        for i in range(n):
            self._state.append(_initial(spec.start_enu_m[i], spec.start_yaw_rad[i]))
        self._state.append(_initial(spec.load_start_enu_m, spec.load_start_yaw_rad))
        # Rotors: per vehicle a tuple of (x, y, spin·yaw coefficient) and the thrust curve.
        self._rotors = [
            tuple((r.position_flu_m[0], r.position_flu_m[1], -r.spin * v.yaw_torque_per_thrust_m)
                  for r in v.rotors)
            for v in spec.vehicles
        ]
        self._rotor_thrust_n = [[0.0, 0.0, 0.0, 0.0] for _ in range(n)]
        self._alpha_dt_s = 0.0
        self._motor_alpha = [0.0] * n
        """Per vehicle 1 − exp(−dt/τ) of the motor lag, for the step `_alpha_dt_s`."""
        # Contact points per body (body frame) and the reach that bounds them.
        self._contacts: list[tuple[Vec3, ...]] = []
        for v in spec.vehicles:
            self._contacts.append(
                tuple((r.position_flu_m[0], r.position_flu_m[1], -v.leg_height_m)
                      for r in v.rotors)
            )
        self._contacts.append(tuple(load.contact_points))
        self._reach = [max(math.sqrt(x * x + y * y + z * z) for x, y, z in c)
                       for c in self._contacts]
        self._contact_flags = [False] * (n + 1)
        anchors = load.anchors
        self._cables = [
            (c.vehicle, spec.vehicles[c.vehicle].cable_attach_flu_m, anchors[c.anchor],
             c.length_m, c.stiffness_n_m, c.damping_n_s_m, c.band_m, c.model == "inelastic")
            for c in spec.cables
        ]
        self._tension_n = [0.0] * len(spec.cables)
        self._stretch_m = [0.0] * len(spec.cables)
        self._jerks: list[CableJerk] = []
        self._crosswind: list[tuple[float, float, float, float, float]] | None = None
        """Per vehicle (w₁ x, w₁ y, w₂ x, w₂ y, w₂ z) of the current hold; None while all zero."""
        self._next_crosswind_s = 0.0
        # Constants of the step, unpacked there in one go (see `step`).
        wind = spec.wind
        self._wind_on = any(c != 0.0 for c in wind.steady_enu_m_s) or bool(wind.gusts)
        gnd = spec.ground
        self._ground = ((gnd.height_m, gnd.stiffness_n_m, gnd.damping_n_s_m,
                         gnd.friction_coefficient, gnd.friction_slip_m_s)
                        if gnd.enabled else None)
        # Per vehicle, in the order `step` unpacks them (mixed floats and tuples).
        self._vehicle_consts: list[tuple[Any, ...]] = []
        for i, v in enumerate(spec.vehicles):
            if len(self._rotors[i]) != 4:
                raise ValueError(f"vehicle {i}: expected 4 rotors, got {len(self._rotors[i])}")
            rotors = tuple(x for rx, ry, kq in self._rotors[i] for x in (-rx, ry, kq))
            # The last entry: None for a spring-damper (the default, one test in the step),
            # else (smoothing band, jerks) of a smoothed or inelastic cable.
            cables = tuple((k, *attach, *anchor, length, stiff, damp,
                            (band, jerk) if band or jerk else None)
                           for k, (j, attach, anchor, length, stiff, damp, band, jerk)
                           in enumerate(self._cables) if j == i)
            self._vehicle_consts.append((
                v.mass_kg, v.mass_kg * self._g, v.linear_drag_n_s_m, *v.inertia_kg_m2,
                v.max_thrust_per_rotor_n, 1.0 - v.thrust_curve_factor, v.thrust_curve_factor,
                *rotors, self._reach[i], self._contacts[i], cables,
            ))
        self._load_drag = (load.linear_drag_n_s_m, load.mass_kg * self._g)
        self._load_consts = (load.mass_kg, *load.inertia, self._reach[n], self._contacts[n])
        jx, jy, jz = load.inertia
        self._load_mass_inertia = (load.mass_kg, jx, jy, jz)

    # ---- read-only access ---------------------------------------------------------------------

    @property
    def time_s(self) -> float:
        return self._time_s

    def vehicle(self, i: int) -> BodyState:
        if not 0 <= i < self.n_vehicles:
            raise IndexError(f"vehicle {i} out of range (0..{self.n_vehicles - 1})")
        return _view(self._state[i])

    def load(self) -> BodyState:
        return _view(self._state[self.n_vehicles])

    def vehicles(self) -> list[BodyState]:
        return [_view(s) for s in self._state[: self.n_vehicles]]

    def vehicle_attitudes(self) -> list[tuple[Quat, Vec3]]:
        """Each vehicle's (q_enu_flu, omega_flu_rad_s), all an inner loop reads: cheaper than
        `vehicles()` at the inner-loop rate."""
        return [((s[6], s[7], s[8], s[9]), (s[10], s[11], s[12]))
                for s in self._state[: self.n_vehicles]]

    @property
    def cable_tensions_n(self) -> tuple[float, ...]:
        """Tension of each cable after the last step, N (>= 0; 0 when slack)."""
        return tuple(self._tension_n)

    @property
    def cable_slack(self) -> tuple[bool, ...]:
        """True for each cable that was not stretched in the last step."""
        return tuple(s <= 0.0 for s in self._stretch_m)

    @property
    def cable_jerks(self) -> tuple[CableJerk, ...]:
        """Every inelastic cable's jerks so far, in the order they happened."""
        return tuple(self._jerks)

    def vehicle_on_ground(self, i: int) -> bool:
        return self._contact_flags[i]

    @property
    def load_on_ground(self) -> bool:
        return self._contact_flags[self.n_vehicles]

    def rotor_thrusts_n(self, i: int) -> tuple[float, ...]:
        return tuple(self._rotor_thrust_n[i])

    def check_finite(self, step_s: float) -> None:
        """SimulationDivergedError, naming the step `step_s` it is run at, unless every body's
        state is finite and within `DIVERGED_BEYOND` (a diverging state passes through huge
        finite values first, which MAVLink's float32 fields cannot carry). One sum of squares
        over the state, cheap enough to run before every read: a nan fails the comparison, an
        overflow is inf."""
        if not sum(sum(map(operator.mul, s, s)) for s in self._state) < _DIVERGED_SQ:
            raise SimulationDivergedError(
                f"non-finite state at t = {self._time_s:.3f} s: sim.step_s = {step_s} s is too "
                "long for the stiffest floor contact or cable on the lightest body (lower it, or "
                "ground.stiffness_n_m / cables' stiffness_n_m, or raise the load's mass)"
            )

    # ---- test and scenario set-up -------------------------------------------------------------

    def set_vehicle_state(self, i: int, state: BodyState) -> None:
        self._state[i] = _flat(state)

    def set_load_state(self, state: BodyState) -> None:
        self._state[self.n_vehicles] = _flat(state)

    def set_rotor_thrusts_n(self, i: int, thrusts_n: Sequence[float]) -> None:
        """Set the motors' lagged thrust states directly (e.g. to start in hover)."""
        if len(thrusts_n) != 4:
            raise ValueError("expected 4 rotor thrusts")
        self._rotor_thrust_n[i] = [float(t) for t in thrusts_n]

    def energy_j(self) -> float:
        """Kinetic + gravitational (from z = 0) + cable spring energy of the current state, J (a
        smoothed cable's k ∫ e ds, e its effective stretch)."""
        e = 0.0
        for b, s in enumerate(self._state):
            m, inertia = self._mass[b], self._inertia[b]
            e += 0.5 * m * (s[3] ** 2 + s[4] ** 2 + s[5] ** 2) + m * self._g * s[2]
            e += 0.5 * (inertia[0] * s[10] ** 2 + inertia[1] * s[11] ** 2 + inertia[2] * s[12] ** 2)
        load = self._state[self.n_vehicles]
        for i, attach, anchor, length, k, _, band, _ in self._cables:
            pa = _point(self._state[i], attach)
            pb = _point(load, anchor)
            stretch = math.dist(pa, pb) - length
            if stretch > 0.0:
                e += k * smoothed_energy(stretch, band) if band else 0.5 * k * stretch * stretch
        return e

    # ---- the step -----------------------------------------------------------------------------

    def step(self, dt_s: float, motor_commands: Sequence[Sequence[float]]) -> None:
        """Advance by dt_s (s) with each vehicle's 4 motor commands in [0, 1] (clipped).

        One pass per vehicle (its rotors, cables, contacts and integration), then the load: the
        cables read the load's state from the start of the step and the load integrates last, so
        this is the same computation as summing all forces first. Inlined on purpose (see the
        module docstring); `energy_j` and the tests check it."""
        n = self.n_vehicles
        if len(motor_commands) != n:
            raise ValueError(f"expected motor commands for {n} vehicles, got {len(motor_commands)}")
        if not 0.0 < dt_s <= 0.01:
            raise ValueError(f"dt_s must be in (0, 0.01], got {dt_s}")
        if dt_s != self._alpha_dt_s:
            self._alpha_dt_s = dt_s
            self._motor_alpha = [1.0 - math.exp(-dt_s / v.motor_time_constant_s)
                                 for v in self.spec.vehicles]
        t = self._time_s
        if self._wind_on:
            wx_air, wy_air, wz_air = self._air_velocity(t)
        else:
            wx_air = wy_air = wz_air = 0.0
        if t >= self._next_crosswind_s:
            self._draw_crosswind()
        crosswind = self._crosswind
        sqrt = math.sqrt
        states = self._state
        thrusts_n = self._rotor_thrust_n
        alphas = self._motor_alpha
        tension_n = self._tension_n
        stretch_m = self._stretch_m
        flags = self._contact_flags
        ground = self._ground
        gh = ground[0] if ground is not None else 0.0

        # The load: rotation (body→world) and force/torque accumulators.
        (lpx, lpy, lpz, lvx, lvy, lvz, lqw, lqx, lqy, lqz, lox, loy, loz) = states[n]
        xx, yy, zz = lqx * lqx, lqy * lqy, lqz * lqz
        xy, xz, yz = lqx * lqy, lqx * lqz, lqy * lqz
        wx, wy, wz = lqw * lqx, lqw * lqy, lqw * lqz
        l0, l1, l2 = 1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy)
        l3, l4, l5 = 2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx)
        l6, l7, l8 = 2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy)
        c, mg = self._load_drag
        lfx, lfy, lfz = c * (wx_air - lvx), c * (wy_air - lvy), c * (wz_air - lvz) - mg
        ltx = lty = ltz = 0.0

        for i in range(n):
            (m, mg, c, jx, jy, jz, tmax, omf, fac,
             rx0, ry0, kq0, rx1, ry1, kq1, rx2, ry2, kq2, rx3, ry3, kq3,
             reach, contacts, cables) = self._vehicle_consts[i]
            (px, py, pz, vx, vy, vz, qw, qx, qy, qz, ox, oy, oz) = states[i]
            xx, yy, zz = qx * qx, qy * qy, qz * qz
            xy, xz, yz = qx * qy, qx * qz, qy * qz
            wx, wy, wz = qw * qx, qw * qy, qw * qz
            r0, r1, r2 = 1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy)
            r3, r4, r5 = 2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx)
            r6, r7, r8 = 2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy)

            # Rotors: first-order lag of each rotor's thrust towards its commanded thrust
            # T_max ((1 - f) c + f c²); the rotor moment (y f, -x f) and drag torque k f.
            alpha = alphas[i]
            t0, t1, t2, t3 = thrusts_n[i]
            c0, c1, c2, c3 = motor_commands[i]
            c0 = 0.0 if not c0 > 0.0 else (1.0 if c0 > 1.0 else c0)
            c1 = 0.0 if not c1 > 0.0 else (1.0 if c1 > 1.0 else c1)
            c2 = 0.0 if not c2 > 0.0 else (1.0 if c2 > 1.0 else c2)
            c3 = 0.0 if not c3 > 0.0 else (1.0 if c3 > 1.0 else c3)
            t0 += alpha * (tmax * (omf * c0 + fac * c0 * c0) - t0)
            t1 += alpha * (tmax * (omf * c1 + fac * c1 * c1) - t1)
            t2 += alpha * (tmax * (omf * c2 + fac * c2 * c2) - t2)
            t3 += alpha * (tmax * (omf * c3 + fac * c3 * c3) - t3)
            thrusts_n[i] = [t0, t1, t2, t3]
            total = t0 + t1 + t2 + t3
            tx = ry0 * t0 + ry1 * t1 + ry2 * t2 + ry3 * t3
            ty = rx0 * t0 + rx1 * t1 + rx2 * t2 + rx3 * t3  # rx: the hubs' x, negated
            tz = kq0 * t0 + kq1 * t1 + kq2 * t2 + kq3 * t3
            if crosswind is None:
                fx = c * (wx_air - vx) + total * r2
                fy = c * (wy_air - vy) + total * r5
            else:
                w1x, w1y, w2x, w2y, w2z = crosswind[i]
                fx = c * (wx_air - vx) + (total * r2 + w1x)
                fy = c * (wy_air - vy) + (total * r5 + w1y)
                tx += w2x
                ty += w2y
                tz += w2z
            fz = c * (wz_air - vz) - mg + total * r8

            # Cables: tension-only spring-dampers between a vehicle point and a load anchor (a
            # smoothed one on its effective stretch; an inelastic one jerks as it turns taut).
            for k, ax, ay, az, bx, by, bz, length, stiff, damp, model in cables:
                # Vehicle attach point and its velocity (ω × r in body, rotated to world).
                pax = px + r0 * ax + r1 * ay + r2 * az
                pay = py + r3 * ax + r4 * ay + r5 * az
                paz = pz + r6 * ax + r7 * ay + r8 * az
                # Load anchor.
                dx = lpx + l0 * bx + l1 * by + l2 * bz - pax
                dy = lpy + l3 * bx + l4 * by + l5 * bz - pay
                dz = lpz + l6 * bx + l7 * by + l8 * bz - paz
                dist = sqrt(dx * dx + dy * dy + dz * dz)
                stretch = dist - length
                if stretch <= 0.0:
                    stretch_m[k] = stretch
                    tension_n[k] = 0.0
                    continue
                cx, cy, cz = oy * az - oz * ay, oz * ax - ox * az, ox * ay - oy * ax
                vax = vx + r0 * cx + r1 * cy + r2 * cz
                vay = vy + r3 * cx + r4 * cy + r5 * cz
                vaz = vz + r6 * cx + r7 * cy + r8 * cz
                cx, cy, cz = loy * bz - loz * by, loz * bx - lox * bz, lox * by - loy * bx
                vbx = lvx + l0 * cx + l1 * cy + l2 * cz
                vby = lvy + l3 * cx + l4 * cy + l5 * cz
                vbz = lvz + l6 * cx + l7 * cy + l8 * cz
                ux, uy, uz = dx / dist, dy / dist, dz / dist
                rate = (vbx - vax) * ux + (vby - vay) * uy + (vbz - vaz) * uz
                if model is None:
                    stretch_m[k] = stretch
                else:
                    band, jerk = model
                    if jerk and stretch_m[k] <= 0.0 and rate > 0.0:
                        # Taut while separating: the jerk sets both rows' velocities (vehicle
                        # and load) at once; the cables after it see the load's new velocity.
                        vrow, lrow = states[i], states[n]
                        impulse = _jerk(vrow, (r0, r1, r2, r3, r4, r5, r6, r7, r8),
                                        (ax, ay, az), (m, jx, jy, jz), lrow,
                                        (l0, l1, l2, l3, l4, l5, l6, l7, l8), (bx, by, bz),
                                        self._load_mass_inertia, (ux, uy, uz), rate)
                        self._jerks.append(CableJerk(t, k, rate, impulse))
                        vx, vy, vz = vrow[3], vrow[4], vrow[5]
                        ox, oy, oz = vrow[10], vrow[11], vrow[12]
                        lvx, lvy, lvz = lrow[3], lrow[4], lrow[5]
                        lox, loy, loz = lrow[10], lrow[11], lrow[12]
                        rate = 0.0
                    stretch_m[k] = stretch
                    if band:
                        stretch, slope = smoothed_stretch(stretch, band)
                        rate *= slope
                tension = stiff * stretch + damp * rate
                if tension < 0.0:
                    tension = 0.0
                tension_n[k] = tension
                ux *= tension
                uy *= tension
                uz *= tension
                fx += ux
                fy += uy
                fz += uz
                lfx -= ux
                lfy -= uy
                lfz -= uz
                # Torques: r × (Rᵀ F) in each body's frame.
                ex = r0 * ux + r3 * uy + r6 * uz
                ey = r1 * ux + r4 * uy + r7 * uz
                ez = r2 * ux + r5 * uy + r8 * uz
                tx += ay * ez - az * ey
                ty += az * ex - ax * ez
                tz += ax * ey - ay * ex
                ex = -(l0 * ux + l3 * uy + l6 * uz)
                ey = -(l1 * ux + l4 * uy + l7 * uz)
                ez = -(l2 * ux + l5 * uy + l8 * uz)
                ltx += by * ez - bz * ey
                lty += bz * ex - bx * ez
                ltz += bx * ey - by * ex

            # Ground: only bodies whose contact points can reach the floor.
            if ground is not None and pz - reach <= gh:
                acc = [fx, fy, fz, tx, ty, tz]
                flags[i] = _contact(ground, contacts, states[i],
                                    (r0, r1, r2, r3, r4, r5, r6, r7, r8), acc)
                fx, fy, fz, tx, ty, tz = acc
            else:
                flags[i] = False

            states[i] = _stepped(states[i], fx, fy, fz, tx, ty, tz, m, jx, jy, jz, dt_s)

        m, jx, jy, jz, reach, contacts = self._load_consts
        if ground is not None and lpz - reach <= gh:
            acc = [lfx, lfy, lfz, ltx, lty, ltz]
            flags[n] = _contact(ground, contacts, states[n], (l0, l1, l2, l3, l4, l5, l6, l7, l8),
                                acc)
            lfx, lfy, lfz, ltx, lty, ltz = acc
        else:
            flags[n] = False
        states[n] = _stepped(states[n], lfx, lfy, lfz, ltx, lty, ltz, m, jx, jy, jz, dt_s)
        self._time_s = t + dt_s

    def _air_velocity(self, t: float) -> Vec3:
        wind = self.spec.wind
        wx, wy, wz = wind.steady_enu_m_s
        for gust in wind.gusts:
            phase = (t - gust.start_s) / gust.duration_s
            if 0.0 < phase < 1.0:
                a = 0.5 * (1.0 - math.cos(2.0 * math.pi * phase))
                gx, gy, gz = gust.velocity_enu_m_s
                wx, wy, wz = wx + a * gx, wy + a * gy, wz + a * gz
        return (wx, wy, wz)

    def _draw_crosswind(self) -> None:
        cw = self.spec.wind.crosswind
        self._next_crosswind_s += cw.hold_s
        if cw.force_n == 0.0 and cw.torque_n_m == 0.0:
            return
        u = self._rng.uniform(-1.0, 1.0, size=(self.n_vehicles, 5))
        f, m = cw.force_n, cw.torque_n_m
        self._crosswind = [(f * a, f * b, m * c, m * d, m * e) for a, b, c, d, e in u.tolist()]


def _stepped(
    state: list[float], fx: float, fy: float, fz: float, tx: float, ty: float, tz: float,
    m: float, jx: float, jy: float, jz: float, dt_s: float,
) -> list[float]:
    """A body's state row (position, velocity, attitude, body rates) after `dt_s` under the
    world force (fx, fy, fz) (N) and body torque (tx, ty, tz) (N m), mass `m` (kg) and principal
    inertia (jx, jy, jz) (kg m²). Semi-implicit Euler: rates first, then poses from the new
    rates. Euler's equations take the gyroscopic term ω × Jω at the step's midpoint rate (one
    explicit predictor, one corrector): explicit Euler on that term gains energy and angular
    momentum every step; the midpoint keeps both (module docstring)."""
    px, py, pz, vx, vy, vz, qw, qx, qy, qz, ox, oy, oz = state
    hdt = 0.5 * dt_s
    vx += dt_s * fx / m
    vy += dt_s * fy / m
    vz += dt_s * fz / m
    hx, hy, hz = jx * ox, jy * oy, jz * oz
    mx = ox + hdt * (tx - (oy * hz - oz * hy)) / jx
    my = oy + hdt * (ty - (oz * hx - ox * hz)) / jy
    mz = oz + hdt * (tz - (ox * hy - oy * hx)) / jz
    hx, hy, hz = jx * mx, jy * my, jz * mz
    ox += dt_s * (tx - (my * hz - mz * hy)) / jx
    oy += dt_s * (ty - (mz * hx - mx * hz)) / jy
    oz += dt_s * (tz - (mx * hy - my * hx)) / jz
    nw = qw - hdt * (qx * ox + qy * oy + qz * oz)
    nx = qx + hdt * (qw * ox + qy * oz - qz * oy)
    ny = qy + hdt * (qw * oy + qz * ox - qx * oz)
    nz = qz + hdt * (qw * oz + qx * oy - qy * ox)
    inv = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    return [px + dt_s * vx, py + dt_s * vy, pz + dt_s * vz, vx, vy, vz,
            nw * inv, nx * inv, ny * inv, nz * inv, ox, oy, oz]


def _jerk(
    vrow: list[float], r: tuple[float, ...], a: Vec3, vehicle: tuple[float, float, float, float],
    lrow: list[float], rl: tuple[float, ...], b: Vec3, load: tuple[float, float, float, float],
    u: Vec3, rate: float,
) -> float:
    """The impulse (N s) of a perfectly inelastic jerk along a cable, set into the vehicle's and
    the load's state rows `vrow` and `lrow` (their velocities and body rates, in place).

    The cable runs along the world unit vector `u` from the vehicle's point `a` to the load's
    anchor `b` (body frames; rotations `r` and `rl`, row-major body→world), whose ends separate at
    `rate` > 0 (m/s). The impulse P = rate / (1/m_v + 1/m_l + Σ nᵀ J⁻¹ n), n = the point × u in
    each body's frame, pulls the vehicle by +P u and the load by −P u at those points: the
    separation along the cable is zero after it, linear and angular momentum are kept, and the
    kinetic energy falls by ½ P rate. `vehicle` and `load` are (mass, jx, jy, jz)."""
    ux, uy, uz = u
    m, jx, jy, jz = vehicle
    ml, kx, ky, kz = load
    ax, ay, az = a
    bx, by, bz = b
    ex = r[0] * ux + r[3] * uy + r[6] * uz
    ey = r[1] * ux + r[4] * uy + r[7] * uz
    ez = r[2] * ux + r[5] * uy + r[8] * uz
    nx, ny, nz = ay * ez - az * ey, az * ex - ax * ez, ax * ey - ay * ex
    ex = rl[0] * ux + rl[3] * uy + rl[6] * uz
    ey = rl[1] * ux + rl[4] * uy + rl[7] * uz
    ez = rl[2] * ux + rl[5] * uy + rl[8] * uz
    qx, qy, qz = by * ez - bz * ey, bz * ex - bx * ez, bx * ey - by * ex
    inverse_mass = (1.0 / m + nx * nx / jx + ny * ny / jy + nz * nz / jz
                    + 1.0 / ml + qx * qx / kx + qy * qy / ky + qz * qz / kz)
    p = rate / inverse_mass
    vrow[3] += p * ux / m
    vrow[4] += p * uy / m
    vrow[5] += p * uz / m
    vrow[10] += p * nx / jx
    vrow[11] += p * ny / jy
    vrow[12] += p * nz / jz
    lrow[3] -= p * ux / ml
    lrow[4] -= p * uy / ml
    lrow[5] -= p * uz / ml
    lrow[10] -= p * qx / kx
    lrow[11] -= p * qy / ky
    lrow[12] -= p * qz / kz
    return p


def _contact(
    ground: tuple[float, float, float, float, float],
    points: tuple[Vec3, ...],
    s: list[float],
    r: tuple[float, ...],
    acc: list[float],
) -> bool:
    """Add the floor's penalty normal force and regularised Coulomb friction at each contact
    point of body state s (rotation r, row-major body→world) to acc = [F world, τ body]; True
    when a point is below the floor. ground = (height, k, c, μ, slip speed)."""
    h, k_n, c_n, mu, slip = ground
    r0, r1, r2, r3, r4, r5, r6, r7, r8 = r
    pz0, vx0, vy0, vz0 = s[2], s[3], s[4], s[5]
    ox, oy, oz = s[10], s[11], s[12]
    fx0, fy0, fz0, tx0, ty0, tz0 = acc
    touching = False
    for px, py, pz in points:
        depth = h - (pz0 + r6 * px + r7 * py + r8 * pz)
        if depth <= 0.0:
            continue
        touching = True
        cx, cy, cz = oy * pz - oz * py, oz * px - ox * pz, ox * py - oy * px
        vz = vz0 + r6 * cx + r7 * cy + r8 * cz
        normal = k_n * depth - c_n * vz
        if normal <= 0.0:
            continue
        vx = vx0 + r0 * cx + r1 * cy + r2 * cz
        vy = vy0 + r3 * cx + r4 * cy + r5 * cz
        speed = math.sqrt(vx * vx + vy * vy)
        scale = mu * normal / (speed if speed > slip else slip)
        fx, fy = -scale * vx, -scale * vy
        fx0 += fx
        fy0 += fy
        fz0 += normal
        ex = r0 * fx + r3 * fy + r6 * normal
        ey = r1 * fx + r4 * fy + r7 * normal
        ez = r2 * fx + r5 * fy + r8 * normal
        tx0 += py * ez - pz * ey
        ty0 += pz * ex - px * ez
        tz0 += px * ey - py * ex
    acc[:] = fx0, fy0, fz0, tx0, ty0, tz0
    return touching


def _initial(position: Sequence[float], yaw_rad: float) -> list[float]:
    return [float(position[0]), float(position[1]), float(position[2]), 0.0, 0.0, 0.0,
            math.cos(0.5 * yaw_rad), 0.0, 0.0, math.sin(0.5 * yaw_rad), 0.0, 0.0, 0.0]


def _point(s: list[float], r_flu: Vec3) -> Vec3:
    """World position of body point r_flu for flat state s."""
    return vec.add((s[0], s[1], s[2]), quat.rotate((s[6], s[7], s[8], s[9]), r_flu))


def _view(s: list[float]) -> BodyState:
    return BodyState((s[0], s[1], s[2]), (s[3], s[4], s[5]), (s[6], s[7], s[8], s[9]),
                     (s[10], s[11], s[12]))


def _flat(state: BodyState) -> list[float]:
    return [*map(float, state.position_enu_m), *map(float, state.velocity_enu_m_s),
            *map(float, state.q_enu_flu), *map(float, state.omega_flu_rad_s)]

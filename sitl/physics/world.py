"""The 3D world: N quadrotors, one rigid load, tension-only cables, a floor with friction, wind.

Pure and deterministic: `World.step(dt_s, motor_commands)` advances the state by one fixed step;
no clock, no I/O. Randomness (the crosswind) comes from a numpy Generator seeded by the spec.

Integrator: semi-implicit (symplectic) Euler — velocities and body rates from this step's forces,
then positions and attitudes from the new velocities. It costs one force evaluation per step
(RK4 costs four, and the real-time target needs the step to be a few tens of µs in CPython), and,
being symplectic, it has no secular energy drift on the conservative part (springs, gravity).
Stability of the stiff parts at step h: a cable of stiffness k pulling a mass m needs
h·√(k/m) < 2 and the viscous terms h·c/m < 1; the defaults (k = 2000 N/m, c = 4 N s/m, a 0.15 kg
half-load, h = 1 ms) give 0.12 and 0.03. See docs/simulator.md for the numbers.

The hot path works on Python floats in local variables on purpose: small numpy arrays cost more
in call overhead than the arithmetic they do.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from coop_fc.core import quat, vec
from coop_fc.core.quat import Quat
from coop_fc.core.vec import Vec3
from sitl.physics.spec import WorldSpec


@dataclass(frozen=True)
class BodyState:
    """True state of one rigid body: ENU world, FLU body, q rotates body→world (w, x, y, z)."""

    position_enu_m: Vec3
    velocity_enu_m_s: Vec3
    q_enu_flu: Quat
    omega_flu_rad_s: Vec3


class World:
    """Simulated bodies 0..n-1 are the vehicles, body n is the load."""

    def __init__(self, spec: WorldSpec) -> None:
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
        self._motor_alpha: dict[tuple[int, float], float] = {}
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
             c.length_m, c.stiffness_n_m, c.damping_n_s_m)
            for c in spec.cables
        ]
        self._tension_n = [0.0] * len(spec.cables)
        self._stretch_m = [0.0] * len(spec.cables)
        self._crosswind = [(0.0, 0.0, 0.0, 0.0, 0.0)] * n
        self._next_crosswind_s = 0.0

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

    @property
    def cable_tensions_n(self) -> tuple[float, ...]:
        """Tension of each cable after the last step, N (>= 0; 0 when slack)."""
        return tuple(self._tension_n)

    @property
    def cable_slack(self) -> tuple[bool, ...]:
        """True for each cable that was not stretched in the last step."""
        return tuple(s <= 0.0 for s in self._stretch_m)

    def vehicle_on_ground(self, i: int) -> bool:
        return self._contact_flags[i]

    @property
    def load_on_ground(self) -> bool:
        return self._contact_flags[self.n_vehicles]

    def rotor_thrusts_n(self, i: int) -> tuple[float, ...]:
        return tuple(self._rotor_thrust_n[i])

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
        """Kinetic + gravitational (from z = 0) + cable spring energy of the current state, J."""
        e = 0.0
        for b, s in enumerate(self._state):
            m, inertia = self._mass[b], self._inertia[b]
            e += 0.5 * m * (s[3] ** 2 + s[4] ** 2 + s[5] ** 2) + m * self._g * s[2]
            e += 0.5 * (inertia[0] * s[10] ** 2 + inertia[1] * s[11] ** 2 + inertia[2] * s[12] ** 2)
        load = self._state[self.n_vehicles]
        for i, attach, anchor, length, k, _ in self._cables:
            a = _point(self._state[i], attach)
            b = _point(load, anchor)
            stretch = math.dist(a, b) - length
            if stretch > 0.0:
                e += 0.5 * k * stretch * stretch
        return e

    # ---- the step -----------------------------------------------------------------------------

    def step(self, dt_s: float, motor_commands: Sequence[Sequence[float]]) -> None:
        """Advance by dt_s (s) with each vehicle's 4 motor commands in [0, 1] (clipped)."""
        n = self.n_vehicles
        if len(motor_commands) != n:
            raise ValueError(f"expected motor commands for {n} vehicles, got {len(motor_commands)}")
        if not 0.0 < dt_s <= 0.01:
            raise ValueError(f"dt_s must be in (0, 0.01], got {dt_s}")
        t = self._time_s
        g = self._g
        states = self._state
        masses = self._mass
        wx_air, wy_air, wz_air = self._air_velocity(t)
        if t >= self._next_crosswind_s:
            self._draw_crosswind()
        crosswind = self._crosswind

        # Rotation matrices (body→world) and force/torque accumulators.
        rot = []
        force = []
        torque = []
        for b, s in enumerate(states):
            qw, qx, qy, qz = s[6], s[7], s[8], s[9]
            xx, yy, zz = qx * qx, qy * qy, qz * qz
            xy, xz, yz = qx * qy, qx * qz, qy * qz
            wx, wy, wz = qw * qx, qw * qy, qw * qz
            rot.append((
                1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy),
                2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx),
                2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy),
            ))
            c = self._drag[b]
            m = masses[b]
            force.append([c * (wx_air - s[3]), c * (wy_air - s[4]), c * (wz_air - s[5]) - m * g])
            torque.append([0.0, 0.0, 0.0])

        # Rotors: first-order lag of each rotor's thrust towards its commanded thrust.
        for i in range(n):
            vspec = self.spec.vehicles[i]
            key = (i, dt_s)
            alpha = self._motor_alpha.get(key)
            if alpha is None:
                alpha = 1.0 - math.exp(-dt_s / vspec.motor_time_constant_s)
                self._motor_alpha[key] = alpha
            tmax = vspec.max_thrust_per_rotor_n
            fac = vspec.thrust_curve_factor
            thrusts = self._rotor_thrust_n[i]
            cmds = motor_commands[i]
            total = tau_x = tau_y = tau_z = 0.0
            for j, (rx, ry, kq) in enumerate(self._rotors[i]):
                cmd = cmds[j]
                cmd = 0.0 if not cmd > 0.0 else (1.0 if cmd > 1.0 else cmd)
                target = tmax * ((1.0 - fac) * cmd + fac * cmd * cmd)
                f = thrusts[j] + alpha * (target - thrusts[j])
                thrusts[j] = f
                total += f
                tau_x += ry * f
                tau_y -= rx * f
                tau_z += kq * f
            r = rot[i]
            fb = force[i]
            cw = crosswind[i]
            fb[0] += total * r[2] + cw[0]
            fb[1] += total * r[5] + cw[1]
            fb[2] += total * r[8]
            tb = torque[i]
            tb[0] += tau_x + cw[2]
            tb[1] += tau_y + cw[3]
            tb[2] += tau_z + cw[4]

        # Cables: tension-only spring-dampers between a vehicle point and a load anchor.
        ls = states[n]
        lr = rot[n]
        lf = force[n]
        lt = torque[n]
        for k, (i, (ax, ay, az), (bx, by, bz), length, stiff, damp) in enumerate(self._cables):
            s = states[i]
            r = rot[i]
            # Vehicle attach point and its velocity (ω × r in body, rotated to world).
            pax = s[0] + r[0] * ax + r[1] * ay + r[2] * az
            pay = s[1] + r[3] * ax + r[4] * ay + r[5] * az
            paz = s[2] + r[6] * ax + r[7] * ay + r[8] * az
            ox, oy, oz = s[10], s[11], s[12]
            cx, cy, cz = oy * az - oz * ay, oz * ax - ox * az, ox * ay - oy * ax
            vax = s[3] + r[0] * cx + r[1] * cy + r[2] * cz
            vay = s[4] + r[3] * cx + r[4] * cy + r[5] * cz
            vaz = s[5] + r[6] * cx + r[7] * cy + r[8] * cz
            # Load anchor and its velocity.
            pbx = ls[0] + lr[0] * bx + lr[1] * by + lr[2] * bz
            pby = ls[1] + lr[3] * bx + lr[4] * by + lr[5] * bz
            pbz = ls[2] + lr[6] * bx + lr[7] * by + lr[8] * bz
            ox, oy, oz = ls[10], ls[11], ls[12]
            cx, cy, cz = oy * bz - oz * by, oz * bx - ox * bz, ox * by - oy * bx
            vbx = ls[3] + lr[0] * cx + lr[1] * cy + lr[2] * cz
            vby = ls[4] + lr[3] * cx + lr[4] * cy + lr[5] * cz
            vbz = ls[5] + lr[6] * cx + lr[7] * cy + lr[8] * cz
            dx, dy, dz = pbx - pax, pby - pay, pbz - paz
            dist = math.sqrt(dx * dx + dy * dy + dz * dz)
            stretch = dist - length
            self._stretch_m[k] = stretch
            if stretch <= 0.0:
                self._tension_n[k] = 0.0
                continue
            ux, uy, uz = dx / dist, dy / dist, dz / dist
            rate = (vbx - vax) * ux + (vby - vay) * uy + (vbz - vaz) * uz
            tension = stiff * stretch + damp * rate
            if tension < 0.0:
                tension = 0.0
            self._tension_n[k] = tension
            fx, fy, fz = tension * ux, tension * uy, tension * uz
            fv = force[i]
            fv[0] += fx
            fv[1] += fy
            fv[2] += fz
            lf[0] -= fx
            lf[1] -= fy
            lf[2] -= fz
            # Torques: r × (Rᵀ F) in each body's frame.
            ex = r[0] * fx + r[3] * fy + r[6] * fz
            ey = r[1] * fx + r[4] * fy + r[7] * fz
            ez = r[2] * fx + r[5] * fy + r[8] * fz
            tv = torque[i]
            tv[0] += ay * ez - az * ey
            tv[1] += az * ex - ax * ez
            tv[2] += ax * ey - ay * ex
            ex = -(lr[0] * fx + lr[3] * fy + lr[6] * fz)
            ey = -(lr[1] * fx + lr[4] * fy + lr[7] * fz)
            ez = -(lr[2] * fx + lr[5] * fy + lr[8] * fz)
            lt[0] += by * ez - bz * ey
            lt[1] += bz * ex - bx * ez
            lt[2] += bx * ey - by * ex

        # Ground: penalty normal force and regularised Coulomb friction at each contact point.
        ground = self.spec.ground
        if ground.enabled:
            self._ground_forces(states, rot, force, torque)

        # Semi-implicit Euler: rates first, then poses from the new rates.
        for b, s in enumerate(states):
            m = masses[b]
            jx, jy, jz = self._inertia[b]
            fb = force[b]
            tb = torque[b]
            vx = s[3] + dt_s * fb[0] / m
            vy = s[4] + dt_s * fb[1] / m
            vz = s[5] + dt_s * fb[2] / m
            ox, oy, oz = s[10], s[11], s[12]
            hx, hy, hz = jx * ox, jy * oy, jz * oz
            ox += dt_s * (tb[0] - (oy * hz - oz * hy)) / jx
            oy += dt_s * (tb[1] - (oz * hx - ox * hz)) / jy
            oz += dt_s * (tb[2] - (ox * hy - oy * hx)) / jz
            qw, qx, qy, qz = s[6], s[7], s[8], s[9]
            hdt = 0.5 * dt_s
            nw = qw - hdt * (qx * ox + qy * oy + qz * oz)
            nx = qx + hdt * (qw * ox + qy * oz - qz * oy)
            ny = qy + hdt * (qw * oy + qz * ox - qx * oz)
            nz = qz + hdt * (qw * oz + qx * oy - qy * ox)
            inv = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
            s[0] += dt_s * vx
            s[1] += dt_s * vy
            s[2] += dt_s * vz
            s[3], s[4], s[5] = vx, vy, vz
            s[6], s[7], s[8], s[9] = nw * inv, nx * inv, ny * inv, nz * inv
            s[10], s[11], s[12] = ox, oy, oz
        self._time_s = t + dt_s

    def _ground_forces(
        self,
        states: list[list[float]],
        rot: list[tuple[float, ...]],
        force: list[list[float]],
        torque: list[list[float]],
    ) -> None:
        ground = self.spec.ground
        h = ground.height_m
        k_n, c_n = ground.stiffness_n_m, ground.damping_n_s_m
        mu, slip = ground.friction_coefficient, ground.friction_slip_m_s
        for b, s in enumerate(states):
            if s[2] - self._reach[b] > h:
                self._contact_flags[b] = False
                continue
            r = rot[b]
            touching = False
            ox, oy, oz = s[10], s[11], s[12]
            for px, py, pz in self._contacts[b]:
                z = s[2] + r[6] * px + r[7] * py + r[8] * pz
                depth = h - z
                if depth <= 0.0:
                    continue
                touching = True
                cx, cy, cz = oy * pz - oz * py, oz * px - ox * pz, ox * py - oy * px
                vx = s[3] + r[0] * cx + r[1] * cy + r[2] * cz
                vy = s[4] + r[3] * cx + r[4] * cy + r[5] * cz
                vz = s[5] + r[6] * cx + r[7] * cy + r[8] * cz
                normal = k_n * depth - c_n * vz
                if normal <= 0.0:
                    continue
                speed = math.sqrt(vx * vx + vy * vy)
                scale = mu * normal / (speed if speed > slip else slip)
                fx, fy, fz = -scale * vx, -scale * vy, normal
                fb = force[b]
                fb[0] += fx
                fb[1] += fy
                fb[2] += fz
                ex = r[0] * fx + r[3] * fy + r[6] * fz
                ey = r[1] * fx + r[4] * fy + r[7] * fz
                ez = r[2] * fx + r[5] * fy + r[8] * fz
                tb = torque[b]
                tb[0] += py * ez - pz * ey
                tb[1] += pz * ex - px * ez
                tb[2] += px * ey - py * ex
            self._contact_flags[b] = touching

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

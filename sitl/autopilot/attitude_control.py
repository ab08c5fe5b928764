"""The vehicle inner loop: attitude + collective thrust setpoint (NED←FRD) → four motor commands.

Input is exactly what SET_ATTITUDE_TARGET carries: a quaternion rotating FRD body vectors into
NED, and a collective thrust normalised to [0, 1] (1 = all rotors at full thrust). The measured
attitude and body rates are in NED/FRD, converted by the autopilot's own `sitl.autopilot.ned`.

Attitude law: quaternion PD (Carino, Abaunza & Castillo 2015, the controller of the thesis'
appendix D): with the error q_e = q⁻¹ ⊗ q_sp taken on the short way (w >= 0), the body torque is
τ = J (k_p ⊙ 2 vec(q_e) − k_d ⊙ ω). Gains are angular accelerations per rad and per rad/s, so a
gain set suits any airframe of similar bandwidth.

Thrust path, as PX4's: the normalised collective is linear in newtons (T = thrust · T_max); the
mixer allocates collective and torques to per-rotor normalised thrusts, keeps attitude authority
when a rotor saturates (shifts all rotors together, then scales the torques), and inverts the
autopilot's thrust curve belief THR_MDL_FAC f, n = (1 − f) c + f c², to get motor commands c.
When the belief matches the motors, rotor thrust is exactly linear in the setpoint; when it does
not, the companion sees a thrust error, i.e. an altitude offset, not a crash.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from coop_fc.core.checks import KeyedValueError
from sitl.autopilot.ned import Quat, Vec3
from sitl.physics.spec import VehicleSpec


@dataclass(frozen=True)
class Command:
    """What an emulated autopilot asks its inner loop to track. Attitude mode: `q_ned_frd`;
    rate mode: `rates_frd_rad_s` (integrated into an attitude by the caller).

    `thrust_body` is the normalised body-FRD thrust vector; a multicopter uses −z (0..1).
    """

    q_ned_frd: Quat | None
    rates_frd_rad_s: Vec3 | None
    thrust_body: Vec3

    @property
    def collective(self) -> float:
        return max(0.0, min(1.0, -self.thrust_body[2]))


@dataclass(frozen=True)
class AttitudeGains:
    """PD gains per FRD body axis: k_p in 1/s² (per rad of error), k_d in 1/s."""

    kp_1_s2: tuple[float, float, float] = (140.0, 140.0, 40.0)
    kd_1_s: tuple[float, float, float] = (20.0, 20.0, 10.0)
    # Inner-loop rate: the physics is sampled and the motors updated at this rate.
    rate_hz: float = 500.0

    def validate(self) -> None:
        for name, gains in (("kp_1_s2", self.kp_1_s2), ("kd_1_s", self.kd_1_s)):
            if not all(g >= 0.0 for g in gains):
                raise KeyedValueError(name, f"must be >= 0, got {gains}")
        if not 50.0 <= self.rate_hz <= 2000.0:
            raise KeyedValueError("rate_hz", f"must be in [50, 2000], got {self.rate_hz}")


class AttitudeController:
    """Quaternion PD attitude control and PX4-style mixing for one quad-X airframe."""

    def __init__(self, vehicle: VehicleSpec, gains: AttitudeGains, thr_mdl_fac: float) -> None:
        if not 0.0 <= thr_mdl_fac <= 1.0:
            raise ValueError(f"thr_mdl_fac must be in [0, 1], got {thr_mdl_fac}")
        self._fac = thr_mdl_fac
        self._rotor_max_n = vehicle.max_thrust_per_rotor_n
        jx, jy, jz = vehicle.inertia_kg_m2
        self._kp = (jx * gains.kp_1_s2[0], jy * gains.kp_1_s2[1], jz * gains.kp_1_s2[2])
        self._kd = (jx * gains.kd_1_s[0], jy * gains.kd_1_s[1], jz * gains.kd_1_s[2])
        # Allocation in FRD: thrust f_i acts along −z at hub (x_i, y_i); its moment r × F is
        # (−y_i f, x_i f, 0); a counter-clockwise rotor's drag yaws the body clockwise seen from
        # above, i.e. positively about FRD's down axis.
        k = vehicle.yaw_torque_per_thrust_m
        effect = np.array(
            [
                [1.0] * 4,
                [r.position_flu_m[1] for r in vehicle.rotors],  # −y_frd = y_flu
                [r.position_flu_m[0] for r in vehicle.rotors],
                [r.spin * k for r in vehicle.rotors],
            ]
        )
        mix = np.linalg.inv(effect)
        # Per rotor: newtons per N of collective and per N·m of roll, pitch, yaw torque.
        self._mix = tuple(tuple(float(v) for v in row) for row in mix)
        # The curve inversion's constants: n = a c + f c², c = (−a + √(a² + 4 f n)) / (2 f).
        a = 1.0 - thr_mdl_fac
        self._inverse_curve = (-a, a * a, 4.0 * thr_mdl_fac, 2.0 * thr_mdl_fac)

    def update(
        self, q_sp_ned_frd: Quat, thrust_sp: float, q_ned_frd: Quat, omega_frd_rad_s: Vec3
    ) -> tuple[float, float, float, float]:
        """Motor commands in [0, 1] for the setpoint and the measured attitude and body rates."""
        bw, bx, by, bz = q_sp_ned_frd
        isfinite = math.isfinite
        if not (isfinite(thrust_sp) and isfinite(bw) and isfinite(bx) and isfinite(by)
                and isfinite(bz)):
            raise ValueError("non-finite attitude setpoint")
        thrust_sp = 0.0 if thrust_sp < 0.0 else (1.0 if thrust_sp > 1.0 else thrust_sp)
        # q_e = conj(q) ⊗ q_sp: the rotation from the current body to the setpoint body.
        aw, ax, ay, az = q_ned_frd
        ew = aw * bw + ax * bx + ay * by + az * bz
        ex = aw * bx - ax * bw - ay * bz + az * by
        ey = aw * by + ax * bz - ay * bw - az * bx
        ez = aw * bz - ax * by + ay * bx - az * bw
        sign = 2.0 if ew >= 0.0 else -2.0
        wx, wy, wz = omega_frd_rad_s
        kp0, kp1, kp2 = self._kp
        kd0, kd1, kd2 = self._kd
        return self._mix_to_motors(
            thrust_sp * 4.0 * self._rotor_max_n,
            kp0 * sign * ex - kd0 * wx,
            kp1 * sign * ey - kd1 * wy,
            kp2 * sign * ez - kd2 * wz,
        )

    def _mix_to_motors(
        self, collective_n: float, tx: float, ty: float, tz: float
    ) -> tuple[float, float, float, float]:
        """Per-rotor normalised thrusts from the allocation, desaturated, then motor commands.
        Unrolled over the four rotors (it runs at the inner-loop rate for every vehicle)."""
        fmax = self._rotor_max_n
        (a0, a1, a2, a3), (b0, b1, b2, b3), (c0, c1, c2, c3), (d0, d1, d2, d3) = self._mix
        n0 = a0 * collective_n / fmax
        n1 = b0 * collective_n / fmax
        n2 = c0 * collective_n / fmax
        n3 = d0 * collective_n / fmax
        q0 = (a1 * tx + a2 * ty + a3 * tz) / fmax
        q1 = (b1 * tx + b2 * ty + b3 * tz) / fmax
        q2 = (c1 * tx + c2 * ty + c3 * tz) / fmax
        q3 = (d1 * tx + d2 * ty + d3 * tz) / fmax
        span = max(q0, q1, q2, q3) - min(q0, q1, q2, q3)
        if span > 1.0:  # torques alone exceed the rotors' range: keep their ratios, scale down
            q0, q1, q2, q3 = q0 / span, q1 / span, q2 / span, q3 / span
        n0 += q0
        n1 += q1
        n2 += q2
        n3 += q3
        low = min(n0, n1, n2, n3)
        if low < 0.0:  # shift up (more thrust) to keep attitude authority at low thrust
            n0, n1, n2, n3 = n0 - low, n1 - low, n2 - low, n3 - low
        else:
            high = max(n0, n1, n2, n3)
            if high > 1.0:  # shift down (less thrust) at the top
                over = high - 1.0
                n0, n1, n2, n3 = n0 - over, n1 - over, n2 - over, n3 - over
        n0 = 0.0 if n0 < 0.0 else (1.0 if n0 > 1.0 else n0)
        n1 = 0.0 if n1 < 0.0 else (1.0 if n1 > 1.0 else n1)
        n2 = 0.0 if n2 < 0.0 else (1.0 if n2 > 1.0 else n2)
        n3 = 0.0 if n3 < 0.0 else (1.0 if n3 > 1.0 else n3)
        if self._fac > 0.0:
            neg_a, a_sq, four_f, two_f = self._inverse_curve
            sqrt = math.sqrt
            n0 = (neg_a + sqrt(a_sq + four_f * n0)) / two_f
            n1 = (neg_a + sqrt(a_sq + four_f * n1)) / two_f
            n2 = (neg_a + sqrt(a_sq + four_f * n2)) / two_f
            n3 = (neg_a + sqrt(a_sq + four_f * n3)) / two_f
            # The inversion of n = 1 can round to 1 + 2⁻⁵²: commands stay in [0, 1].
            n0, n1, n2, n3 = (1.0 if n0 > 1.0 else n0, 1.0 if n1 > 1.0 else n1,
                              1.0 if n2 > 1.0 else n2, 1.0 if n3 > 1.0 else n3)
        return (n0, n1, n2, n3)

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

from sitl.autopilot.ned import Quat, Vec3
from sitl.physics.spec import VehicleSpec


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
                raise ValueError(f"{name} must be >= 0, got {gains}")
        if not 50.0 <= self.rate_hz <= 2000.0:
            raise ValueError(f"rate_hz must be in [50, 2000], got {self.rate_hz}")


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

    def update(
        self, q_sp_ned_frd: Quat, thrust_sp: float, q_ned_frd: Quat, omega_frd_rad_s: Vec3
    ) -> tuple[float, float, float, float]:
        """Motor commands in [0, 1] for the setpoint and the measured attitude and body rates."""
        if not (math.isfinite(thrust_sp) and all(math.isfinite(c) for c in q_sp_ned_frd)):
            raise ValueError("non-finite attitude setpoint")
        thrust_sp = 0.0 if thrust_sp < 0.0 else (1.0 if thrust_sp > 1.0 else thrust_sp)
        # q_e = conj(q) ⊗ q_sp: the rotation from the current body to the setpoint body.
        aw, ax, ay, az = q_ned_frd
        bw, bx, by, bz = q_sp_ned_frd
        ew = aw * bw + ax * bx + ay * by + az * bz
        ex = aw * bx - ax * bw - ay * bz + az * by
        ey = aw * by + ax * bz - ay * bw - az * bx
        ez = aw * bz - ax * by + ay * bx - az * bw
        sign = 2.0 if ew >= 0.0 else -2.0
        wx, wy, wz = omega_frd_rad_s
        kp, kd = self._kp, self._kd
        tx = kp[0] * sign * ex - kd[0] * wx
        ty = kp[1] * sign * ey - kd[1] * wy
        tz = kp[2] * sign * ez - kd[2] * wz
        return self._mix_to_motors(thrust_sp * 4.0 * self._rotor_max_n, tx, ty, tz)

    def _mix_to_motors(
        self, collective_n: float, tx: float, ty: float, tz: float
    ) -> tuple[float, float, float, float]:
        fmax = self._rotor_max_n
        base = []
        torque = []
        for m0, m1, m2, m3 in self._mix:
            base.append(m0 * collective_n / fmax)
            torque.append((m1 * tx + m2 * ty + m3 * tz) / fmax)
        span = max(torque) - min(torque)
        if span > 1.0:  # torques alone exceed the rotors' range: keep their ratios, scale down
            torque = [t / span for t in torque]
        n = [b + t for b, t in zip(base, torque, strict=True)]
        low, high = min(n), max(n)
        if low < 0.0:  # shift up (more thrust) to keep attitude authority at low thrust
            n = [v - low for v in n]
        elif high > 1.0:  # shift down (less thrust) at the top
            n = [v - (high - 1.0) for v in n]
        fac = self._fac
        out = []
        for v in n:
            v = 0.0 if v < 0.0 else (1.0 if v > 1.0 else v)
            if fac > 0.0:
                a = 1.0 - fac
                v = (-a + math.sqrt(a * a + 4.0 * fac * v)) / (2.0 * fac)
            out.append(v)
        return (out[0], out[1], out[2], out[3])

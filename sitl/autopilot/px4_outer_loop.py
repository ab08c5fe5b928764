"""The emulated PX4's own outer loop for the modes that take no offboard attitude: HOLD/POSCTL
(and OFFBOARD position setpoints) hold a position, ALTCTL holds height level, LAND descends at
MPC_LAND_SPEED.

Cascaded as PX4's multicopter position control: a P loop on position gives a velocity setpoint
(limited), a PI loop on velocity gives an acceleration (the integral absorbs hover-thrust errors,
e.g. a carried load, which PX4's hover-thrust estimator and integrators absorb likewise), and the
acceleration becomes an attitude (NED←FRD) and a normalised collective thrust through the
hover-thrust model a = g e_down + (thrust / hover) g (body −z). Gains are PX4's defaults
(MPC_XY_P, MPC_Z_P, MPC_XY_VEL_*_ACC, MPC_Z_VEL_*_ACC).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sitl.autopilot import ned
from sitl.autopilot.ned import Quat, Vec3

G_M_S2 = 9.80665


@dataclass(frozen=True)
class PositionGains:
    xy_p_1_s: float = 0.95
    z_p_1_s: float = 1.0
    xy_vel_p_1_s: float = 1.8
    xy_vel_i_1_s2: float = 0.4
    z_vel_p_1_s: float = 4.0
    z_vel_i_1_s2: float = 2.0
    xy_vel_max_m_s: float = 2.0
    z_vel_max_up_m_s: float = 1.0
    z_vel_max_down_m_s: float = 1.0
    # Anti-windup: the integral never asks for more than this acceleration.
    integral_max_m_s2: float = 3.0


def thrust_for_acceleration(
    acc_ned_m_s2: Vec3, yaw_rad: float, hover_thrust: float, tilt_max_rad: float
) -> tuple[Quat, float]:
    """Attitude and normalised thrust producing `acc_ned` (gravity included), tilt-limited."""
    # Specific force the rotors must supply (NED): f = a - g e_down, pointing up (-z) in hover.
    fx, fy, fz = acc_ned_m_s2[0], acc_ned_m_s2[1], acc_ned_m_s2[2] - G_M_S2
    fz = min(fz, -0.1 * G_M_S2)  # never command a downward-pointing thrust axis
    horizontal = math.hypot(fx, fy)
    limit = -fz * math.tan(tilt_max_rad)
    if horizontal > limit:
        fx, fy = fx * limit / horizontal, fy * limit / horizontal
    # Body -z along f; roll/pitch from the direction in the yaw-rotated frame.
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    fwd, right = c * fx + s * fy, -s * fx + c * fy
    pitch = math.atan2(-fwd, -fz)
    roll = math.atan2(right, math.hypot(fwd, fz))
    magnitude = math.sqrt(fx * fx + fy * fy + fz * fz)
    thrust = max(0.0, min(1.0, hover_thrust * magnitude / G_M_S2))
    return ned.quat_from_euler(roll, pitch, yaw_rad), thrust


def velocity_for_position(
    target_ned_m: Vec3, position_ned_m: Vec3, gains: PositionGains
) -> Vec3:
    """The position loop: a limited velocity setpoint toward the target (NED)."""
    vx = gains.xy_p_1_s * (target_ned_m[0] - position_ned_m[0])
    vy = gains.xy_p_1_s * (target_ned_m[1] - position_ned_m[1])
    vz = gains.z_p_1_s * (target_ned_m[2] - position_ned_m[2])
    horizontal = math.hypot(vx, vy)
    if horizontal > gains.xy_vel_max_m_s:
        vx, vy = vx * gains.xy_vel_max_m_s / horizontal, vy * gains.xy_vel_max_m_s / horizontal
    vz = max(-gains.z_vel_max_up_m_s, min(gains.z_vel_max_down_m_s, vz))
    return (vx, vy, vz)


class VelocityController:
    """PI on velocity (NED) with a clamped integral; `reset` when a mode starts."""

    def __init__(self, gains: PositionGains) -> None:
        self.gains = gains
        self._integral: list[float] = [0.0, 0.0, 0.0]

    def reset(self) -> None:
        self._integral = [0.0, 0.0, 0.0]

    def update(
        self,
        dt_s: float,
        velocity_sp_ned_m_s: Vec3,
        velocity_ned_m_s: Vec3,
        yaw_rad: float,
        hover_thrust: float,
        tilt_max_rad: float,
    ) -> tuple[Quat, float]:
        g = self.gains
        kp = (g.xy_vel_p_1_s, g.xy_vel_p_1_s, g.z_vel_p_1_s)
        ki = (g.xy_vel_i_1_s2, g.xy_vel_i_1_s2, g.z_vel_i_1_s2)
        acc = [0.0, 0.0, 0.0]
        for k in range(3):
            error = velocity_sp_ned_m_s[k] - velocity_ned_m_s[k]
            i = self._integral[k] + ki[k] * error * dt_s
            self._integral[k] = max(-g.integral_max_m_s2, min(g.integral_max_m_s2, i))
            acc[k] = kp[k] * error + self._integral[k]
        acc_ned = (acc[0], acc[1], acc[2])
        return thrust_for_acceleration(acc_ned, yaw_rad, hover_thrust, tilt_max_rad)

"""The emulated PX4's own outer loops for the modes that do not take offboard setpoints.

HOLD/POSCTL hold a position, ALTCTL holds height level, LAND descends at MPC_LAND_SPEED. Each
returns an attitude (NED←FRD) and a normalised collective thrust, which the inner loop tracks.
A PD law on position/velocity gives a desired acceleration; its thrust direction and magnitude
follow from a = g e_down + (thrust/hover)·g·(body −z), the hover-thrust model PX4 uses.
"""

from __future__ import annotations

import math

from sitl.autopilot import ned
from sitl.autopilot.ned import Quat, Vec3

G_M_S2 = 9.80665
KP_POS, KD_VEL, KP_VZ = 1.0, 1.8, 2.0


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


def hold_position(
    position_ned_m: Vec3,
    velocity_ned_m_s: Vec3,
    target_ned_m: Vec3,
    yaw_rad: float,
    hover_thrust: float,
    tilt_max_rad: float,
) -> tuple[Quat, float]:
    """PD position hold (HOLD / POSCTL without sticks)."""
    acc = tuple(
        KP_POS * (t - p) - KD_VEL * v
        for t, p, v in zip(target_ned_m, position_ned_m, velocity_ned_m_s, strict=True)
    )
    return thrust_for_acceleration((acc[0], acc[1], acc[2]), yaw_rad, hover_thrust, tilt_max_rad)


def vertical_speed(
    velocity_ned_m_s: Vec3, down_speed_m_s: float, yaw_rad: float, hover_thrust: float,
    tilt_max_rad: float,
) -> tuple[Quat, float]:
    """Level attitude (horizontal velocity damped) at a commanded down-speed (ALTCTL, LAND)."""
    vn, ve, vd = velocity_ned_m_s
    acc = (-KD_VEL * vn, -KD_VEL * ve, KP_VZ * (down_speed_m_s - vd))
    return thrust_for_acceleration(acc, yaw_rad, hover_thrust, tilt_max_rad)

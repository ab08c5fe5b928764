"""The emulated autopilot's own NED/FRD maths, written independently of `coop_fc.core.frames`.

The simulated world is ENU (x east, y north, z up) with FLU bodies; PX4 works in NED (x north,
y east, z down) with FRD bodies. This module converts through explicit rotation matrices (not the
quaternion products the companion uses), so that a sign error on either side makes a SITL flight
fail instead of cancelling out.

Quaternions are Hamilton (w, x, y, z) tuples rotating body vectors into the world frame, as
MAVLink's `q` fields (LOCAL_NED ← BODY_FRD) and the simulator's states (ENU ← FLU).
"""

from __future__ import annotations

import math

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]


def enu_to_ned(v: Vec3) -> Vec3:
    """World vector from ENU components to NED components (north = y, east = x, down = -z)."""
    east, north, up = v
    return (north, east, -up)


def ned_to_enu(v: Vec3) -> Vec3:
    """World vector from NED components to ENU components."""
    north, east, down = v
    return (east, north, -down)


def flu_to_frd(v: Vec3) -> Vec3:
    """Body vector from FLU (forward, left, up) to FRD (forward, right, down)."""
    forward, left, up = v
    return (forward, -left, -up)


def frd_to_flu(v: Vec3) -> Vec3:
    """Body vector from FRD to FLU (the same axis flip: it is its own inverse)."""
    forward, right, down = v
    return (forward, -right, -down)


def quat_to_matrix(q: Quat) -> Mat3:
    """Rotation matrix (rows) of a unit quaternion (w, x, y, z)."""
    w, x, y, z = q
    return (
        (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )


def matrix_to_quat(m: Mat3) -> Quat:
    """Unit quaternion (w >= 0) of a rotation matrix, by Shepperd's method (stable for all m)."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = m
    trace = m00 + m11 + m22
    if trace > 0.0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = (0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s)
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        q = ((m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s)
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        q = ((m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        q = ((m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s)
    return q if q[0] >= 0.0 else (-q[0], -q[1], -q[2], -q[3])


def _change_frames(q: Quat) -> Quat:
    """R' = P · R · F, with P the ENU↔NED axis swap-and-flip and F the FLU↔FRD flip.

    Both P and F are their own inverses, so the same map converts either way. Entry-wise: the
    rows of R' are (row 1, row 0, -row 2) of R, and columns 1 and 2 change sign.
    """
    r = quat_to_matrix(q)
    rows = (r[1], r[0], (-r[2][0], -r[2][1], -r[2][2]))
    a, b, c = ((row[0], -row[1], -row[2]) for row in rows)
    return matrix_to_quat((a, b, c))


def q_ned_frd_from_enu_flu(q_enu_flu: Quat) -> Quat:
    """Attitude ENU←FLU (simulator) → NED←FRD (PX4), w >= 0."""
    return _change_frames(q_enu_flu)


def q_enu_flu_from_ned_frd(q_ned_frd: Quat) -> Quat:
    """Attitude NED←FRD (PX4) → ENU←FLU (simulator), w >= 0."""
    return _change_frames(q_ned_frd)


def euler_from_quat(q: Quat) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in rad, intrinsic Z-Y-X, as MAVLink ATTITUDE reports them."""
    m = quat_to_matrix(q)
    roll = math.atan2(m[2][1], m[2][2])
    pitch = math.asin(max(-1.0, min(1.0, -m[2][0])))
    yaw = math.atan2(m[1][0], m[0][0])
    return roll, pitch, yaw


def quat_from_euler(roll: float, pitch: float, yaw: float) -> Quat:
    """Unit quaternion of intrinsic Z-Y-X angles (rad), via its rotation matrix."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    m: Mat3 = (
        (cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr),
        (sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr),
        (-sp, cp * sr, cp * cr),
    )
    return matrix_to_quat(m)


def rotate(q: Quat, v: Vec3) -> Vec3:
    """R(q) · v."""
    m = quat_to_matrix(q)
    return (
        m[0][0] * v[0] + m[0][1] * v[1] + m[0][2] * v[2],
        m[1][0] * v[0] + m[1][1] * v[1] + m[1][2] * v[2],
        m[2][0] * v[0] + m[2][1] * v[1] + m[2][2] * v[2],
    )

"""Hamilton quaternions as float tuples (w, x, y, z).

A quaternion `q_a_b` rotates vectors expressed in frame b into frame a: v_a = q ⊗ v_b ⊗ q*.
`q` and `-q` are the same rotation; `canonical` picks w >= 0 where a unique form is needed.
"""

from __future__ import annotations

import math

from coop_fc.core.vec import Vec3

Quat = tuple[float, float, float, float]

IDENTITY: Quat = (1.0, 0.0, 0.0, 0.0)


def mul(a: Quat, b: Quat) -> Quat:
    """Hamilton product a ⊗ b (apply b first, then a)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def conj(q: Quat) -> Quat:
    return (q[0], -q[1], -q[2], -q[3])


def norm(q: Quat) -> float:
    return math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])


def normalize(q: Quat) -> Quat:
    """Unit quaternion in the direction of q; raises ValueError for a zero or non-finite q."""
    n = norm(q)
    if not (n > 1e-12 and math.isfinite(n)):
        raise ValueError(f"cannot normalise quaternion {q!r}")
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def canonical(q: Quat) -> Quat:
    """The representative of {q, -q} with w >= 0."""
    return q if q[0] >= 0.0 else (-q[0], -q[1], -q[2], -q[3])


def rotate(q: Quat, v: Vec3) -> Vec3:
    """Rotate vector v by unit quaternion q (v_a = R(q_a_b) v_b)."""
    w, x, y, z = q
    # t = 2 (q_vec × v); v' = v + w t + q_vec × t
    tx = 2.0 * (y * v[2] - z * v[1])
    ty = 2.0 * (z * v[0] - x * v[2])
    tz = 2.0 * (x * v[1] - y * v[0])
    return (
        v[0] + w * tx + (y * tz - z * ty),
        v[1] + w * ty + (z * tx - x * tz),
        v[2] + w * tz + (x * ty - y * tx),
    )


def from_axis_angle(axis: Vec3, angle_rad: float) -> Quat:
    """Rotation by angle_rad about the (not necessarily unit) axis, right-hand rule."""
    n = math.sqrt(axis[0] ** 2 + axis[1] ** 2 + axis[2] ** 2)
    if n == 0.0:
        raise ValueError("rotation axis must be non-zero")
    s = math.sin(0.5 * angle_rad) / n
    return (math.cos(0.5 * angle_rad), axis[0] * s, axis[1] * s, axis[2] * s)


def from_yaw(yaw_rad: float) -> Quat:
    """Rotation about the frame's z axis."""
    return (math.cos(0.5 * yaw_rad), 0.0, 0.0, math.sin(0.5 * yaw_rad))


def yaw_of(q: Quat) -> float:
    """Heading of the body x axis about the frame's z axis (ZYX Euler yaw), rad."""
    w, x, y, z = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def to_euler_zyx(q: Quat) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in rad for the intrinsic z-y'-x'' sequence of unit quaternion q."""
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    sinp = max(-1.0, min(1.0, 2.0 * (w * y - z * x)))
    pitch = math.asin(sinp)
    return roll, pitch, yaw_of(q)


def from_euler_zyx(roll_rad: float, pitch_rad: float, yaw_rad: float) -> Quat:
    """Inverse of `to_euler_zyx`: q = q_z(yaw) ⊗ q_y(pitch) ⊗ q_x(roll)."""
    cr, sr = math.cos(0.5 * roll_rad), math.sin(0.5 * roll_rad)
    cp, sp = math.cos(0.5 * pitch_rad), math.sin(0.5 * pitch_rad)
    cy, sy = math.cos(0.5 * yaw_rad), math.sin(0.5 * yaw_rad)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def tilt_rad(q: Quat) -> float:
    """Angle between the body z axis and the frame's z axis, rad."""
    x, y = q[1], q[2]
    cos_tilt = 1.0 - 2.0 * (x * x + y * y)
    return math.acos(max(-1.0, min(1.0, cos_tilt)))


def is_finite(q: Quat) -> bool:
    return all(math.isfinite(c) for c in q)

"""Desired force → attitude quaternion + collective thrust (appendix D, Theorem D.1.1), with yaw.

Theorem D.1.1 gives the minimal rotation taking the body thrust axis b = +z (FLU) onto the force:

    q' = (b·F + ‖F‖, b × F),   q_tilt = q'/‖q'‖

Any rotation about the thrust axis keeps the thrust along F, so the heading is free. It is fixed
by composing a yaw about the *body* z axis after the tilt, q = q_tilt ⊗ q_z(γ), with γ chosen so
that the body x axis lies in the vertical plane of the desired heading ψ and points forward:

    x_b = sign(n_z) · (y_c × n) / ‖y_c × n‖,   y_c = (−sin ψ, cos ψ, 0),  n = F/‖F‖

(x_b ⊥ y_c puts it in span{(cos ψ, sin ψ, 0), e_z}; sign(n_z) makes x_b·(cos ψ, sin ψ, 0) > 0), and
γ = atan2 of x_b seen in the tilted frame. Then body z = n exactly and the ZYX yaw equals ψ
exactly. Composing with a yaw about *world* z before tilting would not keep the heading.
Degenerate cases are defined, never NaN: ‖F‖ below `zero_force_n` gives a level attitude at
heading ψ with zero thrust, flagged; F near or exactly antiparallel to b (pointing down) goes
through a well-conditioned tilt (`tilt_quaternion`) and still gets body x along the heading;
F horizontal along y_c uses x_b = (cos ψ, sin ψ, 0).
"""

from __future__ import annotations

from dataclasses import dataclass
from math import atan2, cos, hypot, isfinite, sin, sqrt

from coop_fc.core import quat
from coop_fc.core.quat import Quat
from coop_fc.core.vec import Vec3

ZERO_FORCE_N = 1e-6
"""Below this force magnitude the thrust direction is undefined; the safe output is used."""


@dataclass(frozen=True)
class AttitudeThrust:
    q_enu_flu: Quat
    """Desired attitude, body FLU → world ENU, canonical (w ≥ 0)."""
    thrust_n: float
    """Collective thrust along body +z, N."""
    zero_force: bool
    """True when the force was too small to define a direction (level attitude returned)."""


def tilt_quaternion(n: Vec3) -> Quat:
    """A rotation taking e_z onto the unit vector n, well conditioned for every n.

    For n_z ≥ 0 it is the minimal rotation of D.1 with b = e_z: q' = (1 + n_z, e_z × n). For
    n_z < 0 that formula loses accuracy (1 + n_z cancels; exactly antiparallel it is 0/0), so a
    half turn about x (e_z → −e_z) is followed by the minimal rotation −e_z → n, whose q' is
    (1 − n_z, −e_z × n). The heading is set afterwards (`force_to_attitude`), so which rotation
    about n this picks does not matter.
    """
    if n[2] >= 0.0:
        s = 1.0 / sqrt(2.0 * (1.0 + n[2]))
        return ((1.0 + n[2]) * s, -n[1] * s, n[0] * s, 0.0)
    s = 1.0 / sqrt(2.0 * (1.0 - n[2]))
    # (1 − n_z, n_y, −n_x, 0)·s ⊗ (0, 1, 0, 0)
    return (-n[1] * s, (1.0 - n[2]) * s, 0.0, n[0] * s)


def attitude_thrust(
    fx: float, fy: float, fz: float, yaw_rad: float, zero_force_n: float
) -> tuple[Quat, float, bool]:
    """`force_to_attitude` on finite components, without the record: (q_enu_flu, thrust_n,
    zero_force). The per-tick form, for callers that have checked their inputs."""
    f = hypot(fx, fy, fz)
    if f < zero_force_n:
        return quat.canonical(quat.from_yaw(yaw_rad)), 0.0, True
    n0, n1, n2 = fx / f, fy / f, fz / f
    c, s = cos(yaw_rad), sin(yaw_rad)
    # x_b ∝ y_c × n with y_c = (−s, c, 0)
    b0, b1, b2 = c * n2, s * n2, -s * n1 - c * n0
    xn = sqrt(b0 * b0 + b1 * b1 + b2 * b2)
    if xn < 1e-9:
        b0, b1, b2 = c, s, 0.0
    else:
        k = (-1.0 if n2 < 0.0 else 1.0) / xn
        b0, b1, b2 = k * b0, k * b1, k * b2
    # The rest is canonical(normalize(mul(q_tilt, from_yaw(atan2(v_y, v_x))))) with
    # v = rotate(conj(q_tilt), x_b), written out with the same floating-point operations in the
    # same order as those `quat` functions (so the result is bit-identical to composing them;
    # tests check it), saving their calls and tuples on the per-tick path.
    aw, ax, ay, az = tilt_quaternion((n0, n1, n2))
    x, y, z = -ax, -ay, -az  # conj(q_tilt): x_b seen in the tilted frame
    tx = 2.0 * (y * b2 - z * b1)
    ty = 2.0 * (z * b0 - x * b2)
    tz = 2.0 * (x * b1 - y * b0)
    half_gamma = 0.5 * atan2(b1 + aw * ty + (z * tx - x * tz), b0 + aw * tx + (y * tz - z * ty))
    bw, bx, by, bz = cos(half_gamma), 0.0, 0.0, sin(half_gamma)  # from_yaw(γ)
    w = aw * bw - ax * bx - ay * by - az * bz
    x = aw * bx + ax * bw + ay * bz - az * by
    y = aw * by - ax * bz + ay * bw + az * bx
    z = aw * bz + ax * by - ay * bx + az * bw
    m = sqrt(w * w + x * x + y * y + z * z)  # ≈ 1: a product of unit quaternions
    w, x, y, z = w / m, x / m, y / m, z / m
    if w >= 0.0:
        return (w, x, y, z), f, False
    return (-w, -x, -y, -z), f, False


def force_to_attitude(
    force_enu_n: Vec3, yaw_rad: float, zero_force_n: float = ZERO_FORCE_N
) -> AttitudeThrust:
    """Attitude putting body +z along force_enu_n with ZYX yaw yaw_rad, and thrust ‖F‖."""
    fx, fy, fz = force_enu_n
    if not (isfinite(hypot(fx, fy, fz)) and isfinite(yaw_rad)):
        raise ValueError(f"force {force_enu_n} and yaw {yaw_rad} must be finite")
    return AttitudeThrust(*attitude_thrust(fx, fy, fz, yaw_rad, zero_force_n))

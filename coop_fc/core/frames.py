"""The only place where ENU/FLU meet NED/FRD.

Inside coop-fc the world frame is ENU (x east, y north, z up) and the body frame FLU
(x forward, y left, z up). MAVLink uses NED (x north, y east, z down) and FRD (x forward,
y right, z down). Quaternions are (w, x, y, z), rotating body vectors into the world frame,
which is what MAVLink's `q` fields carry (LOCAL_NED ← BODY_FRD).

The world change ENU→NED is the 180° rotation about (x+y)/√2; the body change FRD→FLU is the
180° rotation about x. So q_ned_frd = q_NED_ENU ⊗ q_enu_flu ⊗ q_FLU_FRD.
"""

from __future__ import annotations

import math

from coop_fc.core.quat import Quat
from coop_fc.core.vec import Vec3

_H = math.sqrt(0.5)
# Rotation taking ENU coordinates to NED coordinates (its own inverse up to sign).
Q_NED_ENU: Quat = (0.0, _H, _H, 0.0)
# Rotation taking FRD coordinates to FLU coordinates (its own inverse up to sign).
Q_FLU_FRD: Quat = (0.0, 1.0, 0.0, 0.0)


def enu_to_ned(v_enu: Vec3) -> Vec3:
    """World vector ENU → NED: (e, n, u) → (n, e, -u)."""
    return (v_enu[1], v_enu[0], -v_enu[2])


def ned_to_enu(v_ned: Vec3) -> Vec3:
    """World vector NED → ENU: (n, e, d) → (e, n, -d)."""
    return (v_ned[1], v_ned[0], -v_ned[2])


def flu_to_frd(v_flu: Vec3) -> Vec3:
    """Body vector FLU → FRD: (f, l, u) → (f, -l, -u)."""
    return (v_flu[0], -v_flu[1], -v_flu[2])


def frd_to_flu(v_frd: Vec3) -> Vec3:
    """Body vector FRD → FLU: (f, r, d) → (f, -r, -d)."""
    return (v_frd[0], -v_frd[1], -v_frd[2])


def q_enu_flu_to_ned_frd(q_enu_flu: Quat) -> Quat:
    """Attitude ENU←FLU → attitude NED←FRD, canonical (w >= 0).

    canonical(Q_NED_ENU ⊗ q ⊗ Q_FLU_FRD), expanded (it runs on every setpoint): the product is
    (−h(w+z), −h(x+y), h(y−x), h(z−w)) with h = √½, negated when its w is negative; the terms
    are rounded as in the product, so the result equals it bit for bit (up to signed zeros).
    """
    w, x, y, z = q_enu_flu
    hw, hx, hy, hz = _H * w, _H * x, _H * y, _H * z
    if hw + hz <= 0.0:
        return (-(hw + hz), -(hx + hy), hy - hx, hz - hw)
    return (hw + hz, hx + hy, hx - hy, hw - hz)


def q_ned_frd_to_enu_flu(q_ned_frd: Quat) -> Quat:
    """Attitude NED←FRD → attitude ENU←FLU, canonical (w >= 0): the same map, since both frame
    changes are their own inverses."""
    return q_enu_flu_to_ned_frd(q_ned_frd)


def yaw_enu_to_ned(yaw_enu_rad: float) -> float:
    """Heading measured from east counter-clockwise → from north clockwise, wrapped to (-π, π]."""
    return _wrap(0.5 * math.pi - yaw_enu_rad)


def yaw_ned_to_enu(yaw_ned_rad: float) -> float:
    """Heading measured from north clockwise → from east counter-clockwise, wrapped to (-π, π]."""
    return _wrap(0.5 * math.pi - yaw_ned_rad)


def _wrap(angle_rad: float) -> float:
    wrapped = math.atan2(math.sin(angle_rad), math.cos(angle_rad))
    return math.pi if wrapped == -math.pi else wrapped

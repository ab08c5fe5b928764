"""What a Motive rigid-body stream reports for simulated bodies: frame conversion, noise,
dropouts. Pure (values and a seeded numpy Generator in, samples out).

Up axis: Motive streams Y-up by default (x, y, z)_motive = (east, up, −north) for an ENU world
whose x axis is the calibration square's x; the Z-up setting streams ENU unchanged. A rigid body's
local axes are the Motive world axes at the moment it was created (level, facing +x), so its
orientation is the body→world rotation with both frames in the same convention:
R_motive = C · R_enu_flu · Cᵀ with C the ENU→Motive axis map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from coop_fc.core import quat
from coop_fc.core.checks import KeyedValueError, require_non_negative
from coop_fc.core.quat import Quat
from coop_fc.core.vec import Vec3
from sitl.mocap.natnet_codec import RigidBodySample

UpAxis = Literal["y", "z"]
# ENU → Y-up as a rotation: −90° about x takes (e, n, u) to (e, u, −n).
_Q_YUP_ENU: Quat = (math.sqrt(0.5), -math.sqrt(0.5), 0.0, 0.0)


@dataclass(frozen=True)
class MocapNoise:
    """Per-frame measurement artefacts."""

    position_std_m: float = 0.0005
    rotation_std_rad: float = 0.002
    dropout_probability: float = 0.0

    def validate(self) -> None:
        require_non_negative(self, "position_std_m", "rotation_std_rad")
        if not 0.0 <= self.dropout_probability < 1.0:
            raise KeyedValueError("dropout_probability",
                                  f"must be in [0, 1), got {self.dropout_probability}")


def enu_to_motive(v: Vec3, up_axis: UpAxis) -> Vec3:
    return (v[0], v[2], -v[1]) if up_axis == "y" else v


def motive_to_enu(v: Vec3, up_axis: UpAxis) -> Vec3:
    return (v[0], -v[2], v[1]) if up_axis == "y" else v


def q_motive(q_enu_flu: Quat, up_axis: UpAxis) -> Quat:
    """Body→world attitude in Motive's convention (see module docstring)."""
    if up_axis == "z":
        return q_enu_flu
    return quat.mul(quat.mul(_Q_YUP_ENU, q_enu_flu), quat.conj(_Q_YUP_ENU))


def sample(
    body_id: int,
    position_enu_m: Vec3,
    q_enu_flu: Quat,
    up_axis: UpAxis,
    noise: MocapNoise,
    rng: np.random.Generator,
) -> RigidBodySample:
    """One noisy (or dropped) rigid-body sample in Motive's frame."""
    if noise.dropout_probability and rng.random() < noise.dropout_probability:
        return RigidBodySample(body_id, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), False)
    p = enu_to_motive(position_enu_m, up_axis)
    if noise.position_std_m:
        d = rng.normal(0.0, noise.position_std_m, 3)
        p = (p[0] + float(d[0]), p[1] + float(d[1]), p[2] + float(d[2]))
    q = q_motive(q_enu_flu, up_axis)
    if noise.rotation_std_rad:
        r = rng.normal(0.0, noise.rotation_std_rad, 3)
        angle = float(np.linalg.norm(r))
        if angle > 0.0:
            q = quat.mul(q, quat.from_axis_angle((float(r[0]), float(r[1]), float(r[2])), angle))
    w, x, y, z = quat.canonical(q)
    return RigidBodySample(body_id, p, (x, y, z, w), True)

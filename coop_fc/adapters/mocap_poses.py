"""What every mocap source does to a server's pose at its edge: the server's up axis to ENU, the
check that a pose is one, and the count of samples per body for their rates.

Shared by the NatNet client (`natnet_source`) and the libmotioncapture one
(`motioncapture_source`): both get a position (x, y, z) and a quaternion (x, y, z, w) in the
server's frame, Y-up or Z-up, with the body's axes defined on the server.
"""

from __future__ import annotations

import collections
import math
from collections.abc import Iterable, Sequence
from typing import Literal, Protocol

from coop_fc.core.quat import Quat
from coop_fc.core.vec import Vec3

UpAxis = Literal["y", "z"]
RATE_WINDOW_S = 1.0  # the window of `BodyRates.hz`, s
# How far the squared norm of a streamed quaternion may be off 1 (float32 rounding is ~1e-7).
MAX_QUAT_NORM_ERROR = 1e-3


def to_enu(
    position: Sequence[float], rot_xyzw: Sequence[float], up_axis: UpAxis
) -> tuple[Vec3, Quat]:
    """(x, y, z) and (qx, qy, qz, qw) in the server's frame → ENU position, q_enu_flu.

    Y-up (x, y, z) maps to Z-up (x, -z, y), a proper rotation (+90° about x), applied to the
    position and, by conjugation, to the quaternion's vector part.
    """
    x, y, z = (float(position[0]), float(position[1]), float(position[2]))
    qx, qy, qz, qw = (
        float(rot_xyzw[0]),
        float(rot_xyzw[1]),
        float(rot_xyzw[2]),
        float(rot_xyzw[3]),
    )
    if up_axis == "z":
        return (x, y, z), (qw, qx, qy, qz)
    return (x, -z, y), (qw, qx, -qz, qy)


def bad_pose(position: Vec3, q: Quat) -> str:
    """Why a pose is none (empty when it is one): a coordinate not finite, or a quaternion whose
    norm is off 1 by more than `MAX_QUAT_NORM_ERROR` (a server's floats are within ~1e-7)."""
    w, x, y, z = q
    n2 = w * w + x * x + y * y + z * z
    # One sum: finite unless a value is not (or the sum overflows, which is no pose either).
    if not math.isfinite(position[0] + position[1] + position[2] + n2):
        return f"not finite: position {position}, quaternion {q}"
    if abs(n2 - 1.0) > MAX_QUAT_NORM_ERROR:
        return f"quaternion of norm {math.sqrt(n2):.4g}, not a rotation: {q}"
    return ""


class CountsBadSamples(Protocol):
    """A source's count of the rigid-body samples with no pose, and the last one's reason."""

    bad_samples: int
    last_bad_sample: str


def checked_enu_pose(
    source: CountsBadSamples, body: str, frame_number: int, position: Sequence[float],
    rot_xyzw: Sequence[float], up_axis: UpAxis,
) -> tuple[Vec3, Quat] | None:
    """A server's pose of `body` in ENU (`to_enu`), or None when it is none (`bad_pose`),
    counted on `source` as a missing sample: never a NaN fed to the filter or the autopilot."""
    position_enu, q = to_enu(position, rot_xyzw, up_axis)
    problem = bad_pose(position_enu, q)
    if problem:
        source.bad_samples += 1
        source.last_bad_sample = f"{body} in frame {frame_number}: {problem}"
        return None
    return position_enu, q


class BodyRates:
    """Receive stamps (monotonic s) per body over the last `RATE_WINDOW_S`. Not locked: its
    owner appends to `stamps[body]` and calls `hz` under its own lock."""

    def __init__(self, bodies: Iterable[str]) -> None:
        self.stamps: dict[str, collections.deque[float]] = {
            b: collections.deque(maxlen=2000) for b in bodies
        }

    def hz(self, now_s: float) -> tuple[tuple[str, float], ...]:
        """Samples per second received for each body over the last `RATE_WINDOW_S`."""
        out = []
        for body, stamps in self.stamps.items():
            while stamps and stamps[0] < now_s - RATE_WINDOW_S:
                stamps.popleft()
            out.append((body, len(stamps) / RATE_WINDOW_S))
        return tuple(out)

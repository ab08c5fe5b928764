"""How far a mocap body's pose jumped across a break of its stream (a new `pose_epoch`).

A mocap server that restarts (Motive re-calibrated) or describes a body anew (re-created about
another pivot) may stream it shifted: the frame the body is seen in moved, not the body. The
jump is the first pose of the new epoch less where the old epoch's poses would have put the body
by then: its last pose plus its velocity times the gap. Computed once per break, off the tick.
"""

from __future__ import annotations

import dataclasses

from coop_fc.core.vec import Vec3, add, norm, scale, sub


@dataclasses.dataclass(frozen=True)
class PoseBreak:
    """One body's stream broke: the old epoch's first pose of its recent window and its last
    (positions ENU m, frame times s), the new epoch's first, and why it broke (a phrase: "at a
    mocap server restart")."""

    body: str
    window_start_enu_m: Vec3
    window_start_s: float
    last_enu_m: Vec3
    last_s: float
    first_new_enu_m: Vec3
    first_new_s: float
    cause: str


def old_velocity_enu_m_s(brk: PoseBreak) -> Vec3:
    """The old epoch's velocity over its recent window (zero with one sample only)."""
    dt_s = brk.last_s - brk.window_start_s
    if dt_s <= 0.0:
        return (0.0, 0.0, 0.0)
    return scale(1.0 / dt_s, sub(brk.last_enu_m, brk.window_start_enu_m))


def jump_enu_m(brk: PoseBreak) -> Vec3:
    """new pose − (last old pose + its velocity × the gap), ENU m."""
    gap_s = brk.first_new_s - brk.last_s
    predicted = add(brk.last_enu_m, scale(gap_s, old_velocity_enu_m_s(brk)))
    return sub(brk.first_new_enu_m, predicted)


def jump_beyond_enu_m(brk: PoseBreak, max_jump_m: float) -> Vec3 | None:
    """The jump when it is beyond `max_jump_m`; None when it is none (a restart without a
    shift changes nothing)."""
    j = jump_enu_m(brk)
    return j if norm(j) > max_jump_m else None

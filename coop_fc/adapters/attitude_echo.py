"""The autopilot's ATTITUDE_TARGET echo against the setpoints sent: one check for both backends.

While the vehicle is armed in the commanding mode, an echo that matches none of the last
`HISTORY` setpoints (within `TOLERANCE_RAD` and `THRUST_TOLERANCE`) is a disagreement; one that
makes `PERSISTENT` of the last `WINDOW` echoes disagreements is a mismatch, stamped in
`Telemetry.echo_mismatch_s` (one or two echoes across a mode change are normal; a second sender
slower than us shows in some echoes only, not always in a row). What a mismatch means to the
flight is the supervisor's to decide: it reads the stamp's age.
"""

from __future__ import annotations

import collections
import dataclasses
import math

from coop_fc.adapters.link import Telemetry
from coop_fc.core import frames, quat
from coop_fc.core.quat import Quat

TOLERANCE_RAD = 0.02
THRUST_TOLERANCE = 0.01
HISTORY = 64
PERSISTENT = 3
WINDOW = 5


class EchoCheck:
    """Recent setpoints (appended on the sending thread) and the run of disagreeing echoes (the
    receiving thread's)."""

    def __init__(self) -> None:
        self._sent: collections.deque[tuple[Quat, float]] = collections.deque(maxlen=HISTORY)
        # the last WINDOW echoes compared: True where one disagreed
        self._recent: collections.deque[bool] = collections.deque(maxlen=WINDOW)

    def sent(self, q_ned_frd: Quat, thrust: float) -> None:
        """A setpoint as it goes on the wire (q NED←FRD, thrust 0..1)."""
        self._sent.append((q_ned_frd, thrust))  # atomic: no lock needed

    def fold(
        self, tel: Telemetry, q_ned_frd: Quat, thrust: float, commanding_mode: int, now_s: float
    ) -> Telemetry:
        """`tel` with the echo (q NED←FRD as received, thrust) folded in, received at `now_s`,
        and stamped as a mismatch when it is one; `commanding_mode` is the custom_mode in which
        echoes must match."""
        mismatch_s = tel.echo_mismatch_s
        valid = quat.is_finite(q_ned_frd) and quat.norm(q_ned_frd) > 0.5
        commanding = tel.armed and tel.custom_mode == commanding_mode and self._sent
        # A snapshot, taken only when compared: the sending thread appends meanwhile.
        if not commanding:
            self._recent.clear()  # a new start when commanding begins again
        elif valid:
            disagrees = not any(_close(q_ned_frd, thrust, q, t) for q, t in tuple(self._sent))
            self._recent.append(disagrees)
            if disagrees and sum(self._recent) >= PERSISTENT:
                mismatch_s = now_s
        q_enu_flu = frames.q_ned_frd_to_enu_flu(quat.normalize(q_ned_frd)) if valid else None
        return dataclasses.replace(
            tel,
            attitude_target_s=now_s,
            attitude_target_q_enu_flu=q_enu_flu,
            attitude_target_thrust=thrust,
            echo_mismatch_s=mismatch_s,
        )


def _close(q_a: Quat, thrust_a: float, q_b: Quat, thrust_b: float) -> bool:
    dot = abs(q_a[0] * q_b[0] + q_a[1] * q_b[1] + q_a[2] * q_b[2] + q_a[3] * q_b[3])
    angle = 2.0 * math.acos(min(1.0, dot))
    return angle < TOLERANCE_RAD and abs(thrust_a - thrust_b) < THRUST_TOLERANCE

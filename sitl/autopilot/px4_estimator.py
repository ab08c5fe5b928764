"""An emulated EKF2 as the protocol sees it: what it fuses, when its position is valid.

Attitude, body rates, velocity and barometric height come from the emulated inertial sensors
(the simulator's truth). Position comes only from fused external vision, as EKF2 with
`EKF2_EV_CTRL` set and no GPS: VISION_POSITION_ESTIMATE and ODOMETRY with estimator_type 0-3
(UNKNOWN, NAIVE, VISION, VIO) are fused; between samples the position is propagated with the
velocity; it stops being valid `aid_timeout_s` after the last fused sample. ATT_POS_MOCAP and
ODOMETRY typed MOCAP(6) are not fused (EKF2 does not subscribe to `vehicle_mocap_odometry`).
`in_fusion_window` tells whether a sample's time is still inside EKF2's fusion window.

A pose is taken whole (the emulator trusts the mocap) unless its innovation gate rejects it: a
fused axis further than the gate from the propagated estimate, with the same `reset_counter` as
the pose before, is not fused and the estimate goes on propagating. A changed `reset_counter`
resets the position to the pose at once (EKF2's `ev_reset`, EKF3's ExternalNav position reset),
and so does the first pose once the position has timed out (`aid_timeout_s`: EKF2 resets to the
sensor when its fusion has failed for EKF2_NOAID_TOUT; EKF3's own retry time is not emulated).

All outputs are NED / FRD, metres, seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sitl.autopilot import ned
from sitl.autopilot.ned import Quat, Vec3

# MAV_FRAME ids an ODOMETRY pose may be expressed in.
FRAME_LOCAL_NED, FRAME_LOCAL_ENU, FRAME_LOCAL_FRD, FRAME_LOCAL_FLU = 1, 4, 20, 21
VISION_ESTIMATORS = frozenset({0, 1, 2, 3})
ESTIMATOR_MOCAP = 6
EV_CTRL_HPOS, EV_CTRL_VPOS = 1, 2
# The horizontal position stops being valid this long after the last aiding sample: the
# emulated ArduCopter EKF3's figure (the PX4 emulator reads EKF2_NOAID_TOUT, 5 s by default).
AID_TIMEOUT_S = 1.0
# EKF2 fuses a buffered sample while its fusion horizon is less than 100 ms past the sample's
# time (RingBuffer::pop_first_older_than), never later.
FUSION_WINDOW_S = 0.1
# The emulator's limit for samples timed ahead of it: EKF2 would hold them until its horizon
# gets there (and meanwhile refuse the samples timed before them); the emulator drops them.
FUTURE_LIMIT_S = 0.1


@dataclass(frozen=True)
class InertialSample:
    """What the emulated IMU, gyro-integrated attitude and barometer provide (NED/FRD)."""

    q_ned_frd: Quat
    rates_frd_rad_s: Vec3
    velocity_ned_m_s: Vec3
    baro_down_m: float


def inertial_from_truth(
    position_enu_m: Vec3, velocity_enu_m_s: Vec3, q_enu_flu: Quat, omega_flu_rad_s: Vec3
) -> InertialSample:
    """The autopilot's sensor view of a simulated body (its own frame conversion)."""
    return InertialSample(
        q_ned_frd=ned.q_ned_frd_from_enu_flu(q_enu_flu),
        rates_frd_rad_s=ned.flu_to_frd(omega_flu_rad_s),
        velocity_ned_m_s=ned.enu_to_ned(velocity_enu_m_s),
        baro_down_m=-position_enu_m[2],
    )


class VisionRejectedError(ValueError):
    """A pose message the estimator does not fuse; the text is what PX4 would report."""


@dataclass
class VisionCounts:
    """What became of the vision positions handed to the estimator (the SITL's summary)."""

    fused: int = 0  # taken, the resets included
    gated: int = 0  # beyond the innovation gate with the reset_counter unchanged: not taken
    resets: int = 0  # taken as a reset (a new reset_counter, or fusion timed out), not the first


class Estimator:
    """Local-position state of the emulated EKF2."""

    def __init__(self, aid_timeout_s: float = AID_TIMEOUT_S) -> None:
        self.aid_timeout_s = aid_timeout_s
        # A fault (the scenario's `autopilot_estimate_offset_m`): every fused position shifted by
        # this, as if another vehicle's pose came in.
        self.offset_ned_m: Vec3 = (0.0, 0.0, 0.0)
        self.inertial: InertialSample | None = None
        self._fused_position_ned_m: Vec3 | None = None
        self._fused_at_s = -math.inf
        self._propagated_s = -math.inf
        self.position_ned_m: Vec3 = (0.0, 0.0, 0.0)
        self._reset_counter: int | None = None  # the last fused pose's
        self.vision = VisionCounts()

    def update(self, now_s: float, sample: InertialSample) -> None:
        """Propagate the position with the inertial velocity up to `now_s`."""
        self.inertial = sample
        if self._fused_position_ned_m is not None and self._propagated_s < now_s:
            dt = now_s - self._propagated_s
            v = sample.velocity_ned_m_s
            p = self.position_ned_m
            self.position_ned_m = (p[0] + v[0] * dt, p[1] + v[1] * dt, p[2] + v[2] * dt)
            self._propagated_s = now_s

    def position_valid(self, now_s: float) -> bool:
        return now_s - self._fused_at_s <= self.aid_timeout_s

    def fuse_position(
        self, now_s: float, position_ned_m: Vec3, ev_ctrl: int, reset_counter: int, gate_m: float
    ) -> bool:
        """Fuse one external-vision position (NED) per the EKF2_EV_CTRL bits; False: gated out.

        `gate_m` is the innovation gate as a distance per fused axis: the gate's standard
        deviations times the pose's noise, the innovation's variance taken as the pose's alone
        (the state's own variance, with poses at the mocap rate, is far smaller).
        """
        if not ev_ctrl & (EV_CTRL_HPOS | EV_CTRL_VPOS):
            raise VisionRejectedError("EKF2: vision position fusion disabled (EKF2_EV_CTRL)")
        if not all(math.isfinite(c) for c in position_ned_m):
            raise VisionRejectedError("EKF2: vision position not finite, rejected")
        old, d = self.position_ned_m, self.offset_ned_m
        x = position_ned_m[0] + d[0] if ev_ctrl & EV_CTRL_HPOS else old[0]
        y = position_ned_m[1] + d[1] if ev_ctrl & EV_CTRL_HPOS else old[1]
        z = position_ned_m[2] + d[2] if ev_ctrl & EV_CTRL_VPOS else old[2]
        first = self._reset_counter is None
        reset = reset_counter != self._reset_counter or not self.position_valid(now_s)
        if not reset and max(abs(x - old[0]), abs(y - old[1]), abs(z - old[2])) > gate_m:
            self.vision.gated += 1
            return False
        self.position_ned_m = (x, y, z)
        self._fused_position_ned_m = self.position_ned_m
        self._fused_at_s = now_s
        self._propagated_s = now_s
        self._reset_counter = reset_counter
        self.vision.fused += 1
        if reset and not first:
            self.vision.resets += 1
        return True


def in_fusion_window(sample_s: float, now_s: float) -> bool:
    """Whether EKF2 fuses a vision sample of time `sample_s` that arrives at `now_s`.

    The emulator's fusion horizon is the arrival time. PX4's lags behind by its largest sensor
    delay and moves the sample's time back by EKF2_EV_DELAY; with vision the only delayed aid,
    the two are equal.
    """
    return now_s - FUSION_WINDOW_S < sample_s <= now_s + FUTURE_LIMIT_S


def odometry_position_ned(frame_id: int, x: float, y: float, z: float) -> Vec3:
    """An ODOMETRY pose position in NED, per PX4's frame_id handling.

    LOCAL_FRD is taken as NED (EKF2 would align its yaw; the emulator assumes the mocap frame's
    x axis points north). Any other frame drops the position, as PX4 does.
    """
    if frame_id in (FRAME_LOCAL_NED, FRAME_LOCAL_FRD):
        return (x, y, z)
    if frame_id == FRAME_LOCAL_ENU:
        return ned.enu_to_ned((x, y, z))
    if frame_id == FRAME_LOCAL_FLU:
        return ned.flu_to_frd((x, y, z))
    raise VisionRejectedError(f"ODOMETRY: frame_id {frame_id} unsupported, position dropped")


def check_odometry_type(estimator_type: int) -> None:
    """Raise VisionRejectedError unless EKF2 would fuse an ODOMETRY of this estimator_type."""
    if estimator_type in VISION_ESTIMATORS:
        return
    if estimator_type == ESTIMATOR_MOCAP:
        raise VisionRejectedError(
            "ODOMETRY estimator_type MOCAP is not fused by EKF2: send VISION or VIO"
        )
    raise VisionRejectedError(f"ODOMETRY: estimator_type {estimator_type} unsupported")

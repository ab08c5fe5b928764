"""What a mocap source offers the companion: the NatNet client (`natnet_source`) or
libmotioncapture (`motioncapture_source`), as `mocap.source` says.

Poses crossing this interface are in coop-fc's frames: positions ENU in m, attitudes
`q_enu_flu`, stamps on the receiver's monotonic clock (s). A source converts from its server's
axes at its own edge.
"""

from __future__ import annotations

import collections
import dataclasses
from typing import Protocol

from coop_fc.core.pose_jump import PoseBreak
from coop_fc.core.quat import Quat
from coop_fc.core.vec import Vec3


class MocapError(RuntimeError):
    """The mocap server cannot be reached or does not stream what is configured."""


@dataclasses.dataclass(frozen=True)
class MocapSample:
    """One rigid-body pose: ENU position (m), attitude q_enu_flu, receive time (monotonic s)."""

    body: str
    position_enu_m: Vec3
    q_enu_flu: Quat
    frame_number: int  # the server's (NatNet); libmotioncapture's source counts frames read
    received_s: float
    # The frame's time on the receive clock: its server timestamp plus the least delay seen
    # (`NatNetSource._frame_time`); at most `received_s`. What the velocity filter's dt is from.
    frame_s: float
    server_latency_ticks: int | None
    tracking_valid: bool
    server_latency_s: float | None = None  # None until the server's clock rate is measured
    # Breaks in this body's pose stream so far: the server restarted (its frame, its rigid
    # bodies new), or the body was described anew (re-created in Motive, its pivot and id new).
    # A pose of another epoch is no continuation of the last one.
    pose_epoch: int = 0


class MocapSource(Protocol):
    """The mocap port: the latest pose per configured body, read without blocking, and the
    stream's faults, counted for the loop to say."""

    # Datagrams that could not be read and rigid-body samples with no pose (each a missing
    # sample), with the last reason of each.
    bad_datagrams: int
    last_bad_datagram: str
    bad_samples: int
    last_bad_sample: str

    @property
    def events(self) -> collections.deque[str]:
        """What the loop is to say (the stream restarted), oldest first; it pops them."""

    @property
    def pose_breaks(self) -> collections.deque[PoseBreak]:
        """Each body's first sample of a new `pose_epoch` with the old one's last, oldest
        first; the loop pops them (never on the tick)."""

    def start(self, timeout_s: float) -> None:
        """Connect and check every configured body is streamed; `MocapError` if not."""

    def receive_on_caller(self) -> None:
        """Read the frames only in `wait_frame`, on the calling thread."""

    def wait_frame(self, timeout_s: float) -> bool:
        """Whether a frame with a configured body arrived within `timeout_s` (0: none waits)."""

    def latest(self, body: str) -> MocapSample | None: ...

    def missing_bodies(self) -> tuple[str, ...]:
        """The configured bodies the server does not stream as one body each."""

    def rates_hz(self, now_s: float) -> tuple[tuple[str, float], ...]:
        """Samples per second received for each configured body over the last second."""

"""Clock offset between the companion and its autopilot from MAVLink TIMESYNC round trips, pure.

A round trip is one sample: the companion sends a request stamped `local_send_ns` (ts1, its
monotonic clock), the autopilot answers with its own time `remote_ns` (tc1, ns since its boot)
and the reply arrives at `local_recv_ns`. With the request and the reply taking equally long,
the autopilot read its clock at the round trip's midpoint, so

    offset_ns = remote_ns - (local_send_ns + local_recv_ns) / 2      (remote = local + offset)

and an unequal split of the round trip errs by at most rtt / 2.

The filter keeps the last `window` accepted samples and reports the offset of the one with the
shortest round trip (the sample with the least room for queueing error; NTP's clock filter makes
the same choice). PX4's own filter (mavlink_timesync) smooths every sample exponentially instead;
a minimum over a short window needs no gains, converges after a few samples and is not pulled by
one slow sample. Its cost: the chosen sample can be up to `window` samples old, so the reported
offset lags the clocks' relative drift by that long (tens of ppm: well under 1 ms for a window of
8 s). As in PX4, samples with a round trip above `max_rtt_ns` are rejected, a sample far from the
estimate (`jump_threshold_ns`) is set aside, and `jump_samples` consecutive far samples mean the
remote clock jumped (an autopilot reboot): the filter restarts from the latest one.
"""

from __future__ import annotations

import dataclasses

ACCEPTED = "accepted"
INVALID = "invalid"  # reply before its request, or no remote time (tc1 <= 0)
HIGH_RTT = "high_rtt"
FAR = "far"  # far from the estimate, set aside (not yet a jump)
JUMP = "jump"  # the last of `jump_samples` far samples in a row: the filter restarted


@dataclasses.dataclass(frozen=True)
class TimesyncParams:
    """Filter settings; defaults after PX4's mavlink_timesync where it has one."""

    max_rtt_ns: int = 10_000_000
    """Samples with a longer round trip are rejected (PX4: 10 ms)."""
    window: int = 16
    """Accepted samples the minimum-round-trip choice is made over."""
    converge_samples: int = 4
    """Accepted samples since the last (re)start before the estimate counts as converged."""
    jump_threshold_ns: int = 100_000_000
    """A sample farther than this from the estimate is far (PX4: 100 ms)."""
    jump_samples: int = 5
    """Far samples in a row that mean a time jump and restart the filter (PX4: 5)."""

    def __post_init__(self) -> None:
        if self.max_rtt_ns <= 0:
            raise ValueError(f"max_rtt_ns must be positive, got {self.max_rtt_ns}")
        if self.window < 1:
            raise ValueError(f"window must be at least 1, got {self.window}")
        if not 1 <= self.converge_samples <= self.window:
            raise ValueError(
                f"converge_samples must be in 1..window ({self.window}), got "
                f"{self.converge_samples}"
            )
        if self.jump_threshold_ns <= self.max_rtt_ns:
            raise ValueError(
                f"jump_threshold_ns ({self.jump_threshold_ns}) must exceed max_rtt_ns "
                f"({self.max_rtt_ns}): accepted samples may differ by up to one round trip"
            )
        if self.jump_samples < 1:
            raise ValueError(f"jump_samples must be at least 1, got {self.jump_samples}")


@dataclasses.dataclass(frozen=True)
class TimesyncState:
    """The filter's state and its estimate (`offset_ns`/`rtt_ns` None before any sample)."""

    window: tuple[tuple[int, int], ...] = ()
    """Accepted (rtt_ns, offset_ns) since the last restart, oldest first, at most `window`."""
    since_restart: int = 0
    """Accepted samples since the last restart."""
    far_run: int = 0
    """Consecutive far samples so far."""
    offset_ns: int | None = None
    """remote − local (ns): the offset of the window's shortest round trip."""
    rtt_ns: int | None = None
    """That sample's round trip (ns); the offset's error is at most half of it."""
    converged: bool = False
    accepted: int = 0
    rejected_rtt: int = 0
    jumps: int = 0


def update(
    state: TimesyncState,
    local_send_ns: int,
    remote_ns: int,
    local_recv_ns: int,
    params: TimesyncParams,
) -> tuple[TimesyncState, str]:
    """Feed one round trip; returns the new state and the sample's verdict (ACCEPTED, ...)."""
    rtt_ns = local_recv_ns - local_send_ns
    if remote_ns <= 0 or rtt_ns < 0:
        return state, INVALID
    if rtt_ns > params.max_rtt_ns:
        return dataclasses.replace(state, rejected_rtt=state.rejected_rtt + 1), HIGH_RTT
    offset_ns = remote_ns - (local_send_ns + local_recv_ns) // 2
    sample = (rtt_ns, offset_ns)
    if state.offset_ns is not None and abs(offset_ns - state.offset_ns) > params.jump_threshold_ns:
        if state.far_run + 1 < params.jump_samples:
            return dataclasses.replace(state, far_run=state.far_run + 1), FAR
        restarted = _with_window(state, (sample,), 1, params)
        return dataclasses.replace(restarted, jumps=state.jumps + 1), JUMP
    window = (*state.window, sample)[-params.window :]
    return _with_window(state, window, state.since_restart + 1, params), ACCEPTED


def to_remote_ns(state: TimesyncState, local_ns: int) -> int | None:
    """`local_ns` in the autopilot's clock, or None before convergence."""
    if not state.converged or state.offset_ns is None:
        return None
    return local_ns + state.offset_ns


def _with_window(
    state: TimesyncState,
    window: tuple[tuple[int, int], ...],
    since_restart: int,
    params: TimesyncParams,
) -> TimesyncState:
    rtt_ns, offset_ns = min(window)  # shortest round trip (ties: the smaller offset)
    return dataclasses.replace(
        state,
        window=window,
        since_restart=since_restart,
        far_run=0,
        offset_ns=offset_ns,
        rtt_ns=rtt_ns,
        converged=since_restart >= params.converge_samples,
        accepted=state.accepted + 1,
    )

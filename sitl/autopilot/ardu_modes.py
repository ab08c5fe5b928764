"""ArduCopter flight modes the emulator implements: HEARTBEAT's custom_mode is the mode number
(`mode.h`), base_mode is STABILIZE | MANUAL_INPUT | CUSTOM, + GUIDED while the horizontal
position controller runs, + SAFETY_ARMED (`GCS_MAVLink_Copter.cpp`)."""

from __future__ import annotations

import enum

CUSTOM_MODE_ENABLED = 1
FLAG_GUIDED = 8
FLAG_STABILIZE = 16
FLAG_MANUAL_INPUT = 64
FLAG_SAFETY_ARMED = 128


class Mode(enum.Enum):
    """Mode numbers as ArduCopter's `Mode::Number`."""

    STABILIZE = 0
    ACRO = 1
    ALT_HOLD = 2
    GUIDED = 4
    LOITER = 5
    RTL = 6
    LAND = 9
    POSHOLD = 16
    BRAKE = 17
    GUIDED_NOGPS = 20

    @property
    def requires_position(self) -> bool:
        """Modes ArduCopter refuses (and leaves by EKF failsafe) without a position estimate."""
        return self in (Mode.GUIDED, Mode.LOITER, Mode.RTL, Mode.POSHOLD, Mode.BRAKE)

    @property
    def is_guided(self) -> bool:
        """`in_guided_mode()`: SET_ATTITUDE_TARGET is processed only here."""
        return self in (Mode.GUIDED, Mode.GUIDED_NOGPS)

    @property
    def has_manual_throttle(self) -> bool:
        return self in (Mode.STABILIZE, Mode.ACRO)

    @property
    def armable(self) -> bool:
        return self not in (Mode.LAND, Mode.RTL, Mode.BRAKE)


def base_mode(position_control: bool, armed: bool) -> int:
    flags = CUSTOM_MODE_ENABLED | FLAG_STABILIZE | FLAG_MANUAL_INPUT
    if position_control:
        flags |= FLAG_GUIDED
    return flags | (FLAG_SAFETY_ARMED if armed else 0)


def mode_from_number(number: int) -> Mode | None:
    try:
        return Mode(number)
    except ValueError:
        return None

"""PX4 flight modes as HEARTBEAT encodes them (`px4_custom_mode.h`, `HEARTBEAT.hpp`).

custom_mode = (sub_mode << 24) | (main_mode << 16); base_mode carries CUSTOM_MODE_ENABLED plus the
control flags PX4 derives from the navigation state.
"""

from __future__ import annotations

import enum

# MAV_MODE_FLAG bits (MAVLink minimal.xml).
CUSTOM_MODE_ENABLED = 1
FLAG_AUTO = 4
FLAG_GUIDED = 8
FLAG_STABILIZE = 16
FLAG_MANUAL_INPUT = 64
FLAG_SAFETY_ARMED = 128

# PX4 main modes and AUTO sub-modes.
MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD, MAIN_STABILIZED = (
    1, 2, 3, 4, 5, 6, 7,
)
SUB_AUTO_TAKEOFF, SUB_AUTO_LOITER, SUB_AUTO_RTL, SUB_AUTO_LAND = 2, 3, 5, 6


class Mode(enum.Enum):
    """Navigation states the emulator implements, valued (main_mode, sub_mode)."""

    MANUAL = (MAIN_MANUAL, 0)
    STABILIZED = (MAIN_STABILIZED, 0)
    ALTCTL = (MAIN_ALTCTL, 0)
    POSCTL = (MAIN_POSCTL, 0)
    OFFBOARD = (MAIN_OFFBOARD, 0)
    AUTO_LOITER = (MAIN_AUTO, SUB_AUTO_LOITER)
    AUTO_RTL = (MAIN_AUTO, SUB_AUTO_RTL)
    AUTO_LAND = (MAIN_AUTO, SUB_AUTO_LAND)

    @property
    def custom_mode(self) -> int:
        main, sub = self.value
        return (sub << 24) | (main << 16)

    @property
    def is_auto(self) -> bool:
        return self.value[0] == MAIN_AUTO

    @property
    def needs_position(self) -> bool:
        """Modes PX4 refuses (and fails out of) without a valid local position estimate."""
        return self in (Mode.POSCTL, Mode.AUTO_LOITER, Mode.AUTO_RTL)

    @property
    def needs_position_when_commanded(self) -> bool:
        """Modes a command cannot enter without a valid local position: those above, and Land
        (its relaxed local position). Land is still where the fail-safes fall back to without
        one: the emulation's Descend."""
        return self.needs_position or self is Mode.AUTO_LAND

    def base_mode(self, armed: bool) -> int:
        """HEARTBEAT base_mode: 81/209 manual-like, 29/157 AUTO.*, 17/145 OFFBOARD."""
        flags = CUSTOM_MODE_ENABLED
        if self.is_auto:
            flags |= FLAG_AUTO | FLAG_GUIDED | FLAG_STABILIZE
        elif self is Mode.OFFBOARD:
            flags |= FLAG_STABILIZE
        else:
            flags |= FLAG_MANUAL_INPUT | FLAG_STABILIZE
        return flags | (FLAG_SAFETY_ARMED if armed else 0)


def mode_from_px4(main_mode: int, sub_mode: int) -> Mode | None:
    """The emulated mode for a DO_SET_MODE (p2, p3) pair; None for modes not emulated.

    PX4 accepts AUTO with sub 0 as "keep the AUTO sub-mode"; the emulator maps it to LOITER.
    """
    if main_mode == MAIN_AUTO and sub_mode == 0:
        return Mode.AUTO_LOITER
    for mode in Mode:
        if mode.value == (main_mode, sub_mode if main_mode == MAIN_AUTO else 0):
            return mode
    return None


def mode_from_base_flags(base_mode: int) -> Mode | None:
    """PX4's mapping of a DO_SET_MODE without CUSTOM_MODE_ENABLED (base-mode bits only)."""
    if base_mode & FLAG_AUTO:
        return Mode.AUTO_LOITER  # PX4 picks Mission; the emulator has no missions
    if base_mode & FLAG_MANUAL_INPUT:
        if base_mode & FLAG_GUIDED:
            return Mode.POSCTL
        if base_mode & FLAG_STABILIZE:
            return Mode.STABILIZED
        return Mode.MANUAL
    return None

"""The MAVLink enum values the emulators return, as ints the type checker sees: pymavlink's
dialect module is untyped (its constants are `Any`), so they are named once here."""

from pymavlink.dialects.v20 import common as mav

# MAV_RESULT: a command's outcome in COMMAND_ACK.
MAV_RESULT_ACCEPTED: int = mav.MAV_RESULT_ACCEPTED
MAV_RESULT_TEMPORARILY_REJECTED: int = mav.MAV_RESULT_TEMPORARILY_REJECTED
MAV_RESULT_DENIED: int = mav.MAV_RESULT_DENIED
MAV_RESULT_UNSUPPORTED: int = mav.MAV_RESULT_UNSUPPORTED
MAV_RESULT_FAILED: int = mav.MAV_RESULT_FAILED

# MAV_STATE: HEARTBEAT's system_status.
MAV_STATE_STANDBY: int = mav.MAV_STATE_STANDBY
MAV_STATE_ACTIVE: int = mav.MAV_STATE_ACTIVE
MAV_STATE_CRITICAL: int = mav.MAV_STATE_CRITICAL
MAV_STATE_FLIGHT_TERMINATION: int = mav.MAV_STATE_FLIGHT_TERMINATION

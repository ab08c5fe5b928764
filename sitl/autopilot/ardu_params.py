"""The emulated ArduCopter's parameter table (`ParamTable(specs=SPECS, bytewise=False)`).

Defaults are ArduCopter's (`Parameters.cpp`, `mode.h`, `GCS_MAVLink_Parameters.cpp`) except where
a mocap-lab copter's parameter file sets them: VISO_TYPE = 1 (MAVLink) and the EKF3 source set 1
on ExternalNav (6) instead of GPS/baro/compass. Stream rates: SR0_* serve the GCS link, SR1_* the
API (companion) link; upstream's default is 1 Hz per group. MOT_THST_HOVER and MOT_THST_EXPO are
set per vehicle from its airframe by the SITL process.
"""

from __future__ import annotations

from sitl.autopilot.px4_params import (
    MAV_PARAM_TYPE_INT8,
    MAV_PARAM_TYPE_INT16,
    MAV_PARAM_TYPE_INT32,
    ParamSpec,
)

EXTERNAL_NAV = 6
# SRn_* stream groups the emulator serves, and the messages each group carries.
STREAM_GROUPS: dict[str, tuple[str, ...]] = {
    "EXT_STAT": ("SYS_STATUS",),
    "POSITION": ("LOCAL_POSITION_NED",),
    "EXTRA1": ("ATTITUDE",),
    "EXTRA3": ("BATTERY_STATUS",),
}


def _int8(default: float, lo: float, hi: float) -> ParamSpec:
    return ParamSpec(default, True, lo, hi, MAV_PARAM_TYPE_INT8)


def _int16(default: float, lo: float, hi: float) -> ParamSpec:
    return ParamSpec(default, True, lo, hi, MAV_PARAM_TYPE_INT16)


SPECS: dict[str, ParamSpec] = {
    "SYSID_THISMAV": _int16(1, 1, 255),
    "GUID_OPTIONS": ParamSpec(0, True, 0, 1023, MAV_PARAM_TYPE_INT32),
    "GUID_TIMEOUT": ParamSpec(3.0, False, 0.1, 5.0),
    # The GCS fail-safe: its action (0 off, 5 Land), the heartbeat silence that triggers it, s,
    # and the system id whose heartbeats count ("my GCS").
    "FS_GCS_ENABLE": _int8(0, 0, 7),
    "FS_GCS_TIMEOUT": ParamSpec(5.0, False, 2.0, 120.0),
    "SYSID_MYGCS": _int16(255, 1, 255),
    "DISARM_DELAY": _int8(10, 0, 127),
    "VISO_TYPE": _int8(1, 0, 3),
    "EK3_SRC1_POSXY": _int8(EXTERNAL_NAV, 0, 6),
    "EK3_SRC1_VELXY": _int8(EXTERNAL_NAV, 0, 6),
    "EK3_SRC1_POSZ": _int8(EXTERNAL_NAV, 0, 6),
    "EK3_SRC1_YAW": _int8(EXTERNAL_NAV, 0, 8),
    "WPNAV_SPEED_UP": ParamSpec(250.0, False, 10.0, 1000.0),
    "WPNAV_SPEED_DN": ParamSpec(150.0, False, 10.0, 500.0),
    "LAND_SPEED": _int16(50, 30, 200),
    "ANGLE_MAX": _int16(3000, 1000, 8000),
    "ATC_ANGLE_BOOST": _int8(1, 0, 1),
    "MOT_THST_HOVER": ParamSpec(0.35, False, 0.125, 0.6875),
    "MOT_THST_EXPO": ParamSpec(0.65, False, 0.0, 1.0),
    **{
        f"{prefix}{group}": _int16(1, 0, 50)
        for prefix in ("SR0_", "SR1_")
        for group in STREAM_GROUPS
    },
}

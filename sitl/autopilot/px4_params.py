"""Parameter tables of the emulated autopilots and the parameter protocol's value encoding.

PX4 sends INT32 parameters byte-wise inside PARAM_VALUE's float field (the capability
PARAM_ENCODE_BYTEWISE); ArduPilot sends every value as a plain float with the parameter's own
type (INT8, INT16, INT32, REAL32). Names are at most 16 characters. `ParamTable` holds either
autopilot's table (`SPECS` here are PX4's; ArduCopter's are in `ardu_params`).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mav

MAV_PARAM_TYPE_INT8 = 2
MAV_PARAM_TYPE_INT16 = 4
MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: default value, type, and the allowed range (inclusive).

    `wire_type` is the MAV_PARAM_TYPE sent in PARAM_VALUE (None: INT32 or REAL32 by `is_int`).
    """

    default: float
    is_int: bool
    minimum: float
    maximum: float
    wire_type: int | None = None


# Defaults as PX4 upstream, except where a mocap-lab multicopter airframe sets them
# (MAV_TYPE quadrotor, EV fusion of position+yaw, vision height, offboard exempt from RC loss).
SPECS: dict[str, ParamSpec] = {
    "MAV_SYS_ID": ParamSpec(1, True, 1, 250),
    "MAV_COMP_ID": ParamSpec(1, True, 1, 250),
    "MAV_TYPE": ParamSpec(2, True, 0, 26),
    "MAV_FWDEXTSP": ParamSpec(1, True, 0, 1),
    # MAVLink 2 signing once keyed: 0 unsigned accepted, 1 unsigned on USB only, 2 never.
    "MAV_SIGN_CFG": ParamSpec(1, True, 0, 2),
    "COM_OF_LOSS_T": ParamSpec(1.0, False, 0.0, 60.0),
    "COM_OBL_RC_ACT": ParamSpec(0, True, 0, 7),
    "COM_OBC_LOSS_T": ParamSpec(5.0, False, 0.0, 60.0),
    "COM_RCL_EXCEPT": ParamSpec(4, True, 0, 31),
    "COM_DISARM_PRFLT": ParamSpec(10.0, False, -1.0, 20.0),
    "COM_DISARM_LAND": ParamSpec(2.0, False, -1.0, 20.0),
    "COM_ARM_WO_GPS": ParamSpec(1, True, 0, 2),
    "EKF2_EV_CTRL": ParamSpec(15, True, 0, 15),
    "EKF2_NOAID_TOUT": ParamSpec(5_000_000, True, 500_000, 10_000_000),  # µs
    "EKF2_HGT_REF": ParamSpec(3, True, 0, 3),
    "EKF2_EV_DELAY": ParamSpec(0.0, False, 0.0, 300.0),
    "EKF2_EVP_NOISE": ParamSpec(0.1, False, 0.01, 10.0),
    "EKF2_EVA_NOISE": ParamSpec(0.1, False, 0.05, 1.0),
    "MPC_THR_HOVER": ParamSpec(0.5, False, 0.1, 0.8),
    "MPC_USE_HTE": ParamSpec(1, True, 0, 1),
    "THR_MDL_FAC": ParamSpec(0.0, False, 0.0, 1.0),
    "MPC_LAND_SPEED": ParamSpec(0.7, False, 0.6, 4.0),
    "MPC_TILTMAX_AIR": ParamSpec(45.0, False, 20.0, 89.0),
}


class ParamError(ValueError):
    """A parameter name or value the table does not accept."""


class ParamTypeMismatchError(ParamError):
    """A PX4 PARAM_SET whose param_type is not the parameter's own (INT32 for an integer,
    REAL32 for a float): PX4 writes nothing and answers nothing, saying "param types mismatch
    param: NAME" on its own console only (mavlink_parameters.cpp; releases before sent it as a
    "[pm] …" STATUSTEXT)."""


class ParamTable:
    """Current values in index order (sorted by name, as PX4's param list is).

    `bytewise`: integers travel byte-wise in the float field (PX4), else as float values.
    """

    def __init__(
        self,
        overrides: Mapping[str, float] | None = None,
        specs: Mapping[str, ParamSpec] | None = None,
        bytewise: bool = True,
    ) -> None:
        self._specs = dict(SPECS if specs is None else specs)
        self.bytewise = bytewise
        self._values: dict[str, float] = {n: s.default for n, s in self._specs.items()}
        self.names: tuple[str, ...] = tuple(sorted(self._specs))
        for name, value in (overrides or {}).items():
            self.set(name, value)

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def get_int(self, name: str) -> int:
        return int(self._values[name])

    def set(self, name: str, value: float) -> float:
        """Set a value after checking name, type and range; returns the stored value."""
        spec = self._specs.get(name)
        if spec is None:
            raise ParamError(f"unknown parameter {name!r}")
        if not math.isfinite(value):
            raise ParamError(f"{name}: value must be finite, got {value}")
        if spec.is_int and value != int(value):
            raise ParamError(f"{name}: integer parameter, got {value}")
        if not spec.minimum <= value <= spec.maximum:
            raise ParamError(f"{name}: {value} outside [{spec.minimum}, {spec.maximum}]")
        self._values[name] = float(int(value)) if spec.is_int else float(value)
        return self._values[name]

    def index(self, name: str) -> int:
        return self.names.index(name)

    def wire(self, name: str) -> tuple[float, int]:
        """(param_value, param_type) as the autopilot puts them in PARAM_VALUE."""
        spec = self._specs[name]
        if spec.is_int and self.bytewise:
            return encode_int32(int(self._values[name])), MAV_PARAM_TYPE_INT32
        default_type = MAV_PARAM_TYPE_INT32 if spec.is_int else MAV_PARAM_TYPE_REAL32
        return self._values[name], spec.wire_type or default_type

    def value_message(self, name: str) -> Any:
        """PARAM_VALUE for `name`, with the table's count and the parameter's index."""
        value, ptype = self.wire(name)
        return mav.MAVLink_param_value_message(
            name.encode(), value, ptype, len(self.names), self.index(name)
        )

    def lookup(self, param_id: str, param_index: int) -> str | None:
        """The parameter a PARAM_REQUEST_READ names (index >= 0 wins), None if there is none."""
        if param_index >= 0:
            return self.names[param_index] if param_index < len(self.names) else None
        return param_id if param_id in self._values else None

    def set_from_wire(self, name: str, wire_value: float, param_type: int) -> float:
        """PARAM_SET's value decoded per the table's encoding, then `set` (ParamError if bad;
        ParamTypeMismatchError, on PX4's table, for a param_type that is not the parameter's)."""
        value = wire_value
        if self.bytewise:
            spec = self._specs.get(name)  # an unknown name is refused by `set`
            if spec is not None and param_type != (
                MAV_PARAM_TYPE_INT32 if spec.is_int else MAV_PARAM_TYPE_REAL32
            ):
                raise ParamTypeMismatchError(f"param types mismatch param: {name}")
            if param_type == MAV_PARAM_TYPE_INT32:
                value = float(decode_int32(wire_value))
        return self.set(name, value)


def encode_int32(value: int) -> float:
    """An int32 carried byte-wise in a float32 field."""
    return float(struct.unpack("<f", struct.pack("<i", value))[0])


def decode_int32(wire_value: float) -> int:
    """Inverse of `encode_int32`."""
    return int(struct.unpack("<i", struct.pack("<f", wire_value))[0])

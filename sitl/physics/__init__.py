"""Pure 3D physics of the cooperative transport: quadrotors, a rigid load, cables, floor, wind.

No I/O, no clocks: `World.step(dt_s, motor_commands)` is the whole interface, fed by the inner
loop of each vehicle (`sitl.autopilot.attitude_control`). World frame ENU, body frames FLU.
"""

from sitl.physics.spec import (
    CableSpec,
    CrosswindSpec,
    GroundSpec,
    GustSpec,
    LoadSpec,
    VehicleSpec,
    WindSpec,
    WorldSpec,
)
from sitl.physics.world import BodyState, World

__all__ = [
    "BodyState",
    "CableSpec",
    "CrosswindSpec",
    "GroundSpec",
    "GustSpec",
    "LoadSpec",
    "VehicleSpec",
    "WindSpec",
    "World",
    "WorldSpec",
]

"""In-repo simulator: planar thesis models, the 3D cable-load world, emulated autopilots and mocap.

`sitl` talks to `coop_fc` only through real protocols when run as a process; in lockstep runs it
calls the same `coop_fc.core` functions the companion calls.
"""


class SimulationDivergedError(RuntimeError):
    """A run left the finite numbers or its integrator gave up (the message says where)."""

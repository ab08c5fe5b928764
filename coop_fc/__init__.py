"""coop-fc: companion flight software for cooperative slung-load transport.

`coop_fc.core` is the pure control core (values in, values out); the other subpackages are thin
adapters (MAVLink, NatNet, Zenoh, MCAP) and the runtime that wires them.
"""

__version__ = "0.1.0"

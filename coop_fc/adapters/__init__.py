"""I/O edges of the companion: MAVLink links, autopilot flavours, the mocap client.

Each adapter is thin: it converts between the wire and the core's ENU/FLU float tuples and does
nothing else. NED/FRD appears here only through `coop_fc.core.frames`.
"""

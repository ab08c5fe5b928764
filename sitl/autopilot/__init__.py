"""Emulated autopilot: PX4-like protocol state machine, its estimator and its NED/FRD maths."""

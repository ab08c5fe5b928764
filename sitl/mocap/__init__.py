"""Emulated motion capture: truth sampled with latency, noise and dropouts, served over NatNet."""

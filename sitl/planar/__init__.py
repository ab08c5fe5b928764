"""Planar models of the thesis: the PVTOL rigid body (chapter 3), the crosswind disturbance, and
the two-agent rigid-cable bar system of §4.1 as an index-reduced DAE."""

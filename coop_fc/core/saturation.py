"""Passivity-preserving saturations σ_β for the damping term of the force law (4.37).

Both forms satisfy vᵀσ_β(v) ≥ 0 for every v, which is what keeps the saturated law passive:

- `"norm"` (default): σ(v) = v · min(1, β/‖v‖). Direction-preserving, continuous, ‖σ(v)‖ ≤ β.
- `"per_axis"`: each component clamped to [−β, β], i.e. the scalar saturation (4.35) applied
  element-wise. The literal (4.36), which jumps from v to β·sign(v) once ‖v‖ ≥ β, is
  discontinuous and turns the vector; the element-wise clamp is its continuous reading.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Literal

from coop_fc.core.vec import Vec3

SaturationKind = Literal["norm", "per_axis"]


def saturate_norm(v: Vec3, beta: float) -> tuple[Vec3, bool]:
    """Clamp ‖v‖ to beta keeping the direction; returns (σ(v), whether the clamp was active)."""
    n = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if n <= beta:
        return v, False
    k = beta / n
    return (k * v[0], k * v[1], k * v[2]), True


def saturate_per_axis(v: Vec3, beta: float) -> tuple[Vec3, bool]:
    """Clamp each component of v to [−beta, beta]; returns (σ(v), whether any clamp was active)."""
    out = (
        max(-beta, min(beta, v[0])),
        max(-beta, min(beta, v[1])),
        max(-beta, min(beta, v[2])),
    )
    return out, out != v


Saturation = Callable[[Vec3, float], tuple[Vec3, bool]]
"""σ_β as a function (v, β) → (σ_β(v), whether the clamp was active)."""

_SATURATIONS: dict[str, Saturation] = {"norm": saturate_norm, "per_axis": saturate_per_axis}


def saturation_of(kind: SaturationKind) -> Saturation:
    """The σ_β function of the given kind, for callers that look it up once and apply it often."""
    try:
        return _SATURATIONS[kind]
    except KeyError:
        raise ValueError(f"unknown saturation kind {kind!r} (known: norm, per_axis)") from None


def saturate(v: Vec3, beta: float, kind: SaturationKind) -> tuple[Vec3, bool]:
    """σ_β(v) of the given kind; beta must be positive."""
    if not beta > 0.0:
        raise ValueError(f"saturation limit must be positive, got {beta}")
    return saturation_of(kind)(v, beta)

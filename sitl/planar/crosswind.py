"""Bounded random crosswind (3.55)–(3.56), seeded and piecewise constant.

w_1 ~ U(−a_1, a_1) [N] and w_2 ~ U(−a_2, a_2) [N m] are drawn afresh every `hold_s` seconds and
held in between (a zero-order hold at the thesis' simulation step), so that a fixed-step
integrator aligned with the hold sees no discontinuity inside a step. The same seed gives the
same wind.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Crosswind:
    """A realised crosswind sequence over [0, horizon_s]."""

    hold_s: float
    force_n: np.ndarray  #: w_1 samples [N], one per hold interval
    torque_nm: np.ndarray  #: w_2 samples [N m], one per hold interval

    def at(self, t_s: float) -> tuple[float, float]:
        """(w_1, w_2) acting at time t [s]."""
        k = min(int(t_s / self.hold_s + 1e-9), len(self.force_n) - 1)
        return float(self.force_n[k]), float(self.torque_nm[k])


def make_crosswind(
    *, force_bound_n: float, torque_bound_nm: float, hold_s: float, horizon_s: float, seed: int
) -> Crosswind:
    """Draw a crosswind with |w_1| ≤ force_bound_n and |w_2| ≤ torque_bound_nm."""
    if not (hold_s > 0.0 and horizon_s > 0.0):
        raise ValueError(f"hold_s and horizon_s must be positive, got {hold_s}, {horizon_s}")
    if force_bound_n < 0.0 or torque_bound_nm < 0.0:
        raise ValueError("crosswind bounds must be non-negative")
    n = math.ceil(horizon_s / hold_s) + 1
    rng = np.random.default_rng(seed)
    return Crosswind(
        hold_s=hold_s,
        force_n=rng.uniform(-force_bound_n, force_bound_n, n),
        torque_nm=rng.uniform(-torque_bound_nm, torque_bound_nm, n),
    )

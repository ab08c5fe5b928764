"""Cost of one agent-controller tick and of one velocity-filter update (pure core, one core).

Target: a control tick of about 10 µs so that 500 Hz costs well under 1 % of a core, and the
lockstep simulator can run many agents faster than real time.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from coop_fc.core.agent_controller import AgentParams, ControllerState, Reference, TickInputs, step
from coop_fc.core.force_law import ForceLawParams
from coop_fc.core.objective_catalogue import ObjectiveSpec, build_terms
from coop_fc.core.thrust_limits import ThrustLimits
from coop_fc.core.thrust_model import ThrustModel
from coop_fc.core.velocity_filter import VelocityFilterParams, VelocityFilterState, update

TICK_TARGET_US = 10.0
TICK_LIMIT_US = 30.0


def _per_call_us(call: Callable[[], object], n: int) -> float:
    best = math.inf
    for _ in range(5):
        start = time.perf_counter()
        for _ in range(n):
            call()
        best = min(best, (time.perf_counter() - start) / n * 1e6)
    return best


def main() -> None:
    params = AgentParams(
        agent="follower",
        force_law=ForceLawParams(mass_kg=1.5, load_share_kg=0.435, damping_n_s_per_m=2.7,
                                 damping_limit_n=5.0),
        terms=build_terms(ObjectiveSpec("leader_follower"), "follower"),
        limits=ThrustLimits(min_thrust_n=2.0, max_thrust_n=38.0, max_tilt_rad=0.6),
        thrust_model=ThrustModel(max_thrust_n=40.0, quadratic_factor=0.3),
    )
    params.validate()
    inputs = TickInputs(1.0, (0.1, 0.9, 1.4), (0.2, -0.1, 0.05), 0.01,
                        Reference((0.0, 0.0, 1.5), 0.3), {"leader": (0.0, 0.0, 1.5)})
    state = ControllerState()
    tick_us = _per_call_us(lambda: step(state, inputs, params), 20000)
    fparams = VelocityFilterParams()
    fstate = update(VelocityFilterState(), 0.0, (0.0, 0.0, 0.0), fparams)
    filt_us = _per_call_us(lambda: update(fstate, 0.01, (0.01, 0.0, 0.0), fparams), 20000)
    verdict = "ok" if tick_us <= TICK_LIMIT_US else "TOO SLOW"
    print(f"agent_controller.step: {tick_us:.1f} µs/tick (target ~{TICK_TARGET_US:.0f} µs, "
          f"limit {TICK_LIMIT_US:.0f} µs) {verdict}")
    print(f"velocity_filter.update: {filt_us:.1f} µs/sample")
    print(f"share of one core at 500 Hz: {tick_us * 500 / 1e4:.2f} %")

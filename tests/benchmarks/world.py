"""Real-time factor of lockstep flights at 1 kHz physics, inner loops and the control core included.

Targets: thesis-experiment (2 quadrotors + bar + 2 cables) >= 20x real time; 16 vehicles >= 2x.
The machine is shared and noisy: each figure is the best of `REPEATS` runs, wall clock (the
target) and process CPU time (less sensitive to other load).
"""

from __future__ import annotations

import dataclasses
import math
import time

from sitl.lockstep import run
from sitl.physics.spec import CableSpec, LoadSpec
from sitl.scenario import LoadedScenario, build_world_spec, load_scenario

REPEATS = 3


def _factors(loaded: LoadedScenario, duration_s: float) -> tuple[float, float]:
    """Best (wall, CPU) real-time factors over REPEATS runs."""
    wall = cpu = 0.0
    for _ in range(REPEATS):
        t0, c0 = time.perf_counter(), time.process_time()
        result = run(loaded, max_duration_s=duration_s)
        t1, c1 = time.perf_counter(), time.process_time()
        wall = max(wall, result.duration_s / (t1 - t0))
        cpu = max(cpu, result.duration_s / (c1 - c0))
    return wall, cpu


def sixteen_vehicles() -> LoadedScenario:
    """16 vehicles on a ring around a custom 16-anchor load, formation objective."""
    base = load_scenario("three-agents-plate")
    n, radius = 16, 2.6
    angles = [2.0 * math.pi * k / n for k in range(n)]
    ring = [(radius * math.cos(a), radius * math.sin(a)) for a in angles]
    names = ["leader"] + [f"v{k}" for k in range(1, n)]
    first = base.scenario.vehicles[0]
    vehicles = tuple(dataclasses.replace(first, name=names[k], start_xy_m=ring[k])
                     for k in range(n))
    load = LoadSpec(kind="custom", mass_kg=2.0, inertia_kg_m2=(2.0, 2.0, 4.0),
                    anchors_flu_m=tuple((x, y, 0.0) for x, y in ring),
                    contact_points_flu_m=tuple((x, y, 0.0) for x, y in ring[::4]))
    offsets = {names[k]: (ring[k][0] - ring[0][0], ring[k][1] - ring[0][1], 0.0)
               for k in range(1, n)}
    objective = dataclasses.replace(base.scenario.controller.objective, offsets_enu_m=offsets)
    sc = dataclasses.replace(
        base.scenario, vehicles=vehicles,
        load=dataclasses.replace(base.scenario.load, spec=load),
        cables=tuple(CableSpec(k, k) for k in range(n)),
        controller=dataclasses.replace(base.scenario.controller, objective=objective),
    )
    specs = tuple(base.vehicle_specs[0] for _ in range(n))
    return LoadedScenario(sc, "16 vehicles", specs, build_world_spec(sc, specs, "16 vehicles"))


def main() -> None:
    print(f"best of {REPEATS} runs; wall clock (CPU time)")
    two, two_cpu = _factors(load_scenario("thesis-experiment"), 60.0)
    print(f"thesis-experiment (2 quads + bar, 1 kHz, whole mission): {two:6.1f}x real time "
          f"({two_cpu:.1f}x) (target >= 20x)")
    many, many_cpu = _factors(sixteen_vehicles(), 5.0)
    print(f"16 vehicles + load, 1 kHz, 5 s of take-off:              {many:6.1f}x real time "
          f"({many_cpu:.1f}x) (target >= 2x)")

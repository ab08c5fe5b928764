"""Real-time factor of lockstep flights at 1 kHz physics, inner loops and the control core included.

Targets: thesis-experiment (2 quadrotors + bar + 2 cables) >= 20x real time; 16 vehicles >= 2x.
"""

from __future__ import annotations

import dataclasses
import math
import time

from sitl.lockstep import run
from sitl.physics.spec import CableSpec, LoadSpec
from sitl.scenario import LoadedScenario, build_world_spec, load_scenario


def _factor(loaded: LoadedScenario, duration_s: float) -> float:
    t0 = time.perf_counter()
    result = run(loaded, max_duration_s=duration_s)
    return result.duration_s / (time.perf_counter() - t0)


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
    two = _factor(load_scenario("thesis-experiment"), 60.0)
    print(f"thesis-experiment (2 quads + bar, 1 kHz, whole mission): {two:6.1f}x real time "
          f"(target >= 20x)")
    many = _factor(sixteen_vehicles(), 5.0)
    print(f"16 vehicles + load, 1 kHz, 5 s of take-off:              {many:6.1f}x real time "
          f"(target >= 2x)")

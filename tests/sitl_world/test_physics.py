"""Physics checks of the 3D world: energy, free fall, cable tension-only behaviour, determinism."""

import math

import pytest

from sitl import SimulationDivergedError
from sitl.physics import BodyState, CableSpec, GroundSpec, LoadSpec, VehicleSpec, World, WorldSpec

QUAD = VehicleSpec(linear_drag_n_s_m=0.0, cable_attach_flu_m=(0.0, 0.0, 0.0))


STATIC_DROP_M = 1.0 + 0.15 * 9.81 / 2000  # cable length + static stretch under half the bar


def two_quads_and_bar(
    z_m: float, *, damping: float = 0.0, ground: bool = False, drop_m: float = STATIC_DROP_M
) -> WorldSpec:
    """The bar hanging drop_m below the vehicles (default: taut at its static stretch)."""
    return WorldSpec(
        vehicles=(QUAD, QUAD),
        start_enu_m=((0.0, -0.5, z_m), (0.0, 0.5, z_m)),
        start_yaw_rad=(0.0, 0.0),
        load=LoadSpec(linear_drag_n_s_m=0.0),
        load_start_enu_m=(0.0, 0.0, z_m - drop_m),
        load_start_yaw_rad=math.pi / 2,
        cables=(CableSpec(0, 1, damping_n_s_m=damping), CableSpec(1, 0, damping_n_s_m=damping)),
        ground=GroundSpec(enabled=ground),
    )


def test_energy_drift_below_half_percent_over_10_s_with_taut_cables():
    # GIVEN the bar hanging taut and swinging sideways, vehicles held by constant vertical thrust
    # (a conservative force: its potential is -T z), no damping, no wind, no floor.
    world = World(two_quads_and_bar(50.0))
    load = world.load()
    world.set_load_state(BodyState(load.position_enu_m, (0.6, 0.0, 0.0), load.q_enu_flu,
                                   (0.0, 0.0, 0.0)))
    hover = (QUAD.mass_kg + 0.15) * 9.81 / 4
    for i in range(2):
        world.set_rotor_thrusts_n(i, [hover] * 4)
    cmd = [[hover / QUAD.max_thrust_per_rotor_n] * 4] * 2

    def total() -> float:
        lift = sum(4 * hover * v.position_enu_m[2] for v in world.vehicles())
        return world.energy_j() - lift

    e0 = total()
    rest = e0 - 0.5 * 0.3 * 0.6**2  # the energy of the motion is the swing's kinetic energy
    worst = 0.0
    tensions = []
    for _ in range(10_000):
        world.step(0.001, cmd)
        worst = max(worst, abs(total() - e0))
        tensions.append(world.cable_tensions_n)
    # THEN the drift is < 0.5 % of the total energy and also small against the swing's energy.
    assert worst < 0.005 * abs(e0)
    assert worst < 0.05 * (e0 - rest)
    assert all(t > 0.0 for pair in tensions for t in pair), "cables must stay taut"


def test_free_fall_matches_g():
    world = World(two_quads_and_bar(100.0, drop_m=0.5))
    for _ in range(1000):
        world.step(0.001, [[0.0] * 4] * 2)
    v = world.vehicle(0)
    assert v.velocity_enu_m_s[2] == pytest.approx(-9.81, rel=1e-9)
    assert v.position_enu_m[2] == pytest.approx(100.0 - 0.5 * 9.81 * 1.0**2, abs=0.01)
    assert all(world.cable_slack)


def test_slack_cable_carries_no_force_and_tension_is_never_negative():
    # Vehicles start 0.3 m lower than the cable length: slack; then one climbs hard and snaps it.
    spec = two_quads_and_bar(50.0, damping=20.0)
    world = World(spec)
    for i in range(2):
        v = world.vehicle(i)
        world.set_vehicle_state(i, BodyState((v.position_enu_m[0], v.position_enu_m[1], 49.7),
                                             (0.0, 0.0, 0.0), v.q_enu_flu, (0.0, 0.0, 0.0)))
    load_v0 = world.load().velocity_enu_m_s
    world.step(0.001, [[0.0] * 4] * 2)
    assert world.cable_slack == (True, True)
    assert world.cable_tensions_n == (0.0, 0.0)
    # The load fell freely: only gravity acted on it.
    assert world.load().velocity_enu_m_s[2] == pytest.approx(load_v0[2] - 9.81e-3, abs=1e-12)
    seen: list[float] = []
    for k in range(3000):
        cmd = [[1.0] * 4, [0.3] * 4] if k % 400 < 200 else [[0.0] * 4, [0.5] * 4]
        world.step(0.001, cmd)
        seen.extend(world.cable_tensions_n)
    assert min(seen) >= 0.0
    assert max(seen) > 1.0, "the scenario must actually tension the cables"
    assert any(t == 0.0 for t in seen), "and slacken them again"


def test_everything_rests_on_the_floor_and_the_load_lifts_off_when_pulled():
    spec = two_quads_and_bar(0.08, ground=True)
    spec = WorldSpec(**{**spec.__dict__, "load_start_enu_m": (0.0, 0.0, 0.0)})
    world = World(spec)
    for _ in range(500):
        world.step(0.001, [[0.0] * 4] * 2)
    # (a tuple: `assert world.load_on_ground` would narrow the property for the type check, which
    # would take the lift-off below for one that cannot happen)
    assert (world.load_on_ground, world.vehicle_on_ground(0)) == (True, True)
    assert abs(world.vehicle(0).position_enu_m[2] - 0.08) < 0.005
    thrust = (QUAD.mass_kg + 0.3) * 9.81 / QUAD.max_thrust_n
    for _ in range(6000):
        world.step(0.001, [[thrust] * 4] * 2)
        if not world.load_on_ground:
            break
    assert not world.load_on_ground
    assert not any(world.cable_slack)


def test_equal_seeds_give_identical_runs_and_other_seeds_differ():
    from sitl.physics import CrosswindSpec, WindSpec

    def final(seed: int) -> tuple:
        base = two_quads_and_bar(20.0)
        wind = WindSpec(crosswind=CrosswindSpec(force_n=1.0, torque_n_m=0.01))
        spec = WorldSpec(**{**base.__dict__, "seed": seed, "wind": wind})
        world = World(spec)
        for _ in range(500):
            world.step(0.001, [[0.5] * 4] * 2)
        return world.vehicle(0).position_enu_m + world.load().position_enu_m

    assert final(4) == final(4)
    assert final(4) != final(5)


def test_listing_the_cables_in_another_order_gives_the_same_motion():
    # Everything on the floor, then an uneven climb: contacts, friction, both cables and the
    # load's torques all act; only the order of the load's force sums may differ (rounding).
    base = two_quads_and_bar(0.08, ground=True, damping=4.0)
    base = WorldSpec(**{**base.__dict__, "load_start_enu_m": (0.0, 0.0, 0.0)})
    swapped = WorldSpec(**{**base.__dict__, "cables": base.cables[::-1]})
    worlds = [World(base), World(swapped)]
    cmd = [[0.63, 0.63, 0.632, 0.632], [0.62] * 4]
    for _ in range(1500):
        for world in worlds:
            world.step(0.001, cmd)
    a, b = worlds
    assert not a.load_on_ground, "the scenario must lift the load"
    for i in range(2):
        for x, y in zip(a.vehicle(i).position_enu_m, b.vehicle(i).position_enu_m, strict=True):
            assert x == pytest.approx(y, abs=1e-12)
    for x, y in zip(a.load().q_enu_flu, b.load().q_enu_flu, strict=True):
        assert x == pytest.approx(y, abs=1e-12)
    assert a.cable_tensions_n == pytest.approx(b.cable_tensions_n[::-1], abs=1e-9)


def test_motor_lag_is_first_order_at_whatever_step_size_is_used():
    quad = VehicleSpec(thrust_curve_factor=0.4, motor_time_constant_s=0.03)
    spec = WorldSpec(vehicles=(quad,), start_enu_m=((0.0, 0.0, 10.0),), start_yaw_rad=(0.0,),
                     load=LoadSpec(), load_start_enu_m=(0.0, 0.0, 1.0), load_start_yaw_rad=0.0,
                     cables=())
    world = World(spec)
    target = quad.max_thrust_per_rotor_n * (0.6 * 0.5 + 0.4 * 0.25)  # command 0.5 on the curve
    world.step(0.001, [[0.5, 0.5, 0.5, 2.0]])  # the last command is clipped to 1
    first = target * (1.0 - math.exp(-0.001 / 0.03))
    assert world.rotor_thrusts_n(0)[0] == pytest.approx(first, rel=1e-12)
    full = quad.max_thrust_per_rotor_n * (1.0 - math.exp(-0.001 / 0.03))
    assert world.rotor_thrusts_n(0)[3] == pytest.approx(full, rel=1e-12)
    world.step(0.005, [[0.5] * 4])
    second = first + (target - first) * (1.0 - math.exp(-0.005 / 0.03))
    assert world.rotor_thrusts_n(0)[0] == pytest.approx(second, rel=1e-12)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 1e308, 2e6])
def test_check_finite_names_the_step_when_any_state_component_is_not_finite(bad: float):
    """2e6 rad/s is finite, but a state on its way there: the SITL's float32 MAVLink fields
    overflowed on such values before the nan came (a traceback, not the one line)."""
    world = World(two_quads_and_bar(2.0))
    world.check_finite(0.001)  # the start is finite
    s = world.vehicle(1)
    rates = (0.0, bad, bad)  # 1e308 twice: finite, but its squares overflow
    world.set_vehicle_state(1, BodyState(s.position_enu_m, s.velocity_enu_m_s, s.q_enu_flu, rates))
    with pytest.raises(SimulationDivergedError, match=r"at t = 0\.000 s: sim\.step_s = 0\.002 s"):
        world.check_finite(0.002)


def _tumbling(load: LoadSpec, omega_flu: tuple[float, float, float]) -> World:
    """The load alone in free fall (its one cable far too long to tighten), spinning."""
    spec = WorldSpec(vehicles=(QUAD,), start_enu_m=((0.0, 0.0, 50.0),), start_yaw_rad=(0.0,),
                     load=load, load_start_enu_m=(0.0, 0.0, 50.0), load_start_yaw_rad=0.0,
                     cables=(CableSpec(0, 0, length_m=1000.0),), ground=GroundSpec(enabled=False))
    world = World(spec)
    s = world.load()
    world.set_load_state(BodyState(s.position_enu_m, s.velocity_enu_m_s, s.q_enu_flu, omega_flu))
    return world


def _momentum_and_energy(world: World) -> tuple[tuple[float, float, float], float]:
    from coop_fc.core import quat

    s = world.load()
    j = world.spec.load.inertia
    w = s.omega_flu_rad_s
    energy = 0.5 * (j[0] * w[0] ** 2 + j[1] * w[1] ** 2 + j[2] * w[2] ** 2)
    return quat.rotate(s.q_enu_flu, (j[0] * w[0], j[1] * w[1], j[2] * w[2])), energy


@pytest.mark.parametrize(
    ("load", "omega"),
    [
        # The plate (inertias 1:1:2) tumbling: Euler's equations couple all three rates.
        (LoadSpec(kind="plate", linear_drag_n_s_m=0.0), (2.0, 1.0, 4.0)),
        # The thin bar spinning about its axis while it tumbles: a fast gyroscopic precession.
        (LoadSpec(linear_drag_n_s_m=0.0), (20.0, 3.0, 0.0)),
        # No symmetry at all, tumbling near its major axis.
        (LoadSpec(kind="custom", inertia_kg_m2=(0.01, 0.02, 0.03), anchors_flu_m=((0.5, 0, 0),),
                  contact_points_flu_m=((0.5, 0, 0),), linear_drag_n_s_m=0.0), (1.0, 1.0, 5.0)),
    ],
)
def test_a_torque_free_tumbling_load_keeps_its_angular_momentum_and_energy(load, omega):
    # GIVEN the load in free fall with no torque on it (no cable taut, no floor, no drag)
    world = _tumbling(load, omega)
    h0, e0 = _momentum_and_energy(world)
    worst_h = worst_e = 0.0
    for _ in range(5000):
        world.step(0.001, [[0.0] * 4])
        h, e = _momentum_and_energy(world)
        worst_h = max(worst_h, abs(math.hypot(*h) - math.hypot(*h0)) / math.hypot(*h0))
        worst_e = max(worst_e, abs(e - e0) / e0)
    # THEN over 5 s its rotational energy and the size of its angular momentum stay put (the
    # explicit gyroscopic term gained 1-2 % on the plate and multiplied the bar's energy by 7)
    # and the momentum keeps its direction in the world to the attitude update's first order.
    assert worst_e < 1e-3
    assert worst_h < 1e-3
    assert math.dist(h, h0) < 0.02 * math.hypot(*h0)

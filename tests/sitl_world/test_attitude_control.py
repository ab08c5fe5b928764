"""The emulated autopilot's attitude control and mixer: linear thrust path, limits."""

import pytest

from sitl.autopilot.attitude_control import AttitudeController, AttitudeGains
from sitl.physics import VehicleSpec

LEVEL = (1.0, 0.0, 0.0, 0.0)


def _rotor_thrust_n(spec: VehicleSpec, command: float) -> float:
    f = spec.thrust_curve_factor
    return spec.max_thrust_per_rotor_n * ((1.0 - f) * command + f * command * command)


@pytest.mark.parametrize("fac", [0.0, 0.3, 1.0])
def test_rotor_thrust_is_linear_in_the_setpoint_when_the_belief_matches_the_motors(fac):
    spec = VehicleSpec(thrust_curve_factor=fac)
    ctl = AttitudeController(spec, AttitudeGains(), fac)
    for thrust in (0.1, 0.45, 0.8):
        motors = ctl.update(LEVEL, thrust, LEVEL, (0.0, 0.0, 0.0))
        total = sum(_rotor_thrust_n(spec, c) for c in motors)
        assert total == pytest.approx(thrust * spec.max_thrust_n, rel=1e-12)


@pytest.mark.parametrize("fac", [0.0, 0.3, 0.7])
def test_commands_stay_within_0_1_at_full_thrust_and_large_attitude_errors(fac):
    ctl = AttitudeController(VehicleSpec(thrust_curve_factor=fac), AttitudeGains(), fac)
    tilted = (0.7, 0.5, -0.3, 0.4)
    for q_sp, thrust, omega in [(LEVEL, 1.0, (0.0, 0.0, 0.0)), (tilted, 0.95, (3.0, -2.0, 0.5)),
                                (tilted, 0.02, (-4.0, 1.0, 2.0)), (LEVEL, 2.0, (0.0, 0.0, 9.0))]:
        motors = ctl.update(q_sp, thrust, LEVEL, omega)
        assert all(0.0 <= c <= 1.0 for c in motors), motors


def test_a_non_finite_setpoint_is_refused():
    ctl = AttitudeController(VehicleSpec(), AttitudeGains(), 0.0)
    with pytest.raises(ValueError, match="non-finite"):
        ctl.update((float("nan"), 0.0, 0.0, 0.0), 0.5, LEVEL, (0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="non-finite"):
        ctl.update(LEVEL, float("inf"), LEVEL, (0.0, 0.0, 0.0))


@pytest.mark.parametrize(
    ("axis", "t63_ms", "t90_ms"),
    # The linear loop k_p / (τ_m s³ + s² + k_d s + k_p) with the default gains and the 30 ms
    # motor lag: roll and pitch (140 s⁻², 20 s⁻¹) and yaw (40 s⁻², 10 s⁻¹), docs/simulator.md.
    [((1.0, 0.0, 0.0), 155.7, 227.8), ((0.0, 1.0, 0.0), 155.7, 227.8),
     ((0.0, 0.0, 1.0), 284.7, 433.4)],
)
def test_an_attitude_step_given_in_enu_flu_is_tracked_about_that_axis_as_documented(
    axis, t63_ms, t90_ms
):
    import math

    from coop_fc.core import frames, quat
    from sitl.autopilot import ned
    from sitl.physics import CableSpec, GroundSpec, LoadSpec, World, WorldSpec

    # GIVEN a hovering vehicle (no drag, no cable tight) and a 0.2 rad step about one FLU axis,
    # sent as SET_ATTITUDE_TARGET carries it (NED←FRD), the inner loop at its 500 Hz
    spec = VehicleSpec(linear_drag_n_s_m=0.0)
    world = World(WorldSpec(vehicles=(spec,), start_enu_m=((0.0, 0.0, 50.0),),
                            start_yaw_rad=(0.0,), load=LoadSpec(),
                            load_start_enu_m=(0.0, 0.0, 40.0), load_start_yaw_rad=0.0,
                            cables=(CableSpec(0, 0, length_m=100.0),),
                            ground=GroundSpec(enabled=False)))
    hover = spec.mass_kg * 9.81 / spec.max_thrust_n
    world.set_rotor_thrusts_n(0, [hover * spec.max_thrust_per_rotor_n] * 4)
    ctl = AttitudeController(spec, AttitudeGains(), 0.0)
    step_rad = 0.2
    q_sp = frames.q_enu_flu_to_ned_frd(quat.from_axis_angle(axis, step_rad))
    motors = (0.0, 0.0, 0.0, 0.0)
    angles = []
    for k in range(1500):
        if k % 2 == 0:
            q, omega = world.vehicle_attitudes()[0]
            motors = ctl.update(q_sp, hover, ned.q_ned_frd_from_enu_flu(q), ned.flu_to_frd(omega))
        world.step(0.001, [motors])
        q = world.vehicle(0).q_enu_flu
        angles.append(2.0 * math.atan2(sum(a * b for a, b in zip(axis, q[1:], strict=True)), q[0]))
    # THEN it turns about that axis only, positively, with the linear loop's rise times
    t63 = next(k for k, a in enumerate(angles) if a >= 0.632 * step_rad) + 1
    t90 = next(k for k, a in enumerate(angles) if a >= 0.9 * step_rad) + 1
    assert t63 == pytest.approx(t63_ms, abs=4.0)
    assert t90 == pytest.approx(t90_ms, abs=4.0)
    assert max(angles) < 1.02 * step_rad
    assert angles[-1] == pytest.approx(step_rad, abs=1e-3)
    q = world.vehicle(0).q_enu_flu
    assert quat.rotate(q, axis) == pytest.approx(axis, abs=1e-6)

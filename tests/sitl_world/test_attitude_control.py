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

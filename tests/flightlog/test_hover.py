"""The steady hover of a flight and the thrust model it fits (`coop_fc.flightlog.hover`), on
synthetic ticks: a vehicle whose true max thrust is known, flown with a model that misstates it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coop_fc.core.thrust_model import ThrustModel, normalized_to_thrust_n
from coop_fc.flightlog import hover
from coop_fc.flightlog.hover import hover_fit, steady_stretches

RATE_HZ = 100.0
WEIGHT_N = (1.5 + 0.15) * 9.81
TRUE_MAX_N = 29.44


def flight(duration_s: float, *, speed: float = 0.0, tilt_deg: float = 0.5,
           noise: float = 0.02, seed: int = 0) -> dict[str, np.ndarray]:
    """Ticks at RATE_HZ: velocity noise about a constant `speed` east, a constant tilt, all
    eligible; the command the true linear vehicle needs for WEIGHT_N, each tick the weight."""
    n = round(duration_s * RATE_HZ)
    rng = np.random.default_rng(seed)
    v = rng.uniform(-noise, noise, (n, 3))
    v[:, 0] += speed
    return {
        "t_s": np.arange(n) / RATE_HZ,
        "velocity_enu_m_s": v,
        "tilt_rad": np.full(n, math.radians(tilt_deg)),
        "eligible": np.ones(n, dtype=bool),
        "thrust_norm": np.full(n, WEIGHT_N / TRUE_MAX_N),
        "weight_n": np.full(n, WEIGHT_N),
    }


def joined(*parts: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The flights one after the other, each part's clock going on from the last."""
    out = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    lengths = [len(p["t_s"]) for p in parts]
    out["t_s"] = np.arange(sum(lengths)) / RATE_HZ
    return out


def test_a_hover_flown_with_a_wrong_model_fits_the_vehicles_true_max_thrust():
    model = ThrustModel(33.0)  # overstates the 29.44 N vehicle
    fit = hover_fit(**flight(10.0), model=model)
    assert fit is not None
    assert fit.fitted_max_thrust_n == pytest.approx(TRUE_MAX_N, rel=1e-12)
    assert fit.thrust_norm == pytest.approx(WEIGHT_N / TRUE_MAX_N)
    assert fit.model_hover == pytest.approx(WEIGHT_N / 33.0)
    assert fit.weight_n == pytest.approx(WEIGHT_N)
    assert (fit.stretches, fit.model) == (1, model)
    assert fit.duration_s == pytest.approx(10.0 - 1 / RATE_HZ)


def test_the_quadratic_factor_is_kept_and_each_ticks_command_counted_on_its_own_curve():
    # The command swings about the hover (a height oscillation): on a curved model the thrust
    # at the mean command is not the mean thrust, so a fit from the mean would be off.
    f, true_max = 0.6, 40.0
    truth = ThrustModel(true_max, f)
    ticks = flight(8.0)
    n = len(ticks["t_s"])
    u = 0.45 + 0.15 * np.sin(2 * math.pi * 0.5 * ticks["t_s"])
    ticks["thrust_norm"] = u
    # the weight the true vehicle carries on average at these commands
    made = np.array([normalized_to_thrust_n(float(c), truth) for c in u])
    ticks["weight_n"] = np.full(n, made.mean())
    fit = hover_fit(**ticks, model=ThrustModel(45.0, f))
    assert fit is not None
    assert fit.fitted_max_thrust_n == pytest.approx(true_max, rel=1e-9)
    assert fit.model.quadratic_factor == f
    at_mean = made.mean() / normalized_to_thrust_n(float(u.mean()), ThrustModel(1.0, f))
    assert abs(at_mean - true_max) > 0.5  # what taking the mean command would have said


def test_the_weight_is_each_ticks_own():
    # the load share dropped half way (another AgentParams): the sums weigh each tick's
    ticks = flight(6.0)
    half = len(ticks["t_s"]) // 2
    ticks["weight_n"][half:] = 1.5 * 9.81
    ticks["thrust_norm"][half:] = 1.5 * 9.81 / TRUE_MAX_N
    fit = hover_fit(**ticks, model=ThrustModel(33.0))
    assert fit is not None
    assert fit.fitted_max_thrust_n == pytest.approx(TRUE_MAX_N, rel=1e-12)


@pytest.mark.parametrize("why, change", [
    ("moving", {"speed": 2 * hover.SPEED_MAX_M_S}),
    ("tilted", {"tilt_deg": 2 * math.degrees(hover.TILT_MAX_RAD)}),
])
def test_no_steady_hover_when_moving_or_tilted(why, change):
    assert hover_fit(**flight(10.0, **change), model=ThrustModel(33.0)) is None, why


def test_no_steady_hover_when_accelerating():
    # slow, but speeding up and down at 1.5x the limit, back and forth within the speed limit
    # (a vertical bob): each ramp lasts longer than the acceleration's window
    ticks = flight(10.0, noise=0.0)
    a = 1.5 * hover.ACCEL_MAX_M_S2
    peak = 0.95 * hover.SPEED_MAX_M_S
    period = 4 * peak / a
    assert period / 2 > 1.2 * hover.ACCEL_WINDOW_S
    phase = ticks["t_s"] % period
    ticks["velocity_enu_m_s"][:, 2] = peak - a * np.abs(phase - period / 2)
    assert np.abs(ticks["velocity_enu_m_s"]).max() <= hover.SPEED_MAX_M_S
    assert hover_fit(**ticks, model=ThrustModel(33.0)) is None
    ticks["velocity_enu_m_s"] *= 0.5  # the same bob at 0.75x the limit is steady
    assert hover_fit(**ticks, model=ThrustModel(33.0)) is not None


def test_no_steady_hover_outside_the_eligible_ticks_or_shorter_than_the_minimum():
    ticks = flight(10.0)
    ticks["eligible"][:] = False
    assert hover_fit(**ticks, model=ThrustModel(33.0)) is None
    short = flight(0.9 * hover.MIN_STRETCH_S)
    assert hover_fit(**short, model=ThrustModel(33.0)) is None
    assert hover_fit(**flight(0.0), model=ThrustModel(33.0)) is None


def test_stretches_are_split_where_the_hover_is_not_steady_and_at_a_gap():
    # 3 s steady, 1 s moving, 7 s steady with a gap in the ticks at 7 s and an ineligible tick
    # at 10 s (after the gap's time): the last piece is too short
    gap_s = 2 * hover.MAX_TICK_GAP_S
    ticks = joined(flight(3.0), flight(1.0, speed=0.5), flight(7.0))
    ticks["t_s"][ticks["t_s"] >= 7.0 - 1e-9] += gap_s
    ticks["eligible"][np.searchsorted(ticks["t_s"], 10.0)] = False
    stretches = steady_stretches(ticks["t_s"], ticks["velocity_enu_m_s"], ticks["tilt_rad"],
                                 ticks["eligible"])
    t = ticks["t_s"]
    half = hover.ACCEL_WINDOW_S / 2  # the moving second shows in the acceleration this early
    tick = 1 / RATE_HZ
    assert [(t[a], t[b - 1]) for a, b in stretches] == [
        (0.0, pytest.approx(3.0 - half - tick)),
        (pytest.approx(4.0 + half), pytest.approx(7.0 - tick)),
        (pytest.approx(7.0 + gap_s), pytest.approx(10.0 - tick)),
    ]
    fit = hover_fit(**ticks, model=ThrustModel(33.0))
    assert fit is not None and fit.stretches == 3
    assert fit.duration_s == pytest.approx(sum(t[b - 1] - t[a] for a, b in stretches))

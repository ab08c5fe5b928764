"""The three cable models: their force laws, the inelastic jerk, and a mission across the switch.

`spring_damper` (the default), `smoothed` (its tension ramps in over a band of stretch) and
`inelastic` (a jerk removes the ends' separation as the cable turns taut, then the
spring-damper): zero when slack, the smoothed ramp continuous at both ends of its band, the jerk
keeping momentum and taking energy, and the thesis experiment flown on each, its cables taut at
take-off, slack again at landing.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from coop_fc.cli import main as cli_main
from coop_fc.typed_config import ConfigError
from sitl.lockstep import RunResult, run
from sitl.outcome import summarize
from sitl.physics import BodyState, CableSpec, GroundSpec, LoadSpec, VehicleSpec, World, WorldSpec
from sitl.physics.spec import DEFAULT_SMOOTHING_BAND_M, CableModel, smoothed_stretch
from sitl.scenario import load_scenario

MODELS: tuple[CableModel, ...] = ("spring_damper", "smoothed", "inelastic")
QUAD = VehicleSpec(linear_drag_n_s_m=0.0)
DT = 0.001


def _world(model: CableModel, *, load: LoadSpec | None = None, damping: float = 4.0,
           band: float | None = None) -> World:
    """One vehicle 50 m up, the load 0.9 m under its attach point (its 1 m cable slack), no drag,
    wind or floor; the load a thin bar across the cable unless `load` is given."""
    load = load or LoadSpec(linear_drag_n_s_m=0.0)
    attach_z = 50.0 + QUAD.cable_attach_flu_m[2]
    x0 = -load.anchors[0][0]
    return World(WorldSpec(
        vehicles=(QUAD,), start_enu_m=((0.0, 0.0, 50.0),), start_yaw_rad=(0.0,),
        load=load, load_start_enu_m=(x0, 0.0, attach_z - 0.9), load_start_yaw_rad=0.0,
        cables=(CableSpec(0, 0, damping_n_s_m=damping, model=model, smoothing_band_m=band),),
        ground=GroundSpec(enabled=False)))


def _set_stretch(world: World, stretch_m: float, rate_m_s: float) -> None:
    """Put the load's anchor `stretch_m` beyond the cable's length under the attach point, both
    bodies still but the load moving down at `rate_m_s`."""
    v = world.vehicle(0)
    attach_z = v.position_enu_m[2] + QUAD.cable_attach_flu_m[2]
    s = world.load()
    world.set_load_state(BodyState((s.position_enu_m[0], 0.0, attach_z - 1.0 - stretch_m),
                                   (0.0, 0.0, -rate_m_s), s.q_enu_flu, (0.0, 0.0, 0.0)))


def _tension(model: CableModel, stretch_m: float, rate_m_s: float = 0.0, *,
             damping: float = 4.0, band: float | None = None) -> float:
    world = _world(model, damping=damping, band=band)
    _set_stretch(world, stretch_m, rate_m_s)
    world.step(DT, [[0.0] * 4])
    return world.cable_tensions_n[0]


@pytest.mark.parametrize("model", MODELS)
def test_a_slack_cable_of_every_model_carries_nothing(model: CableModel) -> None:
    for stretch, rate in ((-0.1, 2.0), (-1e-6, -1.0), (-0.5, 0.0)):
        world = _world(model)
        _set_stretch(world, stretch, rate)
        world.step(DT, [[0.0] * 4])
        assert world.cable_tensions_n == (0.0,)
        assert world.cable_slack == (True,)
        # only gravity acted on the load: it keeps falling as it did
        assert world.load().velocity_enu_m_s[2] == pytest.approx(-rate - 9.81 * DT, abs=1e-12)
        assert world.cable_jerks == ()


@pytest.mark.parametrize("model", MODELS)
def test_no_model_pushes_when_the_ends_close_fast(model: CableModel) -> None:
    # a small stretch closing at 10 m/s: the damping term alone would push
    assert _tension(model, 1e-4, -10.0) == 0.0


def test_the_spring_damper_and_the_inelastic_cable_share_the_law_while_taut() -> None:
    k, c = 2000.0, 4.0
    for stretch, rate in ((0.002, 0.0), (0.01, -0.5)):
        expected = k * stretch + c * rate
        # (still or closing: no jerk)
        assert _tension("spring_damper", stretch, rate) == pytest.approx(expected, rel=1e-9)
        assert _tension("inelastic", stretch, rate) == pytest.approx(expected, rel=1e-9)


@pytest.mark.parametrize("band", [DEFAULT_SMOOTHING_BAND_M, 0.02])
def test_the_smoothed_ramp_is_continuous_with_its_slope_at_both_ends_of_its_band(band) -> None:
    k = 2000.0
    h = 1e-6 * band

    def elastic(s: float) -> float:
        return _tension("smoothed", s, damping=0.0, band=band)

    def slope(s: float) -> float:
        return (elastic(s + h) - elastic(s - h)) / (2.0 * h)

    # at the band's start it rises from zero with zero slope
    assert elastic(h) == pytest.approx(0.0, abs=1e-6 * k * band)
    assert slope(2.0 * h) == pytest.approx(0.0, abs=1e-4 * k)
    # at its end it joins the spring-damper, shifted by half the band, with the same value and
    # slope from either side
    inside, beyond = elastic(band - h), elastic(band + h)
    assert inside == pytest.approx(beyond, rel=1e-5)
    assert beyond == pytest.approx(k * (band + h - 0.5 * band), rel=1e-9)
    assert slope(band - 2.0 * h) == pytest.approx(k, rel=1e-4)
    assert slope(band + 2.0 * h) == pytest.approx(k, rel=1e-6)
    # the damper acts on the effective stretch's rate: no jump in tension as the cable turns taut
    # while its ends separate fast
    assert _tension("smoothed", h, 2.0, band=band) < 1e-4 * k * band
    assert _tension("spring_damper", h, 2.0) == pytest.approx(4.0 * 2.0, rel=1e-3)
    # and the effective stretch's slope joins 1 at the band's end
    assert smoothed_stretch(band, band) == (0.5 * band, 1.0)


def test_the_smoothed_cable_keeps_its_energy_through_its_band() -> None:
    # GIVEN the load falling at 1 m/s into the undamped smoothed cable, everything in free fall
    world = _world("smoothed", damping=0.0)
    _set_stretch(world, -0.01, 1.0)
    e0 = world.energy_j()
    # (semi-implicit Euler under gravity alone loses ½ M g² dt² a step, exactly)
    drift = 0.5 * (QUAD.mass_kg + world.spec.load.mass_kg) * 9.81**2 * DT**2
    worst, slack = 0.0, []
    for n in range(1, 401):
        world.step(DT, [[0.0] * 4])
        worst = max(worst, abs(world.energy_j() - (e0 - n * drift)))
        slack.append(world.cable_slack[0])
    # THEN it caught the load and threw it back...
    caught = slack.index(False)
    assert True in slack[caught:]
    # ...and its elastic energy k ∫ e ds kept the total: the catch only traded kinetic for
    # elastic energy (at most ½ m v² = 0.15 J at 1 m/s)
    assert worst < 0.01 * 0.5 * 0.3 * 1.0**2


def _momentum(world: World) -> tuple[float, float, float]:
    bodies = [(QUAD.mass_kg, world.vehicle(0)), (world.spec.load.mass_kg, world.load())]
    return (sum(m * b.velocity_enu_m_s[0] for m, b in bodies),
            sum(m * b.velocity_enu_m_s[1] for m, b in bodies),
            sum(m * b.velocity_enu_m_s[2] for m, b in bodies))


def _separation_rate(world: World) -> float:
    """The rate at which the cable's ends separate along it, m/s."""
    from coop_fc.core import quat, vec

    def point(b: BodyState, r: vec.Vec3) -> tuple[vec.Vec3, vec.Vec3]:
        arm = quat.rotate(b.q_enu_flu, r)
        spin = quat.rotate(b.q_enu_flu, vec.cross(b.omega_flu_rad_s, r))
        return vec.add(b.position_enu_m, arm), vec.add(b.velocity_enu_m_s, spin)

    pa, va = point(world.vehicle(0), QUAD.cable_attach_flu_m)
    pb, vb = point(world.load(), world.spec.load.anchors[0])
    u = vec.scale(1.0 / math.dist(pa, pb), vec.sub(pb, pa))
    return vec.dot(vec.sub(vb, va), u)


POINT_LOAD = LoadSpec(kind="custom", mass_kg=0.3, inertia_kg_m2=(0.01, 0.01, 0.01),
                      anchors_flu_m=((0.0, 0.0, 0.0),), contact_points_flu_m=((0.0, 0.0, 0.0),),
                      linear_drag_n_s_m=0.0)


@pytest.mark.parametrize("load", [POINT_LOAD, LoadSpec(linear_drag_n_s_m=0.0)],
                         ids=["anchor at the centre of mass", "anchor at the end of a bar"])
def test_the_inelastic_jerk_removes_the_separation_keeping_momentum_and_taking_energy(load):
    # GIVEN the load falling at 1 m/s into the inelastic cable, slack a step before, taut now
    world = _world("inelastic", load=load)
    _set_stretch(world, -1e-9, 1.0)
    world.step(DT, [[0.0] * 4])
    assert world.cable_slack == (True,)
    _set_stretch(world, 1e-5, 1.0)
    p0, e0 = _momentum(world), world.energy_j()
    rate0 = _separation_rate(world)
    # WHEN it steps
    world.step(DT, [[0.0] * 4])
    # THEN one jerk took the separation away at once: what is left is one step of the spring
    (jerk,) = world.cable_jerks
    assert (jerk.cable, jerk.time_s, jerk.rate_m_s) == (0, pytest.approx(DT), rate0)
    assert abs(_separation_rate(world)) < 0.02 * rate0
    # momentum is kept: only gravity changed it over the step (no drag, no thrust)
    m = QUAD.mass_kg + load.mass_kg
    p1 = _momentum(world)
    assert p1[:2] == (pytest.approx(p0[0], abs=1e-12), pytest.approx(p0[1], abs=1e-12))
    assert p1[2] == pytest.approx(p0[2] - m * 9.81 * DT, abs=1e-9)
    # the energy it took is ½ P rate >= 0, and is what the bodies lost
    assert jerk.energy_lost_j > 0.0
    assert world.energy_j() - e0 == pytest.approx(-jerk.energy_lost_j, rel=0.02)
    if load is POINT_LOAD:
        # through both centres of mass the effective mass is the reduced mass: no spin
        reduced = QUAD.mass_kg * load.mass_kg / m
        assert jerk.impulse_n_s == pytest.approx(reduced * rate0, rel=1e-9)
        assert world.load().omega_flu_rad_s == (0.0, 0.0, 0.0)
    else:
        # at the bar's end the jerk also spins the bar: less of the bar's mass resists it
        reduced = QUAD.mass_kg * load.mass_kg / m
        assert jerk.impulse_n_s < 0.5 * reduced * rate0
        assert world.load().omega_flu_rad_s[1] != 0.0
    # and a cable that stays taut does not jerk again
    world.step(DT, [[0.0] * 4])
    assert len(world.cable_jerks) == 1


def _catch(model: CableModel) -> tuple[float, float, float]:
    """The point load falling at 1 m/s into its slack cable from 1 cm above its length, all in
    free fall, for 0.3 s: the highest tension of the catch (every step), the impulse the
    inelastic jerk gave, and the fastest the ends then closed again (m/s: the rebound)."""
    world = _world(model, load=POINT_LOAD)
    _set_stretch(world, -0.01, 1.0)
    peak = rebound = 0.0
    for _ in range(300):
        world.step(DT, [[0.0] * 4])
        peak = max(peak, world.cable_tensions_n[0])
        rebound = max(rebound, -_separation_rate(world))
    return peak, sum(j.impulse_n_s for j in world.cable_jerks), rebound


def test_at_re_tautening_the_jerk_is_an_impulse_the_spring_spreads_and_the_ramp_softens():
    caught = {m: _catch(m) for m in MODELS}
    spring, smoothed, inelastic = (caught[m][0] for m in MODELS)
    # the inelastic jerk gives the reduced mass's momentum at once: its mean force over the step
    # far above any spring's peak; after it the spring-damper holds ends that no longer separate
    reduced = QUAD.mass_kg * POINT_LOAD.mass_kg / (QUAD.mass_kg + POINT_LOAD.mass_kg)
    assert caught["inelastic"][1] == pytest.approx(reduced * 1.0, rel=0.02)
    assert caught["inelastic"][1] / DT > 5.0 * spring
    assert inelastic < 0.2 * spring
    # the smoothed ramp has no damping jump and catches over its band: a lower peak
    assert smoothed < 0.7 * spring
    # the springs give back what they stored: the ends close again at most of the 1 m/s they
    # separated at; the jerk took that energy (what is left is one step's stretch, released)
    assert caught["spring_damper"][2] > 0.5
    assert caught["smoothed"][2] > 0.5
    assert caught["inelastic"][2] < 0.2 * caught["spring_damper"][2]


@pytest.mark.parametrize(("override", "message"), [
    ('cables[0].model="inelstic"', "cables[0].model: must be one of 'spring_damper', "
     "'smoothed', 'inelastic', got 'inelstic'; did you mean 'inelastic'?"),
    ("cables[1].smoothing_band_m=0.05", "cables[1].smoothing_band_m: only a smoothed cable has "
     "a band (model = 'smoothed'), this one is 'spring_damper': leave it out"),
    ("cables[0].smoothing_band_m=0", None),
    ("cables[0].modle=1", "cables[0].modle: unknown key (known: anchor, damping_n_s_m, length_m, "
     "model, smoothing_band_m, stiffness_n_m, vehicle); did you mean 'model'?"),
])
def test_a_bad_cable_model_is_refused_naming_its_key(override: str, message: str | None):
    overrides = (override,) if message else ('cables[0].model="smoothed"', override)
    with pytest.raises(ConfigError) as info:
        load_scenario("thesis-experiment", overrides)
    said = message or "cables[0].smoothing_band_m: must be > 0, got 0.0"
    assert str(info.value).endswith(said)


def _flown(model: CableModel) -> RunResult:
    # Control (and so the trace) at the physics rate: every step's tension is seen.
    return run(load_scenario("thesis-experiment", (
        f'cables[0].model="{model}"', f'cables[1].model="{model}"',
        "sim.control_rate_hz=1000")))


@pytest.fixture(scope="module")
def flights() -> dict[str, RunResult]:
    return {m: _flown(m) for m in MODELS}


@pytest.mark.parametrize("model", MODELS)
def test_the_thesis_experiment_succeeds_across_the_switch_on_every_model(flights, model):
    result = flights[model]
    summary = summarize(result)
    assert summary["success"], [k for k, c in summary["criteria"].items() if not c["ok"]]
    assert summary["cable_models"] == [model, model]
    a = result.trace.arrays()
    assert all(np.isfinite(a[k]).all() for k in ("vehicle_p", "load_p", "tension_n"))
    phase, slack = a["phase"], a["slack"]
    # slack on the floor, taut once the load hangs, slack again once it is down
    assert slack[0].all()
    assert not slack[phase == "transport"].any()
    assert slack[-1].all()
    assert summary["criteria"]["max_tension_n"]["ok"]


def test_re_tautening_at_take_off_peaks_as_each_model_implies(flights):
    a = {m: flights[m].trace.arrays() for m in MODELS}
    takeoff = {m: a[m]["tension_n"][a[m]["phase"] == "takeoff"].max() for m in MODELS}
    jerks = flights["inelastic"].cable_jerks
    # the inelastic cables jerk once each as they turn taut under the lifting vehicles
    assert sorted(j.cable for j in jerks) == [0, 1]
    assert all(j.impulse_n_s > 0.0 and j.energy_lost_j > 0.0 for j in jerks)
    # and over one step that impulse is a far larger force than any spring's peak
    assert min(j.impulse_n_s for j in jerks) / DT > 2.0 * takeoff["spring_damper"]
    # the spring-damper catches with its damping jump and throws the load back: the highest
    # tension; the ramp and the jerk (which took the separation) leave the springs less
    assert takeoff["smoothed"] < takeoff["spring_damper"]
    assert takeoff["inelastic"] < takeoff["spring_damper"]
    # thrown back, the spring-damper's cables go slack and taut again; the others' catch once
    turns_taut = {m: int((np.diff(a[m]["slack"].astype(int), axis=0) == -1).sum())
                  for m in MODELS}
    assert turns_taut["smoothed"] == turns_taut["inelastic"] == 2
    assert turns_taut["spring_damper"] > 2
    summary = summarize(flights["inelastic"])["cable_jerks"]
    assert summary == {"count": 2, "max_impulse_n_s": max(j.impulse_n_s for j in jerks),
                       "energy_lost_j": sum(j.energy_lost_j for j in jerks)}


def test_sim_flies_the_scenario_s_cable_model_and_says_so(tmp_path):
    code = cli_main(["sim", "thesis-experiment", "--out", str(tmp_path), "--no-figures",
                     "--no-progress", "--set", 'cables[0].model="inelastic"',
                     "--set", 'cables[1].model="smoothed"'])
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert code == 0 and summary["success"] is True
    assert summary["cable_models"] == ["inelastic", "smoothed"]
    # only the inelastic cable jerked, once, as it turned taut at take-off
    assert summary["cable_jerks"]["count"] == 1
    assert summary["cable_jerks"]["energy_lost_j"] > 0.0

"""`flight_criteria` on synthetic series: a formation's followers judged on their offsets."""

from __future__ import annotations

import numpy as np
import pytest

from coop_fc.core.objective_catalogue import ObjectiveKind, ObjectiveSpec
from sitl.outcome import flight_criteria
from sitl.scenario import SuccessSection

NAMES = ("leader", "left", "right")
OFFSETS = {"left": (-0.866, 0.5, 0.0), "right": (-0.866, -0.5, 0.0)}
FORMATION = ObjectiveSpec("formation", offsets_enu_m=OFFSETS)
SUCCESS = SuccessSection(load_target_xy_m=(1.0, 0.5), offset_tol_m=0.05)
LEADER_AT = np.array([1.577, 0.5, 1.6])
SAMPLES, END = 10, 7  # the cruise ends at sample 7; the landing follows


def _series(error_enu_m: dict[str, tuple[float, float, float]]) -> dict[str, np.ndarray]:
    """The formation held at every sample, each follower `error_enu_m` off its place; the
    load resting under the leader's target."""
    places = [LEADER_AT, *(LEADER_AT + np.array(OFFSETS[f]) for f in NAMES[1:])]
    errors = [np.array(error_enu_m.get(n, (0.0, 0.0, 0.0))) for n in NAMES]
    p = np.array([[place + error for place, error in zip(places, errors, strict=True)]] * SAMPLES)
    return {"vehicle_p": p, "vehicle_tilt_rad": np.zeros((SAMPLES, 3)),
            "load_p": np.array([[1.0, 0.5, 0.5]] * SAMPLES), "load_v": np.zeros((SAMPLES, 3))}


def _judge(a: dict[str, np.ndarray], objective: ObjectiveSpec = FORMATION):
    cruise = np.arange(SAMPLES) <= END
    return flight_criteria(SUCCESS, objective, NAMES, a, END, cruise, 0.01)


def test_followers_that_hold_their_offsets_pass() -> None:
    criteria, _, formation = _judge(_series({}))
    for follower in ("left", "right"):
        crit = criteria[f"offset_error_m[leader-{follower}]"]
        assert crit == {"value": pytest.approx(0.0, abs=1e-12), "limit": 0.05, "op": "<=",
                        "ok": True}
        assert formation[f"leader-{follower}"]["offset_enu_m"] == list(OFFSETS[follower])
    assert formation["leader-left"]["relative_enu_m"] == pytest.approx([-0.866, 0.5, 0.0])


def test_a_follower_off_its_offset_beyond_the_tolerance_fails_alone() -> None:
    # 0.06 m east and 0.08 m down of its place: 0.1 m away, in 3D (the offset has a height).
    criteria, _, formation = _judge(_series({"right": (0.06, 0.0, -0.08)}))
    right = criteria["offset_error_m[leader-right]"]
    assert right["value"] == pytest.approx(0.1)
    assert right["limit"] == 0.05 and right["ok"] is False
    assert criteria["offset_error_m[leader-left]"]["ok"] is True
    assert formation["leader-right"]["relative_enu_m"] == pytest.approx([-0.806, -0.5, -0.08])


def test_a_leader_off_its_place_moves_every_follower_off_its_offset() -> None:
    # The offsets are from the leader: a leader 0.07 m north of where the followers hold
    # leaves both 0.07 m off.
    criteria, _, _ = _judge(_series({"leader": (0.0, 0.07, 0.0)}))
    for follower in ("left", "right"):
        crit = criteria[f"offset_error_m[leader-{follower}]"]
        assert crit["value"] == pytest.approx(0.07) and crit["ok"] is False


def test_the_offsets_are_judged_at_the_end_of_the_cruise_not_after_it() -> None:
    a = _series({})
    a["vehicle_p"][END + 1:, 1] += (0.0, 0.5, -1.0)  # "left" leaves its place after the cruise
    criteria, _, _ = _judge(a)
    assert criteria["offset_error_m[leader-left]"]["value"] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("kind", ["leader_follower", "passive_formation", "academic"])
def test_no_objective_but_a_formation_judges_offsets(kind: ObjectiveKind) -> None:
    # A passive formation's followers run no objective: the offsets it may list are not flown.
    objective = ObjectiveSpec(kind, offsets_enu_m=OFFSETS)
    criteria, _, formation = _judge(_series({"right": (0.5, 0.0, 0.0)}), objective)
    assert formation == {}
    assert not [name for name in criteria if name.startswith("offset_error_m")]

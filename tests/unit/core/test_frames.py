"""Frames: hand-worked rotations between ENU/FLU and NED/FRD, and round trips."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from coop_fc.core import frames, quat

H = math.sqrt(0.5)


def test_world_vectors_swap_axes_and_flip_z():
    assert frames.enu_to_ned((1.0, 2.0, 3.0)) == (2.0, 1.0, -3.0)
    assert frames.ned_to_enu((2.0, 1.0, -3.0)) == (1.0, 2.0, 3.0)


def test_body_vectors_flip_y_and_z():
    assert frames.flu_to_frd((1.0, 2.0, 3.0)) == (1.0, -2.0, -3.0)
    assert frames.frd_to_flu((1.0, -2.0, -3.0)) == (1.0, 2.0, 3.0)


@pytest.mark.parametrize(
    ("q_enu_flu", "q_ned_frd"),
    [
        # Level, nose east (ENU yaw 0) is NED yaw +90°.
        (quat.IDENTITY, (H, 0.0, 0.0, H)),
        # Level, nose north (ENU yaw +90°) is NED yaw 0.
        (quat.from_yaw(math.pi / 2), (1.0, 0.0, 0.0, 0.0)),
        # Nose north, right wing down: +30° about forward x in FLU (left wing up) and in FRD.
        (
            quat.mul(quat.from_yaw(math.pi / 2), quat.from_axis_angle((1, 0, 0), math.pi / 6)),
            quat.from_axis_angle((1, 0, 0), math.pi / 6),
        ),
        # Nose north, pitched nose down: FLU pitch +20° about y(left) is FRD pitch -20°.
        (
            quat.mul(quat.from_yaw(math.pi / 2), quat.from_axis_angle((0, 1, 0), math.radians(20))),
            quat.from_axis_angle((0, 1, 0), -math.radians(20)),
        ),
    ],
)
def test_hand_worked_attitudes(q_enu_flu, q_ned_frd):
    got = frames.q_enu_flu_to_ned_frd(q_enu_flu)
    np.testing.assert_allclose(got, quat.canonical(q_ned_frd), atol=1e-12)
    back = frames.q_ned_frd_to_enu_flu(got)
    np.testing.assert_allclose(back, quat.canonical(q_enu_flu), atol=1e-12)


def test_attitude_conversion_agrees_with_vector_conversion():
    rng = np.random.default_rng(1)
    for _ in range(200):
        q = quat.normalize(tuple(rng.normal(size=4)))
        v_flu = tuple(rng.normal(size=3))
        v_enu = quat.rotate(q, v_flu)
        q_ned = frames.q_enu_flu_to_ned_frd(q)
        v_ned = quat.rotate(q_ned, frames.flu_to_frd(v_flu))
        np.testing.assert_allclose(v_ned, frames.enu_to_ned(v_enu), atol=1e-12)


def test_antipodal_quaternions_convert_to_the_same_attitude():
    q = quat.normalize((0.3, -0.5, 0.2, 0.7))
    minus_q = (-q[0], -q[1], -q[2], -q[3])
    assert frames.q_enu_flu_to_ned_frd(q) == pytest.approx(frames.q_enu_flu_to_ned_frd(minus_q))


@pytest.mark.parametrize(
    ("yaw_enu", "yaw_ned"),
    [(0.0, math.pi / 2), (math.pi / 2, 0.0), (math.pi, -math.pi / 2), (-math.pi / 2, math.pi)],
)
def test_yaw_conversion(yaw_enu, yaw_ned):
    assert frames.yaw_enu_to_ned(yaw_enu) == pytest.approx(yaw_ned)
    assert frames.yaw_ned_to_enu(yaw_ned) == pytest.approx(math.atan2(math.sin(yaw_enu),
                                                                      math.cos(yaw_enu)))


@given(st.tuples(*[st.floats(-1.0, 1.0)] * 4).filter(lambda q: sum(c * c for c in q) > 1e-6))
def test_attitude_conversion_equals_the_frame_change_product(raw):
    """The expanded conversion is the product Q_NED_ENU ⊗ q ⊗ Q_FLU_FRD (canonical), exactly."""
    q = quat.normalize(raw)
    product = quat.canonical(quat.mul(quat.mul(frames.Q_NED_ENU, q), frames.Q_FLU_FRD))
    assert frames.q_enu_flu_to_ned_frd(q) == product
    assert frames.q_ned_frd_to_enu_flu(q) == product

"""The echo check both link backends share, without a link: what counts as a mismatch."""

from __future__ import annotations

import math

import pytest

from coop_fc.adapters.attitude_echo import PERSISTENT, WINDOW, EchoCheck
from coop_fc.adapters.link import Telemetry
from coop_fc.core import quat

OFFBOARD = 6 << 16
SENT = quat.from_yaw(0.4)
OTHER = quat.IDENTITY


def fold_all(
    check: EchoCheck, tel: Telemetry, echoes: list[quat.Quat], start_s: float = 1.0
) -> Telemetry:
    """The echoes, received 0.1 s apart from `start_s` (10 Hz, as PX4 and ArduCopter send)."""
    for k, q in enumerate(echoes):
        tel = check.fold(tel, q, 0.5, OFFBOARD, start_s + 0.1 * k)
    return tel


@pytest.mark.parametrize(("armed", "mode", "stamped"),
                         [(True, OFFBOARD, True), (False, OFFBOARD, False), (True, 0, False)])
def test_only_persistent_disagreement_while_commanding_is_a_mismatch(armed, mode, stamped):
    check = EchoCheck()
    check.sent(SENT, 0.5)
    tel = Telemetry(armed=armed, custom_mode=mode)
    tel = fold_all(check, tel, [OTHER] * (PERSISTENT - 1) + [SENT])
    assert tel.echo_mismatch_s is None
    # A run of disagreeing echoes: each that makes PERSISTENT of the last WINDOW stamps it.
    tel = fold_all(check, tel, [OTHER] * (2 * PERSISTENT - 1), start_s=2.0)
    assert tel.echo_mismatch_s == (pytest.approx(2.0 + 0.1 * (2 * PERSISTENT - 2)) if stamped
                                   else None)
    tel = fold_all(check, tel, [SENT] * 5, start_s=3.0)  # agreeing again: the stamp stays
    assert tel.echo_mismatch_s == (pytest.approx(2.0 + 0.1 * (2 * PERSISTENT - 2)) if stamped
                                   else None)


def test_the_antipodal_quaternion_matches_and_a_nonsense_one_is_no_echo():
    check = EchoCheck()
    check.sent(SENT, 0.5)
    tel = Telemetry(armed=True, custom_mode=OFFBOARD)
    antipodal = (-SENT[0], -SENT[1], -SENT[2], -SENT[3])
    tel = fold_all(check, tel, [antipodal] * PERSISTENT)
    assert tel.echo_mismatch_s is None and tel.attitude_target_q_enu_flu is not None
    tel = fold_all(check, tel, [(math.nan, 0.0, 0.0, 0.0)] * PERSISTENT)
    assert tel.echo_mismatch_s is None and tel.attitude_target_q_enu_flu is None
    assert tel.attitude_target_thrust == 0.5
    assert tel.attitude_target_s == pytest.approx(1.0 + 0.1 * (PERSISTENT - 1))


def test_nothing_sent_yet_is_no_mismatch():
    tel = fold_all(EchoCheck(), Telemetry(armed=True, custom_mode=OFFBOARD), [OTHER] * PERSISTENT)
    assert tel.echo_mismatch_s is None


def test_a_second_sender_slower_than_ours_shows_in_some_echoes_and_is_a_mismatch():
    """Every other echo is the other program's setpoint: never three in a row, but three of
    the last five (a 50 Hz sender beside our 100 Hz once went unseen)."""
    check = EchoCheck()
    check.sent(SENT, 0.5)
    tel = Telemetry(armed=True, custom_mode=OFFBOARD)
    tel = fold_all(check, tel, [OTHER, SENT, OTHER, SENT])
    assert tel.echo_mismatch_s is None
    tel = fold_all(check, tel, [OTHER], start_s=2.0)
    assert (PERSISTENT, WINDOW) == (3, 5) and tel.echo_mismatch_s == pytest.approx(2.0)


def test_two_echoes_across_a_mode_change_then_agreement_is_no_mismatch():
    check = EchoCheck()
    check.sent(SENT, 0.5)
    tel = fold_all(check, Telemetry(armed=True, custom_mode=OFFBOARD), [OTHER, OTHER] + [SENT] * 10)
    assert tel.echo_mismatch_s is None

"""The echo check both link backends share, without a link: what counts as a mismatch."""

from __future__ import annotations

import math

import pytest

from coop_fc.adapters.attitude_echo import PERSISTENT, EchoCheck
from coop_fc.adapters.link import Telemetry
from coop_fc.core import quat

OFFBOARD = 6 << 16
SENT = quat.from_yaw(0.4)
OTHER = quat.IDENTITY


def fold_all(check: EchoCheck, tel: Telemetry, echoes: list[quat.Quat]) -> Telemetry:
    for q in echoes:
        tel = check.fold(tel, q, 0.5, OFFBOARD, 1.0)
    return tel


@pytest.mark.parametrize(
    ("armed", "mode", "counted"), [(True, OFFBOARD, 1), (False, OFFBOARD, 0), (True, 0, 0)]
)
def test_only_persistent_disagreement_while_commanding_counts(armed, mode, counted):
    check = EchoCheck()
    check.sent(SENT, 0.5)
    tel = Telemetry(armed=armed, custom_mode=mode)
    tel = fold_all(check, tel, [OTHER] * (PERSISTENT - 1) + [SENT])
    assert tel.echo_mismatches == 0
    tel = fold_all(check, tel, [OTHER] * (2 * PERSISTENT - 1))  # one run, counted once
    assert tel.echo_mismatches == counted


def test_the_antipodal_quaternion_matches_and_a_nonsense_one_is_no_echo():
    check = EchoCheck()
    check.sent(SENT, 0.5)
    tel = Telemetry(armed=True, custom_mode=OFFBOARD)
    antipodal = (-SENT[0], -SENT[1], -SENT[2], -SENT[3])
    tel = fold_all(check, tel, [antipodal] * PERSISTENT)
    assert tel.echo_mismatches == 0 and tel.attitude_target_q_enu_flu is not None
    tel = fold_all(check, tel, [(math.nan, 0.0, 0.0, 0.0)] * PERSISTENT)
    assert tel.echo_mismatches == 0 and tel.attitude_target_q_enu_flu is None
    assert tel.attitude_target_thrust == 0.5 and tel.attitude_target_s == 1.0


def test_nothing_sent_yet_is_no_mismatch():
    tel = fold_all(EchoCheck(), Telemetry(armed=True, custom_mode=OFFBOARD), [OTHER] * PERSISTENT)
    assert tel.echo_mismatches == 0

"""The leader verb's refusals of its own arguments, before any bus session is opened."""

from __future__ import annotations

import pytest

from coop_fc.cli import build_parser


@pytest.mark.parametrize("option", ["--wait-s", "--ack-timeout-s"])
@pytest.mark.parametrize("value", ["nan", "inf", "-1", "0"])
def test_a_duration_that_is_not_finite_and_positive_is_refused(
    option: str, value: str, capsys: pytest.CaptureFixture[str]
) -> None:
    # NaN or inf would make `--wait-s` wait forever, and a NaN, 0 or negative verdict timeout
    # would not wait at all
    with pytest.raises(SystemExit) as exit_:
        build_parser().parse_args(["leader", option, value, "hold"])
    assert exit_.value.code == 2
    assert (f"argument {option}: must be a finite number of seconds > 0, got '{value}'"
            in capsys.readouterr().err)

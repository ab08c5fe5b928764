"""Progress off a terminal: plain lines on step/phase changes and at most every period; on a
terminal, a tqdm bar (the `operator` extra)."""

from __future__ import annotations

import io
import sys

import pytest

from coop_fc.extras import MissingExtraError
from coop_fc.ops.demo import DemoOptions
from coop_fc.ops.mission import load_mission
from coop_fc.ops.progress_line import ProgressLine
from coop_fc.ops.runner import Progress


def test_a_pipe_gets_one_line_per_change_and_at_most_one_per_period() -> None:
    mission = load_mission(DemoOptions().mission)
    out = io.StringIO()
    now = [0.0]
    line = ProgressLine(mission, stream=out, period_s=5.0, clock=lambda: now[0])

    def at(t_s: float, step: int, phase: str, error_m: float) -> None:
        now[0] = t_s
        line.update(Progress(phase, step, "flying", error_m, {}))

    at(0.0, 0, "step 1/5 spacing", 0.5)
    at(1.0, 0, "step 1/5 spacing", 0.4)  # same step, within the period: nothing
    at(2.0, 1, "step 2/5 altitude", 0.3)  # step change: a line at once
    at(6.9, 1, "step 2/5 altitude", 0.2)  # 4.9 s after the last line: nothing
    at(7.0, 1, "step 2/5 altitude", 0.1)  # a full period: a line
    lines = out.getvalue().splitlines()
    assert "\r" not in out.getvalue()
    assert lines == [
        "thesis-transport 0/5 step 1/5 spacing: flying err 0.50 m",
        "thesis-transport 1/5 step 2/5 altitude: flying err 0.30 m",
        "thesis-transport 1/5 step 2/5 altitude: flying err 0.10 m",
    ]


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_a_terminal_without_tqdm_names_the_operator_extra(monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "tqdm", None)  # as if not installed
    with pytest.raises(MissingExtraError, match=r"^needs tqdm: pip install 'coop-fc\[operator\]'$"):
        ProgressLine(load_mission(DemoOptions().mission), stream=_Terminal())


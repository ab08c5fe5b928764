"""Live mission progress: a tqdm bar over the steps with the current detail on a terminal; plain
lines (one per step or phase change, else at most one per `period_s`) when the output is a file
or a pipe, so logs do not get one endless line of redraws."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from types import TracebackType
from typing import TYPE_CHECKING, NoReturn, TextIO

from coop_fc.extras import needs
from coop_fc.ops.mission import Mission
from coop_fc.ops.runner import Progress

if TYPE_CHECKING:
    from tqdm import tqdm


class ProgressLine:
    """`with ProgressLine(mission) as p: runner(on_progress=p.update)`."""

    def __init__(self, mission: Mission, extra: str = "", stream: TextIO | None = None,
                 period_s: float = 5.0, clock: Callable[[], float] = time.monotonic) -> None:
        self._stream = stream if stream is not None else sys.stderr
        self._name = mission.name
        self._total = len(mission.steps)
        self._period_s = period_s
        self._clock = clock
        self._last: tuple[int, str] | None = None
        self._last_s = -float("inf")
        self._bar: tqdm[NoReturn] | None = None
        if self._stream.isatty():
            with needs("operator"):
                from tqdm import tqdm

            self._bar = tqdm(total=self._total, unit="step", desc=mission.name, file=self._stream,
                             bar_format="{desc} {n_fmt}/{total_fmt} [{elapsed}] {postfix}")
        self.extra = extra

    def update(self, progress: Progress, extra: str = "") -> None:
        done = max(progress.step_index, 0)
        err = f" err {progress.error_m:.2f} m" if progress.error_m is not None else ""
        warn = f" | {len(progress.events)} fail-safe event(s)" if progress.events else ""
        text = f"{progress.phase}: {progress.detail}{err}{warn}{extra or self.extra}"
        if self._bar is not None:
            if done != self._bar.n:
                self._bar.n = done
            self._bar.set_postfix_str(text, refresh=True)
            return
        now = self._clock()
        key = (done, progress.phase)
        if key != self._last or now - self._last_s >= self._period_s:
            self._last, self._last_s = key, now
            print(f"{self._name} {done}/{self._total} {text}", file=self._stream, flush=True)

    def __enter__(self) -> ProgressLine:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._bar is not None:
            self._bar.close()

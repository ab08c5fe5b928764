"""Live mission progress on the terminal: a tqdm bar over the steps with the current detail."""

from __future__ import annotations

from types import TracebackType

from tqdm import tqdm

from coop_fc.ops.mission import Mission
from coop_fc.ops.runner import Progress


class ProgressLine:
    """`with ProgressLine(mission) as p: runner(on_progress=p.update)`."""

    def __init__(self, mission: Mission, extra: str = "") -> None:
        self._bar = tqdm(
            total=len(mission.steps),
            unit="step",
            desc=mission.name,
            bar_format="{desc} {n_fmt}/{total_fmt} [{elapsed}] {postfix}",
        )
        self.extra = extra

    def update(self, progress: Progress, extra: str = "") -> None:
        done = max(progress.step_index, 0)
        if done != self._bar.n:
            self._bar.n = done
        err = f" err {progress.error_m:.2f} m" if progress.error_m is not None else ""
        warn = f" | {len(progress.events)} fail-safe event(s)" if progress.events else ""
        self._bar.set_postfix_str(
            f"{progress.phase}: {progress.detail}{err}{warn}{extra or self.extra}", refresh=True
        )

    def __enter__(self) -> ProgressLine:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._bar.close()

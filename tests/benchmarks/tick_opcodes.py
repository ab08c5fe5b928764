"""What one flying tick executes, counted rather than timed: bytecodes and Python calls.

On a shared virtual machine the tick's timing moves by a quarter from one hour to the next
(docs/companion.md, §Figures), more than most changes to the tick. The count of interpreted
operations does not move: the tick, at hover on the live flight state of the companion
benchmark's flight, run under a tracer that counts every bytecode and every Python call, by
function. Two revisions compare exactly; the figure is the tick's own code (the benchmark's
hooks are counted apart). No target: it says where the tick's operations are, not how long they
take.
"""

from __future__ import annotations

import collections
import sys
import tempfile
from pathlib import Path
from types import FrameType
from typing import Any, ClassVar

from tests.benchmarks import companion as flight

TRACED_TICKS = 3  # each counted tick is preceded by two untraced ones on the same inputs
TOP_FUNCTIONS = 30
_HARNESS = str(Path(flight.__file__).parent)


class _Counter:
    """A `sys.settrace` tracer counting bytecodes ('opcode' events) and calls per function."""

    def __init__(self) -> None:
        self.opcodes: collections.Counter[str] = collections.Counter()
        self.calls: collections.Counter[str] = collections.Counter()

    def trace(self, frame: FrameType, event: str, arg: Any) -> Any:
        code = frame.f_code
        name = f"{code.co_qualname} ({Path(code.co_filename).name})"
        if code.co_filename.startswith(_HARNESS):
            name = f"[benchmark] {name}"
        if event == "call":
            frame.f_trace_opcodes = True
            self.calls[name] += 1
        elif event == "opcode":
            self.opcodes[name] += 1
        return self.trace


class _CountingProbe(flight._Probe):
    """The companion benchmark's probe; at each back-to-back point it counts one tick instead
    of timing a burst."""

    counted: ClassVar[list[_Counter]] = []

    def _back_to_back(self, now: float) -> None:
        if len(self.counted) >= TRACED_TICKS:
            return
        self._repeating = True
        self._tick(now)
        self._tick(now)
        counter = _Counter()
        sys.settrace(counter.trace)
        try:
            self._tick(now)
        finally:
            sys.settrace(None)
        self._repeating = False
        self.counted.append(counter)


def main() -> None:
    ref = flight._ReferenceWorkload()
    try:
        with tempfile.TemporaryDirectory() as d:
            flight._fly(Path(d), ref, rate_hz=100.0, trigger="periodic", logged=False,
                        back_to_back=True, probe_class=_CountingProbe, measure_s=2.0)
    finally:
        ref.close()
    counted = _CountingProbe.counted
    if len(counted) < TRACED_TICKS:
        raise RuntimeError(f"only {len(counted)} of {TRACED_TICKS} ticks counted")

    def own(c: collections.Counter[str]) -> int:
        return sum(n for name, n in c.items() if not name.startswith("[benchmark]"))

    for i, c in enumerate(counted):
        print(f"tick_{i}_bytecodes {own(c.opcodes):10d}")
        print(f"tick_{i}_python_calls {own(c.calls):6d}")
    last = counted[-1]
    print(f"bytecodes and calls by function, tick {len(counted) - 1}:")
    for name, n in last.opcodes.most_common(TOP_FUNCTIONS):
        print(f"  {n:6d} {last.calls[name]:4d}  {name}")

"""Run the benchmarks: `python -m tests.benchmarks [NAME ...]` (all of them by default).

Every module in this package exposing `main() -> None` is a benchmark; it prints its own figures
and the targets they are held against. Benchmarks are not part of the test suite.
"""

from __future__ import annotations

import importlib
import pkgutil
import sys

import tests.benchmarks as package


def available() -> list[str]:
    modules = pkgutil.iter_modules(package.__path__)
    return sorted(m.name for m in modules if not m.name.startswith("_"))


def run(names: list[str]) -> int:
    known = available()
    if any(n in ("-h", "--help") for n in names):
        print("usage: ./run.sh bench [NAME ...]  (python -m tests.benchmarks [NAME ...])\n"
              "runs the named benchmarks, all of them without a name; each prints its figures "
              f"and targets\navailable: {', '.join(known)}")
        return 0
    unknown = [n for n in names if n not in known]
    if unknown:
        print(f"unknown benchmark(s): {', '.join(unknown)}; available: {', '.join(known)}",
              file=sys.stderr)
        return 2
    for name in names or known:
        print(f"== benchmark {name}", flush=True)
        importlib.import_module(f"tests.benchmarks.{name}").main()
    return 0


if __name__ == "__main__":
    sys.exit(run(sys.argv[1:]))

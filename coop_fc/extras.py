"""Optional dependencies: the extras of `pip install 'coop-fc[EXTRA]'` and the one error a
command stops with when it needs a package that is not installed.

A bare `pip install coop-fc` is what a companion computer beside an autopilot needs (the pymavlink
backend, NatNet, Zenoh, the MCAP log, `config` and `log info`/`export`). Whatever else a command
needs is imported where it is used, inside `needs(EXTRA)`, or checked at the command's start with
`require(EXTRA)` when the work before the import is long (a simulated flight before its figures).
`EXTRAS` is what `pyproject.toml`'s optional-dependencies hold, by import name.
"""

from __future__ import annotations

import contextlib
import importlib.util
from collections.abc import Iterator

EXTRAS: dict[str, tuple[str, ...]] = {
    "mavsdk": ("mavsdk",),  # the MAVSDK link backend (link.backend = "mavsdk")
    "motioncapture": ("motioncapture",),  # the second mocap source (mocap.source)
    "plot": ("matplotlib",),  # figures: log plot, a replay's comparison, the demo's
    "ulog": ("pyulog",),  # PX4 ULog import (log replay of a .ulg)
    "operator": ("tqdm",),  # the progress bar of leader mission on a terminal
    # sim, demo and reproduce: their progress bars, figures, and the LQR design and ODE solver
    "sim": ("matplotlib", "scipy", "tqdm"),
}


class MissingExtraError(Exception):
    """A package of an extra is not installed: says which, and how to install it."""

    def __init__(self, package: str, extra: str) -> None:
        super().__init__(f"needs {package}: pip install 'coop-fc[{extra}]'")
        self.package = package
        self.extra = extra


@contextlib.contextmanager
def needs(extra: str) -> Iterator[None]:
    """Imports of `extra`'s packages in this block: one that is not installed raises
    `MissingExtraError`; any other missing module (a bug, a broken install) is raised as it is."""
    try:
        yield
    except ModuleNotFoundError as e:
        package = (e.name or "").partition(".")[0]
        if package not in EXTRAS[extra]:
            raise
        raise MissingExtraError(package, extra) from None


def require(extra: str) -> None:
    """Raise `MissingExtraError` unless every package of `extra` is installed (found, not
    imported): a command calls it before work that would be lost were an import to fail at its
    end."""
    with needs(extra):
        for package in EXTRAS[extra]:
            if importlib.util.find_spec(package) is None:
                raise ModuleNotFoundError(f"No module named {package!r}", name=package)

"""Run one reproduction target: simulate, check the done-criteria, write figures and summary.json.

Targets: `pvtol` (chapter 3, table 3.1), `cooperative` (chapter 4, table 4.1, laws (4.51) and
(4.52) side by side), `cooperative-pvtol` (chapter 4 with PVTOL agents, Theorem 4.2.6). Outputs
go to `<out_dir>/<target>/`.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sitl.thesis.checks import Check, failures
from sitl.thesis.params import TABLE_FILES, load_params

TARGETS: tuple[str, ...] = tuple(TABLE_FILES)


@dataclass(frozen=True)
class Reproduction:
    """The outcome of one target."""

    target: str
    summary: dict[str, Any]
    checks: list[Check]
    out_dir: Path | None

    @property
    def failed(self) -> list[Check]:
        return failures(self.checks)


def _runner(target: str) -> Callable[..., tuple[dict[str, Any], list[Check]]]:
    if target == "pvtol":
        from sitl.thesis.pvtol_example import run_example as run_pvtol

        return run_pvtol
    from sitl.thesis.cooperative_example import laws_for_target
    from sitl.thesis.cooperative_example import run_example as run_cooperative

    def run(ex: Any, out: Path | None, *, target: str, progress: bool) -> Any:
        return run_cooperative(ex, laws_for_target(target), out, target=target,
                               progress=progress)

    return run


def reproduce(
    target: str,
    *,
    out_dir: Path | None,
    params_file: Path | None = None,
    overrides: tuple[str, ...] = (),
    progress: bool = False,
) -> Reproduction:
    """Run `target` with its table (plus `params_file` / `overrides`); write outputs if out_dir."""
    params = load_params(target, params_file, overrides)
    target_dir = None if out_dir is None else out_dir / target
    if target_dir is not None:
        target_dir.mkdir(parents=True, exist_ok=True)
    summary, checks = _runner(target)(params, target_dir, target=target, progress=progress)
    summary["params_source"] = str(params_file) if params_file is not None else "shipped table"
    summary["checks"] = [c.as_dict() for c in checks]
    summary["passed"] = not failures(checks)
    if target_dir is not None:
        (target_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return Reproduction(target, summary, checks, target_dir)

"""PNG figures of a lockstep run: 3D trajectory, positions with references, spacing, altitudes,
cable tensions. Matplotlib with the non-interactive Agg backend (headless runs and CI).

A vehicle's reference is drawn on the axes its objective terms read only (the follower of
Th. 5.2.1 reads z alone), as `coop-fc log plot` does."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from coop_fc.core.objective_catalogue import ObjectiveSpec, build_terms
from sitl.lockstep import RunResult


def write_figures(result: RunResult, out_dir: Path) -> list[Path]:
    """Write the figures into out_dir; returns their paths."""
    a = result.trace.arrays()
    names = result.trace.names
    t, p, ref, load = a["t_s"], a["vehicle_p"], a["reference_p"], a["load_p"]
    read = reference_axes_read(result.scenario.scenario.controller.objective, names)
    paths = []

    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    for i, name in enumerate(names):
        ax.plot(p[:, i, 0], p[:, i, 1], p[:, i, 2], label=name)
    ax.plot(load[:, 0], load[:, 1], load[:, 2], "k--", label="load")
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")
    ax.set_zlabel("z up [m]")
    ax.legend()
    ax.set_title("trajectory (ENU)")
    paths.append(_save(fig, out_dir / "trajectory_3d.png"))

    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    for k, axis in enumerate("xyz"):
        for i, name in enumerate(names):
            line, = axes[k].plot(t, p[:, i, k], label=name)
            if k in read[i]:
                axes[k].plot(t, ref[:, i, k], ":", color=line.get_color(), label=f"{name} ref")
        axes[k].plot(t, load[:, k], "k--", label="load")
        axes[k].set_ylabel(f"{axis} [m]")
        axes[k].grid(True)
    axes[0].legend(fontsize="small", ncol=3)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle("positions and references (ENU)")
    paths.append(_save(fig, out_dir / "positions.png"))

    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for i in range(1, len(names)):
        d = p[:, i] - p[:, 0]
        axes[0].plot(t, np.abs(d[:, 1]), label=f"|Δy| {names[0]}–{names[i]}")
        axes[1].plot(t, np.linalg.norm(d, axis=1), label=f"distance {names[0]}–{names[i]}")
    spacing = result.scenario.scenario.success.spacing_m
    axes[0].axhline(spacing, color="k", ls=":", label="d")
    axes[0].set_ylabel("[m]")
    axes[1].set_ylabel("[m]")
    axes[1].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(True)
        ax.legend(fontsize="small")
    fig.suptitle("spacing")
    paths.append(_save(fig, out_dir / "spacing.png"))

    fig, ax = plt.subplots(figsize=(8, 4))
    for i, name in enumerate(names):
        line, = ax.plot(t, p[:, i, 2], label=name)
        if 2 in read[i]:
            ax.plot(t, ref[:, i, 2], ":", color=line.get_color())
    ax.plot(t, load[:, 2], "k--", label="load")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("z [m]")
    ax.grid(True)
    ax.legend()
    ax.set_title("altitudes (dotted: references)")
    paths.append(_save(fig, out_dir / "altitudes.png"))

    fig, ax = plt.subplots(figsize=(8, 4))
    for k in range(a["tension_n"].shape[1]):
        ax.plot(t, a["tension_n"][:, k], label=f"cable {k}")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("tension [N]")
    ax.grid(True)
    ax.legend()
    ax.set_title("cable tensions (0 = slack)")
    paths.append(_save(fig, out_dir / "tensions.png"))
    return paths


def reference_axes_read(objective: ObjectiveSpec, names: Sequence[str]) -> list[set[int]]:
    """Per vehicle, the axes of its reference that its objective terms read."""
    return [
        {axis for term in build_terms(objective, name) for axis in term.reference_axes}
        for name in names
    ]


def _save(fig: Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

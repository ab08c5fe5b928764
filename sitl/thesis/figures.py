"""PNG figures in the layout of the thesis' figures 3-2…3-11 and 4-3…4-10.

Figures are drawn on matplotlib `Figure` objects with the Agg canvas directly, so nothing touches
pyplot's global state or needs a display.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

Array = np.ndarray


@dataclass(frozen=True)
class Curve:
    """One plotted line: label and values over the panel's time axis."""

    label: str
    values: Array


@dataclass(frozen=True)
class Panel:
    """One axes: a title (the law's name, for side-by-side figures) and its curves."""

    title: str
    t_s: Array
    curves: Sequence[Curve]


def save_figure(
    path: Path, caption: str, ylabel: str, panels: Sequence[Panel], *, dpi: int = 110
) -> Path:
    """Draw the panels side by side (left to right) and write a PNG; returns the path."""
    fig = Figure(figsize=(5.0 * len(panels), 3.6), constrained_layout=True)
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(panels), sharey=True, squeeze=False)[0]
    for ax, panel in zip(axes, panels, strict=True):
        for curve in panel.curves:
            ax.plot(panel.t_s, curve.values, label=curve.label, linewidth=1.2)
        ax.set_xlabel("t [s]")
        ax.grid(True, alpha=0.3)
        if panel.title:
            ax.set_title(panel.title, fontsize=10)
        ax.legend(fontsize=8, loc="best")
    axes[0].set_ylabel(ylabel)
    fig.suptitle(caption, fontsize=11)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    return path

"""Command-line options shared by several verbs."""

from __future__ import annotations

import argparse
import math
from typing import Any


def add_overrides(parser: argparse.ArgumentParser | Any, what: str) -> None:
    """`--set KEY=VALUE` (repeatable), collected in `args.overrides`; `what` says what it sets."""
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help=f"override {what} (repeatable, each KEY once); KEY: dotted names, NAME[i] for "
        "entry i (from 0) of an array; VALUE: TOML, else a bare string",
    )


def seconds(text: str) -> float:
    """A duration option: a finite number of seconds above 0 (NaN or inf would wait forever)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds, got {text!r}") from None
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"must be a finite number of seconds > 0, got {text!r}")
    return value

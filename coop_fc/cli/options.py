"""Command-line options shared by several verbs."""

from __future__ import annotations

import argparse
from typing import Any


def add_overrides(parser: argparse.ArgumentParser | Any, what: str) -> None:
    """`--set KEY=VALUE` (repeatable), collected in `args.overrides`; `what` says what it sets."""
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help=f"override {what} (repeatable); KEY: dotted names, NAME[i] for entry i (from 0) "
        "of an array; VALUE: TOML, else a bare string",
    )

"""`coop-fc` command line: thin verbs over typed functions.

Each verb lives in its own module `coop_fc.cli.<verb>` exposing `register(subparsers)`, which adds
its parser and sets `func` to a callable taking the parsed namespace and returning an exit code.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from coop_fc import __version__
from coop_fc.typed_config import ConfigError

# Verb modules, in the order `coop-fc --help` lists them.
VERB_MODULES: tuple[str, ...] = (
    "reproduce",
    "sim",
    "leader",
    "demo",
    "sitl",
    "companion",
    "log",
    "config",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="coop-fc",
        description="Companion flight software for cooperative slung-load transport.",
    )
    parser.add_argument("--version", action="version", version=f"coop-fc {__version__}")
    sub = parser.add_subparsers(dest="verb", metavar="VERB", required=True)
    for name in VERB_MODULES:
        importlib.import_module(f"coop_fc.cli.{name}").register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        code: int = args.func(args)
    except ConfigError as e:
        print(f"coop-fc: configuration error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("coop-fc: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader of our output went away (e.g. `| head`): not an error of ours.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    return code


if __name__ == "__main__":
    sys.exit(main())

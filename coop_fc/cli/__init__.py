"""`coop-fc` command line: thin verbs over typed functions.

Each verb lives in its own module `coop_fc.cli.<verb>` exposing `register(subparsers)`, which adds
its parser and sets `func` to a callable taking the parsed namespace and returning an exit code.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Callable, Sequence

from coop_fc import __version__
from coop_fc.extras import MissingExtraError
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
    return run_verb(args.func, args)


def run_verb(
    func: Callable[[argparse.Namespace], int], args: argparse.Namespace, prog: str = "coop-fc"
) -> int:
    """Run one verb; a configuration error, a path that cannot be written, a package not
    installed, an interrupt or a closed pipe become one line on stderr and an exit code instead
    of a traceback."""
    try:
        return func(args)
    except ConfigError as e:
        print(f"{prog}: configuration error: {e}", file=sys.stderr)
        return 2
    except MissingExtraError as e:  # an environment error, as a path that cannot be written
        print(f"{command_name(args, prog)}: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader of our output went away (e.g. `| head`): not an error of ours.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as e:
        if e.filename is None:  # a socket's, a process's: not a path the user gave
            raise
        # An output folder or file that cannot be made or written (a read-only disk, a typo).
        print(f"{prog}: cannot write {e.filename}: {e.strerror}", file=sys.stderr)
        return 2


def command_name(args: argparse.Namespace, prog: str = "coop-fc") -> str:
    """The command as typed, "coop-fc log plot": the verb (`verb`) and its action, which a verb
    with actions keeps as `<verb>_verb`."""
    verb = getattr(args, "verb", None)
    words = [prog, verb, getattr(args, f"{verb}_verb", None) if verb else None]
    return " ".join(w for w in words if w)


if __name__ == "__main__":
    sys.exit(main())

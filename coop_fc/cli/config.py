"""`coop-fc config show KIND FILE [--set KEY=VALUE]`: the effective configuration, as JSON.

Loads a file exactly as the verb that uses it would (same schema, same defaults, same checks),
applies the overrides, and prints every value, defaults included: what will really fly. A bad
value fails with the file, key and reason, as it would at start. A reproduction table is named
by its target, as `coop-fc reproduce` takes it, and a `--params` file is merged over it.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from typing import Any

from coop_fc.cli.options import add_overrides
from coop_fc.typed_config import to_dict


def _companion(path: str, overrides: tuple[str, ...]) -> Any:
    from coop_fc.app.config import load_config

    return load_config(path, overrides)


def _scenario(path: str, overrides: tuple[str, ...]) -> Any:
    from sitl.scenario import load_scenario

    loaded = load_scenario(path, overrides)
    return {"scenario": loaded.scenario, "vehicle_types": loaded.vehicle_specs}


def _mission(path: str, overrides: tuple[str, ...]) -> Any:
    from coop_fc.ops.mission import load_mission

    return load_mission(path, overrides)


def _bus(path: str, overrides: tuple[str, ...]) -> Any:
    from coop_fc.bus.session import BusSettings, check_files
    from coop_fc.typed_config import load_file, source_of

    settings = load_file(BusSettings, path, overrides)
    check_files(settings, source=source_of(path, overrides))
    return settings


def _reproduce(target: str, overrides: tuple[str, ...], params_file: str | None = None) -> Any:
    from sitl.thesis.params import load_params

    return load_params(target, params_file, overrides)


def _replay(path: str, overrides: tuple[str, ...]) -> Any:
    from coop_fc.flightlog.replay import ReplayError, import_settings_table, load_import_settings
    from coop_fc.typed_config import ConfigError, source_of

    try:
        return import_settings_table(load_import_settings(path, overrides))
    except ReplayError as e:  # a --set refused as `log replay` refuses it: "--set KEY: why"
        raise ConfigError(source_of(path, overrides), "", str(e)) from None


LOADERS: dict[str, Callable[[str, tuple[str, ...]], Any]] = {
    "companion": _companion,
    "scenario": _scenario,
    "mission": _mission,
    "bus": _bus,
    "reproduce": _reproduce,
    "replay": _replay,
}


# Which verbs read a file of each kind, for the help.
READ_BY = {
    "companion": "coop-fc companion --config (configs/companions/)",
    "scenario": "coop-fc sim, sitl and demo --scenario (configs/scenarios/, also by name; shown "
    "with its vehicle types)",
    "mission": "coop-fc leader mission and demo --mission (configs/missions/)",
    "bus": "coop-fc leader --bus, as a companion's [bus] section (configs/zenoh/)",
    "reproduce": "coop-fc reproduce TARGET --params (FILE is the TARGET: pvtol, cooperative or "
    "cooperative-pvtol, its shipped table in configs/reproduce/, with --params merged over it)",
    "replay": "coop-fc log replay FLIGHT.tlog|.ulg --config (configs/replay/; [params] as a "
    "coop-fc log records them)",
}

SHOW_DESCRIPTION = (
    "Load FILE as the verb that reads it does at start (the same schema, defaults and checks), "
    "apply every --set, and print every value, defaults included, as JSON: what will really "
    "fly. KIND is what the file configures: "
    + "; ".join(f"{kind}, read by {verbs}" for kind, verbs in READ_BY.items())
    + ". Exit 0 with the JSON on stdout, or 2 with one line naming the file, the key and the "
    "reason, as that verb refuses it."
)


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "config",
        help="show the effective configuration of a file",
        description="Check a configuration file as the verb that reads it would, and show "
        "every value it flies with: coop-fc config show KIND FILE.",
    )
    sub = p.add_subparsers(dest="config_verb", metavar="show", required=True)
    show = sub.add_parser("show", help="print every value, defaults included, as JSON",
                          description=SHOW_DESCRIPTION)
    show.add_argument("kind", choices=sorted(LOADERS), metavar="KIND",
                      help=f"what the file configures: {', '.join(sorted(LOADERS))}")
    show.add_argument("file", metavar="FILE",
                      help="TOML path (a scenario may also be given by name; for reproduce, the "
                      "target)")
    show.add_argument("--params", metavar="FILE.toml", default=None,
                      help="reproduce only: a TOML file merged over the target's shipped table, "
                      "as coop-fc reproduce --params merges it")
    add_overrides(show, "a value before showing it")
    show.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    overrides = tuple(args.overrides)
    if args.kind == "reproduce":
        effective = _reproduce(args.file, overrides, args.params)
    elif args.params is not None:
        print("coop-fc config show: --params is for reproduce (a file merged over a target's "
              f"table); a {args.kind} file is FILE itself", file=sys.stderr)
        return 2
    else:
        effective = LOADERS[args.kind](args.file, overrides)
    json.dump(to_dict(effective), sys.stdout, indent=2)
    sys.stdout.write("\n")
    return 0

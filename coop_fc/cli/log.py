"""`coop-fc log`: inspect, plot, replay and export flight logs (logic in coop_fc.flightlog)."""

from __future__ import annotations

import argparse
import dataclasses
import functools
import sys
from collections.abc import Callable
from pathlib import Path

from coop_fc.cli.options import add_overrides
from coop_fc.extras import require


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser(
        "log",
        help="inspect, plot, replay and export flight logs",
        description="Inspect, plot, replay and export coop-fc flight logs (MCAP); replay real "
        "single-vehicle flights (.tlog, .ulg) through the controller. Each exits 0 when done, "
        "2 with one line naming the file and the reason when a LOG is missing, unreadable or "
        "not a log it reads, a setting or --set is refused, or its output folder cannot be "
        "written (or holds an earlier export's or plot's files, without --overwrite); replay "
        "also 1 when a setpoint differs from the log's (or it has no tick).",
    )
    verbs = parser.add_subparsers(dest="log_verb", metavar="ACTION", required=True)

    info = verbs.add_parser(
        "info",
        help="duration, channels, rates, gaps, events, signal ranges",
        description="Summarise one flight log: what kind of log it is (a companion's, the SITL's "
        "ground truth), revision, start and duration, the battery at its start and end (the "
        "autopilot's SYS_STATUS), the vehicle.thrust_model.max_thrust_n a steady hover in the "
        "active phase fits (thrust-model calibration), every channel's count and rates (a "
        "count only for a channel of events: /events, /truth/phase, ...), gaps, "
        "mocap stale stretches and latency, the events, the MAVLink link's load per message "
        "type, and the range of every input and output signal; a line only for what the log "
        "holds (a truth log has no setpoint, gap or mocap line).",
    )
    info.add_argument("log", type=Path, metavar="LOG", help="a coop-fc flight log (MCAP)")
    info.set_defaults(func=_info)

    export = verbs.add_parser(
        "export",
        help="one CSV per channel, MAVLink as .tlog, metadata",
        description="Write one CSV per channel, the raw MAVLink traffic as mavlink.tlog (or, for "
        "the MAVSDK backend, mavlink_messages.jsonl) and metadata.json into one folder. A "
        "folder that holds files of an earlier export is refused (which file is of which log "
        "could not be told) unless --overwrite is given.",
    )
    export.add_argument("log", type=Path, metavar="LOG", help="a coop-fc flight log (MCAP)")
    export.add_argument(
        "--out",
        "--csv",
        type=Path,
        dest="out",
        metavar="DIR",
        help="output folder (default: LOG with suffix .export; --csv is its older name)",
    )
    export.add_argument(
        "--overwrite",
        action="store_true",
        help="replace the files of an earlier export in DIR (its CSVs, which its metadata.json "
        "names, mavlink.tlog, mavlink_messages.jsonl, metadata.json) and remove those this "
        "export does not write, saying which; other files in DIR are left as they are",
    )
    export.set_defaults(func=_export)

    plot = verbs.add_parser(
        "plot",
        help="the chapter-5 figures of one or more agents' logs",
        description="Draw the chapter-5 figures (positions, spacing, altitudes, speeds, attitude, "
        "angular speed, 3-D trajectory, force, limits, battery, cable tensions) of one flight's "
        "logs on "
        "one timeline: several companions' logs aligned by the mocap frames they all received "
        "(unless --no-align), the others on their own clocks; logs that cannot be of one "
        "flight are drawn with a warning. A "
        "folder that holds figures of an earlier plot is refused (which figure is of which "
        "logs could not be told) unless --overwrite is given.",
    )
    plot.add_argument(
        "logs",
        type=Path,
        nargs="+",
        metavar="LOG",
        help="companion logs (one per agent) and optionally the SITL truth log",
    )
    plot.add_argument("--out", type=Path, required=True, metavar="DIR",
                      help="folder for the PNG figures (made if missing)")
    plot.add_argument(
        "--overwrite",
        action="store_true",
        help="replace the figures of an earlier plot in DIR (files named as this verb's "
        "figures: positions.png, spacing.png, ...) and remove those this plot does not draw, "
        "saying which; other files in DIR are left as they are",
    )
    plot.add_argument(
        "--no-align",
        action="store_true",
        help="draw every log on its own clock (its wall clock at open), as synchronised as "
        "the computers' clocks were; by default several companions' logs are aligned by the "
        "mocap frames they all received, each log's offset against the first said on stderr",
    )
    plot.set_defaults(func=_plot)

    replay = verbs.add_parser(
        "replay",
        help="re-run the controller on a log's inputs; check or compare setpoints",
        description="Re-run agent_controller.step on every logged tick. Without changes every "
        "setpoint must match the log bit for bit (exit 1 and the first differing tick and field "
        "otherwise). With --config/--set (AgentParams fields, e.g. --set force_law."
        "damping_n_s_per_m=2.0) it writes what the changed parameters would have commanded, "
        "beside what was commanded, with figures; every logged params record takes every "
        "change, the fail-safe and landed ones too, and the replay says per change the logged "
        "and new value in each record and the ticks it was flown. A .tlog or .ulg of a real "
        "flight is replayed "
        "with the parameters of --config (required then).",
    )
    replay.add_argument("log", type=Path, metavar="LOG",
                        help="a companion's flight log (MCAP), or a .tlog/.ulg flight")
    replay.add_argument(
        "--config",
        type=Path,
        metavar="FILE",
        help="TOML of AgentParams values (partial: the logged ones fill the rest)",
    )
    add_overrides(replay, "one AgentParams field")
    replay.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help="folder for the comparison (default: LOG with suffix .replay, next to the log)",
    )
    replay.set_defaults(func=_replay)


def _refusing_bad_input(verb: Callable[[argparse.Namespace], int]) -> Callable[..., int]:
    """Exit 2 with one line naming the file and the reason (a missing or malformed log), as
    `log replay` does, instead of a traceback."""

    @functools.wraps(verb)
    def run(args: argparse.Namespace) -> int:
        from coop_fc.flightlog.codec import CodecError
        from coop_fc.flightlog.reader import LogFormatError

        try:
            return verb(args)
        except (LogFormatError, CodecError) as e:
            print(f"coop-fc log {args.log_verb}: {e}", file=sys.stderr)
            return 2

    return run


@_refusing_bad_input
def _info(args: argparse.Namespace) -> int:
    from coop_fc.flightlog.info import format_summary, summarize
    from coop_fc.flightlog.reader import open_log

    print(format_summary(summarize(open_log(args.log))))
    return 0


@_refusing_bad_input
def _export(args: argparse.Namespace) -> int:
    from coop_fc.flightlog.export import earlier_export, export_csv
    from coop_fc.flightlog.reader import open_log
    from coop_fc.flightlog.records import TOPIC_MAVLINK

    log = open_log(args.log)
    out: Path = args.out or args.log.with_suffix(".export")
    earlier = earlier_export(out, log)
    if _refused_for_earlier(args, out, earlier, _EXPORT):
        return 2
    written = export_csv(log, out)
    for path in written:
        print(path)
    _replace_earlier(args, out, earlier, written, _EXPORT)
    if log.truncated:  # the export holds what the log kept; metadata.json says it too
        print(f"{args.log}: the log is cut short ({log.truncation}): exported up to its end",
              file=sys.stderr)
    if log.has(TOPIC_MAVLINK) and not any(p.suffix == ".tlog" for p in written):
        print(f"no mavlink.tlog: {TOPIC_MAVLINK} holds the MAVSDK backend's decoded messages, "
              "not MAVLink frames (in mavlink_messages.jsonl)", file=sys.stderr)
    return 0


@_refusing_bad_input
def _plot(args: argparse.Namespace) -> int:
    require("plot")  # before the logs are read and aligned
    from coop_fc.flightlog.plot import align_logs, earlier_figures, mismatches, plot_logs
    from coop_fc.flightlog.reader import open_log

    logs = [open_log(p) for p in args.logs]
    earlier = earlier_figures(args.out)
    if _refused_for_earlier(args, args.out, earlier, _PLOT):
        return 2
    alignment = None if args.no_align else align_logs(logs)
    clocks = None if alignment is None else [a.clock for a in alignment]
    for a in alignment or ():
        print(f"coop-fc log plot: {a.text}", file=sys.stderr)
    for warning in mismatches(logs, clocks):  # drawn all the same, and said on every figure
        print(f"coop-fc log plot: warning: {warning}", file=sys.stderr)
    written = plot_logs(logs, args.out, clocks)
    for path in written:
        print(path)
    _replace_earlier(args, args.out, earlier, written, _PLOT)
    return 0


@dataclasses.dataclass(frozen=True)
class _OwnFiles:
    """How a verb that fills a folder with files of its own names says them."""

    files: str
    """What they are, in the plural: "figures"."""
    file: str
    of: str
    """What each is of: "logs"."""
    not_written: str
    """Why an earlier run's file is removed with --overwrite: "these logs do not draw them"."""


_PLOT = _OwnFiles("figures", "figure", "logs", "these logs do not draw them")
_EXPORT = _OwnFiles("files", "file", "log", "this export does not write them")


def _refused_for_earlier(args: argparse.Namespace, out: Path, earlier: list[Path],
                         own: _OwnFiles) -> bool:
    """Whether `out` holds an earlier run's files and no --overwrite: said on stderr, before
    anything is written, since beside the new files nobody could tell which are of what."""
    if not earlier or args.overwrite:
        return False
    verb = args.log_verb
    print(f"coop-fc log {verb}: {out} holds {own.files} of an earlier {verb} ({_names(earlier)}): "
          f"beside them, which {own.file} is of which {own.of} could not be told; give "
          "--overwrite to replace them, or another --out folder", file=sys.stderr)
    return True


def _replace_earlier(args: argparse.Namespace, out: Path, earlier: list[Path],
                     written: list[Path], own: _OwnFiles) -> None:
    """With --overwrite, once the new files are written: remove the earlier run's files that
    were not written again, and say which were replaced and which removed."""
    verb = args.log_verb
    replaced = [p for p in earlier if p in written]
    stale = [p for p in earlier if p not in written]
    for path in stale:
        path.unlink()
    if replaced:
        print(f"coop-fc log {verb}: --overwrite: replaced the earlier {verb}'s "
              f"{_names(replaced)} in {out}", file=sys.stderr)
    if stale:
        print(f"coop-fc log {verb}: --overwrite: removed the earlier {verb}'s {_names(stale)} "
              f"from {out}: {own.not_written}", file=sys.stderr)


def _names(paths: list[Path]) -> str:
    return ", ".join(p.name for p in paths)


def _replay(args: argparse.Namespace) -> int:
    from coop_fc.flightlog import replay

    return replay.run_cli(
        args.log,
        config=args.config,
        overrides=args.overrides,
        out_dir=args.out,
        stdout=sys.stdout,
        stderr=sys.stderr,
    )

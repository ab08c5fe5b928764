"""`coop-fc log export`: one CSV per channel, the raw MAVLink traffic as a .tlog, and a JSON file
with the log's header and writer statistics (their values of the types they were written from,
`writer.metadata_values`), configuration, channel schemas and, for a log cut short, why
(`FlightLog.truncation`).

CSV columns are `t_s` (seconds since the log's first record), `log_time_us` (shared time base),
`mono_us` (writer's monotonic clock) and the flattened fields (`p_enu_m[0]`, `setpoint.thrust`);
a record's own top-level `t_s` (the SITL truth's simulated time) is written as `record.t_s`, so
no two columns share a name. Floats are written with repr, so a CSV keeps every bit. The .tlog
holds both directions in the format QGroundControl and MAVExplorer read (8-byte big-endian µs
wall-clock stamp, then the packet), in time order;
a log of the MAVSDK backend, whose raw channel holds the messages it decoded as JSON text, gets
`mavlink_messages.jsonl` instead (one line per message: `t_s`, `direction`, `message`).

`earlier_export` finds the files an earlier export left in a folder (`output.earlier_files`):
those named as this one's, and the CSVs of every channel the earlier `metadata.json` lists, so
that an export of another log into the folder can replace them all.
"""

from __future__ import annotations

import csv
import json
import struct
from pathlib import Path

from coop_fc.flightlog import mavlink_traffic
from coop_fc.flightlog.output import earlier_files, output_folder
from coop_fc.flightlog.reader import FlightLog
from coop_fc.flightlog.records import TOPIC_MAVLINK
from coop_fc.flightlog.writer import HEADER_METADATA, STATS_METADATA, metadata_values

_RENAMED = {"t_s": "record.t_s"}
"""A record field named as a column the export adds, and the name it is written under."""


TLOG = "mavlink.tlog"
JSONL = "mavlink_messages.jsonl"
"""The raw traffic of a pymavlink-backend log, and the decoded messages of a MAVSDK-backend one."""
METADATA = "metadata.json"


def csv_name(topic: str) -> str:
    """The CSV file a channel is exported to: its topic, `/` as `_`."""
    return f"{topic.strip('/').replace('/', '_') or 'root'}.csv"


def earlier_export(out_dir: str | Path, log: FlightLog) -> list[Path]:
    """The files in `out_dir` named as an export's (an earlier one's): the CSV of a channel of
    `log` or of the earlier export (its `metadata.json`'s channels), the raw traffic and the
    metadata; the CSVs by name, then the others in the order an export writes them."""
    out = Path(out_dir)
    topics = set(log.channels)
    try:
        earlier = json.loads((out / METADATA).read_text()).get("channels")
    except (OSError, ValueError, AttributeError):  # none, or not an export's
        earlier = None
    if isinstance(earlier, dict):
        topics |= {t for t in earlier if isinstance(t, str)}
    return earlier_files(out, [*sorted(map(csv_name, topics)), TLOG, JSONL, METADATA])


def export_csv(log: FlightLog, out_dir: str | Path) -> list[Path]:
    """Write the export files into `out_dir` (created if needed); returns the paths written."""
    out = output_folder(Path(out_dir))
    start_us = log.start_us or 0
    written = []
    for topic in sorted(log.channels):
        cols = log.columns(topic)
        names = list(cols)
        path = out / csv_name(topic)
        with path.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["t_s", *(_RENAMED.get(n, n) for n in names)])
            n = len(cols["log_time_us"])
            for i in range(n):
                t_s = (int(cols["log_time_us"][i]) - start_us) / 1e6
                w.writerow([repr(t_s), *(_cell(cols[k][i]) for k in names)])
        written.append(path)
    # In time order, equal stamps in write order: the companion stamps a datagram as it crosses
    # the link but sends and receives on different threads, so a datagram can be written after
    # a later-stamped one, and a tlog reader expects its stamps never to go back.
    traffic = sorted(mavlink_traffic.datagrams(log), key=lambda d: d[0])
    if mavlink_traffic.holds_frames(log):
        path = out / TLOG
        with path.open("wb") as f:
            for t_us, _, data in traffic:
                f.write(struct.pack(">Q", t_us) + data)
        written.append(path)
    elif log.has(TOPIC_MAVLINK):  # a MAVSDK-backend log: the messages it decoded, as JSON text
        path = out / JSONL
        with path.open("w") as f:
            for t_us, way, data in traffic:
                line = {"t_s": (t_us - start_us) / 1e6, "direction": way,
                        "message": json.loads(data)}
                f.write(json.dumps(line) + "\n")
        written.append(path)
    stats = log.writer_stats
    meta = {  # the header's and the stats' values as written (MCAP metadata holds strings)
        "header": metadata_values(HEADER_METADATA, log.header),
        "config": log.config,
        "truncated": log.truncated,
        "truncation": log.truncation,  # why the log ends early; None for a whole one
        "writer_stats": None if stats is None else metadata_values(STATS_METADATA, stats),
        "channels": {
            t: {"count": c.count, "schema_name": c.schema_name, "schema": c.schema}
            for t, c in sorted(log.channels.items())
        },
    }
    path = out / METADATA
    path.write_text(json.dumps(meta, indent=2) + "\n")
    written.append(path)
    return written


def _cell(value: object) -> str:
    if hasattr(value, "item"):  # numpy scalar → Python scalar (repr of np.float64 is verbose)
        value = value.item()
    if isinstance(value, float):
        return repr(value)
    return "" if value is None else str(value)

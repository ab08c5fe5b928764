"""What the mcap library's own stream reader (a standard tool) reads of a log."""

from __future__ import annotations

from pathlib import Path

from mcap.exceptions import EndOfFile
from mcap.records import Message
from mcap.stream_reader import StreamReader


def message_count(path: Path) -> int:
    """Messages the stream reader yields before the file ends (cleanly or at a cut)."""
    count = 0
    try:
        with path.open("rb") as f:
            for rec in StreamReader(f).records:
                count += isinstance(rec, Message)
    except EndOfFile:
        pass
    return count

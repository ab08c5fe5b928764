"""MAVLink 2 message signing: the key file, the wall-clock timestamp, pymavlink's signing state.

A signed frame carries incompat flag 0x01 and 13 more bytes: the link id, a 48-bit timestamp in
10 µs units since 2015-01-01 00:00 UTC, and the first 6 bytes of SHA-256(key ‖ frame ‖ link id ‖
timestamp). The timestamp starts at the wall clock and steps by one per frame, so it rises
across restarts too (a frame a second is 10⁵ units behind the clock). The key is 32 bytes,
kept in a file as 64 hex digits: MAVProxy's `signing setup PASSPHRASE`, Mission Planner and
QGroundControl turn a passphrase into the key with SHA-256, so the file of a lab's passphrase is
`printf %s 'PASSPHRASE' | sha256sum | cut -d' ' -f1`.
"""

from __future__ import annotations

import logging
import os
import stat
import time
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

KEY_BYTES = 32
_EPOCH_2015_S = 1420070400  # 2015-01-01 00:00:00 UTC, the timestamps' origin
_MSG_ID_RADIO = 166  # ArduPilot's dialect: a SiK radio's own report
# What PX4 and ArduPilot accept unsigned on a link that requires signing (a radio's own
# messages; PX4 also ADSB_VEHICLE and COLLISION).
UNSIGNED_ALLOWED = frozenset((
    mavlink2.MAVLINK_MSG_ID_RADIO_STATUS,
    _MSG_ID_RADIO,
    mavlink2.MAVLINK_MSG_ID_ADSB_VEHICLE,
    mavlink2.MAVLINK_MSG_ID_COLLISION,
))


def read_key_file(path: str | Path) -> bytes:
    """The 32-byte key of a key file (64 hex digits; whitespace around them ignored).
    ValueError saying what is wrong with the file, never its content."""
    try:
        text = Path(path).read_text(encoding="ascii", errors="replace").strip()
    except FileNotFoundError:
        raise ValueError(f"key file not found: {path}") from None
    except OSError as e:
        raise ValueError(f"cannot read key file {path}: {e.strerror}") from None
    if len(text) != 2 * KEY_BYTES:
        raise ValueError(
            f"key file {path} must hold the {KEY_BYTES}-byte key as {2 * KEY_BYTES} hex digits, "
            f"it holds {len(text)} characters"
        )
    try:
        return bytes.fromhex(text)
    except ValueError:
        raise ValueError(
            f"key file {path} must hold the {KEY_BYTES}-byte key as {2 * KEY_BYTES} hex digits "
            "(0-9, a-f), it holds other characters"
        ) from None


def readable_by_others(path: str | Path) -> bool:
    """Whether users other than the file's owner and group may read the key file."""
    return bool(os.stat(path).st_mode & stat.S_IROTH)


def wall_clock_timestamp(now_s: float | None = None) -> int:
    """The signing timestamp of `now_s` (default: now), in 10 µs units since 2015-01-01 UTC."""
    return int(((time.time() if now_s is None else now_s) - _EPOCH_2015_S) * 100_000)


def set_up(mav: Any, key: bytes, *, sign_outgoing: bool, link_id: int = 0,
           allow_unsigned: frozenset[int] | None = UNSIGNED_ALLOWED) -> None:
    """Give a pymavlink `MAVLink` the key: it signs what it sends (`sign_outgoing`), starting at
    the wall clock's timestamp, and drops received frames not signed with the key but the
    message ids in `allow_unsigned` (None: it drops none), as a `MAVLink_bad_data` "Invalid
    signature" of robust parsing."""
    # pymavlink logs every frame it drops for its signature ("sig mismatch", at INFO): the
    # link's counts say them instead, at the first and every REPORT_EVERY more.
    logging.getLogger(mavlink2.__name__).setLevel(logging.WARNING)
    signing = mav.signing
    signing.secret_key = key
    signing.link_id = link_id
    signing.sign_outgoing = sign_outgoing
    signing.timestamp = wall_clock_timestamp()
    signing.allow_unsigned_callback = (
        (lambda _mav, _msg_id: True) if allow_unsigned is None
        else lambda _mav, msg_id: msg_id in allow_unsigned
    )


def rejected_unsigned(bad: Any) -> bool:
    """Whether a frame dropped for its signature (a `MAVLink_bad_data`) had none at all."""
    data = bad.data
    return not (len(data) > 2 and data[0] == mavlink2.PROTOCOL_MARKER_V2
                and data[2] & mavlink2.MAVLINK_IFLAG_SIGNED)

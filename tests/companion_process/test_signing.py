"""A PX4 requiring MAVLink 2 signing flies only a companion with its key (real SITL process)."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.companion_process.harness import kill_all, start_companion
from tests.netutil import unique_team
from tests.sitl_process.conftest import start_sitl

pytestmark = pytest.mark.process

EXIT_REFUSED = 3


def _key_file(path: Path, key: bytes) -> Path:
    path.write_text(key.hex() + "\n")
    path.chmod(0o600)
    return path


def test_a_px4_requiring_signing_serves_the_companion_with_its_key_and_refuses_the_others(
    tmp_path,
):
    lab_key = _key_file(tmp_path / "lab.key", bytes(range(32)))
    other_key = _key_file(tmp_path / "other.key", bytes(range(1, 33)))
    sitl = start_sitl(
        tmp_path, "--set", f'vehicles[0].autopilot_signing_key_file="{lab_key}"',
        "--set", "vehicles[0].autopilot_params={MAV_SIGN_CFG=2}",
    )
    outputs = {}
    try:
        # The wrong key first, then none, then the lab's: each companion restarts the
        # signing timestamps from the wall clock, above the last one's.
        for name, extra in (
            ("wrong", ("--set", f'link.signing_key_file="{other_key}"',
                       "--set", "link.connect_timeout_s=2.0")),
            ("none", ()),
            ("right", ("--set", f'link.signing_key_file="{lab_key}"',
                       "--set", "supervisor.team_ready_timeout_s=3.0")),
        ):
            (tmp_path / name).mkdir()
            c = start_companion(
                tmp_path / name, "thesis-leader.toml", api_port=sitl.api_base,
                natnet_port=sitl.natnet_port, team=unique_team("signing"), extra=extra,
            )
            try:
                assert c.wait_exit(40.0) == EXIT_REFUSED, c.output()
            finally:
                kill_all(c)
            outputs[name] = c.output()
    finally:
        sitl.stop()
    wrong = outputs["wrong"]
    assert "refusing to fly: no autopilot heartbeat with system id 1 on udpin:" in wrong
    assert ("frames with a bad MAVLink 2 signature dropped: the autopilot signs with another "
            "key than link.signing_key_file's)") in wrong
    assert "MAVLink frames with a bad signature dropped (1 so far)" in wrong  # said at once
    assert "sig mismatch" not in wrong  # pymavlink's line for each of them is not
    # Unsigned, the companion hears the autopilot but is not answered.
    assert ("(its frames are signed, MAVLink 2 signing, and the companion's are not: a link with "
            "signing enforced drops them; set link.signing_key_file to the autopilot's key)"
            ) in outputs["none"]
    # and its unanswered stream requests name signing, not the link's stream settings
    assert ("PX4 did not answer SET_MESSAGE_INTERVAL for LOCAL_POSITION_NED at 30 Hz (no "
            "COMMAND_ACK): its frames are signed") in outputs["none"]
    assert "MAV_n_MODE" not in outputs["none"]
    assert "arming" not in outputs["none"] and "arming" not in wrong
    # With the key: parameters read and written, every pre-flight check passed, and the wait
    # for the (absent) follower is all that stops it.
    right = outputs["right"]
    assert "autopilot fail-safe parameters match the profile" in right, right
    assert ("waiting for every teammate to pass its pre-flight checks before engaging (at most "
            "3 s): follower (not on the bus)") in right
    assert "dropped" not in right

"""A scripted autopilot endpoint on loopback UDP for link unit tests (not the SITL's emulator).

`FakeAutopilot` heartbeats and records; `serve_params` and `serve_commands` make it answer the
parameter protocol and COMMAND_LONG the way PX4 or ArduCopter do, and
`arducopter` builds one that identifies as an ArduCopter quadrotor; `connected` pairs one with a
connected pymavlink link.
"""

from __future__ import annotations

import contextlib
import socket
import struct
import threading
import time
from collections.abc import Callable, Collection, Iterator
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from coop_fc.adapters.mavlink_link import MavlinkLink
from tests.netutil import free_udp_port

# ArduCopter flight-mode numbers (custom_mode).
ARDUCOPTER_MODES = {"STABILIZE": 0, "ALT_HOLD": 2, "GUIDED": 4, "LAND": 9, "GUIDED_NOGPS": 20}
_INT32 = mavlink2.MAV_PARAM_TYPE_INT32
_REAL32 = mavlink2.MAV_PARAM_TYPE_REAL32


class FakeAutopilot:
    """Sends heartbeats to `companion_port`, records everything it receives, answers on demand."""

    def __init__(
        self, companion_port: int, *, sysid: int = 1, autopilot: int = 12, vehicle_type: int = 2
    ) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.target = ("127.0.0.1", companion_port)
        self.mav = mavlink2.MAVLink(self, sysid, 1)
        self.parser = mavlink2.MAVLink(None, 0, 0)
        self.autopilot = autopilot
        self.vehicle_type = vehicle_type  # the heartbeat's MAV_TYPE (2 = quadrotor)
        self.base_mode = 1
        self.custom_mode = 0
        self.received: list[mavlink2.MAVLink_message] = []
        self.reply: dict[str, Callable[[Any], None]] = {}  # message type -> run by the reader
        # name -> (value, MAV_PARAM_TYPE_*) once `serve_params` is called; values as numbers.
        self.params: dict[str, tuple[float, int]] = {}
        self.read_only: set[str] = set()  # PARAM_SET on these is answered with the old value
        self.refused_commands: set[int] = set()  # COMMAND_LONGs answered FAILED
        # (uid, flight_sw_version) sent as AUTOPILOT_VERSION on REQUEST_MESSAGE; None: silent.
        self.version: tuple[int, int] | None = None
        self.beating = True  # False: no heartbeats (a slow heartbeat, or a silent vehicle)
        self._stop = threading.Event()
        self._threads = [
            threading.Thread(target=self._beat, daemon=True),
            threading.Thread(target=self._read, daemon=True),
        ]
        for t in self._threads:
            t.start()

    def write(self, data: bytes) -> None:
        self.sock.sendto(data, self.target)

    def of_type(self, mtype: str) -> list[mavlink2.MAVLink_message]:
        return [m for m in list(self.received) if m.get_type() == mtype]

    def wait_for(
        self,
        mtype: str,
        timeout_s: float = 2.0,
        where: Callable[[mavlink2.MAVLink_message], bool] = lambda m: True,
    ) -> mavlink2.MAVLink_message:
        """The latest message of `mtype` (that `where` accepts), waiting up to `timeout_s`."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            found = [m for m in self.of_type(mtype) if where(m)]
            if found:
                return found[-1]
            time.sleep(0.01)
        raise AssertionError(f"no {mtype} received")

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join()
        self.sock.close()

    # -- scripted answers -------------------------------------------------------------------

    def serve_params(self, params: dict[str, float | tuple[float, int]]) -> None:
        """Answer PARAM_REQUEST_READ and PARAM_SET from `params` (a bare value is REAL32).

        Integer parameters go out as PX4 sends them (the int's bytes in the float field) when
        this is a PX4, by value when it is an ArduPilot; an unknown name gets no answer.
        """
        for name, entry in params.items():
            self.params[name] = entry if isinstance(entry, tuple) else (float(entry), _REAL32)
        self.reply["PARAM_REQUEST_READ"] = lambda msg: self._send_param(param_name(msg.param_id))
        self.reply["PARAM_SET"] = self._on_param_set

    def serve_commands(self, modes: Collection[int]) -> None:
        """Answer DO_SET_MODE (COMMAND_LONG or SET_MODE) and arm/disarm as ArduCopter does.

        A mode is accepted only with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and a number in `modes`
        (then the heartbeat reports it), otherwise FAILED; arming sets SAFETY_ARMED.
        """
        self.reply["COMMAND_LONG"] = lambda msg: self._on_command(msg, modes)
        self.reply["SET_MODE"] = lambda msg: self._on_set_mode(msg, modes)

    def _send_param(self, name: str) -> None:
        if name not in self.params:
            return
        value, param_type = self.params[name]
        wire = value
        if self.autopilot == mavlink2.MAV_AUTOPILOT_PX4 and param_type == _INT32:
            wire = struct.unpack("<f", struct.pack("<i", round(value)))[0]
        index = list(self.params).index(name)
        self.mav.param_value_send(name.encode(), wire, param_type, len(self.params), index)

    def _on_param_set(self, msg: mavlink2.MAVLink_message) -> None:
        name = param_name(msg.param_id)
        if name not in self.params:
            return
        param_type = self.params[name][1]
        value = float(msg.param_value)
        if self.autopilot == mavlink2.MAV_AUTOPILOT_PX4 and param_type == _INT32:
            value = float(struct.unpack("<i", struct.pack("<f", msg.param_value))[0])
        if name not in self.read_only:
            self.params[name] = (value, param_type)
        self._send_param(name)

    def _set_mode(self, base_mode: int, custom_mode: int, modes: Collection[int]) -> int:
        if not base_mode & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED or custom_mode not in modes:
            return mavlink2.MAV_RESULT_FAILED
        self.custom_mode = custom_mode
        return mavlink2.MAV_RESULT_ACCEPTED

    def _on_command(self, msg: mavlink2.MAVLink_message, modes: Collection[int]) -> None:
        if msg.command == mavlink2.MAV_CMD_DO_SET_MODE:
            result = self._set_mode(round(msg.param1), round(msg.param2), modes)
        elif msg.command == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
            armed = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
            self.base_mode = (
                self.base_mode | armed if msg.param1 == 1.0 else self.base_mode & ~armed
            )
            result = mavlink2.MAV_RESULT_ACCEPTED
        elif msg.command == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = (
                mavlink2.MAV_RESULT_FAILED
                if msg.command in self.refused_commands
                else mavlink2.MAV_RESULT_ACCEPTED
            )
        else:
            result = mavlink2.MAV_RESULT_UNSUPPORTED
        self.mav.command_ack_send(msg.command, result, 0, 0, msg.get_srcSystem(), 191)

    def _on_set_mode(self, msg: mavlink2.MAVLink_message, modes: Collection[int]) -> None:
        result = self._set_mode(msg.base_mode, msg.custom_mode, modes)
        self.mav.command_ack_send(mavlink2.MAVLINK_MSG_ID_SET_MODE, result, 0, 0, 0, 0)

    # -- threads ----------------------------------------------------------------------------

    def _beat(self) -> None:
        while not self._stop.is_set():
            if self.beating:
                self.mav.heartbeat_send(
                    self.vehicle_type, self.autopilot, self.base_mode, self.custom_mode, 3
                )
            self._stop.wait(0.2)

    def _read(self) -> None:
        while not self._stop.is_set():
            try:
                data, _ = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            except OSError:
                return
            for msg in self.parser.parse_buffer(data) or []:
                self.received.append(msg)
                if self.version is not None and _asks_for_version(msg):
                    uid, sw = self.version
                    self.mav.autopilot_version_send(
                        0, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, uid, [0] * 18
                    )
                handler = self.reply.get(msg.get_type())
                if handler is not None:
                    handler(msg)


def arducopter(
    companion_port: int, params: dict[str, float | tuple[float, int]], *, sysid: int = 1
) -> FakeAutopilot:
    """An ArduCopter quadrotor in STABILIZE: ARDUPILOTMEGA heartbeat, its modes, `params`."""
    ap = FakeAutopilot(companion_port, sysid=sysid, autopilot=mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA)
    ap.base_mode = (
        mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink2.MAV_MODE_FLAG_STABILIZE_ENABLED
    )
    ap.custom_mode = ARDUCOPTER_MODES["STABILIZE"]
    ap.serve_params(params)
    ap.serve_commands(ARDUCOPTER_MODES.values())
    return ap


def param_name(param_id: str | bytes) -> str:
    text = param_id if isinstance(param_id, str) else param_id.decode()
    return text.rstrip("\x00")


def _asks_for_version(msg: mavlink2.MAVLink_message) -> bool:
    return (
        msg.get_type() == "COMMAND_LONG"
        and msg.command == mavlink2.MAV_CMD_REQUEST_MESSAGE
        and round(msg.param1) == mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION
    )


@contextlib.contextmanager
def connected(
    autopilot: str = "px4",
    params: dict[str, float | tuple[float, int]] | None = None,
    **link_options: Any,
) -> Iterator[tuple[MavlinkLink, FakeAutopilot]]:
    """A pymavlink link of `autopilot`'s flavour connected to a scripted PX4 or ArduCopter that
    serves `params`; quick timeouts unless `link_options` say otherwise."""
    port = free_udp_port()
    options: dict[str, Any] = {
        "identity_window_s": 0.15, "command_timeout_s": 0.2, "command_retries": 1,
    }
    link = MavlinkLink(
        f"udpin:127.0.0.1:{port}", sysid=1, autopilot=autopilot,
        **{**options, **link_options},
    )
    if autopilot == "ardupilot":
        ap = arducopter(port, params or {})
    else:
        ap = FakeAutopilot(port, autopilot=mavlink2.MAV_AUTOPILOT_PX4)
        ap.serve_params(params or {})
    try:
        link.connect(timeout_s=3.0)
        yield link, ap
    finally:
        link.close()
        ap.close()

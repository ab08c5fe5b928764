"""A scripted autopilot endpoint on loopback UDP for link unit tests (not the SITL's emulator)."""

from __future__ import annotations

import socket
import threading
import time

from pymavlink.dialects.v20 import common as mavlink2


class FakeAutopilot:
    """Sends heartbeats to `companion_port`, records everything it receives, answers on demand."""

    def __init__(self, companion_port: int, *, sysid: int = 1, autopilot: int = 12) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.target = ("127.0.0.1", companion_port)
        self.mav = mavlink2.MAVLink(self, sysid, 1)
        self.parser = mavlink2.MAVLink(None, 0, 0)
        self.autopilot = autopilot
        self.base_mode = 1
        self.custom_mode = 0
        self.received: list[mavlink2.MAVLink_message] = []
        self.reply: dict[str, object] = {}  # message type -> callable(msg) run by the reader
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

    def wait_for(self, mtype: str, timeout_s: float = 2.0) -> mavlink2.MAVLink_message:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            found = self.of_type(mtype)
            if found:
                return found[-1]
            time.sleep(0.01)
        raise AssertionError(f"no {mtype} received")

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join()
        self.sock.close()

    def _beat(self) -> None:
        while not self._stop.is_set():
            self.mav.heartbeat_send(2, self.autopilot, self.base_mode, self.custom_mode, 3)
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
                handler = self.reply.get(msg.get_type())
                if handler is not None:
                    handler(msg)  # type: ignore[operator]

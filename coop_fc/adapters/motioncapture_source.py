"""Mocap poses through libmotioncapture (the optional `motioncapture` package): Vicon, Qualisys,
VRPN and OptiTrack servers behind one API, for labs whose mocap speaks no NatNet.

What the library (1.1) hands out, and so what this source can say:
- per frame, a name → pose map of the bodies tracked in it: position (m) and quaternion in the
  server's frame. OptiTrack: Motive's axes (Y-up unless streamed Z-up), multicast streaming only
  against the in-repo server; Vicon: Z-up (the library sets the DataStream axis mapping
  forward-left-up); Qualisys: QTM's global frame (Z-up unless calibrated otherwise); VRPN: the
  server's axes. `mocap.up_axis` names the server's up axis and is converted here
  (`mocap_poses.to_enu`), body axes alike (a body defined with x forward comes out FLU).
- no occlusion flag in its Python API: OptiTrack and Vicon leave an untracked body out of the
  frame (a missing sample, not counted: the body's rate falls, and after `RATE_WINDOW_S` without
  a pose it is a missing body); Qualisys lists it with an unset pose, which the pose check
  refuses (counted in `bad_samples`, as is any pose not finite or not a rotation).
- no frame number, frame time or latency: `frame_number` counts the frames this source has
  read (from 1; OptiTrack's wait keeps only the newest datagram, so a slow reader skips frames
  uncounted), `frame_s` is the receive time, `server_latency_*` is None. Two companions' counts
  do not name the same frames, so their logs are not aligned by frame (`log plot`); a server
  restart is not seen (`pose_epoch` stays 0).

The library's wait for a frame has no timeout (it returns once a frame came), so frames are
always read by a receive thread of ours: `receive_on_caller` keeps it and `wait_frame` waits on
the frame it signals. Its connect holds the interpreter and, for OptiTrack and Vicon, waits
without end for a server that does not answer; `start` first checks, within its timeout, that
the server answers at its address.
"""

from __future__ import annotations

import collections
import select
import socket
import struct
import threading
import time
from collections.abc import Mapping, Sequence
from typing import Any, Literal

from coop_fc.adapters.mocap import MocapError, MocapSample
from coop_fc.adapters.mocap_poses import BodyRates, UpAxis, checked_enu_pose
from coop_fc.core.pose_jump import PoseBreak
from coop_fc.core.records import record
from coop_fc.extras import needs

# The system types libmotioncapture 1.1's wheel accepts (its "mock" aside): `motioncapture.connect`
# refuses others ("nokov", "fzmotion", "optitrack_closed_source" are in later sources, not there).
MotioncaptureType = Literal["optitrack", "qualisys", "vicon", "vrpn"]
# Each system's server port when `mocap.motioncapture_port` is not set: NatNet's command port,
# QTM's base port, the Vicon DataStream's and VRPN's.
DEFAULT_PORTS: Mapping[str, int] = {"optitrack": 1510, "qualisys": 22222, "vicon": 801,
                                    "vrpn": 3883}
# NatNet's connect request and the server's answer; the probe's disconnect (no payloads).
_NAT_CONNECT = struct.pack("<HH", 0, 0)
_NAT_SERVERINFO = 1
_NAT_DISCONNECT = struct.pack("<HH", 9, 0)
_STOP_WAIT_S = 0.5  # how long `close` waits for the receive thread's wait to return, s


def library_config(
    system: MotioncaptureType, host: str, port: int, local_ip: str
) -> dict[str, str]:
    """The `motioncapture.connect` settings of `system` at `host`:`port` (OptiTrack joins the
    multicast group on `local_ip`; Vicon and VRPN take the port in the host name)."""
    if system == "optitrack":
        return {"hostname": host, "interface_ip": local_ip, "port_command": str(port)}
    if system == "qualisys":
        return {"hostname": host, "port": str(port)}
    return {"hostname": f"{host}:{port}"}


def probe(system: MotioncaptureType, host: str, port: int, timeout_s: float) -> None:
    """`MocapError` unless the server answers at `host`:`port` within `timeout_s`: a NatNet
    server its connect request (UDP; the probe then disconnects, so a unicast server does not
    stream to it), the others a TCP connection."""
    where = f"{host}:{port}"
    try:
        if system != "optitrack":
            socket.create_connection((host, port), timeout=timeout_s).close()
            return
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            sock.sendto(_NAT_CONNECT, (host, port))
            deadline_s = time.monotonic() + timeout_s
            while (left_s := deadline_s - time.monotonic()) > 0.0:
                if select.select((sock,), (), (), left_s)[0]:
                    reply = sock.recv(65536)
                    if struct.unpack_from("<H", reply)[0] == _NAT_SERVERINFO:
                        sock.sendto(_NAT_DISCONNECT, (host, port))
                        return
    except (OSError, struct.error) as e:
        raise MocapError(f"no {system} server answered at {where} ({e})") from None
    raise MocapError(f"no {system} server answered at {where} within {timeout_s:.1f} s")


class MotioncaptureSource:
    """Latest pose per configured body from libmotioncapture, with a receive-rate estimate."""

    # The library reads the datagrams itself: none is counted here.
    bad_datagrams = 0
    last_bad_datagram = ""

    def __init__(
        self,
        bodies: Sequence[str],
        *,
        system: MotioncaptureType,
        host: str,
        port: int | None = None,
        local_ip: str = "127.0.0.1",
        up_axis: UpAxis = "z",
    ) -> None:
        if not bodies:
            raise ValueError("at least one mocap body must be configured")
        with needs("motioncapture"):
            import motioncapture
        self._library: Any = motioncapture
        self.bodies = tuple(bodies)
        self.system = system
        self.host = host
        self.port = DEFAULT_PORTS[system] if port is None else port
        self.local_ip = local_ip
        self.up_axis = up_axis
        self._mocap: Any = None
        self._lock = threading.Lock()
        self._latest: dict[str, MocapSample] = {}
        self._rates = BodyRates(self.bodies)
        self._streamed: frozenset[str] = frozenset()  # every body of the last frame, ours or not
        self._new_frame = threading.Event()
        self._stop = threading.Event()
        self._reader: threading.Thread | None = None
        self.frames_received = 0
        self.bad_samples = 0  # configured bodies with a pose that is none, and the last reason
        self.last_bad_sample = ""
        self.events: collections.deque[str] = collections.deque(maxlen=32)
        # None ever: a server restart is not seen here (`pose_epoch` stays 0).
        self.pose_breaks: collections.deque[PoseBreak] = collections.deque(maxlen=1)

    def start(self, timeout_s: float) -> None:
        """Connect, read frames and check every configured body is in one within `timeout_s`."""
        probe(self.system, self.host, self.port, timeout_s)
        config = library_config(self.system, self.host, self.port, self.local_ip)
        try:
            self._mocap = self._library.connect(self.system, config)
        except RuntimeError as e:
            raise MocapError(f"libmotioncapture could not connect to the {self.system} server at "
                             f"{self.host}:{self.port}: {e}") from None
        self._reader = threading.Thread(
            target=self._read_loop, name="motioncapture-reader", daemon=True
        )
        self._reader.start()
        deadline_s = time.monotonic() + timeout_s
        while self.missing_bodies() and time.monotonic() < deadline_s:
            self._new_frame.wait(0.05)
        missing = self.missing_bodies()
        if missing:
            with self._lock:
                known = sorted(self._streamed)
            raise MocapError(
                f"mocap bodies not streamed: {', '.join(missing)} (the server streams: "
                f"{', '.join(known) or 'none'}); check the names on the mocap server (a body "
                "not tracked is left out of the frames)"
            )

    def close(self) -> None:
        """Stop reading. The library's wait cannot be interrupted: a thread waiting for a frame
        that does not come is left (a daemon) after `_STOP_WAIT_S`."""
        self._stop.set()
        if self._reader is not None:
            self._reader.join(_STOP_WAIT_S)
            self._reader = None

    def receive_on_caller(self) -> None:
        """Nothing: the library's wait has no timeout, so the receive thread keeps reading and
        `wait_frame` waits on it (one thread hand-off per frame)."""

    def wait_frame(self, timeout_s: float) -> bool:
        """Whether a frame with a configured body arrived since the last call, waiting up to
        `timeout_s` for one (0: none waits)."""
        arrived = self._new_frame.wait(timeout_s)
        self._new_frame.clear()
        return arrived

    def latest(self, body: str) -> MocapSample | None:
        # Lock-free: the receive thread replaces whole immutable samples (an atomic dict store).
        return self._latest.get(body)

    def missing_bodies(self) -> tuple[str, ...]:
        """The configured bodies with no pose over the last `RATE_WINDOW_S` (none streamed yet,
        not tracked, or not named so on the server)."""
        return tuple(b for b, hz in self.rates_hz(time.monotonic()) if hz == 0.0)

    def rates_hz(self, now_s: float) -> tuple[tuple[str, float], ...]:
        """Samples per second received for each body over the last second."""
        with self._lock:
            return self._rates.hz(now_s)

    def _read_loop(self) -> None:
        mocap = self._mocap
        while not self._stop.is_set():
            mocap.waitForNextFrame()  # releases the interpreter while it waits
            self._on_frame(time.monotonic(), mocap.rigidBodies)

    def _on_frame(self, now: float, bodies: Mapping[str, Any]) -> None:
        """One frame's name → library pose map (the receive thread)."""
        self.frames_received += 1
        frame_number = self.frames_received
        samples = []
        for name in self.bodies:
            rb = bodies.get(name)
            if rb is None:
                continue  # not tracked in this frame: a missing sample
            q = rb.rotation
            pose = checked_enu_pose(self, name, frame_number, rb.position,
                                    (q.x, q.y, q.z, q.w), self.up_axis)
            if pose is None:
                continue  # a missing sample too
            position, q_enu = pose
            samples.append(record(MocapSample, {
                "body": name,
                "position_enu_m": position,
                "q_enu_flu": q_enu,
                "frame_number": frame_number,
                "received_s": now,
                "frame_s": now,
                "server_latency_ticks": None,
                "tracking_valid": True,
                "server_latency_s": None,
                "pose_epoch": 0,
            }))
        with self._lock:
            self._streamed = frozenset(bodies)
            stamps = self._rates.stamps
            for sample in samples:
                self._latest[sample.body] = sample
                stamps[sample.body].append(now)
        if samples:
            self._new_frame.set()

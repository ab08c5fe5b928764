"""MAVLink 2 link to one autopilot over UDP, encoded and decoded with pymavlink.

The companion speaks as MAV_TYPE_ONBOARD_CONTROLLER with the vehicle's own system id and the
onboard-computer component id (PX4's onboard-computer-lost check listens for exactly that). URLs
follow pymavlink/MAVSDK: `udpin:HOST:PORT` listens and replies to whoever sent the autopilot
heartbeat (PX4 SITL sends to 14540+i), `udpout:HOST:PORT` sends to a fixed address.

One reader thread decodes incoming frames into a `Telemetry` snapshot; sends happen on the
caller's thread under a lock. Every datagram in and out is handed to `on_raw` for the flight log.

A second thread sends the heartbeat (1 Hz) and TIMESYNC requests (`timesync_rate_hz`); the replies
feed `coop_fc.adapters.timesync`, whose estimate is in the telemetry. Once it has converged, the
forwarded mocap is stamped in the autopilot's clock (before: the companion's monotonic clock). The
autopilot's own TIMESYNC requests are not answered: PX4 would then convert those stamps a second
time (it adds its offset to the companion's clock once its filter converges).

With a signing key (`link.signing_key_file`) every frame out is signed, pymavlink's and the
directly framed alike (`mavlink_frames.FrameEncoder.frame_signed`, one timestamp sequence), and
every frame in must be signed with that key: PX4 and ArduPilot sign all they send once keyed, so
an unsigned frame (but a radio's RADIO_STATUS, `mavlink_signing.UNSIGNED_ALLOWED`) is not our
autopilot's. Both kinds of dropped frames are counted and said (`on_fault`) at the first and
every REPORT_EVERY more, and a connect that hears no heartbeat says which it dropped.
"""

from __future__ import annotations

import collections
import dataclasses
import errno
import math
import socket
import struct
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from coop_fc.adapters import mavlink_signing, timesync
from coop_fc.adapters.attitude_echo import EchoCheck
from coop_fc.adapters.link import (
    ATTITUDE_TYPE_MASK,
    MAV_AUTOPILOT_PX4,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_REQUEST_MESSAGE,
    MAV_COMP_ID_AUTOPILOT1,
    MAV_COMP_ID_ONBOARD_COMPUTER,
    MAV_MODE_FLAG_SAFETY_ARMED,
    MAV_RESULT_ACCEPTED,
    MAVLINK_MSG_ID_AUTOPILOT_VERSION,
    AutopilotIdentity,
    CommandResult,
    LinkError,
    Telemetry,
    battery_remaining_pct,
    report_due,
)
from coop_fc.adapters.mavlink_frames import FrameEncoder
from coop_fc.adapters.receive_thread import ReceiveThread
from coop_fc.addresses import check_host, split_host_port
from coop_fc.core import frames, quat
from coop_fc.core.checks import KeyedValueError
from coop_fc.core.quat import Quat
from coop_fc.core.vec import Vec3

RawSink = Callable[[str, float, bytes], None]  # (direction "in"/"out", monotonic s, datagram)
TextSink = Callable[[str], None]

_NON_VEHICLE_TYPES = {
    mavlink2.MAV_TYPE_GCS,
    mavlink2.MAV_TYPE_ONBOARD_CONTROLLER,
    mavlink2.MAV_TYPE_GIMBAL,
    mavlink2.MAV_TYPE_ADSB,
    mavlink2.MAV_TYPE_CAMERA,
}
_INT_PARAM_TYPES = {
    mavlink2.MAV_PARAM_TYPE_UINT8,
    mavlink2.MAV_PARAM_TYPE_INT8,
    mavlink2.MAV_PARAM_TYPE_UINT16,
    mavlink2.MAV_PARAM_TYPE_INT16,
    mavlink2.MAV_PARAM_TYPE_UINT32,
    mavlink2.MAV_PARAM_TYPE_INT32,
}
_NAN_COVARIANCE = [math.nan] + [0.0] * 20  # "covariance unknown" (first element NaN)
_HEARTBEAT_PERIOD_S = 1.0
_READER_WAIT_S = 0.1  # the receive thread's wait per recv: how soon it sees a stop
_TIMESYNC_PENDING = 16  # requests whose reply is still matched (older ones are late anyway)


class _TimesyncLayout:
    """TIMESYNC with its MAVLink 2 extension fields (target_system, target_component), which this
    pymavlink dialect predates; extension fields leave CRC_EXTRA unchanged."""

    id = mavlink2.MAVLINK_MSG_ID_TIMESYNC
    crc_extra = mavlink2.MAVLink_timesync_message.crc_extra
    unpacker = struct.Struct("<qqBB")  # tc1, ts1, target_system, target_component


@dataclasses.dataclass(frozen=True)
class UdpUrl:
    """A parsed `udpin:`/`udpout:` URL."""

    listen: bool
    host: str
    port: int

    @staticmethod
    def parse(url: str) -> UdpUrl:
        """`udpin:HOST:PORT` → UdpUrl; a KeyedValueError at key `url` (the [link] key it is
        read from) says what is wrong with it."""
        form = "udpin:HOST:PORT or udpout:HOST:PORT"
        scheme, _, rest = url.partition(":")
        if scheme not in ("udpin", "udpout"):
            raise KeyedValueError("url", f"must be {form}, got {url!r}")
        host, port = split_host_port("url", rest, form=form, given=url)
        try:
            check_host("url", host)
        except KeyedValueError as e:
            raise KeyedValueError("url", f"the host {e.reason}") from None
        return UdpUrl(scheme == "udpin", host, port)


class _Sender:
    """File-like sink pymavlink's encoder writes packed frames into."""

    def __init__(self, link: MavlinkLink) -> None:
        self._link = link

    def write(self, data: bytes) -> None:
        self._link._write(data)


class MavlinkLink:
    """The pymavlink backend of `coop_fc.adapters.link.AutopilotLink`.

    Parameters
    ----------
    url : `udpin:HOST:PORT` or `udpout:HOST:PORT`.
    sysid : the vehicle's system id; the companion uses it too, and refuses any other autopilot.
    autopilot : "px4" or "ardupilot": selects the mocap message and parameter encoding.
    mocap_message : "vision_position_estimate" or "odometry" (PX4); ArduPilot always ODOMETRY in
        LOCAL_FRD / BODY_FRD, the only frames it accepts.
    commanding_mode : custom_mode in which ATTITUDE_TARGET echoes must match what was sent.
    timesync_rate_hz : TIMESYNC requests per second (0 = none: mocap keeps the companion's clock).
    timesync_params : the offset filter's settings (None: the defaults, after PX4's).
    signing_key : the 32-byte MAVLink 2 signing key (None: frames go unsigned, and any are read).
    on_fault : told, on the reading thread, of the frames dropped for their signature.
    """

    def __init__(
        self,
        url: str,
        *,
        sysid: int,
        autopilot: str = "px4",
        mocap_message: str = "vision_position_estimate",
        commanding_mode: int = 0,
        command_timeout_s: float = 0.5,
        command_retries: int = 3,
        identity_window_s: float = 1.5,
        heartbeat_timeout_s: float = 3.0,
        on_raw: RawSink | None = None,
        on_statustext: TextSink | None = None,
        timesync_rate_hz: float = 2.0,
        timesync_params: timesync.TimesyncParams | None = None,
        signing_key: bytes | None = None,
        on_fault: TextSink | None = None,
    ) -> None:
        if not (timesync_rate_hz == 0.0 or 0.1 <= timesync_rate_hz <= 50.0):
            raise ValueError(f"timesync_rate_hz must be 0 (off) or 0.1..50, got {timesync_rate_hz}")
        if autopilot not in ("px4", "ardupilot"):
            raise ValueError(f"autopilot must be 'px4' or 'ardupilot', got {autopilot!r}")
        if mocap_message not in ("vision_position_estimate", "odometry"):
            raise ValueError(f"unknown mocap_message {mocap_message!r}")
        self.url = UdpUrl.parse(url)
        self.sysid = sysid
        self.autopilot = autopilot
        self.mocap_message = "odometry" if autopilot == "ardupilot" else mocap_message
        self.commanding_mode = commanding_mode
        self.command_timeout_s = command_timeout_s
        self.command_retries = command_retries
        self.identity_window_s = identity_window_s
        self.heartbeat_timeout_s = heartbeat_timeout_s
        self._on_raw = on_raw
        self._on_statustext = on_statustext
        self._on_fault = on_fault
        self._tx = mavlink2.MAVLink(_Sender(self), sysid, MAV_COMP_ID_ONBOARD_COMPUTER)
        self._rx = mavlink2.MAVLink(None, 0, 0)
        self._rx.robust_parsing = True
        self._signing = signing_key is not None
        signing = None
        if signing_key is not None:
            mavlink_signing.set_up(self._tx, signing_key, sign_outgoing=True)
            mavlink_signing.set_up(self._rx, signing_key, sign_outgoing=False)
            signing = self._tx.signing
        # Frames dropped for their signature (the reading thread), and the counts last said.
        self.dropped_unsigned = self.dropped_bad_signature = 0
        self._said_unsigned = self._said_bad_signature = 0
        # The per-tick messages are framed directly (same bytes, a fraction of the cost).
        encoders = [
            FrameEncoder(layout, sysid, MAV_COMP_ID_ONBOARD_COMPUTER, signing)
            for layout in (
                mavlink2.MAVLink_set_attitude_target_message,
                mavlink2.MAVLink_vision_position_estimate_message,
                mavlink2.MAVLink_odometry_message,
                _TimesyncLayout,
            )
        ]
        self._attitude_frame, self._vision_frame, self._odometry_frame, self._timesync_frame = (
            e.frame if signing is None else e.frame_signed for e in encoders
        )
        self.timesync_rate_hz = timesync_rate_hz
        self._timesync_params = timesync_params or timesync.TimesyncParams()
        self._timesync = timesync.TimesyncState()  # the reading thread only
        self._timesync_pending: collections.deque[int] = collections.deque(
            maxlen=_TIMESYNC_PENDING
        )
        # remote − local (ns) once converged, else None: read whole by the sending thread.
        self._clock_offset_ns: int | None = None
        self._sock: socket.socket | None = None
        self._peer: tuple[str, int] | None = None
        self._send_lock = threading.Lock()
        self._state_lock = threading.Condition()
        self._telemetry = Telemetry()
        self._heartbeat_sources: dict[int, set[str]] = collections.defaultdict(set)
        self._vehicle_heartbeat: object | None = None
        self._version: object | None = None  # the autopilot's AUTOPILOT_VERSION
        self._acks: dict[int, tuple[int, int]] = {}  # command -> (result, sequence)
        self._ack_seq = 0
        self._params: dict[str, tuple[float, int]] = {}
        self._signed_seen = False  # our autopilot's frames carry a MAVLink 2 signature
        self._echo = EchoCheck()
        self._texts: collections.deque[str] = collections.deque(maxlen=20)
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        # Not running: read by `read_waiting` callers.
        self._reader = ReceiveThread("mavlink-rx", self._read_loop)
        self._t0 = time.monotonic()

    # -- lifecycle ---------------------------------------------------------------------------

    def connect(self, timeout_s: float) -> AutopilotIdentity:
        """Open the socket, heartbeat, wait for the autopilot, check its identity.

        Raises LinkError naming the reason: no heartbeat within `timeout_s`, a heartbeat from
        another system id, or the same system id answering from two addresses.
        """
        self._open_socket()
        deadline = time.monotonic() + timeout_s
        with self._state_lock:
            while self._vehicle_heartbeat is None:
                remaining = deadline - time.monotonic()
                if remaining <= 0.0:
                    seen = self._describe_sources()
                    raise LinkError(
                        f"no autopilot heartbeat with system id {self.sysid} on {self._url_text()}"
                        f" within {timeout_s:.1f} s{seen}{self._dropped_hint()}"
                    )
                self._state_lock.wait(min(remaining, 0.1))
        time.sleep(self.identity_window_s)
        with self._state_lock:
            msg = self._vehicle_heartbeat
            addresses = sorted(self._heartbeat_sources.get(self.sysid, set()))
            others = sorted(s for s in self._heartbeat_sources if s != self.sysid)
        if len(addresses) > 1:
            raise LinkError(_duplicate_text(self.sysid, addresses))
        if others:
            raise LinkError(
                f"autopilots with system ids {others} also answer on {self._url_text()}; "
                f"expected only system id {self.sysid}"
            )
        assert msg is not None
        version = self._request_version()
        return AutopilotIdentity(
            sysid=self.sysid,
            compid=MAV_COMP_ID_AUTOPILOT1,
            autopilot=int(msg.autopilot),  # type: ignore[attr-defined]
            vehicle_type=int(msg.type),  # type: ignore[attr-defined]
            address=addresses[0],
            uid=None if version is None else int(version.uid),  # type: ignore[attr-defined]
            flight_sw_version=(
                None if version is None else int(version.flight_sw_version)  # type: ignore[attr-defined]
            ),
        )

    def _request_version(self) -> object | None:
        """AUTOPILOT_VERSION by REQUEST_MESSAGE, asked twice, `command_timeout_s` each; None
        when it does not come (older firmware: the identity is then heartbeat-only)."""
        for confirmation in range(2):
            self._send(self._tx.command_long_encode(
                self.sysid, MAV_COMP_ID_AUTOPILOT1, MAV_CMD_REQUEST_MESSAGE, confirmation,
                float(MAVLINK_MSG_ID_AUTOPILOT_VERSION), 0, 0, 0, 0, 0, 0,
            ))
            with self._state_lock:
                if self._state_lock.wait_for(lambda: self._version is not None,
                                             self.command_timeout_s):
                    return self._version
        return None

    def close(self) -> None:
        self._stop.set()
        self._reader.stop()
        for t in self._threads:
            t.join(timeout=1.0)
        self._threads.clear()
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self) -> MavlinkLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- state -------------------------------------------------------------------------------

    def telemetry(self) -> Telemetry:
        # The snapshot is immutable and replaced whole by the reader thread: no lock, no copy.
        return self._telemetry

    def time_boot_ms(self) -> int:
        return int((time.monotonic() - self._t0) * 1000.0)

    # -- sending -----------------------------------------------------------------------------

    def end_setpoints(self) -> None:
        """Nothing to do: the stream is the companion's own sends, and it has stopped."""

    def send_attitude_target(self, q_enu_flu: Quat, thrust: float, time_boot_ms: int) -> None:
        """SET_ATTITUDE_TARGET: q NED←FRD (w, x, y, z), collective thrust 0..1, type_mask 7."""
        w, x, y, z = q_enu_flu
        # A sum of squares is finite exactly when every component is (NaN and inf propagate).
        norm_sq = w * w + x * x + y * y + z * z
        if not (math.isfinite(norm_sq) and abs(math.sqrt(norm_sq) - 1.0) < 1e-3):
            raise ValueError(f"refusing to send a non-unit or non-finite attitude {q_enu_flu!r}")
        if not (math.isfinite(thrust) and 0.0 <= thrust <= 1.0):
            raise ValueError(f"refusing to send thrust {thrust!r} outside 0..1")
        q_ned_frd = frames.q_enu_flu_to_ned_frd(q_enu_flu)
        self._echo.sent(q_ned_frd, thrust)
        self._send_framed(
            self._attitude_frame, time_boot_ms & 0xFFFFFFFF, *q_ned_frd, 0.0, 0.0, 0.0, thrust,
            self.sysid, MAV_COMP_ID_AUTOPILOT1, ATTITUDE_TYPE_MASK,
        )

    def send_mocap(
        self, position_enu_m: Vec3, q_enu_flu: Quat, velocity_enu_mps: Vec3 | None, time_usec: int,
        reset_counter: int,
    ) -> None:
        """Forward a mocap pose as the autopilot's estimator fuses it (vision-typed, NED/FRD).

        `time_usec` is the sample's time on the companion's monotonic clock (µs); once TIMESYNC
        has converged it goes on the wire in the autopilot's clock (µs since its boot).
        `velocity_enu_mps` None (no estimate yet, e.g. after a mocap gap): the pose without
        velocity (PX4), or nothing for this sample (ArduPilot).
        """
        # Without an estimate, send neither a zero velocity (a false measurement of a moving
        # vehicle) nor NaN (neither autopilot is documented to read NaN ODOMETRY velocity as
        # unknown). ArduPilot turns ODOMETRY's velocity into a vision
        # speed, and how it reads VISION_POSITION_ESTIMATE's frame against ODOMETRY's LOCAL_FRD
        # is not documented: skipping one sample assumes nothing. PX4 takes
        # VISION_POSITION_ESTIMATE into the same estimator input, in NED, as vision ODOMETRY in
        # LOCAL_NED (§5): the pose goes on.
        if velocity_enu_mps is None and self.autopilot == "ardupilot":
            return
        offset_ns = self._clock_offset_ns
        if offset_ns is not None:
            remote_usec = time_usec + offset_ns // 1000
            if remote_usec >= 0:  # a sample from before the autopilot's boot keeps its stamp
                time_usec = remote_usec
        p_ned = frames.enu_to_ned(position_enu_m)
        q_ned_frd = frames.q_enu_flu_to_ned_frd(q_enu_flu)
        if self.mocap_message == "vision_position_estimate" or velocity_enu_mps is None:
            roll, pitch, yaw = quat.to_euler_zyx(q_ned_frd)
            self._send_framed(
                self._vision_frame, time_usec, p_ned[0], p_ned[1], p_ned[2], roll, pitch, yaw,
                *_NAN_COVARIANCE, reset_counter,
            )
            return
        # Velocity in the body FRD frame (child frame BODY_FRD).
        v_body_frd = frames.flu_to_frd(quat.rotate(quat.conj(q_enu_flu), velocity_enu_mps))
        frame_id = (
            mavlink2.MAV_FRAME_LOCAL_FRD
            if self.autopilot == "ardupilot"
            else mavlink2.MAV_FRAME_LOCAL_NED
        )
        self._send_framed(
            self._odometry_frame, time_usec, p_ned[0], p_ned[1], p_ned[2], *q_ned_frd,
            v_body_frd[0], v_body_frd[1], v_body_frd[2], math.nan, math.nan, math.nan,
            *_NAN_COVARIANCE, *_NAN_COVARIANCE, frame_id, mavlink2.MAV_FRAME_BODY_FRD,
            reset_counter, mavlink2.MAV_ESTIMATOR_TYPE_VISION, 0,
        )

    def send_heartbeat(self) -> None:
        msg = self._tx.heartbeat_encode(
            mavlink2.MAV_TYPE_ONBOARD_CONTROLLER,
            mavlink2.MAV_AUTOPILOT_INVALID,
            0,
            0,
            mavlink2.MAV_STATE_ACTIVE,
        )
        self._send(msg)

    def send_timesync_request(self) -> None:
        """TIMESYNC request: tc1 = 0, ts1 = our monotonic ns, addressed to the autopilot."""
        with self._send_lock:
            seq = self._next_seq()
            ts1 = time.monotonic_ns()
            self._timesync_pending.append(ts1)
            self._write(self._timesync_frame(seq, 0, ts1, self.sysid, MAV_COMP_ID_AUTOPILOT1))

    def command(self, command: int, params: Sequence[float]) -> CommandResult:
        """COMMAND_LONG to the autopilot; waits for its ACK, retrying with rising confirmation."""
        if len(params) > 7:
            raise ValueError("COMMAND_LONG takes at most 7 parameters")
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        for attempt in range(self.command_retries + 1):
            with self._state_lock:
                seq_before = self._ack_seq
            msg = self._tx.command_long_encode(
                self.sysid, MAV_COMP_ID_AUTOPILOT1, command, attempt, *p
            )
            self._send(msg)
            deadline = time.monotonic() + self.command_timeout_s
            with self._state_lock:
                while True:
                    ack = self._acks.get(command)
                    if ack is not None and ack[1] > seq_before:
                        if ack[0] == mavlink2.MAV_RESULT_IN_PROGRESS:
                            deadline = time.monotonic() + self.command_timeout_s
                            seq_before = ack[1]
                        else:
                            self._note_arming(command, ack[0], p[0])
                            return CommandResult(command, ack[0], attempt + 1)
                    remaining = deadline - time.monotonic()
                    if remaining <= 0.0:
                        break
                    self._state_lock.wait(remaining)
        return CommandResult(command, None, self.command_retries + 1)

    def _note_arming(self, command: int, result: int, param1: float) -> None:
        """An accepted arm/disarm is the armed state now (caller holds the lock): PX4's 1 Hz
        heartbeat says so up to a second later, and until then the disarmed vehicle's
        ATTITUDE_TARGET echo would count as a setpoint mismatch."""
        if command == MAV_CMD_COMPONENT_ARM_DISARM and result == MAV_RESULT_ACCEPTED:
            self._telemetry = dataclasses.replace(self._telemetry, armed=param1 == 1.0)

    def read_param(self, name: str) -> float:
        """PARAM_REQUEST_READ → the PARAM_VALUE's value (integers decoded per autopilot)."""
        if len(name) > 16:
            raise ValueError(f"parameter name {name!r} longer than 16 characters")
        for _ in range(self.command_retries + 1):
            with self._state_lock:
                self._params.pop(name, None)
            msg = self._tx.param_request_read_encode(
                self.sysid, MAV_COMP_ID_AUTOPILOT1, name.encode("ascii"), -1
            )
            self._send(msg)
            with self._state_lock:
                if self._state_lock.wait_for(lambda: name in self._params, self.command_timeout_s):
                    value, param_type = self._params[name]
                    return self._decode_param(value, param_type)
        raise LinkError(
            f"autopilot did not answer a read of parameter {name}{self._unanswered_hint()}"
        )

    def unanswered_cause(self) -> str:
        """Why an autopilot that signs its frames may not answer: ours go unsigned."""
        if not self._signed_seen or self._signing:
            return ""
        return (
            "its frames are signed, MAVLink 2 signing, and the companion's are not: a link "
            "with signing enforced drops them; set link.signing_key_file to the autopilot's key"
        )

    def _unanswered_hint(self) -> str:
        """`unanswered_cause` as a parenthesis after a message, or nothing."""
        cause = self.unanswered_cause()
        return f" ({cause})" if cause else ""

    def _dropped_hint(self) -> str:
        """What the frames dropped for their signature say of the autopilot's key."""
        hints = []
        if self.dropped_bad_signature:
            hints.append(
                f"{self.dropped_bad_signature} frames with a bad MAVLink 2 signature dropped: "
                "the autopilot signs with another key than link.signing_key_file's"
            )
        if self.dropped_unsigned:
            hints.append(
                f"{self.dropped_unsigned} unsigned frames dropped: the autopilot does not sign; "
                "give it link.signing_key_file's key (SETUP_SIGNING, MAVProxy's signing setup) "
                "or leave the setting out"
            )
        return "".join(f" ({h})" for h in hints)

    def _count_dropped(self, msg: Any) -> None:
        """A frame pymavlink dropped for its signature, counted and said at the first and every
        REPORT_EVERY more (the reading thread)."""
        if mavlink_signing.rejected_unsigned(msg):
            self.dropped_unsigned = count = self.dropped_unsigned + 1
            if not report_due(count, self._said_unsigned):
                return
            self._said_unsigned = count
            text = (
                f"unsigned MAVLink frames dropped ({count} so far): the link signs "
                "(link.signing_key_file) and a keyed autopilot signs all it sends, so these are "
                "not its frames, or it has no key"
            )
        else:
            self.dropped_bad_signature = count = self.dropped_bad_signature + 1
            if not report_due(count, self._said_bad_signature):
                return
            self._said_bad_signature = count
            text = (
                f"MAVLink frames with a bad signature dropped ({count} so far): signed with "
                "another key than link.signing_key_file's, or replayed"
            )
        if self._on_fault is not None:
            self._on_fault(text)

    def set_param(self, name: str, value: float) -> float:
        """PARAM_SET with the parameter's own type; returns the value the autopilot echoes."""
        self.read_param(name)
        with self._state_lock:
            param_type = self._params[name][1]
        wire = float(value)
        if param_type in _INT_PARAM_TYPES and self.autopilot == "px4":
            wire = struct.unpack("<f", struct.pack("<i", round(value)))[0]
        for _ in range(self.command_retries + 1):
            with self._state_lock:
                self._params.pop(name, None)
            msg = self._tx.param_set_encode(
                self.sysid, MAV_COMP_ID_AUTOPILOT1, name.encode("ascii"), wire, param_type
            )
            self._send(msg)
            with self._state_lock:
                if self._state_lock.wait_for(lambda: name in self._params, self.command_timeout_s):
                    echoed, echoed_type = self._params[name]
                    return self._decode_param(echoed, echoed_type)
        raise LinkError(
            f"autopilot did not acknowledge setting parameter {name}{self._unanswered_hint()}"
        )

    # -- internals ---------------------------------------------------------------------------

    def _decode_param(self, value: float, param_type: int) -> float:
        if param_type in _INT_PARAM_TYPES and self.autopilot == "px4":
            # PX4 sends integer parameters byte-wise in the float field (PARAM_ENCODE_BYTEWISE).
            return float(struct.unpack("<i", struct.pack("<f", value))[0])
        return float(value)

    def _url_text(self) -> str:
        kind = "udpin" if self.url.listen else "udpout"
        return f"{kind}:{self.url.host}:{self.url.port}"

    def _describe_sources(self) -> str:
        if not self._heartbeat_sources:
            return " (no vehicle heartbeat at all)"
        seen = ", ".join(
            f"sysid {s} from {', '.join(sorted(a))}" for s, a in self._heartbeat_sources.items()
        )
        return f" (seen: {seen})"

    def _open_socket(self) -> None:
        if self._sock is not None:
            raise LinkError("link already connected")
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            if self.url.listen:
                # No SO_REUSEADDR: with it a second listener binds the same port without an
                # error and takes the autopilot's datagrams from the first, mid-flight.
                sock.bind((self.url.host, self.url.port))
            else:
                sock.bind(("0.0.0.0", 0))
                # As the replies' source reads: what the impostor check compares with.
                self._peer = (socket.gethostbyname(self.url.host), self.url.port)
        except OSError as e:
            sock.close()
            hint = (" (another companion or MAVLink program already listens there)"
                    if e.errno == errno.EADDRINUSE else "")
            raise LinkError(f"cannot open {self._url_text()}: {e}{hint}") from None
        self._sock = sock
        self._stop.clear()
        t = threading.Thread(target=self._heartbeat_loop, name="mavlink-hb", daemon=True)
        t.start()
        self._threads.append(t)
        self.receive_on_thread()

    def receive_on_thread(self) -> None:
        """Read the autopilot's messages on a receive thread of the link's own (after `connect`,
        the default; again after `receive_on_caller`)."""
        if self._reader.running:
            return
        if self._sock is None:
            raise LinkError("link is closed")
        self._sock.settimeout(_READER_WAIT_S)
        self._reader.start()

    def receive_on_caller(self) -> None:
        """Stop the receive thread: from now on messages are read only in `read_waiting`, on the
        calling thread (a loop that polls its sockets the whole period: no other thread then
        takes the interpreter from it when a message arrives). The caller must call
        `read_waiting` often: telemetry, ACKs (`command` from other threads waits for them) and
        TIMESYNC replies are handled there."""
        self._reader.stop()
        if self._sock is not None:
            self._sock.setblocking(False)

    def read_waiting(self) -> None:
        """Read and handle every datagram waiting on the socket, without blocking (after
        `receive_on_caller`)."""
        sock = self._sock
        if sock is None or self._reader.running:
            return  # closed, or the receive thread reads
        while True:
            try:
                data, addr = sock.recvfrom(65535)
            except OSError:
                # Nothing waiting, or an ICMP error of an earlier send: read again next call
                # (a link that stays silent shows as a stale heartbeat).
                return
            self._take(data, addr)

    def _send(self, msg: mavlink2.MAVLink_message) -> None:
        with self._send_lock:
            self._tx.send(msg)

    def _send_framed(self, frame: Callable[..., bytes], *fields: Any) -> None:
        """A `FrameEncoder` frame of `fields`, numbered in the link's sequence."""
        with self._send_lock:
            self._write(frame(self._next_seq(), *fields))

    def _next_seq(self) -> int:
        """The frame sequence number, shared with pymavlink's encoder (caller holds the send
        lock)."""
        tx = self._tx
        seq: int = tx.seq  # pymavlink is untyped; its encoder's sequence is an int
        tx.seq = (seq + 1) & 0xFF
        return seq

    def _write(self, data: bytes) -> None:
        sock, peer = self._sock, self._peer
        if sock is None:
            raise LinkError("link is closed")
        if peer is None:
            return  # udpin before the autopilot's first heartbeat: nobody to talk to yet
        sent_s = time.monotonic()  # handed to the socket: the tx stamp in the log
        try:
            sock.sendto(data, peer)
        except OSError:
            # Peer unreachable (ICMP), or, with the socket non-blocking (`receive_on_caller`), its
            # send buffer full: the loss shows as a missing heartbeat.
            return
        if self._on_raw is not None:
            self._on_raw("out", sent_s, data)

    def _heartbeat_loop(self) -> None:
        """Heartbeat at 1 Hz and TIMESYNC requests at `timesync_rate_hz`, on one thread."""
        timesync_period_s = 1.0 / self.timesync_rate_hz if self.timesync_rate_hz else math.inf
        next_heartbeat_s = next_timesync_s = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            try:
                if now >= next_heartbeat_s:
                    self.send_heartbeat()
                    next_heartbeat_s = max(next_heartbeat_s + _HEARTBEAT_PERIOD_S, now)
                if now >= next_timesync_s:
                    self.send_timesync_request()
                    next_timesync_s = max(next_timesync_s + timesync_period_s, now)
            except LinkError:
                return
            self._stop.wait(max(0.0, min(next_heartbeat_s, next_timesync_s) - time.monotonic()))

    def _read_loop(self) -> None:
        """The receive thread (see `receive_on_thread`)."""
        reader = self._reader
        while not reader.stopping:
            sock = self._sock
            if sock is None:
                return
            try:
                data, addr = sock.recvfrom(65535)
            except (TimeoutError, BlockingIOError):
                continue
            except OSError:
                if reader.stopping:
                    return
                continue
            self._take(data, addr)

    def _take(self, data: bytes, addr: tuple[str, int]) -> None:
        """One datagram from the autopilot, on the reading thread: logged raw, parsed, handled."""
        now = time.monotonic()
        if self._on_raw is not None:
            self._on_raw("in", now, data)
        for msg in self._rx.parse_buffer(data) or []:
            self._handle(msg, f"{addr[0]}:{addr[1]}", addr, now)

    def _handle(self, msg: mavlink2.MAVLink_message, source: str, addr: object, now: float) -> None:
        mtype = msg.get_type()
        src_sys = msg.get_srcSystem()
        src_comp = msg.get_srcComponent()
        # Once the link has its autopilot, another address with our id is an impostor: its
        # heartbeat raises the duplicate below, nothing of it is read as ours.
        ours = src_sys == self.sysid and (self._peer is None or addr == self._peer)
        if ours and msg.get_header().incompat_flags & mavlink2.MAVLINK_IFLAG_SIGNED:
            self._signed_seen = True
        if mtype == "HEARTBEAT":
            if msg.type in _NON_VEHICLE_TYPES or msg.autopilot == mavlink2.MAV_AUTOPILOT_INVALID:
                return
            with self._state_lock:
                sources = self._heartbeat_sources[src_sys]
                if source not in sources:
                    sources.add(source)
                    if src_sys == self.sysid and len(sources) > 1:
                        conflict = _duplicate_text(self.sysid, sorted(sources))
                        self._telemetry = dataclasses.replace(
                            self._telemetry, identity_conflict=conflict
                        )
                if not ours or src_comp != MAV_COMP_ID_AUTOPILOT1:
                    self._state_lock.notify_all()
                    return
                if self._peer is None and self.url.listen:
                    self._peer = addr  # type: ignore[assignment]
                self._vehicle_heartbeat = msg
                self._telemetry = dataclasses.replace(
                    self._telemetry,
                    heartbeat_s=now,
                    armed=bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED),
                    custom_mode=int(msg.custom_mode),
                    system_status=int(msg.system_status),
                )
                self._state_lock.notify_all()
            return
        if not ours:
            if mtype == "BAD_DATA" and self._signing and msg.reason == "Invalid signature":
                self._count_dropped(msg)
            return
        if src_comp != MAV_COMP_ID_AUTOPILOT1 and mtype != "STATUSTEXT":
            return  # another component of the vehicle (a camera, a second companion's program)
        with self._state_lock:
            if mtype == "LOCAL_POSITION_NED":
                self._telemetry = dataclasses.replace(
                    self._telemetry,
                    local_position_s=now,
                    position_enu_m=frames.ned_to_enu((msg.x, msg.y, msg.z)),
                    velocity_enu_mps=frames.ned_to_enu((msg.vx, msg.vy, msg.vz)),
                )
            elif mtype == "ATTITUDE_QUATERNION":
                self._telemetry = dataclasses.replace(
                    self._telemetry,
                    attitude_s=now,
                    attitude_q_enu_flu=frames.q_ned_frd_to_enu_flu(
                        (float(msg.q1), float(msg.q2), float(msg.q3), float(msg.q4))
                    ),
                )
            elif mtype == "EXTENDED_SYS_STATE":
                self._telemetry = dataclasses.replace(
                    self._telemetry, landed_state=int(msg.landed_state)
                )
            elif mtype == "SYS_STATUS":
                self._telemetry = dataclasses.replace(
                    self._telemetry,
                    battery_remaining_pct=battery_remaining_pct(int(msg.battery_remaining)),
                )
            elif mtype == "ATTITUDE_TARGET":
                q_ned_frd: Quat = (
                    float(msg.q[0]), float(msg.q[1]), float(msg.q[2]), float(msg.q[3])
                )
                self._telemetry = self._echo.fold(
                    self._telemetry, q_ned_frd, float(msg.thrust), self.commanding_mode, now
                )
            elif mtype == "TIMESYNC":
                self._handle_timesync(msg, now)
            elif mtype == "COMMAND_ACK":
                # Ours, not the ACK of another program on our system id (MAVROS, a GCS tool).
                if msg.target_system in (0, self.sysid) and msg.target_component in (
                    0, MAV_COMP_ID_ONBOARD_COMPUTER
                ):
                    self._ack_seq += 1
                    self._acks[int(msg.command)] = (int(msg.result), self._ack_seq)
                    self._state_lock.notify_all()
            elif mtype == "AUTOPILOT_VERSION":
                self._version = msg
                self._state_lock.notify_all()
            elif mtype == "PARAM_VALUE":
                name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
                self._params[name.rstrip("\x00")] = (float(msg.param_value), int(msg.param_type))
                self._state_lock.notify_all()
            elif mtype == "STATUSTEXT":
                text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
                text = text.rstrip("\x00")
                self._texts.append(text)
                self._telemetry = dataclasses.replace(
                    self._telemetry, statustexts=tuple(self._texts)
                )
                if self._on_statustext is not None:
                    self._on_statustext(text)

    def _handle_timesync(self, msg: mavlink2.MAVLink_message, now: float) -> None:
        """A reply to one of our requests feeds the offset filter (caller holds the lock)."""
        tc1, ts1 = int(msg.tc1), int(msg.ts1)
        if tc1 == 0 or ts1 not in self._timesync_pending:
            return  # the autopilot's own request (not answered, see above), or not ours
        self._timesync_pending.remove(ts1)
        state, _verdict = timesync.update(
            self._timesync, ts1, tc1, round(now * 1e9), self._timesync_params
        )
        self._timesync = state
        self._clock_offset_ns = state.offset_ns if state.converged else None
        self._telemetry = dataclasses.replace(
            self._telemetry,
            timesync_offset_ns=state.offset_ns,
            timesync_rtt_ns=state.rtt_ns,
            timesync_converged=state.converged,
        )


def _duplicate_text(sysid: int, addresses: list[str]) -> str:
    return (
        f"duplicate system id {sysid}: autopilot heartbeats from {' and '.join(addresses)}; "
        "give every vehicle its own MAV_SYS_ID"
    )


def autopilot_name(autopilot: int) -> str:
    return {MAV_AUTOPILOT_PX4: "PX4", 3: "ArduPilot"}.get(autopilot, f"autopilot type {autopilot}")

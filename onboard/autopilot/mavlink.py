"""The MAVLink adapter: an :class:`~uavcov.onboard.autopilot.base.Autopilot` over pymavlink.

The link and the protocol every autopilot speaks alike; what an autopilot does its own way
is a :class:`~.dialect.Dialect` (:mod:`.ardupilot`, :mod:`.px4`), chosen from the first
HEARTBEAT's ``autopilot`` field (``MAV_AUTOPILOT_PX4`` 12: PX4; anything else: ArduPilot),
never from a user flag. Mission numbering is the port's (``items[i]`` at seq ``i + 1``):
the dialect's ``home_items`` says where the items stand on the wire, and the adapter
translates MISSION_CURRENT, MISSION_ITEM_REACHED, MISSION_SET_CURRENT and downloads.
It speaks standard MAVLink 2 common messages:

* **Connection URLs**: ``udp:HOST:PORT`` sends to a vehicle listening there (pymavlink
  ``udpout:``), ``udpin:HOST:PORT`` listens for a vehicle that sends to us (ArduPilot
  SITL's ``--out``), ``tcp:HOST:PORT`` connects, ``serial:/dev/ttyUSB0:57600`` or a bare
  device path opens a serial port.
* **Mission upload** (``MISSION_COUNT`` -> the vehicle asks with ``MISSION_REQUEST`` or
  ``MISSION_REQUEST_INT``, possibly twice for one seq -> ``MISSION_ITEM_INT`` -> the
  vehicle's ``MISSION_ACK``): the dialect's items (ArduPilot: a home placeholder at seq 0;
  PX4: none, the items from seq 0); ``MISSION_COUNT`` is resent when the vehicle stays
  silent; a NACK names its ``MAV_MISSION_RESULT``. The upload is then read back and
  compared, since uploads are not atomic.
* **A booting vehicle** (:mod:`.readiness`): an upload waits while the HEARTBEAT says
  ``MAV_STATE_UNINIT`` / ``_BOOT`` / ``_CALIBRATING``, and a ``MAV_MISSION_NO_SPACE`` with
  ``Only 0 items are supported`` (ArduCopter's mission storage before it is initialised)
  is *not ready yet*: the upload is tried again with back-off, for up to
  :attr:`MavlinkTimeouts.ready_s`. A NO_SPACE for a mission larger than the vehicle holds
  fails at once, giving both numbers. :meth:`MavlinkAutopilot.wait_ready` waits for a GPS
  3D fix, the EKF (ArduPilot) and the prearm checks, and names what is still missing when
  it gives up.
* **Mission download** (an agent restarted mid-flight): ``MISSION_REQUEST_LIST`` ->
  ``MISSION_COUNT`` -> ``MISSION_REQUEST_INT`` per seq -> ``MISSION_ITEM_INT``, each request
  resent when unanswered; ``MISSION_ACK`` ends it; then a fresh ``MISSION_CURRENT`` (asked
  for with ``MAV_CMD_REQUEST_MESSAGE`` when the stream is slow).
* **Commands** (``COMMAND_LONG`` -> ``COMMAND_ACK``) are resent with an incremented
  ``confirmation`` when unanswered; a refusal names its ``MAV_RESULT`` and the vehicle's
  last STATUSTEXT. A mode change is confirmed by the next HEARTBEATs, arming likewise.
  Which modes, and how they are set, is the dialect's.
* **Parameters** (the dialect's fence check on PX4): ``PARAM_REQUEST_READ`` ->
  ``PARAM_VALUE``, resent when unanswered; no answer is None, not an error.
* **Streams**: at connect the agent asks with ``MAV_CMD_SET_MESSAGE_INTERVAL`` for the
  messages it reads, at the rates it needs them (the dialect's ``streams_hz``: position at
  10 Hz, status at 2 Hz), and leaves every other stream at the vehicle's own rate.
* **Link**: we send a GCS HEARTBEAT every second (PX4: every 0.5 s); a vehicle silent for
  ``heartbeat_s`` gives :class:`LinkLost` from ``poll`` and an
  ``AutopilotError("heartbeat", ...)`` from a step in progress.

Answers are sent as soon as a request is received (no sleeps), because ArduPilot's
protocol timeouts run in simulated time: at a high speedup a slow client loses the upload.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import socket
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from uavcov.common.errors import InputError

from .ardupilot import ARDUCOPTER_MODES, ArduPilot
from .base import (
    AutopilotError,
    FencePolygon,
    ItemReached,
    LinkLost,
    MissionCurrent,
    MissionItem,
    StatusText,
    StoredMission,
    TelemetrySample,
    VehicleEvent,
    VehicleStatus,
)
from .dialect import Dialect, port_seq, wire_seq
from .px4 import PX4
from .readiness import (
    MAV_AUTOPILOT_PX4,
    READY_TIMEOUT_S,
    Readiness,
    capacity_from_text,
    no_space_verdict,
)

# pymavlink picks MAVLink 1 or 2 framing from this variable when it loads a dialect; the
# mission_type field (fence uploads) only exists in MAVLink 2.
os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from .mavlink_items import WireItem, capture, domain_item

__all__ = ["ARDUCOPTER_MODES", "MavlinkAutopilot", "MavlinkTimeouts", "dialect_for",
           "pymavlink_device"]

_ml: Any = mavutil.mavlink

log = logging.getLogger("uavcov.onboard.autopilot")

_MISSION = _ml.MAV_MISSION_TYPE_MISSION
_FENCE = _ml.MAV_MISSION_TYPE_FENCE


#: UDP receive buffer asked for (bytes; Linux caps it at net.core.rmem_max). At speedup 50
#: a vehicle sends ~2000 datagrams per wall second, and the default buffer (~200 small
#: datagrams) overflows -- losing position samples -- whenever the agent is descheduled
#: for a few tens of milliseconds.
_UDP_RCVBUF_BYTES = 4 * 1024 * 1024


def _enlarge_receive_buffer(conn: Any) -> None:
    """Ask for a larger receive buffer on a UDP link (TCP and serial need none)."""
    sock = getattr(conn, "port", None)
    if isinstance(sock, socket.socket) and sock.type == socket.SOCK_DGRAM:
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, _UDP_RCVBUF_BYTES)


def dialect_for(autopilot: int, home: tuple[float, float]) -> Dialect:
    """The dialect of a vehicle whose HEARTBEAT.autopilot is ``autopilot`` (MAV_AUTOPILOT):
    PX4 for ``MAV_AUTOPILOT_PX4``, ArduPilot (seq-0 placeholder at ``home``) otherwise."""
    if autopilot == MAV_AUTOPILOT_PX4:
        return PX4()
    return ArduPilot(home)


def _param_id(raw: str | bytes) -> str:
    """PARAM_VALUE.param_id as text (NUL-padded to 16 characters on the wire)."""
    text = raw if isinstance(raw, str) else bytes(raw).decode("ascii", "replace")
    return text.rstrip("\x00")


def _enum_name(enum: str, value: int) -> str:
    entry = _ml.enums.get(enum, {}).get(value)
    return str(entry.name) if entry is not None else f"{enum} {value}"


def pymavlink_device(url: str) -> tuple[str, int]:
    """pymavlink's device string and baud rate for a connection URL (see the module doc);
    raises InputError naming the URL when it is none of the accepted forms."""
    def bad(why: str) -> InputError:
        return InputError("command line", "--mavlink", f"{url!r}: {why}")

    scheme, sep, rest = url.partition(":")
    if scheme in ("udp", "udpout", "udpin", "tcp") and sep:
        host, _, port = rest.rpartition(":")
        if not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise bad(f"expected {scheme}:HOST:PORT")
        return f"{'udpout' if scheme == 'udp' else scheme}:{host}:{port}", 115200
    if scheme == "serial" and sep:
        path, _, baud = rest.rpartition(":")
        if path and baud.isdigit():
            return path, int(baud)
        return rest, 115200
    if url.startswith(("/dev/", "COM")):
        path, _, baud = url.partition(",")
        return path, int(baud) if baud.isdigit() else 115200
    raise bad("expected udp:HOST:PORT, udpin:HOST:PORT, tcp:HOST:PORT or serial:PATH[:BAUD]")


@dataclass(frozen=True)
class MavlinkTimeouts:
    """Wall-clock limits (s) of the protocol steps."""

    connect_s: float = 10.0       # first HEARTBEAT
    heartbeat_s: float = 3.0      # vehicle silence that counts as a lost link
    request_s: float = 1.0        # waiting for the next MISSION_REQUEST / MISSION_ACK
    mission_retries: int = 5      # MISSION_COUNT sends before giving up
    command_s: float = 1.0        # waiting for a COMMAND_ACK
    command_retries: int = 3
    confirm_s: float = 3.0        # HEARTBEAT confirming a mode change or arming
    ready_s: float = READY_TIMEOUT_S  # a booting vehicle: how long an upload waits for it
    storage_retry_s: float = 0.5  # first pause after "Only 0 items are supported" ...
    storage_retry_max_s: float = 4.0  # ... doubled up to this
    no_space_text_s: float = 0.5  # waiting for the "Only N items" after a NO_SPACE


@dataclass
class _State:
    """What the vehicle last told us."""

    last_heartbeat: float = 0.0
    link_lost_reported: bool = False
    mode: str = "UNKNOWN"
    armed: bool = False
    ready: Readiness = field(default_factory=Readiness)  # boot, GPS, EKF, prearm
    battery_pct: float | None = None
    landed: bool | None = None
    current_seq: int | None = None   # last MISSION_CURRENT
    current_at: float = -math.inf    # when it came (wall s)
    position: tuple[float, float] | None = None  # last GLOBAL_POSITION_INT (lat, lon deg)
    texts: list[tuple[float, int, str]] = field(default_factory=list)  # (wall s, sev, text)


class MavlinkAutopilot:
    """One vehicle over one MAVLink link. ``clock`` (wall seconds) is injectable for tests.

    ``home`` (lat_deg, lon_deg) fills ArduPilot's seq-0 placeholder (ArduPilot replaces
    it by its own home anyway), and PX4's NAV_TAKEOFF position until the vehicle has
    reported its own. ``dialect`` is the autopilot's (:func:`dialect_for`, from the first
    HEARTBEAT).
    """

    def __init__(self, url: str, home_lat_deg: float, home_lon_deg: float, *,
                 timeouts: MavlinkTimeouts | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        device, baud = pymavlink_device(url)
        self.url = url
        self.home = (home_lat_deg, home_lon_deg)
        self.t = timeouts or MavlinkTimeouts()
        self._clock = clock
        self._s = _State()
        self._events: list[VehicleEvent] = []
        self._last_gcs_heartbeat = -math.inf
        try:
            self._conn: Any = mavutil.mavlink_connection(
                device, baud=baud, source_system=255, source_component=190,
                autoreconnect=False)
        except Exception as exc:  # noqa: BLE001 - pymavlink raises anything on a bad device
            raise AutopilotError("connect", f"cannot open {url}: {exc}") from None
        _enlarge_receive_buffer(self._conn)
        self._target = (1, 1)
        self.dialect: Dialect = ArduPilot(self.home)
        try:
            self._wait_first_heartbeat()
            self._request_streams()
        except BaseException:
            self.close()
            raise

    # ----------------------------------------------------------------- the port

    def wait_ready(self, timeout_s: float) -> None:
        step = "wait ready"
        deadline = self._clock() + timeout_s
        while missing := self._s.ready.missing_to_arm():
            if self._clock() > deadline:
                raise AutopilotError(step, self._s.ready.not_ready(timeout_s, missing))
            self._recv(step, deadline)

    def upload_mission(self, items: Sequence[MissionItem]) -> None:
        wire = self.dialect.mission_wire(items, self._s.position or self.home)
        self._upload("mission upload", _MISSION, wire, self.t.mission_retries)
        self._verify("mission verify", _MISSION, wire, skip=self.dialect.home_items)

    def status(self) -> VehicleStatus:
        s = self._s
        return VehicleStatus(armed=s.armed, mode=s.mode, landed=s.landed)

    def download_mission(self) -> StoredMission:
        step = "mission download"
        started = self._clock()
        count = self._read_count(step, _MISSION)
        items = tuple(domain_item(step, self._read_item(step, _MISSION, seq))
                      for seq in range(self.dialect.home_items, count))  # past any home
        self._conn.mav.mission_ack_send(*self._target, _ml.MAV_MISSION_ACCEPTED, _MISSION)
        return StoredMission(items, self._fresh_current(step, started))

    def upload_fence(self, polygons: Sequence[FencePolygon]) -> None:
        wire: list[WireItem] = []
        for ring in polygons:
            for lat, lon in ring:
                wire.append(WireItem(_ml.MAV_FRAME_GLOBAL,
                                     _ml.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
                                     param1=float(len(ring)), x=round(lat * 1e7),
                                     y=round(lon * 1e7)))
        self._upload("fence upload", _FENCE, wire, retries=2)
        self._verify("fence verify", _FENCE, wire, skip=0)

    def enable_fence(self, enabled: bool) -> None:
        self.dialect.enable_fence(self, enabled)

    def arm_and_takeoff(self, alt_m: float) -> None:
        self.dialect.arm_and_takeoff(self, alt_m)

    def start_mission(self) -> None:
        self.dialect.set_mode(self, self.dialect.mission_mode)

    def pause(self) -> None:
        self.dialect.set_mode(self, self.dialect.hold_mode)

    def set_current(self, seq: int) -> None:
        step = "set current item"
        started = self._clock()
        wire = wire_seq(self.dialect, seq)
        for _ in range(self.t.command_retries):
            self._conn.mav.mission_set_current_send(*self._target, wire)
            deadline = self._clock() + self.t.command_s
            while self._clock() < deadline:
                msg = self._recv(step, deadline)
                if msg is not None and msg.get_type() == "MISSION_CURRENT" and msg.seq == wire:
                    return
        raise AutopilotError(step, self._with_text(
            f"MISSION_CURRENT never showed item {seq} after {self.t.command_retries} tries",
            started))

    def return_to_launch(self) -> None:
        now = self._clock()
        rtl, land = self.dialect.return_modes
        if self._link_silent(now):  # the uplink may still work: ask once, blind
            self.dialect.send_mode_blind(self, rtl)
            raise AutopilotError("return to launch", f"{rtl} sent unconfirmed: no HEARTBEAT "
                                 f"for {now - self._s.last_heartbeat:.1f} s")
        try:
            self.dialect.set_mode(self, rtl)
        except AutopilotError as first:
            if first.step == "heartbeat":
                raise
            try:
                self.dialect.set_mode(self, land)
            except AutopilotError as second:
                raise AutopilotError("return to launch", f"{first}; {second}") from None

    def poll(self, timeout_s: float) -> list[VehicleEvent]:
        deadline = self._clock() + timeout_s
        if self._link_silent(self._clock()):
            self._take_waiting()  # a busy agent is not a silent vehicle
        while not self._events:
            now = self._clock()
            if self._link_silent(now) and not self._s.link_lost_reported:
                self._s.link_lost_reported = True  # once; listening on, for its return
                return [LinkLost(now - self._s.last_heartbeat)]
            if now >= deadline:
                break
            self._pump(min(deadline, now + 0.5) - now)
        for _ in range(1000):  # take what else is already waiting, without blocking
            if self._pump(0.0) is None:
                break
        events, self._events = self._events, []
        return events

    def close(self) -> None:
        conn = getattr(self, "_conn", None)
        if conn is not None:
            self._conn = None
            conn.close()

    def __enter__(self) -> MavlinkAutopilot:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ----------------------------------------------------------------- link

    def _wait_first_heartbeat(self) -> None:
        deadline = self._clock() + self.t.connect_s
        while True:
            now = self._clock()
            if now > deadline:
                raise AutopilotError("connect", f"no HEARTBEAT from {self.url} in "
                                                f"{self.t.connect_s:.0f} s")
            self._send_gcs_heartbeat(now)
            msg = self._conn.recv_match(type="HEARTBEAT", blocking=True,
                                        timeout=min(0.5, deadline - now))
            if msg is not None and msg.type != _ml.MAV_TYPE_GCS \
                    and msg.autopilot != _ml.MAV_AUTOPILOT_INVALID:
                self._target = (msg.get_srcSystem(), msg.get_srcComponent())
                self.dialect = dialect_for(msg.autopilot, self.home)
                log.info("connected to %s (system %d)", self.dialect.name, self._target[0],
                         extra={"autopilot": self.dialect.name, "system": self._target[0]})
                self._handle(msg)
                return

    def _request_streams(self) -> None:
        for msg_id, hz in self.dialect.streams_hz.items():
            self._conn.mav.command_long_send(*self._target,
                                             _ml.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                             msg_id, 1e6 / hz, 0, 0, 0, 0, 0)

    def _send_gcs_heartbeat(self, now: float) -> None:
        if now - self._last_gcs_heartbeat >= self.dialect.gcs_heartbeat_s:
            self._last_gcs_heartbeat = now
            self._conn.mav.heartbeat_send(_ml.MAV_TYPE_GCS, _ml.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def _link_silent(self, now: float) -> bool:
        return now - self._s.last_heartbeat > self.t.heartbeat_s

    def _pump(self, timeout_s: float) -> Any:
        """Receive one message from the vehicle (or None after ``timeout_s``) and record it."""
        self._send_gcs_heartbeat(self._clock())
        msg = self._conn.recv_match(blocking=True, timeout=max(timeout_s, 0.0))
        if msg is None or msg.get_type() == "BAD_DATA":
            return None
        if msg.get_srcSystem() != self._target[0]:
            return None
        self._handle(msg)
        return msg

    def _recv(self, step: str, deadline: float) -> Any:
        """One message before ``deadline`` (None on timeout); raises if the link is lost."""
        now = self._clock()
        if self._link_silent(now):
            self._take_waiting()
            now = self._clock()
            if self._link_silent(now):
                raise AutopilotError(step, "no HEARTBEAT for "
                                     f"{now - self._s.last_heartbeat:.1f} s")
        return self._pump(min(deadline - now, 0.25))

    def _take_waiting(self, limit: int = 5000) -> None:
        """Handle what the vehicle sent that is already waiting on the link, without
        blocking: the agent may have been busy elsewhere (a slow put, a solve) for longer
        than ``heartbeat_s`` while the vehicle went on talking."""
        for _ in range(limit):
            msg = self._conn.recv_match(blocking=False)
            if msg is None:
                return
            if msg.get_type() != "BAD_DATA" and msg.get_srcSystem() == self._target[0]:
                self._handle(msg)

    def _handle(self, msg: Any) -> None:
        s = self._s
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            if msg.get_srcComponent() != self._target[1]:
                return
            s.last_heartbeat = self._clock()
            s.link_lost_reported = False
            s.ready.heartbeat(msg.autopilot, msg.system_status)
            s.armed = bool(msg.base_mode & _ml.MAV_MODE_FLAG_SAFETY_ARMED)
            s.mode = self.dialect.mode_name(msg.custom_mode)
        elif kind == "GLOBAL_POSITION_INT":
            if msg.lat or msg.lon:
                s.position = (msg.lat / 1e7, msg.lon / 1e7)
            self._events.append(TelemetrySample(
                time_s=msg.time_boot_ms / 1000.0, lat_deg=msg.lat / 1e7, lon_deg=msg.lon / 1e7,
                rel_alt_m=msg.relative_alt / 1000.0, vel_north_mps=msg.vx / 100.0,
                vel_east_mps=msg.vy / 100.0, vel_up_mps=-msg.vz / 100.0, mode=s.mode,
                armed=s.armed, battery_pct=s.battery_pct, landed=s.landed))
        elif kind == "SYS_STATUS":
            if msg.battery_remaining >= 0:
                s.battery_pct = float(msg.battery_remaining)
            s.ready.sys_status(msg.onboard_control_sensors_present,
                               msg.onboard_control_sensors_health)
        elif kind == "GPS_RAW_INT":
            s.ready.gps(msg.fix_type)
        elif kind == "EKF_STATUS_REPORT":
            s.ready.ekf(msg.flags)
        elif kind == "EXTENDED_SYS_STATE":
            if msg.landed_state != _ml.MAV_LANDED_STATE_UNDEFINED:
                s.landed = msg.landed_state == _ml.MAV_LANDED_STATE_ON_GROUND
        elif kind == "MISSION_CURRENT":
            seq = port_seq(self.dialect, int(msg.seq))
            s.current_seq, s.current_at = seq, self._clock()
            self._events.append(MissionCurrent(seq))
        elif kind == "MISSION_ITEM_REACHED":
            self._events.append(ItemReached(port_seq(self.dialect, int(msg.seq))))
        elif kind in ("CAMERA_FEEDBACK", "CAMERA_IMAGE_CAPTURED"):
            # PX4's CAMERA_TRIGGER (sent with its CAMERA_IMAGE_CAPTURED) is no second photo
            shot = capture(msg)
            if shot is not None:
                self._events.append(shot)
        elif kind == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode(
                "utf-8", "replace")
            text = text.rstrip("\x00").strip()
            s.texts = [*s.texts[-19:], (self._clock(), msg.severity, text)]
            s.ready.text(msg.severity, text)
            self._events.append(StatusText(msg.severity, text))

    def _with_text(self, answer: str, since: float) -> str:
        """``answer`` plus the most severe recent STATUSTEXT received after ``since``."""
        recent = [(sev, txt) for t, sev, txt in self._s.texts
                  if t >= since - 0.5 and sev <= _ml.MAV_SEVERITY_WARNING]
        if not recent:
            return answer
        _sev, txt = min(recent, key=lambda st: st[0])
        return f"{answer}; vehicle said: '{txt}'"

    # ----------------------------------------------------------------- the dialect's link

    def command(self, step: str, command: int, *params: float) -> None:
        """COMMAND_LONG until ACKed; raises naming the MAV_RESULT and the vehicle's words
        (for the dialect: :class:`~.dialect.Link`)."""
        p = [*params, *[0.0] * (7 - len(params))]
        started = self._clock()
        for confirmation in range(self.t.command_retries):
            self._conn.mav.command_long_send(*self._target, command, confirmation, *p)
            deadline = self._clock() + self.t.command_s
            while self._clock() < deadline:
                msg = self._recv(step, deadline)
                if msg is None or msg.get_type() != "COMMAND_ACK" or msg.command != command:
                    continue
                if msg.result == _ml.MAV_RESULT_IN_PROGRESS:
                    deadline = self._clock() + self.t.command_s
                    continue
                if msg.result == _ml.MAV_RESULT_ACCEPTED:
                    return
                # let a STATUSTEXT sent with the refusal arrive
                self._drain_for(0.2, step)
                raise AutopilotError(step, self._with_text(
                    _enum_name("MAV_RESULT", msg.result), since=started))
        raise AutopilotError(step, self._with_text(
            f"no COMMAND_ACK for {_enum_name('MAV_CMD', command)} after "
            f"{self.t.command_retries} tries", since=started))

    def _drain_for(self, seconds: float, step: str,
                   until: Callable[[], bool] = lambda: False) -> None:
        """Receive for ``seconds`` (less once ``until()`` is True)."""
        deadline = self._clock() + seconds
        while self._clock() < deadline and not until():
            self._recv(step, deadline)

    def send_command(self, command: int, *params: float) -> None:
        """One COMMAND_LONG, no ACK awaited."""
        p = [*params, *[0.0] * (7 - len(params))]
        self._conn.mav.command_long_send(*self._target, command, 0, *p)

    def send_set_mode(self, custom_mode: int) -> None:
        """The SET_MODE message with ``custom_mode``, no answer awaited."""
        self._conn.mav.set_mode_send(self._target[0], _ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                     custom_mode)

    def report(self, event: VehicleEvent) -> None:
        """Give ``event`` to the next :meth:`poll`."""
        self._events.append(event)

    def read_param(self, step: str, name: str) -> float | None:
        """Parameter ``name``'s PARAM_VALUE.param_value (the float as sent), asked for
        with PARAM_REQUEST_READ up to ``command_retries`` times; None if unanswered."""
        for _ in range(self.t.command_retries):
            self._conn.mav.param_request_read_send(*self._target, name.encode("ascii"), -1)
            deadline = self._clock() + self.t.command_s
            while self._clock() < deadline:
                msg = self._recv(step, deadline)
                if msg is not None and msg.get_type() == "PARAM_VALUE" \
                        and _param_id(msg.param_id) == name:
                    return float(msg.param_value)
        return None

    def confirm(self, step: str, done: Callable[[], bool], why: str) -> None:
        """Receive until ``done()``; raises with ``why`` after ``confirm_s``."""
        started = self._clock()
        deadline = started + self.t.confirm_s
        while not done():
            if self._clock() > deadline:
                raise AutopilotError(step, self._with_text(why, since=started))
            self._recv(step, deadline)

    # ----------------------------------------------------------------- missions

    def _send_item(self, seq: int, item: WireItem, mission_type: int) -> None:
        self._conn.mav.mission_item_int_send(*self._target, seq, item.frame, item.command, 0,
                                             1, item.param1, item.param2, item.param3,
                                             item.param4, item.x, item.y, item.z,
                                             mission_type)

    def _upload(self, step: str, mission_type: int,
                items: Sequence[WireItem],
                retries: int) -> None:
        """Upload once the vehicle is up (see the module docstring): wait while it boots,
        try again with back-off while it holds 0 items, both for up to ``ready_s``."""
        ready = self._s.ready
        started = self._clock()
        deadline = started + self.t.ready_s
        pause_s = self.t.storage_retry_s
        while True:
            if ready.booting():
                log.info("vehicle booting: the %s waits", step,
                         extra={"step": step, "waiting_for": ready.booting()})
                self._drain_for(deadline - self._clock(), step,
                                until=lambda: not ready.booting())
            now = self._clock()
            if ready.booting() or (ready.storage_empty and now >= deadline):
                raise AutopilotError(step, ready.not_ready(now - started,
                                                           ready.missing_for_upload()))
            capacity = self._transfer(step, mission_type, items, retries)
            if capacity is None:
                ready.mission_storage(empty=False)
                return
            verdict = no_space_verdict(len(items), capacity if capacity >= 0 else None)
            if verdict is not None:
                raise AutopilotError(step, f"MAV_MISSION_NO_SPACE: {verdict}")
            ready.mission_storage(empty=True)
            log.info("mission storage not ready (Only 0 items are supported): the %s is "
                     "tried again in %.1f s", step, pause_s,
                     extra={"step": step, "retry_s": pause_s})
            self._drain_for(min(pause_s, deadline - self._clock()), step)
            pause_s = min(2.0 * pause_s, self.t.storage_retry_max_s)

    def _transfer(self, step: str, mission_type: int,
                  items: Sequence[WireItem],
                  retries: int) -> int | None:
        """The upload half of the mission protocol (see the module docstring): None once
        accepted; after a MAV_MISSION_NO_SPACE the capacity the vehicle said it has
        (``Only N items are supported``; -1 if it said nothing)."""
        count = len(items)
        started = self._clock()
        highest = -1
        for _attempt in range(retries):
            self._conn.mav.mission_count_send(*self._target, count, mission_type)
            highest = -1
            deadline = self._clock() + self.t.request_s
            while self._clock() < deadline:
                msg = self._recv(step, deadline)
                if msg is None or getattr(msg, "mission_type", 0) != mission_type:
                    continue
                kind = msg.get_type()
                if kind in ("MISSION_REQUEST", "MISSION_REQUEST_INT"):
                    if 0 <= msg.seq < count:  # a repeated seq is answered again
                        self._send_item(msg.seq, items[msg.seq], mission_type)
                        highest = max(highest, msg.seq)
                        deadline = self._clock() + self.t.request_s
                elif kind == "MISSION_ACK":
                    if msg.type == _ml.MAV_MISSION_ACCEPTED:
                        if highest == count - 1:
                            return None
                        continue  # a late ACK of an earlier transaction
                    if msg.type == _ml.MAV_MISSION_NO_SPACE:  # ArduPilot: ACK, then text
                        self._drain_for(self.t.no_space_text_s, step,
                                        until=lambda: self._capacity(started) is not None)
                        capacity = self._capacity(started)
                        return -1 if capacity is None else capacity
                    self._drain_for(0.1, step)
                    raise AutopilotError(step, self._with_text(
                        _enum_name("MAV_MISSION_RESULT", msg.type), since=started))
            # silence: restart the transaction by resending MISSION_COUNT
        silence = (f"all {count} items sent, no MISSION_ACK" if highest == count - 1 else
                   f"no MISSION_REQUEST for item {highest + 1} of {count}")
        raise AutopilotError(step, self._with_text(
            f"timeout: {silence} (MISSION_COUNT sent {retries} times)", since=started))

    def _capacity(self, since: float) -> int | None:
        """N of the latest ``Only N items are supported`` received after ``since``."""
        for t, _sev, text in reversed(self._s.texts):
            if t < since:
                break
            capacity = capacity_from_text(text)
            if capacity is not None:
                return capacity
        return None

    def _verify(self, step: str, mission_type: int,
                items: Sequence[WireItem],
                skip: int) -> None:
        """Read the stored mission back and compare it with ``items`` (but the first
        ``skip``: ArduPilot's home, which it keeps as its own)."""
        count = self._read_count(step, mission_type)
        if count != len(items):
            raise AutopilotError(step, f"vehicle holds {count} items, {len(items)} were sent")
        for seq in range(skip, count):
            got = self._read_item(step, mission_type, seq)
            sent = items[seq]
            command, x, y, z = sent.command, sent.x, sent.y, sent.z
            if got.command != command or (sent.positioned and (abs(got.x - x) > 1
                                                               or abs(got.y - y) > 1)) \
                    or abs(got.z - z) > 0.01 \
                    or abs(got.param1 - sent.param1) >= 1.0:  # AP keeps whole hold s
                hold = "" if abs(got.param1 - sent.param1) < 1.0 else \
                    f" (param1 {got.param1:g}, sent {sent.param1:g})"
                raise AutopilotError(step, f"item {seq} reads back as command {got.command} "
                                           f"at ({got.x}, {got.y}, {got.z:.2f}), sent "
                                           f"{command} at ({x}, {y}, {z:.2f}){hold}")
            if command == _ml.MAV_CMD_DO_CHANGE_SPEED and abs(got.param2 - sent.param2) > 0.01:
                raise AutopilotError(step, f"item {seq} (DO_CHANGE_SPEED) reads back with "
                                           f"speed {got.param2:g} m/s, sent {sent.param2:g}")
        self._conn.mav.mission_ack_send(*self._target, _ml.MAV_MISSION_ACCEPTED, mission_type)

    def _fresh_current(self, step: str, since: float) -> int:
        """The seq of a MISSION_CURRENT received after ``since`` (wall s): the stream's
        next one, or asked for with MAV_CMD_REQUEST_MESSAGE when it is slow."""
        for _ in range(self.t.command_retries):
            deadline = self._clock() + self.t.command_s
            while self._s.current_at < since and self._clock() < deadline:
                self._recv(step, deadline)
            if self._s.current_at >= since and self._s.current_seq is not None:
                return self._s.current_seq
            self._conn.mav.command_long_send(*self._target, _ml.MAV_CMD_REQUEST_MESSAGE, 0,
                                             _ml.MAVLINK_MSG_ID_MISSION_CURRENT,
                                             0, 0, 0, 0, 0, 0)
        raise AutopilotError(step, self._with_text(
            f"no MISSION_CURRENT within {self.t.command_retries * self.t.command_s:g} s",
            since))

    def _read_count(self, step: str, mission_type: int) -> int:
        for _ in range(self.t.mission_retries):
            self._conn.mav.mission_request_list_send(*self._target, mission_type)
            deadline = self._clock() + self.t.request_s
            while self._clock() < deadline:
                msg = self._recv(step, deadline)
                if msg is not None and msg.get_type() == "MISSION_COUNT" \
                        and getattr(msg, "mission_type", 0) == mission_type:
                    return int(msg.count)
        raise AutopilotError(step, "no MISSION_COUNT answers MISSION_REQUEST_LIST")

    def _read_item(self, step: str, mission_type: int, seq: int) -> Any:
        for _ in range(self.t.mission_retries):
            self._conn.mav.mission_request_int_send(*self._target, seq, mission_type)
            deadline = self._clock() + self.t.request_s
            while self._clock() < deadline:
                msg = self._recv(step, deadline)
                if msg is None or getattr(msg, "mission_type", 0) != mission_type:
                    continue
                if msg.get_type() == "MISSION_ITEM_INT" and msg.seq == seq:
                    return msg
                if msg.get_type() == "MISSION_ACK" and msg.type != _ml.MAV_MISSION_ACCEPTED:
                    raise AutopilotError(step, _enum_name("MAV_MISSION_RESULT", msg.type))
        raise AutopilotError(step, f"no MISSION_ITEM_INT answers the request for item {seq}")

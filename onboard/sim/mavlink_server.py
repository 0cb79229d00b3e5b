"""The simulator's I/O shell: the :class:`~uavcov.onboard.sim.model.Vehicle` on a MAVLink 2 link.

It encodes and decodes with pymavlink's ``ardupilotmega`` v2.0 dialect and owns its socket
(UDP: answer whoever sent last, like pymavlink's ``udpin:``; TCP: one client at a time), so
that a single ``select`` waits for either a packet or the next scheduled event in simulated
time: at 1x the process sleeps between events instead of polling.

Simulated time is ``speedup x`` wall time since the link came up (for TCP, since the first
client connected, as ArduPilot SITL's first serial port waits for its client). Stream rates,
mission-protocol timeouts and every fault time are in simulated time.

Cheap at 1x (many simulators share a machine): every stream is scheduled in whole
microseconds of simulated time on the grid of its own interval (a 10 Hz stream at 0.0,
0.1, 0.2 s ..., a 2 Hz one at 0.0, 0.5 s ...), so the streams that fall due together are
handled in one wake-up, from one model step and one position sample, and leave in one
datagram (MAVLink allows several messages per UDP datagram; pymavlink, MAVProxy and
ArduPilot parse them as a byte stream). The model advances on a 10 Hz grid of its own
(:data:`MODEL_TICK_US`) when no stream is due, and to the current time before a packet
from the ground is handled. The default rates are modest, as ArduPilot's are; a ground
station asks for what it needs with MAV_CMD_SET_MESSAGE_INTERVAL.

:attr:`SimServer.lateness` records how far behind its wall-clock schedule the loop ran:
each time a stream message was due, how many wall milliseconds after its due time the loop
got to it (``uav-sim`` logs its max and p99 when it stops). A loop that keeps up at its
speedup stays within a few ms.
"""

from __future__ import annotations

import contextlib
import errno
import logging
import math
import os
import select
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uavcov.onboard.sim.model import (
    CMD_DO_DIGICAM_CONTROL,
    CMD_DO_MOUNT_CONTROL,
    CMD_IMAGE_START_CAPTURE,
    CMD_NAV_FENCE_CIRCLE_EXCLUSION,
    CMD_NAV_FENCE_CIRCLE_INCLUSION,
    CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
    CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
    CMD_NAV_FENCE_RETURN_POINT,
    CMD_NAV_LAND,
    CMD_NAV_RETURN_TO_LAUNCH,
    CMD_NAV_TAKEOFF,
    CMD_NAV_WAYPOINT,
    FRAMES_ABSOLUTE,
    FRAMES_RELATIVE,
    LandedState,
    MissionItem,
    Mode,
    Refusal,
    Telemetry,
    Vehicle,
)
from uavcov.onboard.sim.personality import ArduPilot, Personality

__all__ = ["Lateness", "Link", "ServerOptions", "SimServer", "TcpLink", "UdpLink",
           "open_link"]

log = logging.getLogger("uavcov.onboard.sim")

MISSION_COMMANDS = frozenset({CMD_NAV_WAYPOINT, CMD_NAV_TAKEOFF, CMD_NAV_LAND,
                              CMD_NAV_RETURN_TO_LAUNCH, 177, 178, 183, 206,
                              CMD_DO_DIGICAM_CONTROL, CMD_DO_MOUNT_CONTROL,
                              CMD_IMAGE_START_CAPTURE})
FENCE_COMMANDS = frozenset({CMD_NAV_FENCE_RETURN_POINT, CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                            CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
                            CMD_NAV_FENCE_CIRCLE_INCLUSION, CMD_NAV_FENCE_CIRCLE_EXCLUSION})
#: Items whose x/y are a position (lat/lon x 1e7 in MISSION_ITEM_INT); any other command
#: carries param5/param6 there unscaled (DO_DIGICAM_CONTROL's x = 1: shoot).
LOCATED_COMMANDS = frozenset({CMD_NAV_WAYPOINT, CMD_NAV_TAKEOFF, CMD_NAV_LAND,
                              CMD_NAV_RETURN_TO_LAUNCH}) | FENCE_COMMANDS
MISSION: int = mavlink.MAV_MISSION_TYPE_MISSION
FENCE: int = mavlink.MAV_MISSION_TYPE_FENCE
_ACCEPTED: int = mavlink.MAV_RESULT_ACCEPTED
_DENIED: int = mavlink.MAV_RESULT_DENIED
_UNSUPPORTED: int = mavlink.MAV_RESULT_UNSUPPORTED

#: ArduPilot re-requests a missing item after this long, and gives the upload up after
#: ``UPLOAD_TIMEOUT_S`` without an item (both wall seconds: the link runs in real time
#: whatever the speedup; in simulated seconds, 8 s were 0.16 s of wall time at 50x, and
#: an agent held up that long on a busy machine had its upload cancelled).
REREQUEST_S = 1.0
UPLOAD_TIMEOUT_S = 8.0
#: A stream message up to this late (simulated s; or ``CATCH_UP_WALL_S`` wall seconds at a
#: speedup, whichever is longer) is still sent, stamped with its due time.
CATCH_UP_S = 5.0
CATCH_UP_WALL_S = 1.0
#: The model is stepped at least this often (simulated microseconds), streams or not.
MODEL_TICK_US = 100_000
#: Messages sent together go out in one datagram of at most this many bytes (below an
#: Ethernet MTU, for a ground station across a real network).
MAX_DATAGRAM_BYTES = 1400
#: With a parent to watch, how often (wall s) the loop checks it is still alive.
PARENT_CHECK_S = 0.25
#: BATTERY_STATUS's charge used (mAh) is the energy used over this voltage (4S LiPo)
NOMINAL_VOLTAGE_V = 14.8
FORCE_ARM_MAGIC = 2989  # ArduPilot's param2 values that skip the checks
FORCE_DISARM_MAGIC = 21196

#: Default stream intervals, simulated seconds, by message id (modest, as ArduPilot's: a
#: ground station raises what it needs with MAV_CMD_SET_MESSAGE_INTERVAL).
DEFAULT_INTERVALS_S: dict[int, float] = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.1,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 0.5,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 0.5,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 0.5,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: 0.5,
    mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT: 1.0,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    mavlink.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
}
POSITION_STREAMS = (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                    mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_VFR_HUD)

_SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
            | mavlink.MAV_SYS_STATUS_AHRS | mavlink.MAV_SYS_STATUS_PREARM_CHECK)
_EKF_GOOD = (mavlink.EKF_ATTITUDE | mavlink.EKF_VELOCITY_HORIZ | mavlink.EKF_VELOCITY_VERT
             | mavlink.EKF_POS_HORIZ_REL | mavlink.EKF_POS_HORIZ_ABS | mavlink.EKF_POS_VERT_ABS
             | mavlink.EKF_PRED_POS_HORIZ_REL | mavlink.EKF_PRED_POS_HORIZ_ABS)
_EKF_BOOT = mavlink.EKF_ATTITUDE | mavlink.EKF_CONST_POS_MODE


# ---- links -----------------------------------------------------------------------------------


class Link(Protocol):
    """A byte pipe to one ground station."""

    def readers(self) -> list[socket.socket]: ...
    def writers(self) -> list[socket.socket]: ...
    def on_readable(self, sock: socket.socket) -> list[bytes]: ...
    def on_writable(self, sock: socket.socket) -> None: ...
    def write(self, data: bytes) -> None: ...
    def connected(self) -> bool: ...
    def close(self) -> None: ...


class UdpLink:
    """Bound UDP socket; replies go to the address of the last datagram (pymavlink ``udpin:``)."""

    def __init__(self, host: str, port: int, peer: tuple[str, int] | None = None) -> None:
        """Bind ``host:port``; with ``peer``, send there from the start (SITL's ``--out``)."""
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self.sock.setblocking(False)
        self.peer = peer
        self.address = self.sock.getsockname() if peer is None else peer

    def readers(self) -> list[socket.socket]:
        return [self.sock]

    def writers(self) -> list[socket.socket]:
        return []

    def on_readable(self, sock: socket.socket) -> list[bytes]:
        out: list[bytes] = []
        for _ in range(64):
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:  # ICMP from a peer that went away
                continue
            if self.peer != addr:
                log.info("ground station at udp %s:%d", addr[0], addr[1])
            self.peer = addr
            out.append(data)
        return out

    def on_writable(self, sock: socket.socket) -> None:
        return None

    def write(self, data: bytes) -> None:
        if self.peer is None:
            return
        with contextlib.suppress(BlockingIOError, ConnectionRefusedError, InterruptedError):
            self.sock.sendto(data, self.peer)

    def connected(self) -> bool:
        return True

    def close(self) -> None:
        self.sock.close()


class TcpLink:
    """Listening TCP socket serving one client at a time (ArduPilot SITL's serial ports)."""

    MAX_BUFFER = 1 << 20

    def __init__(self, host: str, port: int) -> None:
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.listener.bind((host, port))
        self.listener.listen(4)
        self.listener.setblocking(False)
        self.address = self.listener.getsockname()
        self.client: socket.socket | None = None
        self.outbox = bytearray()
        self.ever_connected = False

    def readers(self) -> list[socket.socket]:
        return [self.listener] + ([self.client] if self.client is not None else [])

    def writers(self) -> list[socket.socket]:
        return [self.client] if self.client is not None and self.outbox else []

    def on_readable(self, sock: socket.socket) -> list[bytes]:
        if sock is self.listener:
            try:
                conn, addr = self.listener.accept()
            except (BlockingIOError, InterruptedError):
                return []
            if self.client is not None:  # one client per port
                conn.close()
                return []
            conn.setblocking(False)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self.client = conn
            self.ever_connected = True
            log.info("ground station at tcp %s:%d", addr[0], addr[1])
            return []
        try:
            data = sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return []
        except OSError:
            data = b""
        if not data:
            self._drop("closed")
            return []
        return [data]

    def _drop(self, why: str) -> None:
        if self.client is not None:
            log.info("ground station disconnected (%s)", why)
            self.client.close()
        self.client = None
        self.outbox.clear()

    def on_writable(self, sock: socket.socket) -> None:
        self._flush()

    def _flush(self) -> None:
        if self.client is None or not self.outbox:
            return
        try:
            sent = self.client.send(self.outbox)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:
            self._drop(str(exc))
            return
        del self.outbox[:sent]

    def write(self, data: bytes) -> None:
        if self.client is None or len(self.outbox) > self.MAX_BUFFER:
            return
        self.outbox += data
        self._flush()

    def connected(self) -> bool:
        return self.ever_connected

    def close(self) -> None:
        if self.client is not None:
            self.client.close()
        self.listener.close()


def open_link(url: str) -> UdpLink | TcpLink:
    """``udp:HOST:PORT`` (bind, answer whoever sends: pymavlink ``udpin:``), ``tcp:HOST:PORT``
    (listen, one client) or ``udpout:HOST:PORT`` (send to a ground station that listens there,
    like ArduPilot SITL's ``--out``, for pymavlink ``udp:`` / ``udpin:`` clients); port 0 of
    ``udp``/``tcp`` = any free port."""
    scheme, _, rest = url.partition(":")
    host, _, port = rest.rpartition(":")
    if scheme not in ("udp", "udpin", "tcp", "udpout") or not host or not port.isdigit():
        raise ValueError(f"{url!r} is not udp:HOST:PORT, tcp:HOST:PORT or udpout:HOST:PORT")
    if scheme == "tcp":
        return TcpLink(host, int(port))
    if scheme == "udpout":
        return UdpLink("0.0.0.0" if host != "127.0.0.1" else host, 0, peer=(host, int(port)))
    return UdpLink(host, int(port))


# ---- the server ------------------------------------------------------------------------------


class Lateness:
    """How late (wall ms) the loop serviced scheduled events: count, max and a histogram of
    0.1 ms bins up to 1 s (later samples fall in the last bin), for percentiles in bounded
    memory."""

    BIN_MS = 0.1
    BINS = 10_000

    def __init__(self) -> None:
        self.count = 0
        self.max_ms = 0.0
        self._hist = [0] * self.BINS

    def add(self, late_ms: float) -> None:
        """One scheduled event serviced ``late_ms`` wall milliseconds after it was due."""
        late_ms = max(0.0, late_ms)
        self.count += 1
        self.max_ms = max(self.max_ms, late_ms)
        self._hist[min(int(late_ms / self.BIN_MS), self.BINS - 1)] += 1

    def percentile_ms(self, q: float) -> float:
        """The ``q``-th percentile (0..100) in wall ms, to the bin's upper edge (0 if none)."""
        if self.count == 0:
            return 0.0
        rank = math.ceil(q / 100.0 * self.count)
        seen = 0
        for k, n in enumerate(self._hist):
            seen += n
            if seen >= rank:
                return min((k + 1) * self.BIN_MS, self.max_ms)
        return self.max_ms


@dataclass(frozen=True)
class ServerOptions:
    sysid: int = 1
    compid: int = mavlink.MAV_COMP_ID_AUTOPILOT1
    speedup: float = 1.0
    request_int: bool = False
    duplicate_requests: bool = False
    heartbeat_stop_at_s: float | None = None
    upload_timeout: bool = False
    #: HEARTBEAT system_status during the boot phase (ArduCopter's while it initialises;
    #: MAV_STATE_STANDBY: a vehicle whose heartbeat does not show its boot)
    boot_state: int = mavlink.MAV_STATE_BOOT
    #: no stream more often than this per wall second (None: as asked, in simulated time)
    max_wall_hz: float | None = None


@dataclass
class _Upload:
    mission_type: int
    count: int
    items: list[MissionItem] = field(default_factory=list)
    peer: tuple[int, int] = (255, 0)
    last_request_s: float = 0.0   # wall clock (the server's ``clock``), s
    last_progress_s: float = 0.0  # wall clock, s


class _Writer:
    """The file object pymavlink's encoder writes packed messages to: it collects them
    until :meth:`flush`, which hands them to the link together (one UDP datagram of up to
    :data:`MAX_DATAGRAM_BYTES`, more if they do not fit)."""

    def __init__(self, link: Link) -> None:
        self.link = link
        self.sent = 0
        self._pending = bytearray()

    def write(self, data: bytes) -> None:
        self.sent += 1
        if self._pending and len(self._pending) + len(data) > MAX_DATAGRAM_BYTES:
            self.flush()
        self._pending += data

    def flush(self) -> None:
        if self._pending:
            data = bytes(self._pending)
            self._pending.clear()
            self.link.write(data)


class SimServer:
    """Runs ``vehicle`` on ``link`` until ``stop()`` or the wake-up socket fires."""

    def __init__(self, vehicle: Vehicle, link: Link, options: ServerOptions,
                 clock: Callable[[], float] = time.monotonic,
                 personality: Personality | None = None) -> None:
        """``personality``: the autopilot it looks like on the wire (None: ArduPilot; the
        vehicle's config should come from its ``adapt``)."""
        self.vehicle = vehicle
        self.link = link
        self.options = options
        self.clock = clock
        self.personality: Personality = ArduPilot() if personality is None else personality
        #: the streams this autopilot sends by default (s, by message id)
        self.default_intervals_s = self.personality.streams(DEFAULT_INTERVALS_S)
        self._quiet_until_us = _to_us(self.personality.quiet_until_s)
        self._catch_up_us = round(max(CATCH_UP_S, CATCH_UP_WALL_S * options.speedup) * 1e6)
        self.writer = _Writer(link)
        self.mav = mavlink.MAVLink(self.writer, srcSystem=options.sysid,
                                   srcComponent=options.compid)
        self.parser = mavlink.MAVLink(None, srcSystem=options.sysid,
                                      srcComponent=options.compid)
        self.parser.robust_parsing = True
        #: stream interval and next due time by message id, simulated microseconds; each
        #: due time is a multiple of its interval (see the module docstring)
        self.intervals_us = {mid: self._interval_us(s)
                             for mid, s in self.default_intervals_s.items()}
        self.next_due_us = dict.fromkeys(self.intervals_us, 0)
        self._next_model_us = 0
        self.upload: _Upload | None = None
        self.gcs = (255, 0)
        self._wall0: float | None = None
        self._stopping = False
        self._last_mission_current = -1
        self._last_landed_state = LandedState.ON_GROUND
        self._heartbeat_stopped = False
        self._snapshot: Telemetry | None = None
        self.lateness = Lateness()

    def _telemetry(self) -> Telemetry:
        """One noisy position sample per simulated instant, shared by all messages sent then."""
        if self._snapshot is None or self._snapshot.time_s != self.vehicle.time_s:
            self._snapshot = self.vehicle.telemetry()
        return self._snapshot

    # ---- time -----------------------------------------------------------------------------

    def sim_now_s(self) -> float:
        if self._wall0 is None:
            return 0.0
        return (self.clock() - self._wall0) * self.options.speedup

    def start_clock(self) -> None:
        """Simulated time 0 is now (:meth:`run` calls it when the link comes up)."""
        self._wall0 = self.clock()
        log.info("simulation started", extra={"speedup": self.options.speedup})

    def stop(self) -> None:
        self._stopping = True

    # ---- main loop ------------------------------------------------------------------------

    def run(self, wakeup: socket.socket | None = None, parent_pid: int | None = None) -> None:
        """Serve until :meth:`stop` is called or ``wakeup`` becomes readable (a signal);
        with ``parent_pid``, also once that process is no longer this one's parent (it
        died: the simulator is reparented), checked every :data:`PARENT_CHECK_S` wall s."""
        extra = [wakeup] if wakeup is not None else []
        next_check = -math.inf
        while not self._stopping:
            if parent_pid is not None and self.clock() >= next_check:
                next_check = self.clock() + PARENT_CHECK_S
                if os.getppid() != parent_pid:
                    log.warning("parent process %d is gone: stopping", parent_pid)
                    return
            if self._wall0 is None and self.link.connected():
                self.start_clock()
            timeout = self.tick() if self._wall0 is not None else None
            if parent_pid is not None:
                timeout = PARENT_CHECK_S if timeout is None else min(timeout, PARENT_CHECK_S)
            readers = self.link.readers() + extra
            try:
                readable, writable, _ = select.select(readers, self.link.writers(), [], timeout)
            except OSError as exc:
                if exc.errno == errno.EINTR:
                    continue
                raise
            for sock in writable:
                self.link.on_writable(sock)
            for sock in readable:
                if sock in extra:
                    with contextlib.suppress(OSError):
                        sock.recv(64)
                    self._stopping = True
                    continue
                for data in self.link.on_readable(sock):
                    self._receive(data)

    def tick(self) -> float:
        """Step the model to the events due by now, send the streams due then; the wall
        seconds until the next event."""
        now = self.sim_now_s()
        now_us = _to_us(now)
        due = min(self.next_due_us.values(), default=None)
        if due is not None and due <= now_us:
            self.lateness.add((now - due * 1e-6) / self.options.speedup * 1000.0)
        self._catch_up(now_us)
        self._upload_timers(self.clock())
        self.writer.flush()
        nxt = min(min(self.next_due_us.values(), default=self._next_model_us),
                  self._next_model_us) * 1e-6
        wait = (nxt - self.sim_now_s()) / self.options.speedup
        if self.upload is not None:
            wait = min(wait, self.upload.last_request_s + REREQUEST_S - self.clock())
        return max(0.0, wait)

    def _catch_up(self, now_us: int) -> None:
        """Handle every event due by ``now_us`` at its own simulated time, oldest first: the
        model steps there, then the streams due then are sent (one sample for all). A late
        wake-up (at 50x a few wall ms are a whole 10 Hz interval) then delays them in wall
        time without losing any. Events later than that (a stalled process: ``CATCH_UP_S``
        or ``CATCH_UP_WALL_S`` x speedup) are not replayed: the model steps to now and each
        stream due is sent once, then resumes on its grid after now, rather than sending a
        burst."""
        v = self.vehicle
        while True:
            due = min(min(self.next_due_us.values(), default=self._next_model_us),
                      self._next_model_us)
            if due > now_us:
                return
            if due < now_us - self._catch_up_us:
                due = now_us
            v.step_to(due * 1e-6)
            self._flush_events()
            self._streams(due)
            if self._next_model_us <= due:
                self._next_model_us = _after(due, MODEL_TICK_US)

    def _advance(self) -> None:
        """Step the model to the current simulated time (before handling a packet)."""
        if self._wall0 is None:
            return
        now = self.sim_now_s()
        if now > self.vehicle.time_s:
            self.vehicle.step_to(now)
            self._flush_events()

    # ---- outgoing -------------------------------------------------------------------------

    def _flush_events(self) -> None:
        v = self.vehicle
        if _to_us(v.time_s) < self._quiet_until_us:  # not talking yet: lost, as on PX4
            v.drain_events()
            return
        for ev in v.drain_events():
            if ev.kind == "reached":
                self.mav.mission_item_reached_send(ev.seq - self.personality.mission_offset)
                log.info("mission item reached", extra={"seq": ev.seq})
            elif ev.kind == "shot" and ev.shot is not None:
                self.personality.capture(self.mav, ev.shot, self.gcs)
                log.info("camera feedback", extra={"img_idx": ev.shot.img_idx})
            else:
                self.statustext(ev.text, int(ev.severity))
        if v.mission_current != self._last_mission_current:
            self._last_mission_current = v.mission_current
            self._send(mavlink.MAVLINK_MSG_ID_MISSION_CURRENT)
        if v.landed_state != self._last_landed_state:
            self._last_landed_state = v.landed_state
            self._send(mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE)

    def _current_ca(self) -> int:
        """The battery current (cA): the energy model's power over the voltage, else
        15 A flying and 0.5 A on the ground."""
        v = self.vehicle
        if v.config.energy is None:
            return 1500 if v.armed and not v.landed else 50
        return round(v.power_w / v.battery_voltage_v * 100.0)

    def _battery_status(self) -> None:
        """BATTERY_STATUS, as ArduPilot sends it (1 Hz): the voltage in cell 0 (cells
        unknown), current, charge (mAh at the nominal 14.8 V) and energy (hJ) used since
        the last full battery (-1 without the energy model), and the remaining %."""
        v = self.vehicle
        if v.config.energy is None:
            consumed_mah, consumed_hj = -1, -1
        else:
            consumed_hj = round(v.energy_used_j / 100.0)
            consumed_mah = round(v.energy_used_j / NOMINAL_VOLTAGE_V / 3.6)
        pct = v.battery_pct
        state = (mavlink.MAV_BATTERY_CHARGE_STATE_OK if pct >= v.config.low_battery_pct else
                 mavlink.MAV_BATTERY_CHARGE_STATE_LOW if pct >= 10.0 else
                 mavlink.MAV_BATTERY_CHARGE_STATE_CRITICAL)
        cells = [int(v.battery_voltage_v * 1000)] + [0xFFFF] * 9
        self.mav.battery_status_send(0, mavlink.MAV_BATTERY_FUNCTION_ALL,
                                     mavlink.MAV_BATTERY_TYPE_LIPO, 0x7FFF, cells,
                                     self._current_ca(), consumed_mah, consumed_hj,
                                     round(pct), 0, state)

    def statustext(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        """A STATUSTEXT, in the personality's words (it may say nothing there)."""
        worded = self.personality.reword(text, severity)
        if worded is None:
            return
        text, severity = worded
        log.info("statustext: %s", text)
        self.mav.statustext_send(severity, text.encode()[:50])

    def _streams(self, now_us: int) -> None:
        """Send every stream due by ``now_us``; each is due next on its grid after it."""
        due_now = self.next_due_us
        quiet = now_us < self._quiet_until_us  # the autopilot is not talking yet
        for msg_id, due in due_now.items():
            if due > now_us:
                continue
            if not quiet:
                self._send(msg_id)
            # Keep the phase, but do not burst to catch up after a stall.
            due_now[msg_id] = _after(now_us, self.intervals_us[msg_id])

    def _send(self, msg_id: int) -> None:
        v = self.vehicle
        t_ms = round(v.time_s * 1000) & 0xFFFFFFFF
        if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            stop_at = self.options.heartbeat_stop_at_s
            if stop_at is not None and v.time_s >= stop_at:
                if not self._heartbeat_stopped:
                    self._heartbeat_stopped = True
                    log.warning("fault: heartbeat stopped", extra={"sim_s": v.time_s})
                return
            base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            if v.armed:
                base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
            if v.armed:
                status = mavlink.MAV_STATE_ACTIVE
            elif v.booting:
                status = self.options.boot_state
            else:
                status = mavlink.MAV_STATE_STANDBY
            self.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, self.personality.autopilot,
                                    base, self.personality.custom_mode(v), status)
        elif msg_id == mavlink.MAVLINK_MSG_ID_SYS_STATUS:
            health = _SENSORS if v.ready else _SENSORS & ~(mavlink.MAV_SYS_STATUS_PREARM_CHECK
                                                           | mavlink.MAV_SYS_STATUS_SENSOR_GPS)
            present = self.personality.sensors_present(_SENSORS)
            self.mav.sys_status_send(present, present, health, 150,
                                     int(v.battery_voltage_v * 1000), self._current_ca(),
                                     round(v.battery_pct), 0, 0, 0, 0, 0, 0)
        elif msg_id == mavlink.MAVLINK_MSG_ID_BATTERY_STATUS:
            self._battery_status()
        elif msg_id == mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            t = self._telemetry()
            self.mav.global_position_int_send(
                t_ms, int(t.lat_deg * 1e7), int(t.lon_deg * 1e7), int(t.alt_amsl_m * 1000),
                int(t.relative_alt_m * 1000), int(t.vel_en_mps[1] * 100),
                int(t.vel_en_mps[0] * 100), int(-t.climb_mps * 100),
                int(t.heading_deg * 100) % 36000)
        elif msg_id == mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            t = self._telemetry()
            self.mav.local_position_ned_send(t_ms, t.north_m, t.east_m, -t.up_m,
                                             t.vel_en_mps[1], t.vel_en_mps[0], -t.climb_mps)
        elif msg_id == mavlink.MAVLINK_MSG_ID_GPS_RAW_INT:
            t = self._telemetry()
            fix = mavlink.GPS_FIX_TYPE_3D_FIX if v.ready else mavlink.GPS_FIX_TYPE_NO_FIX
            speed = math.hypot(*t.vel_en_mps)
            self.mav.gps_raw_int_send(
                round(v.time_s * 1e6), fix, int(t.lat_deg * 1e7), int(t.lon_deg * 1e7),
                int(t.alt_amsl_m * 1000), 70 if v.ready else 9999, 110 if v.ready else 9999,
                int(speed * 100), int(t.heading_deg * 100) % 36000, 12 if v.ready else 3)
        elif msg_id == mavlink.MAVLINK_MSG_ID_ATTITUDE:
            t = self._telemetry()
            yaw = math.radians(t.heading_deg)
            self.mav.attitude_send(t_ms, t.roll_rad, t.pitch_rad,
                                   yaw if yaw <= math.pi else yaw - 2 * math.pi, 0.0, 0.0, 0.0)
        elif msg_id == mavlink.MAVLINK_MSG_ID_VFR_HUD:
            t = self._telemetry()
            speed = math.hypot(*t.vel_en_mps)
            self.mav.vfr_hud_send(speed, speed, int(t.heading_deg) % 360,
                                  60 if v.armed and not v.landed else 0, t.alt_amsl_m,
                                  t.climb_mps)
        elif msg_id == mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT:
            flags = _EKF_GOOD if v.ready else _EKF_BOOT
            self.mav.ekf_status_report_send(flags, 0.05, 0.05, 0.05, 0.05, 0.0)
        elif msg_id == mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            self.mav.extended_sys_state_send(mavlink.MAV_VTOL_STATE_UNDEFINED, int(v.landed_state))
        elif msg_id == mavlink.MAVLINK_MSG_ID_MISSION_CURRENT:
            off = self.personality.mission_offset
            self.mav.mission_current_send(max(0, v.mission_current - off), len(v.mission) - off)
        elif msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self.mav.autopilot_version_send(
                mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT,
                self.personality.flight_sw_version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0)
        elif msg_id == mavlink.MAVLINK_MSG_ID_HOME_POSITION:
            c = v.config
            self.mav.home_position_send(int(c.home_lat_deg * 1e7), int(c.home_lon_deg * 1e7),
                                        int(c.home_alt_m * 1000), 0.0, 0.0, 0.0,
                                        [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0)

    # ---- incoming -------------------------------------------------------------------------

    def _receive(self, data: bytes) -> None:
        if _to_us(self.sim_now_s()) < self._quiet_until_us:
            return  # the autopilot's MAVLink is not up yet: nobody hears it
        try:
            msgs = self.parser.parse_buffer(data) or []
        except mavlink.MAVError as exc:
            log.warning("dropped a malformed packet: %s", exc)
            return
        if any(msg.get_type() not in ("BAD_DATA", "HEARTBEAT") for msg in msgs):
            self._advance()  # a command acts on the vehicle as it is now
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                continue
            try:
                self._handle(msg)
            except Exception:  # a bad message must not kill the vehicle
                log.exception("error handling %s", msg.get_type())
        self.writer.flush()

    def _for_us(self, msg: Any) -> bool:
        target = getattr(msg, "target_system", 0)
        return target in (0, self.options.sysid)

    def _handle(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "HEARTBEAT" or not self._for_us(msg):
            return
        self.gcs = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "COMMAND_LONG":
            self._command(msg.command, [msg.param1, msg.param2, msg.param3, msg.param4,
                                        msg.param5, msg.param6, msg.param7])
        elif kind == "COMMAND_INT":
            self._command(msg.command, [msg.param1, msg.param2, msg.param3, msg.param4,
                                        msg.x, msg.y, msg.z])
        elif kind == "SET_MODE":
            command, result = self.personality.set_mode_message(self.vehicle, msg.custom_mode)
            self._flush_events()
            self._ack(command, result)
        elif kind == "MISSION_COUNT":
            self._mission_count(msg)
        elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            self._mission_item(msg)
        elif kind == "MISSION_REQUEST_LIST":
            items = self._stored(msg.mission_type)
            self.mav.mission_count_send(*self.gcs, len(items) - self._offset(msg.mission_type),
                                        msg.mission_type)
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            self._mission_request(msg, as_int=kind == "MISSION_REQUEST_INT")
        elif kind == "MISSION_CLEAR_ALL":
            self._clear(msg.mission_type)
            self.mav.mission_ack_send(*self.gcs, mavlink.MAV_MISSION_ACCEPTED, msg.mission_type)
        elif kind == "MISSION_SET_CURRENT":
            if self.vehicle.set_current(msg.seq + self.personality.mission_offset):
                self._send(mavlink.MAVLINK_MSG_ID_MISSION_CURRENT)
        elif kind == "PARAM_REQUEST_READ":
            self._param(msg)
        elif kind == "REQUEST_DATA_STREAM" and msg.req_message_rate > 0 and msg.start_stop:
            for mid in POSITION_STREAMS:
                self._set_interval(mid, 1.0 / msg.req_message_rate)

    def _param(self, msg: Any) -> None:
        """PARAM_VALUE for a parameter the personality has (by name, or by index >= 0);
        nothing for another."""
        names = list(self.personality.params)
        name = msg.param_id if msg.param_index < 0 else \
            (names[msg.param_index] if msg.param_index < len(names) else "")
        if name not in self.personality.params:
            return
        value = self.personality.param_value(self.personality.params[name])
        self.mav.param_value_send(name.encode(), value, mavlink.MAV_PARAM_TYPE_INT32,
                                  len(names), names.index(name))

    # ---- commands -------------------------------------------------------------------------

    def _ack(self, command: int, result: int) -> None:
        self.mav.command_ack_send(command, result, 0, 0, *self.gcs)

    def _command(self, command: int, p: list[float]) -> None:
        v = self.vehicle
        result = mavlink.MAV_RESULT_ACCEPTED
        refusal: Refusal | None = None
        own = self.personality.command(v, command, p)
        if own is not None:
            result = own
        elif command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] >= 0.5:
                refusal = v.arm(force=int(p[1]) == FORCE_ARM_MAGIC)
            else:
                refusal = v.disarm(force=int(p[1]) == FORCE_DISARM_MAGIC)
        elif command == mavlink.MAV_CMD_NAV_TAKEOFF:
            refusal = v.takeoff(float(p[6]))
        elif command == mavlink.MAV_CMD_DO_SET_MODE:
            if not int(p[0]) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                result = mavlink.MAV_RESULT_UNSUPPORTED
            else:
                refusal = v.set_mode(int(p[1]))
        elif command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            refusal = v.set_mode(Mode.RTL)
        elif command == mavlink.MAV_CMD_NAV_LAND:
            refusal = v.set_mode(Mode.LAND)
        elif command == mavlink.MAV_CMD_MISSION_START:
            refusal = v.start_mission()
        elif command == mavlink.MAV_CMD_DO_FENCE_ENABLE:
            if int(p[0]) not in (0, 1):  # 2 (disable the floor only): no floor here
                result = mavlink.MAV_RESULT_UNSUPPORTED
            else:
                refusal = v.enable_fence(int(p[0]) == 1)
        elif command == mavlink.MAV_CMD_DO_DIGICAM_CONTROL:
            if round(p[4]) == 1:  # param5 1: shoot; ACCEPTED whether a photo is taken or not
                v.trigger_camera()
        elif command == mavlink.MAV_CMD_IMAGE_START_CAPTURE:
            if round(p[2]) == 1:  # param3: one image (a series is not simulated)
                v.trigger_camera()
            else:
                result = mavlink.MAV_RESULT_DENIED
        elif command == mavlink.MAV_CMD_DO_MOUNT_CONTROL:
            v.mount_pitch_deg = float(p[0])
        elif command == mavlink.MAV_CMD_DO_CHANGE_SPEED:
            refusal = v.change_speed(float(p[0]), float(p[1]))
        elif command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._message_interval(int(p[0]), p[1])
        elif command == mavlink.MAV_CMD_REQUEST_MESSAGE:
            mid = int(p[0])
            if mid in self.default_intervals_s or mid in (mavlink.MAVLINK_MSG_ID_HOME_POSITION,
                                                     mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION):
                self._ack(command, result)
                self._send(mid)
                return
            result = mavlink.MAV_RESULT_UNSUPPORTED
        elif command == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._ack(command, result)
            self._send(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
            return
        else:
            result = mavlink.MAV_RESULT_UNSUPPORTED
            self.statustext(f"Unsupported command {command}", mavlink.MAV_SEVERITY_WARNING)
        if refusal is not None:
            result = refusal.result
        self._flush_events()  # the STATUSTEXT saying why goes out before the ACK
        self._ack(command, result)
        log.info("command", extra={"command": command, "result": result})

    def _interval_us(self, interval_s: float) -> int:
        """A stream interval in simulated us: ``interval_s``, widened to one wall
        ``1 / max_wall_hz`` at this speedup when the options cap the wall rate."""
        cap = self.options.max_wall_hz
        if cap is not None:
            interval_s = max(interval_s, self.options.speedup / cap)
        return max(1, _to_us(interval_s))

    def _set_interval(self, msg_id: int, interval_s: float) -> None:
        """``msg_id`` every ``interval_s`` (see :meth:`_interval_us`), from the next
        multiple of it on."""
        interval_us = self._interval_us(interval_s)
        self.intervals_us[msg_id] = interval_us
        now_us = _to_us(self.sim_now_s())
        self.next_due_us[msg_id] = -(-now_us // interval_us) * interval_us

    def _message_interval(self, msg_id: int, interval_us: float) -> int:
        if msg_id not in self.default_intervals_s:
            return _DENIED
        if interval_us < 0:  # disable
            self.intervals_us.pop(msg_id, None)
            self.next_due_us.pop(msg_id, None)
        elif interval_us == 0:
            self._set_interval(msg_id, self.default_intervals_s[msg_id])
        else:
            self._set_interval(msg_id, max(interval_us * 1e-6, 0.001))
        return _ACCEPTED

    # ---- mission protocol -----------------------------------------------------------------

    def _stored(self, mission_type: int) -> list[MissionItem]:
        if mission_type == MISSION:
            return self.vehicle.mission
        if mission_type == FENCE:
            return self.vehicle.fence
        return []

    def _offset(self, mission_type: int) -> int:
        """Model seq - wire seq for ``mission_type`` (a home item the wire does not show)."""
        return self.personality.mission_offset if mission_type == MISSION else 0

    def _clear(self, mission_type: int) -> None:
        if mission_type == MISSION:
            self.vehicle.clear_mission()
        elif mission_type == FENCE:
            self.vehicle.set_fence([])

    def _mission_ack(self, result: int, mission_type: int) -> None:
        self.mav.mission_ack_send(*self.gcs, result, mission_type)

    def _mission_count(self, msg: Any) -> None:
        mtype = msg.mission_type
        if mtype not in (MISSION, FENCE):
            self._mission_ack(mavlink.MAV_MISSION_UNSUPPORTED, mtype)
            return
        if msg.count == 0:
            self.upload = None
            self._clear(mtype)
            self._mission_ack(mavlink.MAV_MISSION_ACCEPTED, mtype)
            return
        capacity = self.personality.mission_capacity(self.vehicle)
        if msg.count > capacity:  # as ArduPilot: the NACK, then the text
            self._mission_ack(mavlink.MAV_MISSION_NO_SPACE, mtype)
            self.statustext(f"Only {capacity} items are supported", mavlink.MAV_SEVERITY_WARNING)
            log.info("mission upload refused: no space",
                     extra={"count": msg.count, "capacity": capacity, "mission_type": mtype})
            return
        now = self.clock()
        self.upload = _Upload(mtype, msg.count, peer=self.gcs, last_progress_s=now)
        log.info("mission upload started", extra={"count": msg.count, "mission_type": mtype})
        self._request_next(now)

    def _request_next(self, now: float) -> None:
        up = self.upload
        assert up is not None
        seq = len(up.items)
        times = 2 if self.options.duplicate_requests else 1
        for _ in range(times):
            if self.options.request_int or self.personality.request_int:
                self.mav.mission_request_int_send(*up.peer, seq, up.mission_type)
            else:
                self.mav.mission_request_send(*up.peer, seq, up.mission_type)
        up.last_request_s = now

    def _upload_timers(self, now: float) -> None:
        up = self.upload
        if up is None:
            return
        if now - up.last_progress_s > UPLOAD_TIMEOUT_S:
            self.upload = None
            log.warning("mission upload timed out", extra={"got": len(up.items),
                                                           "count": up.count})
            self._mission_ack(mavlink.MAV_MISSION_OPERATION_CANCELLED, up.mission_type)
        elif now - up.last_request_s >= REREQUEST_S:
            self._request_next(now)

    def _mission_item(self, msg: Any) -> None:
        up = self.upload
        if up is None or msg.mission_type != up.mission_type:
            return
        if msg.seq != len(up.items):  # a late duplicate or out of order: ignore
            return
        scale = 1e-7 if msg.get_type() == "MISSION_ITEM_INT" and \
            msg.command in LOCATED_COMMANDS else 1.0
        lat = msg.x * scale
        lon = msg.y * scale
        item = MissionItem(seq=msg.seq, frame=msg.frame, command=msg.command,
                           param1=msg.param1, param2=msg.param2, param3=msg.param3,
                           param4=msg.param4, x_lat_deg=lat, y_lon_deg=lon, z_m=float(msg.z),
                           autocontinue=msg.autocontinue, mission_type=msg.mission_type)
        error = self._check_item(item)
        if error is not None:
            self.upload = None
            log.warning("mission item rejected", extra={"seq": item.seq, "result": error})
            said = self.personality.item_refused_text()
            if said is not None:  # PX4: the text, then the NACK (mavlink_mission.cpp)
                self.statustext(*said)
            self._mission_ack(error, up.mission_type)
            return
        up.items.append(item)
        now = self.clock()
        up.last_progress_s = now
        if len(up.items) < up.count:
            self._request_next(now)
            return
        self.upload = None
        if self.options.upload_timeout:
            log.warning("fault: upload never acknowledged", extra={"count": up.count})
            return
        if up.mission_type == MISSION:
            # the model's mission starts with home: a placeholder where the wire has none
            home = [MissionItem(seq=0, frame=0, command=CMD_NAV_WAYPOINT)]
            self.vehicle.set_mission(home * self._offset(MISSION) + up.items)
            self.statustext(f"Flight plan received ({up.count - 1} items)")
        else:
            self.vehicle.set_fence(up.items)
            self.statustext(f"Fence received ({up.count} items)")
        self._mission_ack(mavlink.MAV_MISSION_ACCEPTED, up.mission_type)
        self._last_mission_current = -1

    def _check_item(self, item: MissionItem) -> int | None:
        allowed = MISSION_COMMANDS if item.mission_type == MISSION else FENCE_COMMANDS
        if item.seq == 0 and item.mission_type == MISSION and not self._offset(MISSION):
            return None  # home: overwritten anyway
        own = self.personality.check_item(item)
        if own is not None:
            return own
        if item.command not in allowed:
            return int(mavlink.MAV_MISSION_UNSUPPORTED)
        if item.frame not in FRAMES_RELATIVE | FRAMES_ABSOLUTE | {2}:  # 2 = MISSION
            return int(mavlink.MAV_MISSION_UNSUPPORTED_FRAME)
        nav_without_position = item.command in (CMD_NAV_TAKEOFF, CMD_NAV_RETURN_TO_LAUNCH,
                                                CMD_NAV_LAND)
        if not nav_without_position and item.command in (CMD_NAV_WAYPOINT, *FENCE_COMMANDS):
            if not -90.0 <= item.x_lat_deg <= 90.0 or (item.x_lat_deg == 0 and
                                                        item.y_lon_deg == 0):
                return int(mavlink.MAV_MISSION_INVALID_PARAM5_X)
            if not -180.0 <= item.y_lon_deg <= 180.0:
                return int(mavlink.MAV_MISSION_INVALID_PARAM6_Y)
        if item.command == CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION and item.param1 < 3:
            return int(mavlink.MAV_MISSION_INVALID_PARAM1)
        return None

    def _mission_request(self, msg: Any, as_int: bool) -> None:
        items = self._stored(msg.mission_type)
        off = self._offset(msg.mission_type)
        if not 0 <= msg.seq < len(items) - off:
            self._mission_ack(mavlink.MAV_MISSION_INVALID_SEQUENCE, msg.mission_type)
            return
        it = replace(items[msg.seq + off], seq=msg.seq)
        current = int(msg.mission_type == MISSION and msg.seq + off == self.vehicle.mission_current)
        if as_int:
            scale = 1e7 if it.command in LOCATED_COMMANDS else 1.0
            self.mav.mission_item_int_send(
                *self.gcs, it.seq, it.frame, it.command, current, it.autocontinue,
                it.param1, it.param2, it.param3, it.param4, round(it.x_lat_deg * scale),
                round(it.y_lon_deg * scale), it.z_m, msg.mission_type)
        else:
            self.mav.mission_item_send(
                *self.gcs, it.seq, it.frame, it.command, current, it.autocontinue,
                it.param1, it.param2, it.param3, it.param4, it.x_lat_deg, it.y_lon_deg,
                it.z_m, msg.mission_type)


def _to_us(seconds: float) -> int:
    """Simulated seconds as whole microseconds (rounded)."""
    return round(seconds * 1e6)


def _after(t_us: int, interval_us: int) -> int:
    """The first multiple of ``interval_us`` after ``t_us``."""
    return (t_us // interval_us + 1) * interval_us

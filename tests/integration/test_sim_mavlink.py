"""``uav-sim`` as a real process on loopback UDP and TCP, driven with raw pymavlink.

Each test starts ``python -m uavcov.onboard.sim`` on a free port, waits for its JSON ready
line and then for MAVLink messages, always with deadlines (never a fixed sleep), and stops
it with SIGTERM, expecting exit status 0.
"""

from __future__ import annotations

import json
import os
import select
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink import mavutil

from uavcov.common.argv import option
from uavcov.common.geometry import EnuFrame

ROOT = Path(__file__).resolve().parents[2]
HOME = (-42.882, 147.327, 51.0)  # Hobart: far from the simulator's default home
SPEEDUP = 40.0
START_TIMEOUT_S = 20.0
REL = mavutil.mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
#: Five waypoints around home, metres east/north.
SQUARE_ENU_M = [(80.0, 0.0), (80.0, 80.0), (0.0, 120.0), (-80.0, 80.0), (-60.0, -40.0)]
GUIDED, AUTO, RTL = 4, 3, 6

StartSim = Callable[..., "Gcs"]
Item = tuple[int, int, float, float, float, float, float, float, float]  # frame, cmd, p1-4, xyz


def waypoint_items(points_enu_m: list[tuple[float, float]], alt_m: float = 20.0,
                   takeoff: bool = True) -> list[Item]:
    """Home placeholder, TAKEOFF, the WAYPOINTs, RETURN_TO_LAUNCH (an ArduPilot mission)."""
    frame = EnuFrame(*HOME)
    m = mavutil.mavlink
    items: list[Item] = [(REL, m.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, HOME[0], HOME[1], 0.0)]
    if takeoff:
        items.append((REL, m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0.0, 0.0, alt_m))
    for e, n in points_enu_m:
        lat, lon, _ = frame.to_geodetic([[e, n, 0.0]])[0].tolist()
        items.append((REL, m.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, lat, lon, alt_m))
    items.append((REL, m.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, 0.0, 0.0, 0.0))
    return items


class Gcs:
    """A raw pymavlink ground station talking to one simulator process."""

    def __init__(self, proc: subprocess.Popen[str], listen: str) -> None:
        self.proc = proc
        self.listen = listen
        scheme, host, port = listen.split(":")
        url = f"udpout:{host}:{port}" if scheme == "udp" else f"tcp:{host}:{port}"
        self.conn: Any = mavutil.mavlink_connection(url, source_system=255, source_component=190,
                                                    dialect="ardupilotmega")
        self.mav: Any = self.conn.mav
        self.texts: list[str] = []
        self.target = (1, 1)  # the vehicle's system and component ids, from its heartbeat

    def hello(self) -> Any:
        """Announce ourselves (UDP: the sim talks to whoever sent first); the first HEARTBEAT."""
        self.conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS,
                                     mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        hb = self.recv("HEARTBEAT", timeout_s=5.0)
        self.target = (hb.get_srcSystem(), hb.get_srcComponent())
        self.mav = self.conn.mav  # pymavlink switched to MAVLink 2 on the first v2 packet
        return hb

    def recv(self, types: str | list[str], timeout_s: float = 5.0,
             cond: Callable[[Any], bool] | None = None) -> Any:
        """The next message of ``types`` satisfying ``cond``; fails after ``timeout_s``."""
        msg = self.maybe_recv(types, timeout_s, cond)
        if msg is None:
            pytest.fail(f"no {types} within {timeout_s} s (statustexts: {self.texts[-5:]})")
        return msg

    def maybe_recv(self, types: str | list[str], timeout_s: float,
                   cond: Callable[[Any], bool] | None = None) -> Any:
        """Like :meth:`recv` but returns None on timeout."""
        wanted = [types] if isinstance(types, str) else list(types)
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            msg = self.conn.recv_match(type=[*wanted, "STATUSTEXT"], blocking=True,
                                       timeout=min(left, 0.5))
            if msg is None:
                continue
            if msg.get_type() == "STATUSTEXT":
                self.texts.append(msg.text)
                if "STATUSTEXT" not in wanted:
                    continue
            if cond is None or cond(msg):
                return msg
        return None

    def saw_text(self, part: str, timeout_s: float = 5.0) -> str:
        """A STATUSTEXT containing ``part``, already seen or arriving within ``timeout_s``."""
        for text in self.texts:
            if part in text:
                return text
        return str(self.recv("STATUSTEXT", timeout_s, cond=lambda t: part in t.text).text)

    def command(self, command: int, *params: float, timeout_s: float = 5.0) -> int:
        """COMMAND_LONG; the MAV_RESULT of its COMMAND_ACK."""
        p = [*params, *([0.0] * (7 - len(params)))]
        self.mav.command_long_send(*self.target, command, 0, *p)
        ack = self.recv("COMMAND_ACK", timeout_s, cond=lambda m: m.command == command)
        return int(ack.result)

    def set_mode(self, mode: int) -> int:
        return self.command(mavutil.mavlink.MAV_CMD_DO_SET_MODE,
                            mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode)

    def wait_ready(self, timeout_s: float = 10.0) -> None:
        """GPS 3D fix and the prearm check healthy in SYS_STATUS."""
        prearm = mavutil.mavlink.MAV_SYS_STATUS_PREARM_CHECK
        self.recv("GPS_RAW_INT", timeout_s, cond=lambda m: m.fix_type >= 3)
        self.recv("SYS_STATUS", timeout_s,
                  cond=lambda m: m.onboard_control_sensors_health & prearm)

    def upload(self, items: list[Item], mission_type: int = 0, timeout_s: float = 5.0,
               use_int: bool = True) -> tuple[Any, list[tuple[str, int]]]:
        """Upload; answer every request with MISSION_ITEM_INT (or the float MISSION_ITEM).

        Returns the MISSION_ACK (None if none came within ``timeout_s``) and the requests.
        """
        self.mav.mission_count_send(*self.target, len(items), mission_type)
        requests: list[tuple[str, int]] = []
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            msg = self.maybe_recv(["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"],
                                  left, cond=lambda m: m.mission_type == mission_type)
            if msg is None:
                break
            if msg.get_type() == "MISSION_ACK":
                return msg, requests
            requests.append((msg.get_type(), msg.seq))
            frame, cmd, p1, p2, p3, p4, x, y, z = items[msg.seq]
            if use_int:
                self.mav.mission_item_int_send(*self.target, msg.seq, frame, cmd, 0, 1,
                                               p1, p2, p3, p4, round(x * 1e7), round(y * 1e7),
                                               z, mission_type)
            else:
                self.mav.mission_item_send(*self.target, msg.seq, frame - 3 if frame > 4 else frame,
                                           cmd, 0, 1, p1, p2, p3, p4, x, y, z, mission_type)
        return None, requests

    def download(self, mission_type: int = 0, use_int: bool = True) -> list[Any]:
        """Read the stored mission back with MISSION_REQUEST_INT (or MISSION_REQUEST)."""
        self.mav.mission_request_list_send(*self.target, mission_type)
        count = self.recv("MISSION_COUNT", cond=lambda m: m.mission_type == mission_type).count
        kind = "MISSION_ITEM_INT" if use_int else "MISSION_ITEM"
        out = []
        for seq in range(count):
            if use_int:
                self.mav.mission_request_int_send(*self.target, seq, mission_type)
            else:
                self.mav.mission_request_send(*self.target, seq, mission_type)
            out.append(self.recv(kind, cond=_seq_is(seq)))
        self.mav.mission_ack_send(*self.target, mavutil.mavlink.MAV_MISSION_ACCEPTED, mission_type)
        return out

    def arm_takeoff(self, alt_m: float = 20.0) -> None:
        m = mavutil.mavlink
        self.wait_ready()
        assert self.set_mode(GUIDED) == m.MAV_RESULT_ACCEPTED
        assert self.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED
        assert self.command(m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt_m) == \
            m.MAV_RESULT_ACCEPTED


def _seq_is(seq: int) -> Callable[[Any], bool]:
    return lambda msg: bool(msg.seq == seq)


def _free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _read_ready_line(proc: subprocess.Popen[str], timeout_s: float) -> dict[str, Any]:
    assert proc.stdout is not None
    deadline = time.monotonic() + timeout_s
    while (left := deadline - time.monotonic()) > 0:
        readable, _, _ = select.select([proc.stdout], [], [], left)
        if readable:
            line = proc.stdout.readline()
            if not line:
                break
            doc = json.loads(line)
            assert doc["ready"] is True
            return dict(doc)
    proc.kill()
    _, err = proc.communicate(timeout=5)
    pytest.fail(f"uav-sim not ready within {timeout_s} s; stderr:\n{err}")


@pytest.fixture
def start_sim() -> Iterator[Callable[..., Gcs]]:
    """``start_sim(*flags, transport="udp")``: a running simulator and a GCS connected to it."""
    started: list[Gcs] = []

    def start(*flags: str, transport: str = "udp", speedup: float = SPEEDUP) -> Gcs:
        kind = socket.SOCK_DGRAM if transport == "udp" else socket.SOCK_STREAM
        listen = f"{transport}:127.0.0.1:{_free_port(kind)}"
        home = ",".join(str(x) for x in HOME)
        proc = subprocess.Popen(
            [sys.executable, "-m", "uavcov.onboard.sim", option("listen", listen),
             option("home", home), option("speedup", speedup), option("seed", 3), *flags],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
        ready = _read_ready_line(proc, START_TIMEOUT_S)
        assert ready["listen"] == listen
        gcs = Gcs(proc, listen)
        started.append(gcs)
        gcs.hello()
        return gcs

    yield start
    for gcs in started:
        gcs.conn.close()
        if gcs.proc.poll() is None:
            gcs.proc.send_signal(signal.SIGTERM)
        try:
            rc = gcs.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            gcs.proc.kill()
            gcs.proc.wait()
            pytest.fail("uav-sim did not exit on SIGTERM")
        assert gcs.proc.stderr is not None
        gcs.proc.stderr.close()
        assert gcs.proc.stdout is not None
        gcs.proc.stdout.close()
        assert rc == 0, f"uav-sim exited {rc}"


# ---- heartbeat, streams ------------------------------------------------------------------------


@pytest.mark.parametrize("transport", ["udp", "tcp"])
def test_heartbeat_says_arducopter_quadrotor_with_custom_mode(start_sim: StartSim,
                                                             transport: str) -> None:
    gcs = start_sim(transport=transport)
    hb = gcs.recv("HEARTBEAT")
    m = mavutil.mavlink
    assert hb.type == m.MAV_TYPE_QUADROTOR
    assert hb.autopilot == m.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.base_mode & m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED
    assert gcs.conn.WIRE_PROTOCOL_VERSION == "2.0"
    for kind in ("SYS_STATUS", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "GPS_RAW_INT",
                 "ATTITUDE", "EKF_STATUS_REPORT", "EXTENDED_SYS_STATE", "MISSION_CURRENT"):
        gcs.recv(kind)


def test_position_is_reported_near_home_with_gps_noise(start_sim: StartSim) -> None:
    gcs = start_sim()
    gcs.wait_ready()
    pos = gcs.recv("GLOBAL_POSITION_INT")
    frame = EnuFrame(*HOME)
    e, n, _ = frame.to_enu(pos.lat * 1e-7, pos.lon * 1e-7, HOME[2])[0]
    assert abs(e) < 5
    assert abs(n) < 5
    assert abs(pos.alt / 1000 - HOME[2]) < 5


def test_simulated_time_runs_at_the_speedup(start_sim: StartSim) -> None:
    gcs = start_sim(speedup=50.0)
    first = gcs.recv("GLOBAL_POSITION_INT")
    t0 = time.monotonic()
    last = gcs.recv("GLOBAL_POSITION_INT", cond=lambda m: time.monotonic() - t0 > 1.0)
    ratio = (last.time_boot_ms - first.time_boot_ms) / 1000 / (time.monotonic() - t0)
    assert 40 < ratio < 56  # keeps up at 50x


def test_set_message_interval_changes_the_stream_rate(start_sim: StartSim) -> None:
    gcs = start_sim(speedup=20.0)
    m = mavutil.mavlink

    def period_sim_s() -> float:
        """Median spacing of GLOBAL_POSITION_INT in simulated time (robust to a lost packet)."""
        stamps = [gcs.recv("GLOBAL_POSITION_INT").time_boot_ms for _ in range(12)]
        return float(np.median(np.diff(stamps))) / 1000

    assert period_sim_s() == pytest.approx(0.1, abs=0.01)  # 10 Hz by default
    assert gcs.command(m.MAV_CMD_SET_MESSAGE_INTERVAL,
                       m.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 500_000) == m.MAV_RESULT_ACCEPTED
    assert period_sim_s() == pytest.approx(0.5, abs=0.01)
    assert gcs.command(m.MAV_CMD_SET_MESSAGE_INTERVAL,
                       m.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 0) == m.MAV_RESULT_ACCEPTED
    assert period_sim_s() == pytest.approx(0.1, abs=0.01)  # 0 = back to the default


# ---- mission protocol ------------------------------------------------------------------------


@pytest.mark.parametrize(("flags", "request_kind"), [
    ((), "MISSION_REQUEST"),
    (("--request-int",), "MISSION_REQUEST_INT"),
])
@pytest.mark.parametrize("transport", ["udp", "tcp"])
def test_upload_five_waypoints_and_read_them_back(start_sim: StartSim, flags: tuple[str, ...],
                                                  request_kind: str, transport: str) -> None:
    gcs = start_sim(*flags, transport=transport, speedup=20.0)
    items = waypoint_items(SQUARE_ENU_M)
    ack, requests = gcs.upload(items)
    assert ack is not None
    assert ack.type == mavutil.mavlink.MAV_MISSION_ACCEPTED
    assert {kind for kind, _ in requests} == {request_kind}
    assert sorted({seq for _, seq in requests}) == list(range(len(items)))
    for use_int in (True, False):
        back = gcs.download(use_int=use_int)
        assert len(back) == len(items)
        assert back[0].x != 0  # item 0 is home, as on ArduPilot
        for got, want in zip(back[1:], items[1:], strict=True):
            assert got.command == want[1]
            scale, tol = (1e-7, 1.5e-7) if use_int else (1.0, 1e-5)  # MISSION_ITEM: float32
            assert got.x * scale == pytest.approx(want[6], abs=tol)
            assert got.y * scale == pytest.approx(want[7], abs=tol)
            assert got.z == pytest.approx(want[8])


def test_duplicate_requests_still_end_in_an_accepted_upload(start_sim: StartSim) -> None:
    gcs = start_sim("--duplicate-requests", speedup=20.0)
    items = waypoint_items(SQUARE_ENU_M)
    ack, requests = gcs.upload(items)
    assert ack.type == mavutil.mavlink.MAV_MISSION_ACCEPTED
    assert len(requests) > len(items)  # asked more than once for some seq
    assert len(gcs.download()) == len(items)


def test_upload_with_float_mission_items_is_accepted(start_sim: StartSim) -> None:
    gcs = start_sim(speedup=20.0)
    items = waypoint_items(SQUARE_ENU_M)
    ack, _ = gcs.upload(items, use_int=False)
    assert ack.type == mavutil.mavlink.MAV_MISSION_ACCEPTED
    back = gcs.download()
    assert back[2].x * 1e-7 == pytest.approx(items[2][6], abs=1e-5)


def test_silent_client_gets_the_item_re_requested_then_cancelled(start_sim: StartSim) -> None:
    gcs = start_sim(speedup=20.0)
    gcs.mav.mission_count_send(1, 1, 3, 0)
    first = gcs.recv("MISSION_REQUEST", cond=lambda m: m.seq == 0)
    again = gcs.recv("MISSION_REQUEST", cond=lambda m: m.seq == 0)
    assert first.seq == again.seq == 0
    # given up 8 wall seconds after the last progress, whatever the speedup
    ack = gcs.recv("MISSION_ACK", timeout_s=12.0)
    assert ack.type == mavutil.mavlink.MAV_MISSION_OPERATION_CANCELLED


def test_unsupported_command_in_an_upload_is_nacked(start_sim: StartSim) -> None:
    gcs = start_sim(speedup=20.0)
    items = waypoint_items(SQUARE_ENU_M[:1])
    items[1] = (REL, 31337, 0, 0, 0, 0, 0, 0, 0)
    ack, _ = gcs.upload(items)
    assert ack.type == mavutil.mavlink.MAV_MISSION_UNSUPPORTED


def test_exclusion_fence_is_stored_and_read_back(start_sim: StartSim) -> None:
    gcs = start_sim(speedup=20.0)
    m = mavutil.mavlink
    frame = EnuFrame(*HOME)
    square = [(20.0, 20.0), (40.0, 20.0), (40.0, 40.0), (20.0, 40.0)]
    items: list[Item] = []
    for e, n in square:
        lat, lon, _ = frame.to_geodetic([[e, n, 0.0]])[0].tolist()
        items.append((m.MAV_FRAME_GLOBAL_INT, m.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
                      4, 0, 0, 0, lat, lon, 0.0))
    ack, _ = gcs.upload(items, mission_type=m.MAV_MISSION_TYPE_FENCE)
    assert ack.type == m.MAV_MISSION_ACCEPTED
    back = gcs.download(mission_type=m.MAV_MISSION_TYPE_FENCE)
    assert [b.command for b in back] == [m.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION] * 4
    assert [b.param1 for b in back] == [4.0] * 4
    assert len(gcs.download()) == 1  # the flight plan is untouched: home only


def test_an_enabled_fence_crossed_in_auto_triggers_rtl_with_a_critical_text(
        start_sim: StartSim) -> None:
    gcs = start_sim()
    m = mavutil.mavlink
    frame = EnuFrame(*HOME)
    across_first_leg = [(30.0, -10.0), (50.0, -10.0), (50.0, 10.0), (30.0, 10.0)]
    fence: list[Item] = []
    for e, n in across_first_leg:
        lat, lon, _ = frame.to_geodetic([[e, n, 0.0]])[0].tolist()
        fence.append((m.MAV_FRAME_GLOBAL_INT, m.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
                      4, 0, 0, 0, lat, lon, 0.0))
    assert gcs.upload(fence, mission_type=m.MAV_MISSION_TYPE_FENCE)[0].type == \
        m.MAV_MISSION_ACCEPTED
    assert gcs.upload(waypoint_items(SQUARE_ENU_M))[0].type == m.MAV_MISSION_ACCEPTED
    assert gcs.command(m.MAV_CMD_DO_FENCE_ENABLE, 1) == m.MAV_RESULT_ACCEPTED
    gcs.saw_text("Fence enabled")
    gcs.arm_takeoff()
    gcs.recv("HEARTBEAT", cond=lambda hb: hb.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED)
    assert gcs.set_mode(AUTO) == m.MAV_RESULT_ACCEPTED
    text = gcs.recv("STATUSTEXT", timeout_s=20.0, cond=lambda t: "Fence Breached" in t.text)
    assert text.severity == m.MAV_SEVERITY_CRITICAL
    assert text.text == "Fence Breached: exclusion polygon 1"
    gcs.recv("HEARTBEAT", cond=lambda hb: hb.custom_mode == RTL)


def test_fence_enable_accepts_0_and_1_only(start_sim: StartSim) -> None:
    gcs = start_sim()
    m = mavutil.mavlink
    assert gcs.command(m.MAV_CMD_DO_FENCE_ENABLE, 0) == m.MAV_RESULT_ACCEPTED
    assert gcs.command(m.MAV_CMD_DO_FENCE_ENABLE, 2) == m.MAV_RESULT_UNSUPPORTED


def test_fault_fence_enable_refuse(start_sim: StartSim) -> None:
    gcs = start_sim("--fault-fence-enable-refuse")
    m = mavutil.mavlink
    assert gcs.command(m.MAV_CMD_DO_FENCE_ENABLE, 1) == m.MAV_RESULT_FAILED
    gcs.saw_text("Fence: enable refused")


def test_clear_all_leaves_only_home(start_sim: StartSim) -> None:
    gcs = start_sim(speedup=20.0)
    gcs.upload(waypoint_items(SQUARE_ENU_M))
    gcs.mav.mission_clear_all_send(1, 1, 0)
    assert gcs.recv("MISSION_ACK").type == mavutil.mavlink.MAV_MISSION_ACCEPTED
    assert len(gcs.download()) == 1


# ---- flying ----------------------------------------------------------------------------------


@pytest.mark.parametrize("transport", ["udp", "tcp"])
def test_guided_takeoff_auto_mission_then_rtl_lands_and_disarms(start_sim: StartSim,
                                                                transport: str) -> None:
    gcs = start_sim(transport=transport)
    m = mavutil.mavlink
    items = waypoint_items(SQUARE_ENU_M)
    ack, _ = gcs.upload(items)
    assert ack.type == m.MAV_MISSION_ACCEPTED
    gcs.arm_takeoff()
    gcs.recv("HEARTBEAT", cond=lambda hb: hb.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED)
    assert gcs.set_mode(AUTO) == m.MAV_RESULT_ACCEPTED
    reached: list[int] = []
    last_seq = len(items) - 1
    while not reached or reached[-1] < last_seq - 1:
        reached.append(gcs.recv("MISSION_ITEM_REACHED", timeout_s=20.0).seq)
    assert reached == list(range(1, last_seq))  # takeoff + the waypoints, from 1, in order
    gcs.recv("MISSION_CURRENT", cond=lambda mc: mc.seq == last_seq)
    assert gcs.command(m.MAV_CMD_NAV_RETURN_TO_LAUNCH) == m.MAV_RESULT_ACCEPTED
    gcs.recv("HEARTBEAT", cond=lambda hb: hb.custom_mode == RTL)
    gcs.recv("EXTENDED_SYS_STATE", timeout_s=30.0,
             cond=lambda s: s.landed_state == m.MAV_LANDED_STATE_ON_GROUND)
    hb = gcs.recv("HEARTBEAT", cond=lambda hb: not hb.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED)
    assert hb.custom_mode == RTL
    pos = gcs.recv("GLOBAL_POSITION_INT")
    e, n, _ = EnuFrame(*HOME).to_enu(pos.lat * 1e-7, pos.lon * 1e-7, HOME[2])[0]
    assert (e**2 + n**2) ** 0.5 < 5.0
    assert abs(pos.relative_alt) < 2000


def test_mission_rtl_item_ends_landed_and_disarmed(start_sim: StartSim) -> None:
    gcs = start_sim()
    m = mavutil.mavlink
    items = waypoint_items(SQUARE_ENU_M[:2])
    gcs.upload(items)
    gcs.arm_takeoff()
    assert gcs.set_mode(AUTO) == m.MAV_RESULT_ACCEPTED
    reached = [gcs.recv("MISSION_ITEM_REACHED", timeout_s=20.0).seq for _ in items[1:]]
    assert reached == list(range(1, len(items)))
    gcs.recv("HEARTBEAT", cond=lambda hb: not hb.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED)


def test_arming_before_ready_is_refused_with_a_prearm_text(start_sim: StartSim) -> None:
    gcs = start_sim("--ready-after-s", "100000")
    m = mavutil.mavlink
    assert gcs.set_mode(GUIDED) == m.MAV_RESULT_ACCEPTED  # GUIDED is accepted at boot
    assert gcs.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_FAILED
    gcs.saw_text("PreArm: GPS not ready")
    assert gcs.recv("GPS_RAW_INT").fix_type < 3
    prearm = m.MAV_SYS_STATUS_PREARM_CHECK
    assert not gcs.recv("SYS_STATUS").onboard_control_sensors_health & prearm


def test_armed_without_takeoff_disarms_itself(start_sim: StartSim) -> None:
    gcs = start_sim(speedup=20.0)
    m = mavutil.mavlink
    gcs.wait_ready()
    gcs.set_mode(GUIDED)
    assert gcs.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED
    armed = m.MAV_MODE_FLAG_SAFETY_ARMED
    gcs.recv("HEARTBEAT", cond=lambda hb: hb.base_mode & armed)
    t0 = time.monotonic()
    gcs.recv("HEARTBEAT", timeout_s=5.0, cond=lambda hb: not hb.base_mode & armed)
    assert time.monotonic() - t0 > 0.3  # 10 s simulated at 20x, less the time to see it armed


def test_auto_without_takeoff_item_is_refused_on_the_ground(start_sim: StartSim) -> None:
    gcs = start_sim()
    m = mavutil.mavlink
    gcs.upload(waypoint_items(SQUARE_ENU_M, takeoff=False))
    gcs.wait_ready()
    gcs.set_mode(GUIDED)
    assert gcs.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED
    assert gcs.set_mode(AUTO) == m.MAV_RESULT_FAILED
    gcs.saw_text("Missing Takeoff")


def test_set_mode_message_changes_the_mode(start_sim: StartSim) -> None:
    gcs = start_sim()
    m = mavutil.mavlink
    gcs.mav.set_mode_send(1, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, GUIDED)
    ack = gcs.recv("COMMAND_ACK", cond=lambda a: a.command == m.MAVLINK_MSG_ID_SET_MODE)
    assert ack.result == m.MAV_RESULT_ACCEPTED  # as ArduPilot: acked with the message id
    gcs.recv("HEARTBEAT", cond=lambda hb: hb.custom_mode == GUIDED)


def test_autopilot_version_and_home_position_on_request(start_sim: StartSim) -> None:
    gcs = start_sim()
    m = mavutil.mavlink
    assert gcs.command(m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == 0
    caps = gcs.recv("AUTOPILOT_VERSION").capabilities
    assert caps & m.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    assert caps & m.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    assert gcs.command(m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_HOME_POSITION) == 0
    home = gcs.recv("HOME_POSITION")
    assert home.latitude * 1e-7 == pytest.approx(HOME[0], abs=1e-6)


def test_unknown_command_is_acked_unsupported(start_sim: StartSim) -> None:
    gcs = start_sim()
    assert gcs.command(31010) == mavutil.mavlink.MAV_RESULT_UNSUPPORTED


def test_second_tcp_client_is_turned_away(start_sim: StartSim) -> None:
    gcs = start_sim(transport="tcp")
    _, host, port = gcs.listen.split(":")
    with socket.create_connection((host, int(port)), timeout=5) as other:
        other.settimeout(5)
        assert other.recv(100) == b""  # closed at once: one client per port
    gcs.recv("HEARTBEAT")


def test_cpu_use_at_1x_is_small(start_sim: StartSim) -> None:
    stat = Path("/proc/self/stat")
    if not stat.exists():
        pytest.skip("needs /proc")
    gcs = start_sim(speedup=1.0)
    gcs.recv("GLOBAL_POSITION_INT")

    def cpu_s() -> float:
        fields = Path(f"/proc/{gcs.proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

    c0, t0 = cpu_s(), time.monotonic()
    while time.monotonic() - t0 < 3.0:
        gcs.recv("GLOBAL_POSITION_INT")
    share = (cpu_s() - c0) / (time.monotonic() - t0)
    assert share < 0.10


# ---- faults ----------------------------------------------------------------------------------


def test_fault_heartbeat_stop(start_sim: StartSim) -> None:
    gcs = start_sim("--fault-heartbeat-stop-at", "20", speedup=20.0)
    gcs.recv("HEARTBEAT")
    gcs.recv("GLOBAL_POSITION_INT", cond=lambda p: p.time_boot_ms > 21_000)
    assert gcs.maybe_recv("HEARTBEAT", timeout_s=1.0) is None  # 20 s simulated without one
    gcs.recv("GLOBAL_POSITION_INT")  # the rest of the telemetry keeps coming


def test_fault_upload_timeout_never_acks(start_sim: StartSim) -> None:
    gcs = start_sim("--fault-upload-timeout", speedup=20.0)
    items = waypoint_items(SQUARE_ENU_M)
    ack, requests = gcs.upload(items, timeout_s=1.5)
    assert ack is None
    assert {seq for _, seq in requests} == set(range(len(items)))
    assert len(gcs.download()) == 1  # nothing stored


def test_fault_arm_refuse(start_sim: StartSim) -> None:
    gcs = start_sim("--fault-arm-refuse")
    m = mavutil.mavlink
    gcs.wait_ready()
    gcs.set_mode(GUIDED)
    assert gcs.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_FAILED
    gcs.saw_text("PreArm")
    hb = gcs.recv("HEARTBEAT")
    assert not hb.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED


def test_fault_mode_reject(start_sim: StartSim) -> None:
    gcs = start_sim("--fault-mode-reject", "AUTO")
    m = mavutil.mavlink
    gcs.upload(waypoint_items(SQUARE_ENU_M))
    gcs.arm_takeoff()
    assert gcs.set_mode(AUTO) == m.MAV_RESULT_FAILED
    assert "AUTO" in gcs.saw_text("mode change to")
    assert gcs.set_mode(RTL) == m.MAV_RESULT_ACCEPTED


def test_fault_stuck_waypoint_is_never_reached(start_sim: StartSim) -> None:
    gcs = start_sim("--fault-stuck-waypoint", "3")
    m = mavutil.mavlink
    gcs.upload(waypoint_items(SQUARE_ENU_M))
    gcs.arm_takeoff()
    assert gcs.set_mode(AUTO) == m.MAV_RESULT_ACCEPTED
    assert [gcs.recv("MISSION_ITEM_REACHED", timeout_s=20.0).seq for _ in range(2)] == [1, 2]
    t0 = gcs.recv("GLOBAL_POSITION_INT").time_boot_ms
    assert gcs.maybe_recv("MISSION_ITEM_REACHED", timeout_s=2.0) is None  # 80 s simulated
    assert gcs.recv("GLOBAL_POSITION_INT").time_boot_ms - t0 > 60_000
    assert gcs.recv("MISSION_CURRENT").seq == 3


def test_fault_low_battery(start_sim: StartSim) -> None:
    gcs = start_sim("--fault-low-battery-at", "30", speedup=20.0)
    assert gcs.recv("SYS_STATUS").battery_remaining > 90
    gcs.recv("SYS_STATUS", timeout_s=5.0, cond=lambda s: s.battery_remaining <= 10)
    gcs.saw_text("Battery 1 is low")


def test_energy_battery_leg_speed_and_swap(start_sim: StartSim) -> None:
    """With the energy model the battery drains by it (BATTERY_STATUS energy_consumed at
    1 Hz), a mission DO_CHANGE_SPEED sets the leg's ground speed, and --swap-after-s
    swaps the battery once the vehicle has landed and disarmed."""
    gcs = start_sim("--battery-wh=59.29", "--p-hover-w=122.7", "--p-cruise-w=114.8",
                    "--cruise-mps=6.94", "--climb-j-per-m=48", "--descent-fraction=0.85",
                    "--swap-after-s=5", "--wind=2,1")
    m = mavutil.mavlink
    items = waypoint_items(SQUARE_ENU_M[:1])
    items.insert(2, (m.MAV_FRAME_MISSION, m.MAV_CMD_DO_CHANGE_SPEED, 1, 4.0, -1, 0, 0, 0, 0))
    ack, _ = gcs.upload(items)
    assert ack.type == m.MAV_MISSION_ACCEPTED
    assert gcs.download()[2].param2 == 4.0
    full = gcs.recv("BATTERY_STATUS")
    assert (full.energy_consumed, full.battery_remaining) == (0, 100)
    gcs.arm_takeoff()
    assert gcs.set_mode(AUTO) == m.MAV_RESULT_ACCEPTED
    gcs.recv("MISSION_CURRENT", timeout_s=20.0, cond=lambda mc: mc.seq == 3)  # on the leg
    fast = gcs.recv("VFR_HUD", timeout_s=20.0, cond=lambda h: h.groundspeed > 3.9)
    assert fast.groundspeed < 4.1  # 4 m/s, not --speed-mps 10
    gcs.recv("HEARTBEAT", timeout_s=30.0,
             cond=lambda hb: not hb.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED)
    used = gcs.recv("BATTERY_STATUS", cond=lambda b: b.energy_consumed > 0)
    assert 0 < used.battery_remaining < 100
    assert used.energy_consumed > 20 * 48 * 1.85 / 100  # at least the climb and descent
    gcs.saw_text("Battery swapped (simulated)", timeout_s=10.0)
    swapped = gcs.recv("BATTERY_STATUS", cond=lambda b: b.energy_consumed == 0)
    assert swapped.battery_remaining == 100
    assert gcs.command(m.MAV_CMD_DO_CHANGE_SPEED, 1, 6.0, -1) == m.MAV_RESULT_ACCEPTED
    assert gcs.command(m.MAV_CMD_DO_CHANGE_SPEED, 2, 1.0, -1) == m.MAV_RESULT_UNSUPPORTED


# ---- command line ----------------------------------------------------------------------------


def test_config_file_sets_the_same_keys_as_the_flags(start_sim: StartSim, tmp_path: Path) -> None:
    conf = tmp_path / "sim.toml"
    conf.write_text('sysid = 7\nspeed_mps = 12.0\nhome = [47.0, 8.0, 400.0]\n'
                    '"fault-arm-refuse" = true\n', encoding="utf-8")
    gcs = start_sim("--config", str(conf))  # the fixture's --home overrides the file's
    hb = gcs.recv("HEARTBEAT")
    assert hb.get_srcSystem() == 7
    pos = gcs.recv("GLOBAL_POSITION_INT")
    assert pos.lat * 1e-7 == pytest.approx(HOME[0], abs=1e-4)
    gcs.wait_ready()
    m = mavutil.mavlink
    assert gcs.set_mode(GUIDED) == m.MAV_RESULT_ACCEPTED
    assert gcs.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_FAILED  # the fault
    gcs.mav.command_long_send(1, 1, m.MAV_CMD_DO_SET_MODE, 0, 1, AUTO, 0, 0, 0, 0, 0)
    assert gcs.maybe_recv("COMMAND_ACK", 0.5) is None  # addressed to another system: ignored


@pytest.mark.parametrize(("flags", "message"), [
    (["--config", "{tmp}/bad.toml"], "bogus_key"),
    (["--config", "{tmp}/badtype.toml"], "speed_mps"),
    (["--listen", "serial:/dev/ttyS0"], "listen"),
    (["--home", "47.0,8.0"], "home"),
    (["--speedup", "0"], "speedup"),
    (["--fault-mode-reject", "ACRO"], "fault_mode_reject"),
])
def test_bad_arguments_exit_2_naming_the_key(tmp_path: Path, flags: list[str], message: str,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    from uavcov.onboard.sim.cli import main

    (tmp_path / "bad.toml").write_text("bogus_key = 1\n", encoding="utf-8")
    (tmp_path / "badtype.toml").write_text('speed_mps = "fast"\n', encoding="utf-8")
    args = [f.format(tmp=tmp_path) for f in flags]
    assert main(["--listen", "udp:127.0.0.1:0", *args] if args[0] != "--listen" else args) == 2
    assert message in capsys.readouterr().err


def test_sigint_exits_0(start_sim: StartSim) -> None:
    gcs = start_sim()
    gcs.proc.send_signal(signal.SIGINT)
    assert gcs.proc.wait(timeout=10) == 0


def test_udpout_sends_to_a_listening_ground_station() -> None:
    port = _free_port(socket.SOCK_DGRAM)
    conn: Any = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255,
                                           dialect="ardupilotmega")
    proc = subprocess.Popen(
        [sys.executable, "-m", "uavcov.onboard.sim", "--listen", f"udpout:127.0.0.1:{port}",
         "--speedup", "20"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
        cwd=ROOT)
    try:
        _read_ready_line(proc, START_TIMEOUT_S)
        hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=5.0)
        assert hb is not None
        assert hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
        conn.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0, 1, GUIDED,
                                   0, 0, 0, 0, 0)
        deadline = time.monotonic() + 5.0
        ack = None
        while ack is None and time.monotonic() < deadline:
            ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5)
        assert ack is not None
        assert ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED
    finally:
        proc.terminate()
        assert proc.wait(timeout=10) == 0
        assert proc.stdout is not None
        proc.stdout.close()
        conn.close()


def _running(pid: int) -> bool:
    """The process exists and has not exited (a zombie waiting for its reaper has)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    except OSError:  # no procfs: ask the kernel
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        return True
    return stat.rpartition(")")[2].split()[0] not in ("Z", "X")


def test_a_simulator_started_with_parent_pid_exits_when_its_parent_is_killed() -> None:
    # the agent's situation: it starts its simulator, then dies by SIGKILL (no cleanup)
    parent_code = (
        "import os, subprocess, sys\n"
        "p = subprocess.Popen([sys.executable, '-m', 'uavcov.onboard.sim', '--listen',\n"
        "                      'udp:127.0.0.1:0', '--parent-pid', str(os.getpid())],\n"
        "                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)\n"
        "print(p.pid, flush=True)\n"
        "sys.stdin.read()\n")
    parent = subprocess.Popen([sys.executable, "-c", parent_code], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True, cwd=ROOT)
    assert parent.stdout is not None
    assert parent.stdin is not None
    sim_pid = int(parent.stdout.readline())
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while not Path(f"/proc/{sim_pid}").exists() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert _running(sim_pid)
        parent.kill()
        parent.wait(timeout=10)
        deadline = time.monotonic() + 10.0
        while _running(sim_pid) and time.monotonic() < deadline:
            time.sleep(0.02)  # waiting for a condition, with a deadline
        assert not _running(sim_pid), "the simulator outlived its parent"
    finally:
        if _running(sim_pid):
            os.kill(sim_pid, signal.SIGKILL)
        parent.stdout.close()
        parent.stdin.close()

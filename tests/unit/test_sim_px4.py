"""The simulator's PX4 personality (``uav-sim --autopilot=px4``) on the wire.

Most tests drive the I/O shell in-process with a fake link and a fake clock (no socket,
no sleep: simulated time moves only when the test moves the clock) and parse what it sends
with pymavlink; the last one runs ``python -m uavcov.onboard.sim --autopilot=px4`` on
loopback UDP. Every wait has a deadline (simulated seconds for the fake clock, wall
seconds for the process).
"""

from __future__ import annotations

import json
import math
import select
import socket
import struct
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uavcov.common.geometry import EnuFrame
from uavcov.onboard.sim.cli import build, main
from uavcov.onboard.sim.mavlink_server import ServerOptions, SimServer
from uavcov.onboard.sim.model import Faults, SimConfig, Vehicle
from uavcov.onboard.sim.personality import Px4, Px4Mode, make_personality
from uavcov.onboard.sim.testing import MemoryLink

ROOT = Path(__file__).resolve().parents[2]
HOME = (47.397742, 8.545594, 488.0)
REL = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
FRAME_MISSION = mavlink.MAV_FRAME_MISSION
m = mavlink
#: PX4 custom modes: main in bits 16-23, sub in 24-31 (px4_custom_mode.h)
LOITER = (4 << 16) | (3 << 24)
MISSION = (4 << 16) | (4 << 24)
TAKEOFF = (4 << 16) | (2 << 24)
RTL = (4 << 16) | (5 << 24)
LAND = (4 << 16) | (6 << 24)
POSCTL = 3 << 16
ALT_M = 10.0

Item = tuple[int, int, float, float, float, float, int, int, float]  # frame cmd p1-4 x y z


def _latlon_e7(e: float, n: float) -> tuple[int, int]:
    lat, lon, _ = EnuFrame(*HOME).to_geodetic([[e, n, 0.0]])[0].tolist()
    return round(lat * 1e7), round(lon * 1e7)


def px4_mission(points_enu_m: list[tuple[float, float]], shoot_after: int | None = None,
                rtl: bool = True) -> list[Item]:
    """A PX4 mission: NAV_TAKEOFF at home (seq 0), the waypoints, a DO_DIGICAM_CONTROL
    shot after waypoint ``shoot_after`` (0-based), RTL in MAV_FRAME_MISSION."""
    hx, hy = _latlon_e7(0.0, 0.0)
    items: list[Item] = [(REL, m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, hx, hy, ALT_M)]
    for k, (e, n) in enumerate(points_enu_m):
        x, y = _latlon_e7(e, n)
        items.append((REL, m.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, x, y, ALT_M))
        if k == shoot_after:
            items.append((FRAME_MISSION, m.MAV_CMD_DO_DIGICAM_CONTROL, 0, 0, 0, 0, 1, 0, 0.0))
    if rtl:
        items.append((FRAME_MISSION, m.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, 0, 0, 0.0))
    return items


_GCS = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)


class Px4Sim:
    """The server with the PX4 personality on a fake link and clock, and a tiny GCS."""

    def __init__(self, mode_reject: str | None = None, **config: Any) -> None:
        personality = make_personality("px4", mode_reject)
        cfg = personality.adapt(SimConfig(home_lat_deg=HOME[0], home_lon_deg=HOME[1],
                                          home_alt_m=HOME[2], gps_noise_m=0.0, **config))
        self.link = MemoryLink()
        self.clock = [0.0]
        self.server = SimServer(Vehicle(cfg, np.random.default_rng(1)), self.link,
                                ServerOptions(), clock=lambda: self.clock[0],
                                personality=personality)
        self.server.start_clock()
        self.seen: list[Any] = []  # every message the vehicle sent, oldest first
        self._read = 0

    @property
    def vehicle(self) -> Vehicle:
        return self.server.vehicle

    def _new(self) -> list[Any]:
        out = []
        for d in self.link.datagrams[self._read:]:
            out += list(mavlink.MAVLink(None).parse_buffer(d) or [])
        self._read = len(self.link.datagrams)
        self.seen += out
        return out

    def send(self, msg: Any) -> list[Any]:
        """What the vehicle answers right after it receives ``msg``."""
        self._new()
        self.server._receive(msg.pack(_GCS))
        return self._new()

    def wait(self, kind: str, cond: Callable[[Any], bool] = lambda _: True,
             timeout_s: float = 60.0, step_s: float = 0.5) -> Any:
        """Move the clock until a ``kind`` message satisfying ``cond`` comes; fail after
        ``timeout_s`` simulated seconds."""
        end = self.clock[0] + timeout_s
        while self.clock[0] < end:
            self.clock[0] += step_s
            self.server.tick()
            for msg in self._new():
                if msg.get_type() == kind and cond(msg):
                    return msg
        texts = [t.text for t in self.seen if t.get_type() == "STATUSTEXT"][-6:]
        pytest.fail(f"no {kind} within {timeout_s} simulated s (texts: {texts})")

    def run_for(self, seconds: float, step_s: float = 0.5) -> None:
        """Move the clock ``seconds`` simulated seconds on."""
        end = self.clock[0] + seconds
        while self.clock[0] < end:
            self.clock[0] += step_s
            self.server.tick()
            self._new()

    def texts(self) -> list[str]:
        return [t.text for t in self.seen if t.get_type() == "STATUSTEXT"]

    def command(self, command: int, *params: float) -> int:
        """COMMAND_LONG; the MAV_RESULT of its COMMAND_ACK."""
        p = [*params, *([0.0] * (7 - len(params)))]
        answer = self.send(_GCS.command_long_encode(1, 1, command, 0, *p))
        acks = [a for a in answer if a.get_type() == "COMMAND_ACK" and a.command == command]
        assert len(acks) == 1, answer
        return int(acks[0].result)

    def set_mode(self, main: int, sub: int = 0) -> int:
        return self.command(m.MAV_CMD_DO_SET_MODE, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                            main, sub)

    def heartbeat(self) -> Any:
        return self.wait("HEARTBEAT", timeout_s=2.0, step_s=0.25)

    def upload(self, items: list[Item], mission_type: int = 0,
               ) -> tuple[list[tuple[str, int]], list[Any]]:
        """Upload ``items``; the requests (type, seq) and every message after the last."""
        answer = self.send(_GCS.mission_count_encode(1, 1, len(items), mission_type))
        requests: list[tuple[str, int]] = []
        while True:
            reqs = [a for a in answer if a.get_type() in ("MISSION_REQUEST",
                                                          "MISSION_REQUEST_INT")]
            if not reqs:
                return requests, answer
            requests += [(r.get_type(), r.seq) for r in reqs]
            frame, cmd, p1, p2, p3, p4, x, y, z = items[reqs[-1].seq]
            answer = self.send(_GCS.mission_item_int_encode(
                1, 1, reqs[-1].seq, frame, cmd, 0, 1, p1, p2, p3, p4, x, y, z, mission_type))

    def upload_ok(self, items: list[Item], mission_type: int = 0) -> list[Any]:
        """Upload ``items``, which must be accepted; every message after the last."""
        _, answer = self.upload(items, mission_type)
        assert _ack(answer).type == m.MAV_MISSION_ACCEPTED
        return answer

    def ready(self) -> None:
        prearm = m.MAV_SYS_STATUS_PREARM_CHECK
        self.wait("SYS_STATUS", lambda s: bool(s.onboard_control_sensors_health & prearm))


def _ack(answer: list[Any]) -> Any:
    acks = [a for a in answer if a.get_type() == "MISSION_ACK"]
    assert len(acks) == 1, answer
    return acks[0]


# ---- heartbeat and modes -----------------------------------------------------------------------


def test_the_heartbeat_says_px4_from_1_s_and_packs_main_and_sub_mode() -> None:
    sim = Px4Sim(boot_s=3.0)
    sim.server.tick()
    assert sim.send(_GCS.command_long_encode(1, 1, m.MAV_CMD_REQUEST_MESSAGE, 0,
                                             m.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                             0, 0, 0, 0, 0, 0)) == []
    assert sim.seen == []  # PX4 is still starting: nothing on the link, nothing answered
    hb = sim.heartbeat()
    assert 0.99 <= sim.clock[0] <= 1.3
    assert (hb.autopilot, hb.type) == (m.MAV_AUTOPILOT_PX4, m.MAV_TYPE_QUADROTOR)
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
    assert hb.custom_mode == LOITER  # idles in AUTO.LOITER
    assert hb.base_mode & m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.system_status == m.MAV_STATE_BOOT
    later = sim.wait("HEARTBEAT", lambda h: h.system_status == m.MAV_STATE_STANDBY,
                     timeout_s=5.0)
    assert sim.clock[0] >= 3.0
    assert later.custom_mode == LOITER
    assert Px4Mode.from_custom_mode(MISSION).name == "AUTO.MISSION"


def test_do_set_mode_takes_main_and_sub_mode_and_set_mode_the_packed_number() -> None:
    sim = Px4Sim()
    sim.heartbeat()
    assert sim.set_mode(3) == m.MAV_RESULT_ACCEPTED  # POSCTL
    assert sim.heartbeat().custom_mode == POSCTL
    assert sim.set_mode(2) == m.MAV_RESULT_ACCEPTED  # ALTCTL
    assert sim.heartbeat().custom_mode == 2 << 16
    assert sim.set_mode(4, 3) == m.MAV_RESULT_ACCEPTED  # AUTO.LOITER
    assert sim.heartbeat().custom_mode == LOITER
    answer = sim.send(_GCS.set_mode_encode(1, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, POSCTL))
    assert [(a.command, a.result) for a in answer if a.get_type() == "COMMAND_ACK"] == [
        (m.MAV_CMD_DO_SET_MODE, m.MAV_RESULT_ACCEPTED)]
    assert sim.heartbeat().custom_mode == POSCTL
    assert sim.set_mode(6) == m.MAV_RESULT_TEMPORARILY_REJECTED  # OFFBOARD: no setpoints
    assert sim.command(m.MAV_CMD_DO_SET_MODE, 0, 3) == m.MAV_RESULT_UNSUPPORTED


def test_do_set_standard_mode_maps_onto_px4_modes() -> None:
    sim = Px4Sim()
    sim.heartbeat()
    sim.upload_ok(px4_mission([(40.0, 0.0)]))
    for standard, custom in ((1, POSCTL), (6, MISSION), (7, LAND), (5, RTL), (1, POSCTL)):
        assert sim.command(m.MAV_CMD_DO_SET_STANDARD_MODE, standard) == m.MAV_RESULT_ACCEPTED
        assert sim.heartbeat().custom_mode == custom
    assert sim.command(m.MAV_CMD_DO_SET_STANDARD_MODE, 99) == m.MAV_RESULT_UNSUPPORTED


def test_the_mode_reject_fault_takes_px4_mode_names() -> None:
    sim = Px4Sim(mode_reject="AUTO.RTL")
    sim.heartbeat()
    assert sim.set_mode(4, 5) == m.MAV_RESULT_TEMPORARILY_REJECTED
    assert any("AUTO.RTL" in t for t in sim.texts())
    assert sim.set_mode(4, 6) == m.MAV_RESULT_ACCEPTED  # AUTO.LAND is not refused
    with pytest.raises(ValueError, match="fault_mode_reject"):
        make_personality("px4", "GUIDED")


# ---- the mission protocol -----------------------------------------------------------------------


def test_a_mission_is_uploaded_from_seq_0_with_request_int_and_read_back_as_sent() -> None:
    sim = Px4Sim()
    sim.heartbeat()
    items = px4_mission([(40.0, 0.0), (40.0, 40.0)], shoot_after=0)
    requests, answer = sim.upload(items)
    assert requests == [("MISSION_REQUEST_INT", k) for k in range(len(items))]
    assert _ack(answer).type == m.MAV_MISSION_ACCEPTED
    counts = [a for a in sim.send(_GCS.mission_request_list_encode(1, 1, 0))
              if a.get_type() == "MISSION_COUNT"]
    assert [c.count for c in counts] == [len(items)]
    for seq, (frame, cmd, *_params, x, y, z) in enumerate(items):
        back = [a for a in sim.send(_GCS.mission_request_int_encode(1, 1, seq, 0))
                if a.get_type() == "MISSION_ITEM_INT"]
        assert [(b.seq, b.frame, b.command, b.x, b.y, b.z) for b in back] == [
            (seq, frame, cmd, x, y, z)]
    current = sim.wait("MISSION_CURRENT", timeout_s=2.0)
    assert (current.seq, current.total) == (0, len(items))


def _refused(bad: Item) -> list[Item]:
    items = px4_mission([(40.0, 0.0)])
    return [items[0], items[1], bad, items[2]]


@pytest.mark.parametrize(("items", "result"), [
    ([(REL, m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, ALT_M)],
     m.MAV_MISSION_INVALID_PARAM5_X),
    (_refused((REL, m.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, 0, 0, 0.0)),
     m.MAV_MISSION_INVALID_PARAM5_X),
    (_refused((REL, m.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, *_latlon_e7(0.0, 0.0), 15.0)),
     m.MAV_MISSION_INVALID_PARAM7),
], ids=["takeoff-at-0-0", "global-rtl-at-0-0", "global-rtl-with-alt"])
def test_px4_refuses_the_items_it_refuses_with_its_result_and_text(
        items: list[Item], result: int) -> None:
    sim = Px4Sim()
    sim.heartbeat()
    _, answer = sim.upload(items)
    assert _ack(answer).type == result
    texts = [a for a in answer if a.get_type() == "STATUSTEXT"]
    assert [t.text for t in texts] == ["IGN MISSION_ITEM: Invalid item"]
    assert texts[0].severity in (m.MAV_SEVERITY_WARNING, m.MAV_SEVERITY_ERROR)
    assert len(sim.vehicle.mission) == 1  # nothing stored
    assert sim.command(m.MAV_CMD_MISSION_START, 0, 0) == m.MAV_RESULT_DENIED


def test_an_rtl_item_in_the_mission_frame_with_zeros_is_accepted() -> None:
    sim = Px4Sim()
    sim.heartbeat()
    answer = sim.upload_ok(px4_mission([(40.0, 0.0)]))
    assert not [a for a in answer if a.get_type() == "STATUSTEXT"]


def test_mission_start_without_a_mission_is_denied_with_px4s_text() -> None:
    sim = Px4Sim()
    sim.heartbeat()
    assert sim.command(m.MAV_CMD_MISSION_START, 0, 0) == m.MAV_RESULT_DENIED
    assert "Mission start denied! No valid mission" in sim.texts()


# ---- flying ----------------------------------------------------------------------------------


def test_arm_and_mission_start_fly_the_mission_then_rtl_lands_and_disarms_10_s_later() -> None:
    sim = Px4Sim()
    sim.heartbeat()
    items = px4_mission([(40.0, 0.0), (40.0, 40.0)], shoot_after=0)
    sim.upload_ok(items)
    sim.ready()
    assert sim.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED
    assert sim.command(m.MAV_CMD_MISSION_START, 0, len(items) - 1) == m.MAV_RESULT_ACCEPTED
    said = [t for t in sim.seen if t.get_type() == "STATUSTEXT"]
    assert ("Executing Mission", m.MAV_SEVERITY_INFO) in [(t.text, t.severity) for t in said]
    hb = sim.wait("HEARTBEAT", lambda h: h.custom_mode == MISSION, timeout_s=2.0)
    assert hb.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED
    sim.wait("MISSION_ITEM_REACHED", lambda r: r.seq == 4, timeout_s=200.0)  # the RTL item
    reached = [r.seq for r in sim.seen if r.get_type() == "MISSION_ITEM_REACHED"]
    assert reached == [0, 1, 3, 4]  # takeoff, the waypoints, RTL (the DO item 2 is not)
    touchdown_s = sim.clock[0]
    ext = sim.wait("EXTENDED_SYS_STATE", timeout_s=2.0)
    assert ext.landed_state == m.MAV_LANDED_STATE_ON_GROUND
    assert sim.vehicle.armed  # PX4 disarms a while after touchdown
    sim.wait("HEARTBEAT", lambda h: not h.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED,
             timeout_s=15.0)
    assert 9.0 <= sim.clock[0] - touchdown_s <= 11.5
    assert math.hypot(*sim.vehicle.position_enu_m()[:2]) < 3.0  # at home
    assert "Disarmed by landing" in sim.texts()


def test_a_mission_without_rtl_ends_loitering_in_the_air() -> None:
    sim = Px4Sim()
    sim.heartbeat()
    sim.upload_ok(px4_mission([(40.0, 0.0)], rtl=False))
    sim.ready()
    sim.set_mode(4, 4)  # AUTO.MISSION on the ground, disarmed: arming starts it
    assert sim.heartbeat().custom_mode == MISSION
    assert sim.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED
    assert "Executing Mission" in sim.texts()
    text = sim.wait("STATUSTEXT", lambda t: t.text == "Mission finished, loitering",
                    timeout_s=120.0)
    assert text.severity == m.MAV_SEVERITY_INFO
    hb = sim.heartbeat()
    assert hb.custom_mode == LOITER
    assert hb.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED
    sim.run_for(10.0)  # settled where it stopped
    here = sim.vehicle.position_enu_m()
    assert math.dist(here[:2], (40.0, 0.0)) < 4.0
    sim.run_for(20.0)
    later = sim.vehicle.position_enu_m()
    assert later[2] > ALT_M - 1.0  # hovering, not landing
    assert math.dist(here, later) < 0.5
    assert sim.vehicle.armed


def test_asked_for_auto_mission_after_the_end_it_holds_there_in_auto_mission() -> None:
    sim = Px4Sim()
    sim.heartbeat()
    sim.upload_ok(px4_mission([(40.0, 0.0), (40.0, 40.0)], rtl=False))
    sim.ready()
    assert sim.command(m.MAV_CMD_MISSION_START, 0, 0) == m.MAV_RESULT_ACCEPTED
    sim.wait("STATUSTEXT", lambda t: t.text == "Mission finished, loitering", timeout_s=120.0)
    assert sim.heartbeat().custom_mode == LOITER
    assert sim.set_mode(4, 4) == m.MAV_RESULT_ACCEPTED
    assert sim.heartbeat().custom_mode == MISSION
    answer = sim.send(_GCS.mission_set_current_encode(1, 1, 1))  # fly waypoint 1 again
    assert [c.seq for c in answer if c.get_type() == "MISSION_CURRENT"] == [1]
    sim.wait("MISSION_ITEM_REACHED", lambda r: r.seq == 2, timeout_s=60.0)
    sim.wait("HEARTBEAT", lambda h: h.custom_mode == LOITER, timeout_s=10.0)
    assert sim.texts().count("Mission finished, loitering") == 2


def test_the_fence_is_enforced_without_a_switch_and_gf_action_says_return() -> None:
    sim = Px4Sim()
    sim.heartbeat()
    answer = sim.send(_GCS.param_request_read_encode(1, 1, b"GF_ACTION", -1))
    value = next(a for a in answer if a.get_type() == "PARAM_VALUE")
    assert (value.param_id, value.param_type) == ("GF_ACTION", m.MAV_PARAM_TYPE_INT32)
    assert struct.unpack("<i", struct.pack("<f", value.param_value))[0] == 3  # bytewise
    ring = [(15.0, -10.0), (25.0, -10.0), (25.0, 10.0), (15.0, 10.0)]  # on the first leg
    fence: list[Item] = [(0, m.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION, 4, 0, 0, 0,
                          *_latlon_e7(e, n), 0.0) for e, n in ring]
    sim.upload_ok(fence, mission_type=m.MAV_MISSION_TYPE_FENCE)
    sim.upload_ok(px4_mission([(40.0, 0.0)]))
    sim.ready()
    assert sim.command(m.MAV_CMD_MISSION_START, 0, 0) == m.MAV_RESULT_ACCEPTED
    sim.wait("HEARTBEAT", lambda h: h.custom_mode == RTL, timeout_s=60.0)
    assert any("Geofence" in t for t in sim.texts())
    assert sim.vehicle.position_enu_m()[0] < 27.0  # turned back at the fence


def test_auto_loiter_pauses_in_the_air_and_auto_mission_resumes_at_the_current_item() -> None:
    sim = Px4Sim()
    sim.heartbeat()
    sim.upload_ok(px4_mission([(200.0, 0.0), (200.0, 100.0)]))
    sim.ready()
    assert sim.command(m.MAV_CMD_MISSION_START, 0, 0) == m.MAV_RESULT_ACCEPTED
    sim.wait("MISSION_CURRENT", lambda c: c.seq == 1, timeout_s=30.0)  # on the first leg
    sim.run_for(5.0)
    assert sim.set_mode(4, 3) == m.MAV_RESULT_ACCEPTED  # AUTO.LOITER: hold
    sim.run_for(10.0)
    held = sim.vehicle.position_enu_m()
    sim.run_for(10.0)
    assert math.dist(held, sim.vehicle.position_enu_m()) < 0.3
    assert held[0] < 150.0  # stopped short of the waypoint
    assert sim.heartbeat().custom_mode == LOITER
    assert sim.command(m.MAV_CMD_MISSION_START, -1, 0) == m.MAV_RESULT_ACCEPTED  # resume
    assert sim.heartbeat().custom_mode == MISSION
    reached = sim.wait("MISSION_ITEM_REACHED", timeout_s=60.0)
    assert reached.seq == 1  # on to the same waypoint, not the take-off again
    assert sim.command(m.MAV_CMD_MISSION_START, 7, 0) == m.MAV_RESULT_DENIED  # no item 7


def test_the_takeoff_command_climbs_in_auto_takeoff_then_loiters() -> None:
    sim = Px4Sim()
    sim.ready()
    assert sim.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED
    assert sim.command(m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 8.0) == m.MAV_RESULT_ACCEPTED
    assert sim.heartbeat().custom_mode == TAKEOFF
    sim.wait("HEARTBEAT", lambda h: h.custom_mode == LOITER, timeout_s=20.0)
    assert sim.vehicle.position_enu_m()[2] == pytest.approx(8.0, abs=0.6)


def test_arming_is_refused_with_px4_wording_until_ready_and_with_the_fault() -> None:
    sim = Px4Sim(ready_after_s=5.0)
    sim.heartbeat()
    assert sim.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_TEMPORARILY_REJECTED
    assert sim.texts()[-1].startswith(("Preflight Fail: ", "Arming denied: "))
    faulty = Px4Sim(faults=Faults(arm_refuse=True))
    faulty.ready()
    assert faulty.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_DENIED
    assert faulty.texts()[-1].startswith(("Preflight Fail: ", "Arming denied: "))


def test_armed_but_never_started_it_disarms_after_10_s_on_the_ground() -> None:
    sim = Px4Sim()
    sim.ready()
    assert sim.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED
    armed_s = sim.clock[0]
    sim.wait("HEARTBEAT", lambda h: not h.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED,
             timeout_s=15.0)
    assert 9.5 <= sim.clock[0] - armed_s <= 11.5


# ---- readiness, streams, camera ------------------------------------------------------------------


def test_the_prearm_bit_is_only_in_health_and_there_is_no_ekf_status_report() -> None:
    sim = Px4Sim(ready_after_s=4.0)
    prearm = m.MAV_SYS_STATUS_PREARM_CHECK
    first = sim.wait("SYS_STATUS", timeout_s=2.0)
    assert not first.onboard_control_sensors_health & prearm
    sim.ready()
    statuses = [s for s in sim.seen if s.get_type() == "SYS_STATUS"]
    assert len(statuses) >= 3
    assert not any(s.onboard_control_sensors_present & prearm for s in statuses)
    assert not any(s.onboard_control_sensors_enabled & prearm for s in statuses)
    assert sim.wait("GPS_RAW_INT", timeout_s=2.0).fix_type >= 3
    assert not [s for s in sim.seen if s.get_type() == "EKF_STATUS_REPORT"]
    assert sim.command(m.MAV_CMD_SET_MESSAGE_INTERVAL,
                       m.MAVLINK_MSG_ID_EKF_STATUS_REPORT, 100_000) == m.MAV_RESULT_DENIED
    answer = sim.send(_GCS.command_long_encode(1, 1, m.MAV_CMD_REQUEST_MESSAGE, 0,
                                               m.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                               0, 0, 0, 0, 0, 0))
    version = next(a for a in answer if a.get_type() == "AUTOPILOT_VERSION")
    assert (version.flight_sw_version >> 24, version.flight_sw_version >> 16 & 0xFF) == (1, 15)


def test_each_shot_is_a_camera_trigger_and_an_image_captured_counting_from_0() -> None:
    sim = Px4Sim()
    sim.heartbeat()
    for _ in range(2):
        assert sim.command(m.MAV_CMD_DO_DIGICAM_CONTROL, 0, 0, 0, 0, 1) == \
            m.MAV_RESULT_ACCEPTED
    triggers = [t for t in sim.seen if t.get_type() == "CAMERA_TRIGGER"]
    captured = [c for c in sim.seen if c.get_type() == "CAMERA_IMAGE_CAPTURED"]
    assert [t.seq for t in triggers] == [0, 1]
    assert [c.image_index for c in captured] == [0, 1]
    assert all(c.capture_result == 1 for c in captured)
    assert (captured[0].lat / 1e7, captured[0].lon / 1e7) == pytest.approx(HOME[:2], abs=1e-6)
    assert captured[0].relative_alt == 0
    assert captured[0].alt == round(HOME[2] * 1000)
    assert sum(q * q for q in captured[0].q) == pytest.approx(1.0)
    assert not [f for f in sim.seen if f.get_type() == "CAMERA_FEEDBACK"]


def test_a_mission_shot_is_captured_at_its_waypoint_and_drop_shots_at_counts_from_0() -> None:
    items = px4_mission([(40.0, 0.0), (40.0, 40.0)], shoot_after=1)  # the shot is seq 3
    for drop, expected in ((frozenset(), 1), (frozenset({3}), 0)):
        sim = Px4Sim(faults=Faults(drop_shots_at=drop))
        sim.heartbeat()
        sim.upload_ok(items)
        sim.ready()
        assert sim.command(m.MAV_CMD_MISSION_START, 0, 0) == m.MAV_RESULT_ACCEPTED
        sim.wait("MISSION_ITEM_REACHED", lambda r: r.seq == 2, timeout_s=120.0)
        sim.wait("HEARTBEAT", timeout_s=2.0)
        captured = [c for c in sim.seen if c.get_type() == "CAMERA_IMAGE_CAPTURED"]
        triggers = [c for c in sim.seen if c.get_type() == "CAMERA_TRIGGER"]
        assert (len(captured), len(triggers)) == (expected, expected)
        if captured:
            e, n, _ = EnuFrame(*HOME).to_enu(captured[0].lat / 1e7, captured[0].lon / 1e7,
                                             HOME[2])[0].tolist()
            assert math.dist((e, n), (40.0, 40.0)) < 2.5  # within the acceptance radius
            assert captured[0].relative_alt == pytest.approx(ALT_M * 1000, abs=600)


# ---- the command line ---------------------------------------------------------------------------


def test_a_bad_autopilot_is_one_line_naming_the_field(capsys: pytest.CaptureFixture[str],
                                                       tmp_path: Path) -> None:
    assert main(["--listen", "udp:127.0.0.1:0", "--autopilot", "inav"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "uav-sim: error: command line: autopilot: 'inav' is not one of " \
                  "['ardupilot', 'px4']"
    conf = tmp_path / "sim.toml"
    conf.write_text('autopilot = "apm"\n', encoding="utf-8")
    assert main(["--config", str(conf), "--listen", "udp:127.0.0.1:0"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0
    assert f"{conf}: autopilot: 'apm'" in err
    assert main(["--listen", "udp:127.0.0.1:0", "--autopilot=px4",
                 "--fault-mode-reject=AUTO.NOWHERE"]) == 2
    assert "fault_mode_reject: 'AUTO.NOWHERE' is not one of" in capsys.readouterr().err


def test_the_autopilot_can_come_from_the_config_file(tmp_path: Path) -> None:
    from uavcov.onboard.sim.cli import _parser, _settings

    conf = tmp_path / "sim.toml"
    conf.write_text('autopilot = "px4"\nlisten = "udp:127.0.0.1:0"\n'
                    'fault-mode-reject = "AUTO.MISSION"\n', encoding="utf-8")
    settings, source = _settings(_parser().parse_args(["--config", str(conf)]))
    vehicle, server = build(settings, source)
    try:
        assert isinstance(server.personality, Px4)
        assert server.personality.mode_reject == Px4Mode(4, 4)
        assert vehicle.config.land_disarm_s > 0
    finally:
        server.link.close()


def test_uav_sim_with_autopilot_px4_speaks_px4_on_loopback_udp() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen(
        [sys.executable, "-m", "uavcov.onboard.sim", f"--listen=udp:127.0.0.1:{port}",
         "--autopilot=px4", "--speedup=20"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        assert proc.stdout is not None
        readable, _, _ = select.select([proc.stdout], [], [], 20.0)
        assert readable, "no ready line within 20 s"
        assert json.loads(proc.stdout.readline())["ready"] is True
        conn: Any = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255,
                                               source_component=190, dialect="ardupilotmega")
        try:
            conn.mav.heartbeat_send(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=10.0)
            assert hb is not None, "no HEARTBEAT within 10 s"
            assert (hb.autopilot, hb.custom_mode) == (m.MAV_AUTOPILOT_PX4, LOITER)
            conn.mav.mission_count_send(1, 1, 2, 0)
            req = conn.recv_match(type=["MISSION_REQUEST", "MISSION_REQUEST_INT"],
                                  blocking=True, timeout=10.0)
            assert req is not None
            assert (req.get_type(), req.seq) == ("MISSION_REQUEST_INT", 0)
        finally:
            conn.close()
    finally:
        proc.terminate()
        try:
            assert proc.wait(timeout=10.0) == 0
        finally:
            if proc.poll() is None:
                proc.kill()

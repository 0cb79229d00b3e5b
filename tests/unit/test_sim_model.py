"""The simulator's pure vehicle model: flight physics and ArduCopter's state machine.

No sockets, no clock: each test builds a ``Vehicle`` with a seeded generator and steps it;
the last ones drive the I/O shell's schedule with a fake link and a fake clock.
"""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uavcov.common.geometry import EnuFrame
from uavcov.onboard.sim import model
from uavcov.onboard.sim.mavlink_server import ServerOptions, SimServer
from uavcov.onboard.sim.model import (
    CMD_DO_DIGICAM_CONTROL,
    CMD_DO_MOUNT_CONTROL,
    CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
    CMD_NAV_RETURN_TO_LAUNCH,
    CMD_NAV_TAKEOFF,
    CMD_NAV_WAYPOINT,
    Faults,
    LandedState,
    MissionItem,
    Mode,
    Severity,
    Shot,
    SimConfig,
    Vehicle,
)
from uavcov.onboard.sim.testing import MemoryLink

HOME = (47.397742, 8.545594, 488.0)
REL = 3  # MAV_FRAME_GLOBAL_RELATIVE_ALT
WAYPOINTS_ENU_M = [(60.0, 0.0), (60.0, 80.0), (-40.0, 80.0), (-40.0, -30.0)]


def make(**kw: object) -> Vehicle:
    cfg = SimConfig(home_lat_deg=HOME[0], home_lon_deg=HOME[1], home_alt_m=HOME[2],
                    gps_noise_m=0.0, **kw)  # type: ignore[arg-type]
    return Vehicle(cfg, np.random.default_rng(1))


def mission(points_enu_m: list[tuple[float, float]], alt_m: float = 20.0,
            takeoff: bool = True, rtl: bool = True) -> list[MissionItem]:
    frame = EnuFrame(*HOME)
    items = [MissionItem(seq=0, frame=0, command=CMD_NAV_WAYPOINT)]  # placeholder for home
    if takeoff:
        items.append(MissionItem(seq=len(items), frame=REL, command=CMD_NAV_TAKEOFF, z_m=alt_m))
    for e, n in points_enu_m:
        lat, lon, _ = frame.to_geodetic([[e, n, 0.0]])[0].tolist()
        items.append(MissionItem(seq=len(items), frame=REL, command=CMD_NAV_WAYPOINT,
                                 x_lat_deg=lat, y_lon_deg=lon, z_m=alt_m))
    if rtl:
        items.append(MissionItem(seq=len(items), frame=REL, command=CMD_NAV_RETURN_TO_LAUNCH))
    return items


def run(v: Vehicle, seconds: float, until: object = None, dt: float = 0.1,
        said: list[str] | None = None) -> list[int]:
    """Step the vehicle; return the reached seqs. Stops early when ``until(v)`` is true."""
    reached: list[int] = []
    for _ in range(round(seconds / dt)):
        v.step(dt)
        events = v.drain_events()
        reached += [e.seq for e in events if e.kind == "reached"]
        if said is not None:
            said += [e.text for e in events if e.kind == "text"]
        if callable(until) and until(v):
            break
    return reached


def ready_and_armed_in_guided(v: Vehicle) -> None:
    run(v, v.config.ready_after_s + 0.5)
    assert v.set_mode(Mode.GUIDED) is None
    assert v.arm() is None


def test_arming_is_refused_until_gps_and_ekf_are_ready() -> None:
    v = make(ready_after_s=5.0)
    v.set_mode(Mode.GUIDED)
    refusal = v.arm()
    assert refusal is not None
    assert "PreArm" in refusal.text
    assert not v.armed
    run(v, 5.5)
    assert v.ready
    assert v.arm() is None
    assert v.armed


def test_guided_mode_is_accepted_at_boot_before_ready() -> None:
    v = make()
    assert v.set_mode(Mode.GUIDED) is None
    assert v.mode == Mode.GUIDED
    assert not v.ready


def test_armed_on_the_ground_without_takeoff_disarms_after_10_s() -> None:
    v = make()
    ready_and_armed_in_guided(v)
    said: list[str] = []
    run(v, 9.5, said=said)
    assert v.armed
    run(v, 1.0, said=said)
    assert not v.armed
    assert any("auto-disarm" in t for t in said)


def test_guided_takeoff_climbs_to_the_takeoff_altitude_at_the_climb_rate() -> None:
    v = make(climb_mps=2.5)
    ready_and_armed_in_guided(v)
    assert v.takeoff(20.0) is None
    run(v, 4.0)
    assert v.position_enu_m()[2] == pytest.approx(10.0, abs=0.6)  # climb rate limited
    run(v, 20.0)
    assert v.position_enu_m()[2] == pytest.approx(20.0, abs=0.5)
    assert v.landed_state == LandedState.IN_AIR
    run(v, 15.0)
    assert v.armed  # flying: no auto-disarm


def test_takeoff_is_refused_unless_armed_in_guided() -> None:
    v = make()
    run(v, 6.0)
    assert v.takeoff(10.0) is not None
    v.set_mode(Mode.GUIDED)
    assert v.takeoff(10.0) is not None  # not armed


def test_auto_is_refused_on_the_ground_without_a_takeoff_item() -> None:
    v = make()
    v.set_mission(mission(WAYPOINTS_ENU_M, takeoff=False))
    ready_and_armed_in_guided(v)
    refusal = v.set_mode(Mode.AUTO)
    assert refusal is not None
    assert "Takeoff" in refusal.text
    assert v.mode == Mode.GUIDED


def test_auto_is_refused_without_a_mission() -> None:
    v = make()
    ready_and_armed_in_guided(v)
    assert v.set_mode(Mode.AUTO) is not None


def test_item_zero_is_overwritten_with_home() -> None:
    v = make()
    items = mission(WAYPOINTS_ENU_M)
    v.set_mission(items)
    assert v.mission[0].x_lat_deg == pytest.approx(HOME[0])
    assert v.mission[0].y_lon_deg == pytest.approx(HOME[1])
    assert len(v.mission) == len(items)


def test_auto_mission_flies_waypoints_in_order_then_rtl_lands_and_disarms_at_home() -> None:
    v = make()
    items = mission(WAYPOINTS_ENU_M)
    v.set_mission(items)
    ready_and_armed_in_guided(v)
    assert v.set_mode(Mode.AUTO) is None
    reached = run(v, 600.0, until=lambda veh: not veh.armed)
    assert reached == list(range(1, len(items)))  # counting from 1, in order, each once
    assert not v.armed
    assert v.landed
    assert v.landed_state == LandedState.ON_GROUND
    e, n, u = v.position_enu_m()
    assert math.hypot(e, n) < 3.0
    assert u == 0.0


def test_horizontal_speed_never_exceeds_the_limit_without_wind() -> None:
    v = make(speed_mps=8.0)
    v.set_mission(mission([(400.0, 0.0)]))
    ready_and_armed_in_guided(v)
    v.set_mode(Mode.AUTO)
    top = 0.0
    for _ in range(600):
        v.step(0.1)
        top = max(top, float(np.hypot(*v.vel_h_mps)))
    assert 7.5 < top <= 8.0 + 1e-9


def _speed_when_reaching(items: list[MissionItem], seq: int) -> float:
    """Horizontal speed (m/s) at the moment mission item ``seq`` is reported reached."""
    v = make(speed_mps=10.0)
    v.set_mission(items)
    ready_and_armed_in_guided(v)
    v.set_mode(Mode.AUTO)
    for _ in range(20000):
        v.step(0.05)
        if any(e.kind == "reached" and e.seq == seq for e in v.drain_events()):
            return float(np.hypot(*v.vel_h_mps))
    raise AssertionError(f"item {seq} never reached")


def test_a_waypoint_followed_by_another_is_passed_without_stopping() -> None:
    # straight on or a gentle turn: nearly full speed, as ArduCopter's S-curves
    straight = _speed_when_reaching(mission([(200.0, 0.0), (400.0, 0.0)]), 2)
    gentle = _speed_when_reaching(mission([(200.0, 0.0), (400.0, 20.0)]), 2)
    assert straight > 9.0
    assert gentle > 9.0


def test_passing_a_waypoint_overshoots_the_corner_little_more_than_stopping() -> None:
    def overshoot_m(hold_s: float) -> float:
        """How far outside the next leg's line the vehicle swings after a 60 degree turn."""
        corner, nxt = np.array([200.0, 0.0]), np.array([300.0, 173.2])
        items = mission([tuple(corner), tuple(nxt)])
        items[2] = MissionItem(**{**items[2].__dict__, "param1": hold_s})
        v = make(speed_mps=12.0)
        v.set_mission(items)
        ready_and_armed_in_guided(v)
        v.set_mode(Mode.AUTO)
        d = (nxt - corner) / np.linalg.norm(nxt - corner)
        worst = 0.0
        while v.mission_current < 4 and v.time_s < 500.0:
            v.step(0.05)
            if v.mission_current == 3:
                r = v.pos_m[:2] - corner
                worst = max(worst, float(d[1] * r[0] - d[0] * r[1]))  # right of the leg
        return worst

    assert overshoot_m(0.0) < overshoot_m(0.01) + 1.5


def test_the_vehicle_stops_at_a_reversal_a_hold_and_the_last_waypoint() -> None:
    reversal = _speed_when_reaching(mission([(200.0, 0.0), (0.0, 0.0)]), 2)
    last = _speed_when_reaching(mission([(200.0, 0.0)]), 2)
    held = mission([(200.0, 0.0), (400.0, 0.0)])
    held[2] = MissionItem(**{**held[2].__dict__, "param1": 5.0})  # hold 5 s
    hold = _speed_when_reaching(held, 2)
    # braking to a stop at 2.5 m/s^2, the vehicle is 2 m (the acceptance radius) short of
    # the point at sqrt(2 x 2.5 x 2) = 3.2 m/s
    assert reversal < 3.5
    assert last < 3.5
    assert hold < 3.5


def test_passing_waypoints_shortens_a_zigzag_mission() -> None:
    def flight_s(hold_s: float) -> float:
        points = [(100.0 * (k + 1), 15.0 * (k % 2)) for k in range(8)]
        items = mission(points)
        items = [MissionItem(**{**it.__dict__, "param1": hold_s})
                 if it.command == CMD_NAV_WAYPOINT and it.seq > 0 else it for it in items]
        v = make(speed_mps=10.0)
        v.set_mission(items)
        ready_and_armed_in_guided(v)
        v.set_mode(Mode.AUTO)
        start = v.time_s
        run(v, 2000.0, until=lambda veh: veh.mission_current == len(items) - 1)
        return v.time_s - start

    # 17-degree turns, passed near full speed; any hold time makes the vehicle brake to
    # each point instead (it is at 3.2 m/s 2 m short when the point counts as reached)
    passing, stopping = flight_s(0.0), flight_s(0.01)
    assert passing < 0.95 * stopping


def test_waypoint_is_reached_within_its_acceptance_radius() -> None:
    v = make(acceptance_radius_m=2.0)
    frame = EnuFrame(*HOME)
    v.set_mission(mission([(100.0, 50.0)]))
    ready_and_armed_in_guided(v)
    v.set_mode(Mode.AUTO)
    for _ in range(2000):
        v.step(0.1)
        if any(e.kind == "reached" and e.seq == 2 for e in v.drain_events()):
            break
    e, n, _ = v.position_enu_m()
    target = frame.to_enu(v.mission[2].x_lat_deg, v.mission[2].y_lon_deg, HOME[2])[0]
    assert math.hypot(e - target[0], n - target[1]) <= 2.0


def test_rtl_climbs_to_rtl_altitude_flies_home_lands_and_disarms() -> None:
    v = make(rtl_alt_m=30.0)
    ready_and_armed_in_guided(v)
    v.takeoff(10.0)
    run(v, 10.0)
    v.pos_m[:2] = [150.0, -80.0]  # somewhere away from home
    assert v.set_mode(Mode.RTL) is None
    top = 0.0
    for _ in range(3000):
        v.step(0.1)
        top = max(top, v.position_enu_m()[2])
        if not v.armed:
            break
    assert top == pytest.approx(30.0, abs=0.6)
    assert not v.armed
    assert v.landed
    assert math.hypot(*v.position_enu_m()[:2]) < 3.0


def test_land_mode_descends_where_it_is_and_disarms() -> None:
    v = make()
    ready_and_armed_in_guided(v)
    v.takeoff(10.0)
    run(v, 10.0)
    v.set_mode(Mode.LAND)
    run(v, 60.0, until=lambda veh: not veh.armed)
    assert not v.armed
    assert v.landed_state == LandedState.ON_GROUND


def test_battery_drains_with_flight_time() -> None:
    v = make(battery_s=100.0)
    ready_and_armed_in_guided(v)
    v.takeoff(50.0)
    run(v, 10.0)
    assert v.battery_pct == pytest.approx(90.0, abs=1.0)
    run(v, 10.0)
    assert v.battery_pct == pytest.approx(80.0, abs=1.0)


def test_battery_does_not_drain_while_disarmed() -> None:
    v = make(battery_s=100.0)
    run(v, 50.0)
    assert v.battery_pct == 100.0


def test_gps_noise_comes_from_the_injected_generator() -> None:
    cfg = SimConfig(gps_noise_m=2.0, ready_after_s=0.0)
    a = Vehicle(cfg, np.random.default_rng(7))
    b = Vehicle(cfg, np.random.default_rng(7))
    a.step(0.1)
    b.step(0.1)
    ta, tb = a.telemetry(), b.telemetry()
    assert (ta.east_m, ta.north_m) == (tb.east_m, tb.north_m)
    samples = np.array([[t.east_m, t.north_m] for t in (a.telemetry() for _ in range(500))])
    assert 1.6 < samples.std() < 2.4


def test_wind_does_not_stop_the_mission() -> None:
    v = make(wind_en_mps=(3.0, -2.0))
    items = mission(WAYPOINTS_ENU_M)
    v.set_mission(items)
    ready_and_armed_in_guided(v)
    v.set_mode(Mode.AUTO)
    assert run(v, 900.0, until=lambda veh: not veh.armed) == list(range(1, len(items)))


def test_fault_stuck_waypoint_is_never_reached() -> None:
    v = make(faults=Faults(stuck_waypoint_seq=3))
    v.set_mission(mission(WAYPOINTS_ENU_M))
    ready_and_armed_in_guided(v)
    v.set_mode(Mode.AUTO)
    assert run(v, 300.0) == [1, 2]
    assert v.mission_current == 3


def test_fault_low_battery_drops_to_10_percent_and_warns() -> None:
    v = make(faults=Faults(low_battery_at_s=8.0))
    said: list[str] = []
    run(v, 7.9, said=said)
    assert v.battery_pct > 90
    assert not any("Battery" in t for t in said)
    run(v, 0.3, said=said)
    assert v.battery_pct == pytest.approx(10.0)
    assert any("Battery" in t and "low" in t for t in said)


def test_fault_arm_refuse_and_mode_reject() -> None:
    v = make(faults=Faults(arm_refuse=True, mode_reject=Mode.AUTO))
    run(v, 6.0)
    assert v.arm() is not None
    v.set_mission(mission(WAYPOINTS_ENU_M))
    refusal = v.set_mode(Mode.AUTO)
    assert refusal is not None
    assert "AUTO" in refusal.text



# ---- BRAKE (pause) ---------------------------------------------------------------------------


def cruising_to_the_far_waypoint() -> Vehicle:
    """In AUTO at full speed on the long leg to item 3 (100 m up the east-west line, then
    300 m further east)."""
    v = make(speed_mps=10.0)
    v.set_mission(mission([(100.0, 0.0), (100.0, 300.0), (0.0, 300.0)]))
    ready_and_armed_in_guided(v)
    assert v.set_mode(Mode.AUTO) is None
    run(v, 300.0, until=lambda veh: veh.mission_current == 3 and
        float(np.hypot(*veh.vel_h_mps)) > 9.5 and veh.position_enu_m()[1] > 100.0)
    assert v.mission_current == 3
    return v


def test_brake_stops_at_the_acceleration_limit_and_holds_position_and_altitude() -> None:
    v = cruising_to_the_far_waypoint()
    speed0 = float(np.hypot(*v.vel_h_mps))
    alt0 = v.position_enu_m()[2]
    assert v.set_mode(Mode.BRAKE) is None
    speeds = []
    for _ in range(100):  # 10 s
        v.step(0.1)
        speeds.append(float(np.hypot(*v.vel_h_mps)))
    assert all(b <= a + 1e-9 for a, b in itertools.pairwise(speeds[:40]))  # slowing only
    # no faster than the acceleration limit allows: at least speed0 / accel to stop
    stop_s = 0.1 * next(i for i, sp in enumerate(speeds) if sp < 0.05)
    assert speed0 / v.config.accel_mps2 - 0.2 <= stop_s <= speed0 / v.config.accel_mps2 + 0.5
    here = v.position_enu_m()
    run(v, 60.0)  # a minute later: still there, same altitude, same item
    later = v.position_enu_m()
    assert math.dist(here[:2], later[:2]) < 0.05
    assert later[2] == pytest.approx(alt0, abs=0.05)
    assert float(np.hypot(*v.vel_h_mps)) < 0.05
    assert v.mission_current == 3
    assert v.armed
    assert v.landed_state == LandedState.IN_AIR


def test_auto_after_brake_continues_the_current_item_not_the_mission_start() -> None:
    v = cruising_to_the_far_waypoint()
    v.set_mode(Mode.BRAKE)
    run(v, 20.0)
    assert v.set_mode(Mode.AUTO) is None
    assert v.mission_current == 3
    reached = run(v, 600.0, until=lambda veh: not veh.armed)
    assert reached[:2] == [3, 4]  # item 3, then on: items 1 and 2 are not flown again
    assert 1 not in reached
    assert 2 not in reached
    assert not v.armed


def test_brake_holds_against_the_wind() -> None:
    v = make(wind_en_mps=(3.0, -2.0))
    v.set_mission(mission([(300.0, 0.0)]))
    ready_and_armed_in_guided(v)
    v.set_mode(Mode.AUTO)
    run(v, 40.0)
    v.set_mode(Mode.BRAKE)
    run(v, 10.0)
    here = v.position_enu_m()
    run(v, 60.0)
    assert math.dist(here[:2], v.position_enu_m()[:2]) < 0.5


def test_brake_is_refused_before_the_position_is_good() -> None:
    v = make(ready_after_s=5.0)
    refusal = v.set_mode(Mode.BRAKE)
    assert refusal is not None
    assert "BRAKE" in refusal.text
    assert v.mode == Mode.STABILIZE
    run(v, 5.5)
    assert v.set_mode(Mode.BRAKE) is None


# ---- the geofence ----------------------------------------------------------------------------


def fence(polygons_enu_m: list[list[tuple[float, float]]]) -> list[MissionItem]:
    """Exclusion polygons as fence items (consecutive vertices, param1 = vertex count)."""
    frame = EnuFrame(*HOME)
    items: list[MissionItem] = []
    for ring in polygons_enu_m:
        for e, n in ring:
            lat, lon, _ = frame.to_geodetic([[e, n, 0.0]])[0].tolist()
            items.append(MissionItem(seq=len(items), frame=0,
                                     command=CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
                                     param1=float(len(ring)), x_lat_deg=lat, y_lon_deg=lon,
                                     mission_type=1))
    return items


#: a square the first leg (home -> 60 m east) crosses, and one nowhere near the path
ON_THE_PATH = [(25.0, -10.0), (35.0, -10.0), (35.0, 10.0), (25.0, 10.0)]
ELSEWHERE = [(500.0, 500.0), (520.0, 500.0), (520.0, 520.0)]


def fly_through_the_fence(enabled: bool) -> tuple[Vehicle, list[str]]:
    v = make()
    v.set_fence(fence([ELSEWHERE, ON_THE_PATH]))
    if enabled:
        assert v.enable_fence(True) is None
    v.set_mission(mission(WAYPOINTS_ENU_M))
    ready_and_armed_in_guided(v)
    said: list[str] = []
    assert v.set_mode(Mode.AUTO) is None
    run(v, 60.0, until=lambda x: x.mode != Mode.AUTO or x.mission_current >= 3, said=said)
    return v, said


def test_an_enabled_fence_breached_in_the_air_says_so_and_switches_to_rtl() -> None:
    v, said = fly_through_the_fence(enabled=True)
    assert v.mode == Mode.RTL
    assert "Fence Breached: exclusion polygon 2" in said
    e, _, up = v.position_enu_m()
    assert 25.0 <= e <= 36.0  # just inside the zone's west edge, not past it
    assert up > 1.0
    run(v, 200.0, until=lambda x: not x.armed)
    assert not v.armed  # RTL: home, landed, disarmed
    assert math.hypot(*v.position_enu_m()[:2]) < 3.0


def test_the_breach_text_is_critical() -> None:
    v = make()
    v.set_fence(fence([ON_THE_PATH]))
    v.enable_fence(True)
    v.set_mission(mission(WAYPOINTS_ENU_M))
    ready_and_armed_in_guided(v)
    v.set_mode(Mode.AUTO)
    texts = []
    for _ in range(600):
        v.step(0.1)
        texts += [e for e in v.drain_events() if e.kind == "text" and "Fence" in e.text]
        if v.mode == Mode.RTL:
            break
    assert [(t.text, t.severity) for t in texts] == [
        ("Fence Breached: exclusion polygon 1", Severity.CRITICAL)]


def test_a_disabled_fence_is_not_enforced() -> None:
    v, said = fly_through_the_fence(enabled=False)
    assert v.mode == Mode.AUTO
    assert v.mission_current >= 3  # flew on through the zone
    assert not any("Fence Breached" in t for t in said)


def test_a_fence_enabled_then_disabled_is_not_enforced() -> None:
    v = make()
    v.set_fence(fence([ON_THE_PATH]))
    assert v.enable_fence(True) is None
    assert v.enable_fence(False) is None
    assert not v.fence_enabled
    v.set_mission(mission(WAYPOINTS_ENU_M))
    ready_and_armed_in_guided(v)
    v.set_mode(Mode.AUTO)
    run(v, 60.0, until=lambda x: x.mission_current >= 3)
    assert v.mode == Mode.AUTO


def test_the_fence_is_not_enforced_on_the_ground() -> None:
    v = make()
    v.set_fence(fence([[(-5.0, -5.0), (5.0, -5.0), (5.0, 5.0), (-5.0, 5.0)]]))  # round home
    v.enable_fence(True)
    ready_and_armed_in_guided(v)
    said: list[str] = []
    run(v, 2.0, said=said)
    assert v.mode == Mode.GUIDED
    assert not any("Fence" in t for t in said)


def test_fault_fence_enable_refuse() -> None:
    v = make(faults=Faults(fence_enable_refuse=True))
    refusal = v.enable_fence(True)
    assert refusal is not None
    assert "Fence" in refusal.text
    assert not v.fence_enabled



# ---- the I/O shell's schedule (a fake link and clock: no socket) ------------------------------


def _server(clock: list[float]) -> tuple[SimServer, MemoryLink]:
    link = MemoryLink()
    server = SimServer(make(), link, ServerOptions(), clock=lambda: clock[0])
    server.start_clock()
    return server, link


def _messages(datagram: bytes) -> list[Any]:
    return list(mavlink.MAVLink(None).parse_buffer(datagram) or [])


def _gpi_stamps(datagram: bytes) -> list[int]:
    return [m.time_boot_ms for m in _messages(datagram)
            if m.get_type() == "GLOBAL_POSITION_INT"]


def test_streams_due_together_leave_in_one_datagram_per_tick() -> None:
    clock = [1000.0]
    server, link = _server(clock)
    wait_s = server.tick()
    assert len(link.datagrams) == 1  # every stream is due at 0: one datagram
    first = {m.get_type() for m in _messages(link.datagrams[0])}
    assert {"HEARTBEAT", "SYS_STATUS", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED",
            "GPS_RAW_INT", "ATTITUDE", "EXTENDED_SYS_STATE", "MISSION_CURRENT"} <= first
    assert wait_s == pytest.approx(0.1)
    stamps: list[int] = []
    for k in range(1, 101):  # 10 simulated seconds, woken on time
        clock[0] = 1000.0 + 0.1 * k
        before = len(link.datagrams)
        server.tick()
        assert len(link.datagrams) == before + 1  # one wake-up, one datagram
        stamps += _gpi_stamps(link.datagrams[-1])
    assert stamps == [100 * k for k in range(1, 101)]  # 10 Hz, on the grid, none lost


def test_a_late_wakeup_sends_each_missed_tick_at_its_own_time() -> None:
    clock = [50.0]
    server, link = _server(clock)
    server.tick()
    clock[0] = 50.35  # 3.5 intervals late
    server.tick()
    assert [t for d in link.datagrams[1:] for t in _gpi_stamps(d)] == [100, 200, 300]


def test_set_message_interval_puts_the_stream_on_its_own_grid() -> None:
    clock = [0.0]
    server, link = _server(clock)
    for k in range(11):
        clock[0] = 0.1 * k
        server.tick()
        if k == 2:
            clock[0] = 0.234
            server._message_interval(mavlink.MAVLINK_MSG_ID_SYS_STATUS, 500_000)
    together = [set(_gpi_stamps(d)) for d in link.datagrams[1:]
                if any(m.get_type() == "SYS_STATUS" for m in _messages(d))]
    # 2 Hz from the next multiple of 0.5 s (not at once, not 0.5 s after the command),
    # in the datagram of the 10 Hz position tick of the same instant
    assert together == [{500}, {1000}]


def test_max_wall_hz_caps_every_stream_in_wall_time_at_a_high_speedup() -> None:
    clock = [0.0]
    link = MemoryLink()
    server = SimServer(make(), link, ServerOptions(speedup=10.0, max_wall_hz=20.0),
                       clock=lambda: clock[0])
    server.start_clock()
    server._message_interval(mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 100_000)  # 10 Hz asked
    for k in range(401):  # 2 wall s = 20 simulated s, woken every 5 wall ms
        clock[0] = 0.005 * k
        server.tick()
    msgs = [m for d in link.datagrams for m in _messages(d)]
    stamps = [m.time_boot_ms for m in msgs if m.get_type() == "GLOBAL_POSITION_INT"]
    # every 0.5 simulated s = 20 per wall s, instead of 100 (10 Hz x 10)
    assert stamps == [500 * k for k in range(41)]
    heartbeats = [m for m in msgs if m.get_type() == "HEARTBEAT"]
    assert len(heartbeats) == 21  # 1 Hz of simulated time is under the cap: unchanged


def test_uav_sim_rejects_a_max_wall_hz_that_is_not_positive(
        capsys: pytest.CaptureFixture[str]) -> None:
    from uavcov.onboard.sim.cli import main

    assert main(["--listen", "udp:127.0.0.1:0", "--max-wall-hz", "0"]) == 2
    assert "max_wall_hz: 0.0 must be positive" in capsys.readouterr().err


# ---- the boot phase ---------------------------------------------------------------------------


def test_during_the_boot_phase_there_is_no_mission_storage_and_no_arming() -> None:
    v = make(boot_s=8.0, ready_after_s=2.0)  # readiness never comes before the boot's end
    said: list[str] = []
    assert v.booting
    assert v.mission_capacity == 0
    v.set_mode(Mode.GUIDED)
    refusal = v.arm()
    assert refusal is not None
    assert "PreArm" in refusal.text
    run(v, 7.9, said=said)
    assert v.booting
    assert not v.ready
    assert v.mission_capacity == 0
    run(v, 0.2, said=said)
    assert not v.booting
    assert v.ready
    assert v.mission_capacity == 700
    assert v.arm() is None
    assert said[:1] == ["Initialising ArduPilot"]
    assert "ArduPilot Ready" in said


def test_without_a_boot_phase_the_storage_is_there_at_once() -> None:
    v = make(max_mission_items=10)
    assert not v.booting
    assert v.mission_capacity == 10


_GCS = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)


def _answers(server: SimServer, link: MemoryLink, msg: Any) -> list[Any]:
    """What the server sends back right after it receives ``msg`` from the ground."""
    before = len(link.datagrams)
    server._receive(msg.pack(_GCS))
    return [m for d in link.datagrams[before:] for m in _messages(d)]


def _booting_server(clock: list[float], **kw: object) -> tuple[SimServer, MemoryLink]:
    link = MemoryLink()
    server = SimServer(make(**kw), link, ServerOptions(), clock=lambda: clock[0])
    server.start_clock()
    return server, link


def test_a_booting_simulator_answers_like_arducopter_after_power_on() -> None:
    clock = [0.0]
    server, link = _booting_server(clock, boot_s=2.0, ready_after_s=1.0)
    server.tick()
    first = {m.get_type(): m for m in _messages(link.datagrams[0])}
    assert first["HEARTBEAT"].system_status == mavlink.MAV_STATE_BOOT
    assert first["GPS_RAW_INT"].fix_type < 3
    assert not first["EKF_STATUS_REPORT"].flags & mavlink.EKF_POS_HORIZ_ABS
    assert not (first["SYS_STATUS"].onboard_control_sensors_health
                & mavlink.MAV_SYS_STATUS_PREARM_CHECK)
    answer = _answers(server, link, _GCS.mission_count_encode(1, 1, 5, 0))
    assert [m.get_type() for m in answer] == ["MISSION_ACK", "STATUSTEXT"]  # as ArduPilot
    assert answer[0].type == mavlink.MAV_MISSION_NO_SPACE
    assert answer[1].text == "Only 0 items are supported"
    assert answer[1].severity == mavlink.MAV_SEVERITY_WARNING
    for k in range(1, 22):  # 2.1 s: booted
        clock[0] = 0.1 * k
        server.tick()
    assert not server.vehicle.booting
    answer = _answers(server, link, _GCS.mission_count_encode(1, 1, 5, 0))
    assert [m.get_type() for m in answer] == ["MISSION_REQUEST"]
    clock[0] = 3.0
    server.tick()
    beats = [m for d in link.datagrams for m in _messages(d) if m.get_type() == "HEARTBEAT"]
    assert beats[-1].system_status == mavlink.MAV_STATE_STANDBY


def test_a_mission_larger_than_the_storage_is_refused_naming_the_capacity() -> None:
    server, link = _booting_server([0.0], max_mission_items=10)
    server.tick()
    answer = _answers(server, link, _GCS.mission_count_encode(1, 1, 11, 0))
    assert answer[0].type == mavlink.MAV_MISSION_NO_SPACE
    assert answer[1].text == "Only 10 items are supported"
    assert [m.get_type() for m in _answers(server, link, _GCS.mission_count_encode(1, 1, 10, 0))] \
        == ["MISSION_REQUEST"]


@pytest.mark.parametrize(("flags", "words"), [
    (["--boot-s=-1"], "boot_s: -1.0 must not be negative"),
    (["--max-mission-items=0"], "max_mission_items: 0 must be >= 1"),
    (["--boot-state=FLYING"], "boot_state: 'FLYING' is not one of"),
])
def test_uav_sim_rejects_a_bad_boot_setting(flags: list[str], words: str,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    from uavcov.onboard.sim.cli import main

    assert main(["--listen", "udp:127.0.0.1:0", *flags]) == 2
    assert words in capsys.readouterr().err


# ---- the servo camera: shots, CAMERA_FEEDBACK, dropped shots, the hold and yaw -------------------

CAMERA_POINTS_ENU_M = [(60.0, 0.0), (60.0, 80.0), (-40.0, 80.0)]
HOLD_S = 3.0


def test_the_command_numbers_are_mavlinks() -> None:
    assert model.CMD_DO_DIGICAM_CONTROL == mavlink.MAV_CMD_DO_DIGICAM_CONTROL
    assert model.CMD_DO_MOUNT_CONTROL == mavlink.MAV_CMD_DO_MOUNT_CONTROL
    assert model.CMD_IMAGE_START_CAPTURE == mavlink.MAV_CMD_IMAGE_START_CAPTURE


def camera_mission(yaw_deg: float = 90.0) -> list[MissionItem]:
    """TAKEOFF, MOUNT -90, then each point with a hold facing ``yaw_deg`` and a shot, RTL."""
    plain = mission(CAMERA_POINTS_ENU_M)
    items = [plain[0], plain[1],
             MissionItem(seq=0, frame=2, command=CMD_DO_MOUNT_CONTROL, param1=-90.0, z_m=2.0)]
    for wp in plain[2:-1]:
        items.append(MissionItem(**{**wp.__dict__, "param1": HOLD_S, "param4": yaw_deg}))
        items.append(MissionItem(seq=0, frame=2, command=CMD_DO_DIGICAM_CONTROL, x_lat_deg=1.0))
    items.append(plain[-1])
    return [MissionItem(**{**it.__dict__, "seq": k}) for k, it in enumerate(items)]


def fly_camera_mission(v: Vehicle, items: list[MissionItem]) -> tuple[list[Shot], dict[int, float]]:
    """Fly ``items`` to the landing: the shots, and when each item was reached (sim s)."""
    v.set_mission(items)
    ready_and_armed_in_guided(v)
    assert v.start_mission() is None
    shots: list[Shot] = []
    reached: dict[int, float] = {}
    for _ in range(6000):
        v.step(0.1)
        for ev in v.drain_events():
            if ev.kind == "shot" and ev.shot is not None:
                shots.append(ev.shot)
            elif ev.kind == "reached":
                reached.setdefault(ev.seq, v.time_s)
        if v.landed and not v.armed and reached:
            break
    assert v.landed
    assert not v.armed
    return shots, reached


def shot_enu(shot: Shot) -> tuple[float, float]:
    e, n, _ = EnuFrame(*HOME).to_enu(shot.lat_deg, shot.lon_deg, HOME[2])[0].tolist()
    return e, n


def test_each_shot_is_a_photo_at_its_waypoint_after_the_hold_facing_the_yaw() -> None:
    v = make()
    shots, reached = fly_camera_mission(v, camera_mission(yaw_deg=90.0))
    assert [s.img_idx for s in shots] == [1, 2, 3]
    assert v.mount_pitch_deg == -90.0
    for shot, point, seq in zip(shots, CAMERA_POINTS_ENU_M, (3, 5, 7), strict=True):
        assert math.dist(shot_enu(shot), point) < 1.0
        assert shot.alt_rel_m == pytest.approx(20.0, abs=0.5)
        assert shot.alt_msl_m == pytest.approx(HOME[2] + shot.alt_rel_m)
        # reached as ArduCopter says it, once the hold is over: the shot runs then
        assert shot.time_s == pytest.approx(reached[seq], abs=0.15)
        assert shot.yaw_deg == pytest.approx(90.0, abs=1.0)
    assert sorted(reached) == [1, 3, 5, 7, 9]  # the DO items are never reached


def test_dropped_triggers_take_no_photo_and_the_images_count_on() -> None:
    v = make(faults=Faults(drop_shots=frozenset({2})))
    shots, _ = fly_camera_mission(v, camera_mission())
    assert [s.img_idx for s in shots] == [1, 2]
    assert math.dist(shot_enu(shots[1]), CAMERA_POINTS_ENU_M[2]) < 1.0
    assert (v.triggers, v.images) == (3, 2)


def test_a_waypoint_without_a_hold_is_passed_without_turning_to_its_yaw() -> None:
    v = make()
    items = mission(CAMERA_POINTS_ENU_M)
    items[2] = MissionItem(**{**items[2].__dict__, "param4": 200.0})
    v.set_mission(items)
    ready_and_armed_in_guided(v)
    v.start_mission()
    for _ in range(400):
        v.step(0.1)
        if v.mission_current == 3:
            break
    assert v.mission_current == 3
    assert abs((v.heading_deg - 200.0 + 180.0) % 360.0 - 180.0) > 30.0


# ---- on the wire ---------------------------------------------------------------------------


def test_a_digicam_command_is_accepted_and_confirmed_by_camera_feedback() -> None:
    clock = [0.0]
    server, link = _server(clock)
    answer = _answers(server, link, _GCS.command_long_encode(
        1, 1, mavlink.MAV_CMD_DO_DIGICAM_CONTROL, 0, 0, 0, 0, 0, 1, 0, 0))
    ack = [m for m in answer if m.get_type() == "COMMAND_ACK"]
    feedback = [m for m in answer if m.get_type() == "CAMERA_FEEDBACK"]
    assert [a.result for a in ack] == [mavlink.MAV_RESULT_ACCEPTED]
    assert len(feedback) == 1
    fb = feedback[0]
    assert (fb.img_idx, fb.completed_captures, fb.flags) == (1, 1, mavlink.CAMERA_FEEDBACK_PHOTO)
    assert (fb.lat / 1e7, fb.lng / 1e7) == pytest.approx(HOME[:2], abs=1e-6)
    assert fb.alt_msl == pytest.approx(HOME[2], abs=0.01)
    assert answer.index(feedback[0]) < answer.index(ack[0])  # the photo, then the ACK


def test_image_start_capture_of_one_image_is_a_shot_too_and_a_series_is_denied() -> None:
    clock = [0.0]
    server, link = _server(clock)
    one = _answers(server, link, _GCS.command_long_encode(
        1, 1, mavlink.MAV_CMD_IMAGE_START_CAPTURE, 0, 0, 0, 1, 0, 0, 0, 0))
    assert [m.img_idx for m in one if m.get_type() == "CAMERA_FEEDBACK"] == [1]
    series = _answers(server, link, _GCS.command_long_encode(
        1, 1, mavlink.MAV_CMD_IMAGE_START_CAPTURE, 0, 0, 2.0, 0, 0, 0, 0, 0))
    assert [m.result for m in series if m.get_type() == "COMMAND_ACK"] == [
        mavlink.MAV_RESULT_DENIED]
    assert not [m for m in series if m.get_type() == "CAMERA_FEEDBACK"]


def test_a_dropped_shot_is_still_accepted_but_sends_no_feedback() -> None:
    clock = [0.0]
    link = MemoryLink()
    server = SimServer(make(faults=Faults(drop_shots=frozenset({1}))), link, ServerOptions(),
                       clock=lambda: clock[0])
    server.start_clock()
    answer = _answers(server, link, _GCS.command_long_encode(
        1, 1, mavlink.MAV_CMD_DO_DIGICAM_CONTROL, 0, 0, 0, 0, 0, 1, 0, 0))
    assert [m.result for m in answer if m.get_type() == "COMMAND_ACK"] == [
        mavlink.MAV_RESULT_ACCEPTED]
    assert not [m for m in answer if m.get_type() == "CAMERA_FEEDBACK"]


def test_the_camera_items_are_stored_and_read_back_with_param5_unscaled() -> None:
    clock = [0.0]
    server, link = _server(clock)
    v = server.vehicle
    v.set_mode(Mode.GUIDED)
    items = camera_mission()
    _answers(server, link, _GCS.mission_count_encode(1, 1, len(items), 0))
    for it in items:
        x = round(it.x_lat_deg * 1e7) if it.command != CMD_DO_DIGICAM_CONTROL else 1
        y = round(it.y_lon_deg * 1e7)
        _answers(server, link, _GCS.mission_item_int_encode(
            1, 1, it.seq, it.frame if it.seq else 0, it.command, 0, 1, it.param1, 0, 0,
            it.param4, x, y, it.z_m, 0))
    assert [it.command for it in v.mission] == [it.command for it in items]
    shot = v.mission[4]
    assert (shot.command, shot.x_lat_deg) == (CMD_DO_DIGICAM_CONTROL, 1.0)
    back = _answers(server, link, _GCS.mission_request_int_encode(1, 1, 4, 0))
    item = next(m for m in back if m.get_type() == "MISSION_ITEM_INT")
    assert (item.command, item.x) == (CMD_DO_DIGICAM_CONTROL, 1)

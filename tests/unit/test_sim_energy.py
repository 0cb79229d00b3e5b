"""The simulator's leg speeds and battery: MAV_CMD_DO_CHANGE_SPEED flown as ArduCopter
flies it, the battery drained by the energy model (agreeing with the planner's
prediction within 5 %), BATTERY_STATUS, and the battery swap ``--swap-after-s``.

The model is driven directly (no socket, no clock), as in test_sim_model.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from uavcov.common.geometry import EnuFrame
from uavcov.onboard.sim.model import (
    CMD_DO_CHANGE_SPEED,
    CMD_NAV_RETURN_TO_LAUNCH,
    CMD_NAV_TAKEOFF,
    CMD_NAV_WAYPOINT,
    MissionItem,
    Mode,
    SimConfig,
    Vehicle,
)

HOME = (47.397742, 8.545594, 488.0)
REL = 3  # MAV_FRAME_GLOBAL_RELATIVE_ALT
MISSION_FRAME = 2  # MAV_FRAME_MISSION


def make(**kw: object) -> Vehicle:
    cfg = SimConfig(home_lat_deg=HOME[0], home_lon_deg=HOME[1], home_alt_m=HOME[2],
                    gps_noise_m=0.0, ready_after_s=0.0, **kw)  # type: ignore[arg-type]
    return Vehicle(cfg, np.random.default_rng(1))


def speed_item(speed_mps: float, speed_type: float = 1.0) -> MissionItem:
    return MissionItem(seq=0, frame=MISSION_FRAME, command=CMD_DO_CHANGE_SPEED,
                       param1=speed_type, param2=speed_mps, param3=-1.0)


def waypoint(e: float, n: float, alt_m: float, hold_s: float = 0.0) -> MissionItem:
    lat, lon, _ = EnuFrame(*HOME).to_geodetic([[e, n, 0.0]])[0].tolist()
    return MissionItem(seq=0, frame=REL, command=CMD_NAV_WAYPOINT, param1=hold_s,
                       x_lat_deg=lat, y_lon_deg=lon, z_m=alt_m)


def upload(v: Vehicle, items: list[MissionItem]) -> None:
    v.set_mission([MissionItem(seq=0, frame=0, command=CMD_NAV_WAYPOINT), *items])


def start(v: Vehicle) -> None:
    assert v.set_mode(Mode.GUIDED) is None
    assert v.arm() is None
    assert v.start_mission() is None


def fly(v: Vehicle, until: object, limit_s: float = 3000.0, dt: float = 0.1,
        sample: list[tuple[float, int, float]] | None = None) -> list[int]:
    """Step until ``until(v)``; the reached seqs. ``sample`` gets (t, current seq, ground
    speed) after each step."""
    reached: list[int] = []
    for _ in range(round(limit_s / dt)):
        v.step(dt)
        reached += [e.seq for e in v.drain_events() if e.kind == "reached"]
        if sample is not None:
            sample.append((v.time_s, v.mission_current, float(np.hypot(*v.vel_h_mps))))
        if callable(until) and until(v):
            return reached
    raise AssertionError(f"not done in {limit_s} simulated s")


def landed(v: Vehicle) -> bool:
    return v.landed and not v.armed and v.time_s > 1.0


# ---- DO_CHANGE_SPEED ------------------------------------------------------------------------


def speeds_mission() -> list[MissionItem]:
    """1 TAKEOFF, 2 4 m/s, 3 WP 300 m east, 4 7 m/s, 5 WP 300 m north of it, 6 RTL."""
    return [MissionItem(seq=0, frame=REL, command=CMD_NAV_TAKEOFF, z_m=20.0), speed_item(4.0),
            waypoint(300.0, 0.0, 20.0), speed_item(7.0), waypoint(300.0, 300.0, 20.0),
            MissionItem(seq=0, frame=REL, command=CMD_NAV_RETURN_TO_LAUNCH)]


def test_each_leg_is_flown_at_the_speed_its_change_set_and_rtl_at_wpnav_speed() -> None:
    v = make(speed_mps=10.0)
    upload(v, speeds_mission())
    start(v)
    seen: list[tuple[float, int, float]] = []
    reached = fly(v, landed, sample=seen)
    assert reached == [1, 3, 5, 6]  # the DO items are never reached nor current
    by_seq = {seq: max(s for _, q, s in seen if q == seq) for seq in {q for _, q, _ in seen}}
    assert 2 not in by_seq
    assert 4 not in by_seq
    assert by_seq[3] == pytest.approx(4.0, abs=0.01)
    assert by_seq[5] == pytest.approx(7.0, abs=0.01)
    assert by_seq[6] == pytest.approx(10.0, abs=0.01)  # RTL: RTL_SPEED 0 = WPNAV_SPEED


def test_the_change_applies_once_the_item_before_it_completes() -> None:
    v = make(speed_mps=10.0)
    upload(v, speeds_mission())
    start(v)
    fly(v, lambda v: v.mission_current == 3)  # the take-off done: the 4 m/s ran
    assert v.wp_speed_mps == 4.0
    fly(v, lambda v: v.mission_current == 5)  # at the first waypoint: 7 m/s from here
    assert v.wp_speed_mps == 7.0
    assert float(np.hypot(*v.vel_h_mps)) <= 4.0 + 1e-9  # it arrived at the old speed


def test_a_corner_is_passed_no_faster_than_the_next_legs_speed() -> None:
    """Straight on through a waypoint without a hold: full speed, unless the leg after it
    is slower (its CHANGE_SPEED runs at the corner)."""
    def at_corner(slower: bool) -> float:
        v = make(speed_mps=10.0)
        items = [MissionItem(seq=0, frame=REL, command=CMD_NAV_TAKEOFF, z_m=20.0),
                 waypoint(200.0, 0.0, 20.0)]
        if slower:
            items.append(speed_item(3.0))
        upload(v, [*items, waypoint(400.0, 0.0, 20.0),
                   MissionItem(seq=0, frame=REL, command=CMD_NAV_RETURN_TO_LAUNCH)])
        start(v)
        fly(v, lambda v: v.mission_current == 2)
        seen: list[tuple[float, int, float]] = []
        fly(v, lambda v: v.mission_current > 2, sample=seen)
        return seen[-1][2]  # as it reached the waypoint
    assert at_corner(slower=False) == pytest.approx(10.0, abs=0.01)  # not stopped by a DO
    # reached on entering its 2 m acceptance radius, slowing down to 3 m/s at the corner
    assert at_corner(slower=True) <= math.sqrt(3.0 ** 2 + 2.0 * 2.5 * 2.0) + 0.05


def test_a_mode_change_flies_at_wpnav_speed_again() -> None:
    v = make(speed_mps=10.0)
    upload(v, speeds_mission())
    start(v)
    fly(v, lambda v: v.mission_current == 3)
    assert v.wp_speed_mps == 4.0
    assert v.set_mode(Mode.BRAKE) is None
    assert v.set_mode(Mode.AUTO) is None  # ArduCopter: AUTO starts at WPNAV_SPEED
    assert v.wp_speed_mps == 10.0
    seen: list[tuple[float, int, float]] = []
    fly(v, lambda v: v.mission_current == 5, sample=seen)
    assert max(s for _, _, s in seen) == pytest.approx(10.0, abs=0.01)


def test_a_change_speed_command_sets_the_speed_and_odd_ones_are_refused() -> None:
    v = make()
    assert v.change_speed(1.0, 5.5) is None
    assert v.wp_speed_mps == 5.5
    assert v.change_speed(0.0, 0.1) is None  # airspeed, as ground speed; at least 0.2
    assert v.wp_speed_mps == 0.2
    refused = v.change_speed(2.0, 1.0)  # a climb speed
    assert refused is not None
    assert refused.result == 3
    refused = v.change_speed(1.0, -1.0)
    assert refused is not None
    assert refused.result == 2
    assert v.wp_speed_mps == 0.2


def test_a_climb_speed_change_in_a_mission_is_ignored() -> None:
    v = make(speed_mps=10.0)
    items = speeds_mission()
    items[1] = speed_item(4.0, speed_type=2.0)
    upload(v, items)
    start(v)
    fly(v, lambda v: v.mission_current == 3)
    assert v.wp_speed_mps == 10.0
    assert math.isclose(v.config.speed_mps, 10.0)

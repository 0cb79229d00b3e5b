"""Each leg at its own ground speed: the CHANGE_SPEED items (MAV_CMD_DO_CHANGE_SPEED) that
:func:`with_leg_speeds` puts after the navigation item starting each leg, their MAVLink
fields and read-back, and a flight core that flies and reports such a mission right
(the DO items' seqs skipped: visits, retakes, resume, read-back) on the fake autopilot."""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from test_agent import assignment  # the agent tests' work order

from uavcov.common.planning.energy import EnergyModel, ground_speeds_mps
from uavcov.onboard.agent import (
    mission_from_assignment,
    mission_from_vehicle,
    route_rng,
    solve_assignment,
)
from uavcov.onboard.autopilot import (
    AutopilotError,
    FakeAutopilot,
    FakeFaults,
    ItemKind,
    ItemReached,
    MissionCurrent,
    MissionItem,
    StoredMission,
    TelemetrySample,
)
from uavcov.onboard.autopilot.mavlink_items import domain_item, wire_item
from uavcov.onboard.flight import Action, FlightCore, FlightMission
from uavcov.onboard.fly import fly
from uavcov.onboard.mission_items import (
    SPEED_CHANGE_MIN_MPS,
    CameraSettings,
    with_camera,
    with_leg_speeds,
)

HOME = (45.0, 7.6)
CAMERA = CameraSettings(hold_s=3.0, yaw_deg=0.0)
T, W, R = ItemKind.TAKEOFF, ItemKind.WAYPOINT, ItemKind.RETURN_TO_LAUNCH
S, C, M = ItemKind.CHANGE_SPEED, ItemKind.CAMERA_TRIGGER, ItemKind.MOUNT_PITCH


def tour(camera: CameraSettings | None = None) -> FlightMission:
    """PoIs 3, a detour point, 2, 1, 0: 5 WAYPOINTs, 6 legs with the way home."""
    legs = [MissionItem(W, 45.001, 7.601, 40.0, 3), MissionItem(W, 45.0015, 7.602, 40.0, None),
            *(MissionItem(W, 45.002 + 0.001 * k, 7.601, 40.0, 2 - k) for k in range(3))]
    items = (MissionItem(T, *HOME, 40.0), *with_camera(legs, camera), MissionItem(R))
    return FlightMission(1, *HOME, 40.0, 10.0, items, camera=camera)


#: the 6 legs' ground speeds: legs 1 and 2 the same (no item between them)
SPEEDS = (7.0, 12.5, 12.52, 9.0, 10.0, 6.0)


def speedy(camera: CameraSettings | None = None,
           speeds: tuple[float, ...] = SPEEDS) -> FlightMission:
    m = tour(camera)
    return dataclasses.replace(m, items=tuple(with_leg_speeds(list(m.items), speeds, 10.0)))


def kinds(items: Any) -> list[ItemKind]:
    return [it.kind for it in items]


def speeds_in(items: Any) -> list[float]:
    return [it.speed_mps for it in items if it.kind is S]


# ------------------------------------------------------------------ with_leg_speeds


def test_a_change_goes_after_the_item_starting_each_leg_whose_speed_changes() -> None:
    m = speedy()
    # TAKEOFF starts leg 0 (7 m/s, not the 10 in effect), the k-th WAYPOINT leg k; leg 2
    # is within 0.05 m/s of leg 1: no item after the detour point
    assert kinds(m.items) == [T, S, W, S, W, W, S, W, S, W, S, R]
    assert speeds_in(m.items) == [7.0, 12.5, 9.0, 10.0, 6.0]


def test_in_still_air_the_mission_is_unchanged() -> None:
    m = tour(CAMERA)
    still = [10.0, 10.03, 9.96, 10.0, 10.04, 10.0]
    assert with_leg_speeds(list(m.items), still, 10.0) == list(m.items)


def test_with_a_camera_the_change_follows_the_shot() -> None:
    m = speedy(CAMERA)
    assert kinds(m.items) == [T, M, S, W, C, S, W, W, C, S, W, C, S, W, C, S, R]
    assert m.poi_ids == (3, 2, 1, 0)


def test_the_hold_waypoint_ends_the_last_leg_and_starts_none() -> None:
    items = [MissionItem(T, *HOME, 40.0), MissionItem(W, 45.001, 7.601, 40.0, 5),
             MissionItem(W, 45.002, 7.601, 40.0, 6), MissionItem(W, *HOME, 40.0)]
    out = with_leg_speeds(items, [8.0, 9.0, 11.0], 10.0)
    assert kinds(out) == [T, S, W, S, W, S, W]
    assert speeds_in(out) == [8.0, 9.0, 11.0]
    with pytest.raises(ValueError, match="4 leg speeds for a mission of 3 WAYPOINTs ending "
                                         "with a WAYPOINT: it has 3 legs"):
        with_leg_speeds(items, [8.0, 9.0, 11.0, 12.0], 10.0)


def test_a_waypoint_over_the_pad_before_the_rtl_ends_the_last_leg() -> None:
    """The way home flown at its own speed: RTL flies at WPNAV_SPEED, so the tour ends at
    a WAYPOINT over the pad and the RETURN_TO_LAUNCH only lands; one speed per WAYPOINT."""
    items = [MissionItem(T, *HOME, 40.0), MissionItem(W, 45.001, 7.601, 40.0, 5),
             MissionItem(W, 45.002, 7.601, 40.0, 6), MissionItem(W, *HOME, 40.0),
             MissionItem(R)]
    out = with_leg_speeds(items, [8.0, 9.0, 11.0], 10.0)
    assert kinds(out) == [T, S, W, S, W, S, W, R]
    assert speeds_in(out) == [8.0, 9.0, 11.0]
    out = with_leg_speeds(items, [8.0, 9.0, 11.0, 12.0], 10.0)  # RTL flies the 4th leg
    assert kinds(out) == [T, S, W, S, W, S, W, S, R]


def test_an_amended_mission_flies_its_first_leg_at_the_speed_in_effect() -> None:
    items = [MissionItem(W, 45.001, 7.601, 40.0, 5), MissionItem(W, 45.002, 7.601, 40.0, 6),
             MissionItem(R)]
    out = with_leg_speeds(items, [4.0, 8.0, 8.02], 8.0)  # no item can set leg 0's speed
    assert kinds(out) == kinds(items)
    out = with_leg_speeds(items, [4.0, 8.0, 11.0], 9.0)
    assert kinds(out) == [W, S, W, S, R]
    assert speeds_in(out) == [8.0, 11.0]


def test_bad_leg_speeds_are_refused_and_old_changes_replaced() -> None:
    items = list(tour().items)
    with pytest.raises(ValueError, match="4 leg speeds for a mission of 5 WAYPOINTs ending "
                                         "with RETURN_TO_LAUNCH: it has 5 or 6 legs"):
        with_leg_speeds(items, SPEEDS[:4], 10.0)
    with pytest.raises(ValueError, match="leg speeds must be finite numbers > 0"):
        with_leg_speeds(items, (7.0, 0.0, 1.0, 1.0, 1.0, 1.0), 10.0)
    with pytest.raises(ValueError, match="cruise_mps"):
        with_leg_speeds(items, SPEEDS, 0.0)
    once = with_leg_speeds(items, SPEEDS, 10.0)
    assert with_leg_speeds(once, SPEEDS, 10.0) == once
    assert with_leg_speeds(once, [10.0] * 6, 10.0) == items


def test_the_threshold_is_a_twentieth_of_a_metre_per_second() -> None:
    assert SPEED_CHANGE_MIN_MPS == 0.05


def test_the_energy_models_ground_speeds_fit_an_assignments_path() -> None:
    """The contract with mission_from_assignment: np.diff of the route's path."""
    a = assignment()
    route = solve_assignment(a, route_rng(a), "k")
    mission = mission_from_assignment(a, route.path_m, route.path_poi)
    model = EnergyModel(battery_wh=60.0, p_hover_w=120.0, p_cruise_w=115.0, cruise_mps=10.0,
                        wind_mps=4.0, wind_from_deg=270.0)
    g = ground_speeds_mps(np.diff(route.path_m, axis=0), speed_mps=10.0, model=model)
    items = with_leg_speeds(list(mission.items), g.tolist(), a.speed_mps)
    assert items[0].kind is T
    assert items[1].kind is S
    assert items[1].speed_mps == pytest.approx(float(g[0]))
    # each CHANGE_SPEED after the k-th WAYPOINT is leg k's
    k = 0
    for it in items:
        if it.kind is W:
            k += 1
        elif it.kind is S and k > 0:
            assert it.speed_mps == pytest.approx(float(g[k]))
    assert len(speeds_in(items)) >= 2


# ------------------------------------------------------------------ MAVLink fields


def test_a_change_speed_is_do_change_speed_in_ground_speed_with_the_throttle_kept() -> None:
    wire = wire_item(MissionItem(S, speed_mps=7.25))
    assert (wire.frame, wire.command) == (2, 178)  # MAV_FRAME_MISSION, DO_CHANGE_SPEED
    assert (wire.param1, wire.param2, wire.param3) == (1.0, 7.25, -1.0)
    assert (wire.x, wire.y, wire.z) == (0, 0, 0.0)
    assert not wire.positioned


def msg(command: int, p1: float, p2: float) -> Any:
    return SimpleNamespace(command=command, param1=p1, param2=p2, param3=-1.0, param4=0.0,
                           x=0, y=0, z=0.0, seq=4)


def test_a_change_speed_reads_back_as_one_and_a_climb_speed_is_refused() -> None:
    assert domain_item("mission download", msg(178, 1.0, 7.25)) == MissionItem(S,
                                                                                speed_mps=7.25)
    assert domain_item("mission download", msg(178, 0.0, 6.0)).speed_mps == 6.0  # airspeed
    with pytest.raises(AutopilotError, match="item 4 is MAV_CMD_DO_CHANGE_SPEED"):
        domain_item("mission download", msg(178, 2.0, 3.0))


# ------------------------------------------------------------------ the core and the fake


def test_the_dos_seqs_are_skipped_between_navigation_items() -> None:
    m = speedy()  # 1 T, 2 S, 3 W(3), 4 S, 5 W(det), 6 W(2), 7 S, 8 W(1), 9 S, 10 W(0), 11 S, 12 R
    assert [m.next_nav_seq(s) for s in (1, 3, 5, 6, 8, 10)] == [3, 5, 6, 8, 10, 12]
    assert [m.poi_at(s) for s in range(1, 13)] == [None, None, 3, None, None, 2, None, 1,
                                                   None, 0, None, None]
    assert m.leg_m(4) == 0.0
    plain = tour()  # 2 W(3), 3 W(det), 4 W(2)
    assert (m.leg_m(5), m.leg_m(6)) == (plain.leg_m(3), plain.leg_m(4))


def test_each_legs_speed_is_the_last_change_before_its_end() -> None:
    m = speedy()  # 1 T, 2 S 7, 3 W(3), 4 S 12.5, 5 W(det), 6 W(2), 7 S 9, 8 W, 9 S 10, ..
    assert [m.leg_speed_mps(s) for s in (1, 3, 5, 6, 8, 10, 12)] == \
        [10.0, 7.0, 12.5, 12.5, 9.0, 10.0, 10.0]  # the RTL at its own (cruise) speed
    assert tour().leg_speed_mps(3) == 10.0  # no change: the cruise speed


def test_mission_current_jumping_over_a_change_counts_the_item_reached() -> None:
    core = FlightCore(speedy())
    while (action := core.next_action()) is not Action.POLL:  # upload .. take-off
        core.succeeded(action, 0.0)
    core.observe([sample(5.0, mode="GUIDED")], 5.0)
    assert core.next_action() is Action.START_MISSION
    core.succeeded(Action.START_MISSION, 10.0)
    assert core.observe([MissionCurrent(3)], 11.0) == []  # the TAKEOFF done, 2 skipped
    assert core.observe([MissionCurrent(5)], 20.0) == ["PoI 1/4 visited: id 3 (mission item 3)"]
    assert core.observe([MissionCurrent(6)], 25.0) == []  # the detour point
    assert core.observe([ItemReached(6)], 30.0) == ["PoI 2/4 visited: id 2 (mission item 6)"]


def sample(t_s: float, *, mode: str = "AUTO") -> TelemetrySample:
    return TelemetrySample(t_s, HOME[0], HOME[1], 40.0, 0.0, 0.0, 0.0, mode, True, 80.0,
                           False)


def fly_fake(mission: FlightMission, **faults: Any) -> tuple[Any, FakeAutopilot, list[str]]:
    fake = FakeAutopilot(*HOME, faults=FakeFaults(**faults))
    lines: list[str] = []
    outcome = fly(FlightCore(mission), fake, lambda: fake.time_s, lines.append)
    return outcome, fake, lines


def test_the_fake_flies_a_mission_with_changes_and_runs_them_in_order() -> None:
    outcome, fake, lines = fly_fake(speedy())
    assert outcome.ok, lines
    assert outcome.visited_poi_ids == (3, 2, 1, 0)
    assert fake.speeds_mps == [7.0, 12.5, 9.0, 10.0, 6.0]
    assert [ln for ln in lines if "visited: id" in ln] == [
        "PoI 1/4 visited: id 3 (mission item 3)", "PoI 2/4 visited: id 2 (mission item 6)",
        "PoI 3/4 visited: id 1 (mission item 8)", "PoI 4/4 visited: id 0 (mission item 10)"]
    assert lines[-1] == "landed and disarmed"


def test_a_camera_mission_with_changes_retakes_a_dropped_shot_at_its_poi() -> None:
    m = speedy(CAMERA)  # 1 T, 2 M, 3 S, 4 W(3), 5 C, 6 S, 7 W(det), 8 W(2), 9 C, 10 S, ...
    outcome, fake, lines = fly_fake(m, drop_shots=frozenset({2}))
    assert outcome.ok, lines
    assert "retaking the photo at PoI 2: back to mission item 8" in lines
    assert fake.triggers == 5
    assert "photos: 4/4 PoIs captured (4 photos confirmed)" in lines
    # the retake ran the DO items after PoI 2 again: its leg's speed was set twice
    assert fake.speeds_mps == [7.0, 12.5, 9.0, 9.0, 10.0, 6.0]


def test_a_core_resumed_on_the_fake_past_some_changes_flies_on() -> None:
    mission = speedy()
    fake = FakeAutopilot(*HOME)
    fake.upload_mission(mission.items)
    fake.arm_and_takeoff(40.0)
    fake.start_mission()
    reached = [e.seq for _ in range(3) for e in fake.poll(0.0) if isinstance(e, ItemReached)]
    assert reached == [1, 3, 5]  # the first agent died here: item 6 (PoI 2) is next
    stored = fake.download_mission()
    assert stored.current_seq == 6
    assert speeds_in(stored.items) == [7.0, 12.5, 9.0, 10.0, 6.0]
    core = FlightCore(mission)
    lines = core.resume_in_flight(stored.current_seq, fake.status().mode, fake.time_s)
    assert lines == ["resumed in flight at mission item 6 of 12 (AUTO): 1/4 PoIs already "
                     "visited; mission not re-uploaded"]
    outcome = fly(core, fake, lambda: fake.time_s, lines.append)
    assert outcome.ok, lines
    assert outcome.visited_poi_ids == (3, 2, 1, 0)
    assert [ln for ln in lines if "visited: id 3" in ln] == []


def test_a_mission_read_back_with_changes_maps_its_waypoints_to_the_pois() -> None:
    """agent.mission_from_vehicle keeps the CHANGE_SPEED items where they are."""
    a = assignment()
    route = solve_assignment(a, route_rng(a), "k")
    flown = mission_from_assignment(a, route.path_m, route.path_poi)
    g = np.linspace(6.0, 13.0, route.path_m.shape[0] - 1)
    items = tuple(with_leg_speeds(list(flown.items), g.tolist(), 10.0))
    stored = StoredMission(tuple(dataclasses.replace(it, poi_id=None) for it in items), 3)
    back = mission_from_vehicle(a, stored)
    assert back.poi_ids == flown.poi_ids
    assert kinds(back.items) == kinds(items)
    assert speeds_in(back.items) == speeds_in(items)
    assert [back.poi_at(s) for s in range(1, len(items) + 1)] == \
        [it.poi_id for it in items]

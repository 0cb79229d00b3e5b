"""The flight's pure core: the mission built from a plan.json, and the decisions taken from
the autopilot's events (no autopilot, no clock: events and times are made up here)."""

from __future__ import annotations

import copy
from typing import Any

import pytest

from uavcov.common.errors import InputError
from uavcov.onboard.autopilot import (
    AutopilotError,
    ItemKind,
    ItemReached,
    LinkLost,
    MissionCurrent,
    MissionItem,
    StatusText,
    TelemetrySample,
)
from uavcov.onboard.flight import (
    Action,
    CommandAnswer,
    FlightCore,
    FlightMission,
    Outcome,
    mission_from_plan,
)

HOME = (45.0, 7.6)
#: the steps before arming, in order, for a plan with no-fly zones
GROUND_STEPS = (Action.UPLOAD_MISSION, Action.UPLOAD_FENCE, Action.ENABLE_FENCE,
                Action.WAIT_READY)


def plan_doc(n_pois: int = 4, detour_after: int | None = 1) -> dict[str, Any]:
    """A minimal version-1 plan.json with one UAV (id 1) whose tour has ``n_pois`` PoIs
    (ids in reverse order) and a detour point after the ``detour_after``-th."""
    wps: list[dict[str, Any]] = []
    for k in range(n_pois):
        wps.append({"lat_deg": 45.001 + 0.001 * k, "lon_deg": 7.601, "alt_m": 40.0,
                    "poi_id": n_pois - 1 - k})
        if detour_after is not None and k == detour_after - 1:
            wps.append({"lat_deg": 45.0015, "lon_deg": 7.602, "alt_m": 40.0, "poi_id": None})
    return {
        "version": 1, "kind": "uavcov.plan",
        "mission": {"base": {"x_m": 0.0, "y_m": 0.0, "lat_deg": HOME[0], "lon_deg": HOME[1]},
                    "no_fly": [{"name": "tower", "polygon_lonlat": [
                        [7.603, 45.002], [7.604, 45.002], [7.604, 45.003], [7.603, 45.002]]}]},
        "uavs": [{"id": 1, "speed_mps": 10.0, "altitude_m": 40.0,
                  "tour": {"poi_ids": [w["poi_id"] for w in wps if w["poi_id"] is not None],
                           "waypoints": wps}}],
    }


def sample(t_s: float, *, alt_m: float = 40.0, mode: str = "AUTO", armed: bool = True,
           battery_pct: float | None = 80.0, landed: bool | None = False,
           lat_lon: tuple[float, float] = HOME) -> TelemetrySample:
    return TelemetrySample(t_s, lat_lon[0], lat_lon[1], alt_m, 0.0, 0.0, 0.0, mode, armed,
                           battery_pct, landed)


def core_flying(mission: FlightMission | None = None) -> FlightCore:
    """A core that has uploaded, armed, climbed and started AUTO at t = 10 s."""
    core = FlightCore(mission or mission_from_plan(plan_doc(), 1, "plan.json"))
    for action in (*GROUND_STEPS, Action.ARM_AND_TAKEOFF):
        assert core.next_action() is action
        core.succeeded(action, 0.0)
    assert core.next_action() is Action.POLL
    core.observe([sample(5.0, mode="GUIDED")], 5.0)
    assert core.next_action() is Action.START_MISSION
    core.succeeded(Action.START_MISSION, 10.0)
    core.observe([sample(10.0)], 10.0)
    return core


# ------------------------------------------------------------------ mission_from_plan


def test_mission_is_takeoff_then_the_tour_in_order_then_rtl() -> None:
    m = mission_from_plan(plan_doc(), 1, "plan.json")
    kinds = [it.kind for it in m.items]
    assert kinds[0] is ItemKind.TAKEOFF
    assert kinds[-1] is ItemKind.RETURN_TO_LAUNCH
    assert kinds[1:-1] == [ItemKind.WAYPOINT] * 5
    assert m.poi_ids == (3, 2, 1, 0)
    assert m.takeoff_alt_m == 40.0
    assert (m.home_lat_deg, m.home_lon_deg) == HOME


def test_mission_seqs_map_back_to_poi_ids_skipping_takeoff_and_detours() -> None:
    m = mission_from_plan(plan_doc(), 1, "plan.json")
    # seq 0 home, 1 takeoff, 2 PoI 3, 3 detour, 4.. PoIs 2, 1, 0, then RTL
    assert [m.poi_at(s) for s in range(8)] == [None, None, 3, None, 2, 1, 0, None]


def test_fence_rings_are_open_lat_lon() -> None:
    m = mission_from_plan(plan_doc(), 1, "plan.json")
    assert m.fence == (((45.002, 7.603), (45.002, 7.604), (45.003, 7.604)),)


@pytest.mark.parametrize(("path", "field"), [
    (("uavs", 0, "tour"), "tour"),
    (("uavs", 0, "tour", "waypoints", 0, "lat_deg"), "lat_deg"),
    (("mission", "base"), "base"),
])
def test_a_missing_plan_field_is_an_input_error_naming_it(path: tuple[Any, ...],
                                                          field: str) -> None:
    doc = copy.deepcopy(plan_doc())
    parent: Any = doc
    for key in path[:-1]:
        parent = parent[key]
    del parent[path[-1]]
    with pytest.raises(InputError, match=field) as err:
        mission_from_plan(doc, 1, "p.json")
    assert err.value.source == "p.json"


def test_unknown_uav_and_wrong_version_are_input_errors() -> None:
    with pytest.raises(InputError, match="no UAV with id 7"):
        mission_from_plan(plan_doc(), 7, "p.json")
    with pytest.raises(InputError, match="version"):
        mission_from_plan({**plan_doc(), "version": 2}, 1, "p.json")


# ------------------------------------------------------------------ the state machine


def test_happy_flight_visits_every_poi_in_order_and_ends_landed() -> None:
    core = core_flying()
    lines: list[str] = []
    for seq in range(1, 8):
        lines += core.observe([ItemReached(seq), MissionCurrent(seq + 1)], 10.0 + seq)
    assert core.visited_poi_ids == (3, 2, 1, 0)
    assert core.outcome is None  # still in the air
    core.observe([sample(30.0, alt_m=0.0, armed=False, landed=True)], 30.0)
    assert core.outcome is not None
    assert core.outcome.ok
    assert core.next_action() is Action.FINISH
    assert [ln for ln in lines if "visited:" in ln][-1].startswith("PoI 4/4 visited: id 0")


def test_mission_current_advancing_by_one_implies_the_previous_item_reached() -> None:
    core = core_flying()
    for c in range(2, 7):  # 2 -> 3 reaches seq 2 (PoI 3) ... 5 -> 6 reaches seq 5 (PoI 1)
        core.observe([MissionCurrent(c)], 11.0)
    assert core.visited_poi_ids == (3, 2, 1)


def test_stale_mission_current_jump_is_not_a_visit() -> None:
    core = core_flying()
    core.observe([MissionCurrent(6)], 11.0)
    assert core.visited_poi_ids == ()


def test_duplicate_reached_messages_count_once() -> None:
    core = core_flying()
    core.observe([ItemReached(2), ItemReached(2)], 11.0)
    assert core.visited_poi_ids == (3,)


def test_arm_refusal_fails_without_rtl() -> None:
    core = FlightCore(mission_from_plan(plan_doc(), 1, "p.json"))
    for action in GROUND_STEPS:
        core.succeeded(action, 0.0)
    core.failed(Action.ARM_AND_TAKEOFF, AutopilotError("arm", "MAV_RESULT_FAILED"), 1.0)
    assert core.next_action() is Action.FINISH
    assert core.outcome is not None
    assert not core.outcome.ok
    assert core.outcome.message == "arm: MAV_RESULT_FAILED"


def test_upload_failure_fails_at_once() -> None:
    core = FlightCore(mission_from_plan(plan_doc(), 1, "p.json"))
    core.failed(Action.UPLOAD_MISSION, AutopilotError("mission upload", "timeout"), 0.0)
    assert core.outcome is not None
    assert core.outcome.message.startswith("mission upload")


def test_a_refused_fence_is_only_a_warning() -> None:
    core = FlightCore(mission_from_plan(plan_doc(), 1, "p.json"))
    core.succeeded(Action.UPLOAD_MISSION, 0.0)
    lines = core.failed(Action.UPLOAD_FENCE,
                        AutopilotError("fence upload", "MAV_MISSION_UNSUPPORTED"), 0.0)
    assert "warning" in lines[0]
    assert core.next_action() is Action.WAIT_READY


def test_the_fence_is_enabled_after_its_upload() -> None:
    core = FlightCore(mission_from_plan(plan_doc(), 1, "p.json"))
    core.succeeded(Action.UPLOAD_MISSION, 0.0)
    assert core.next_action() is Action.UPLOAD_FENCE
    core.succeeded(Action.UPLOAD_FENCE, 0.0)
    assert core.next_action() is Action.ENABLE_FENCE
    assert core.succeeded(Action.ENABLE_FENCE, 0.0) == ["fence enabled"]
    assert core.next_action() is Action.WAIT_READY


def test_a_refused_fence_upload_is_not_followed_by_enabling() -> None:
    core = FlightCore(mission_from_plan(plan_doc(), 1, "p.json"))
    core.succeeded(Action.UPLOAD_MISSION, 0.0)
    core.failed(Action.UPLOAD_FENCE, AutopilotError("fence upload", "MAV_MISSION_DENIED"), 0)
    assert core.next_action() is Action.WAIT_READY


def test_no_fence_no_enabling() -> None:
    doc = plan_doc()
    del doc["mission"]["no_fly"]
    core = FlightCore(mission_from_plan(doc, 1, "p.json"))
    core.succeeded(Action.UPLOAD_MISSION, 0.0)
    assert core.next_action() is Action.WAIT_READY


def test_a_refused_fence_enable_is_only_a_warning() -> None:
    core = FlightCore(mission_from_plan(plan_doc(), 1, "p.json"))
    core.succeeded(Action.UPLOAD_MISSION, 0.0)
    core.succeeded(Action.UPLOAD_FENCE, 0.0)
    lines = core.failed(Action.ENABLE_FENCE, AutopilotError(
        "fence enable", "MAV_RESULT_FAILED; vehicle said: 'Fence: no position'"), 0.0)
    assert lines == ["warning: fence not enabled (fence enable: MAV_RESULT_FAILED; vehicle "
                     "said: 'Fence: no position'); flying without it"]
    assert core.outcome is None
    assert core.next_action() is Action.WAIT_READY


@pytest.mark.parametrize("severity", [2, 5])  # the simulator: CRITICAL; ArduCopter: NOTICE
def test_a_fence_breach_rtl_fails_the_flight_quoting_the_vehicle(severity: int) -> None:
    core = core_flying()
    core.observe([ItemReached(1), StatusText(6, "Mode RTL")], 11.0)
    lines = core.observe([StatusText(severity, "Fence Breached: exclusion polygon 1"),
                          sample(20.0, mode="RTL")], 20.0)
    assert lines == ["fault: fence: the vehicle breached the geofence and left AUTO for RTL; "
                     "vehicle said: 'Fence Breached: exclusion polygon 1'; the vehicle is "
                     "going home by itself"]
    assert core.next_action() is Action.POLL  # already in RTL: not commanded again
    core.observe([sample(90.0, alt_m=0.0, mode="RTL", armed=False, landed=True)], 90.0)
    assert core.outcome is not None
    assert not core.outcome.ok
    assert core.outcome.message == "fence: the vehicle breached the geofence and left AUTO " \
                                   "for RTL; vehicle said: 'Fence Breached: exclusion polygon 1'"


def test_rejected_auto_sends_the_vehicle_home_then_fails_once_landed() -> None:
    core = FlightCore(mission_from_plan(plan_doc(), 1, "p.json"))
    for action in (*GROUND_STEPS, Action.ARM_AND_TAKEOFF):
        core.succeeded(action, 0.0)
    core.observe([sample(5.0, mode="GUIDED")], 5.0)
    core.failed(Action.START_MISSION, AutopilotError("set mode AUTO", "MAV_RESULT_FAILED"), 6)
    assert core.next_action() is Action.RETURN_TO_LAUNCH
    core.succeeded(Action.RETURN_TO_LAUNCH, 6.0)
    assert core.next_action() is Action.POLL
    assert core.outcome is None
    core.observe([sample(60.0, alt_m=0.0, mode="RTL", armed=False, landed=True)], 60.0)
    assert core.outcome is not None
    assert not core.outcome.ok
    assert core.outcome.message.startswith("set mode AUTO: MAV_RESULT_FAILED")


def test_a_waypoint_never_reached_times_out_in_vehicle_time_and_goes_home() -> None:
    core = core_flying()
    core.observe([ItemReached(1)], 11.0)
    core.observe([sample(60.0)], 60.0)
    assert core.next_action() is Action.POLL
    core.observe([StatusText(4, "stuck"), sample(10_000.0)], 10_000.0)
    assert core.next_action() is Action.RETURN_TO_LAUNCH
    core.succeeded(Action.RETURN_TO_LAUNCH, 10_000.0)
    core.observe([sample(10_100.0, alt_m=0.0, mode="RTL", armed=False, landed=True)], 10_100)
    assert core.outcome is not None
    assert core.outcome.message.startswith("waypoint: mission item 2 (PoI 3) not reached")
    assert "'stuck'" in core.outcome.message


def test_low_battery_sends_the_vehicle_home_naming_the_vehicle_words() -> None:
    core = core_flying()
    core.observe([StatusText(2, "Battery 1 is low"), sample(20.0, battery_pct=10.0)], 20.0)
    assert core.next_action() is Action.RETURN_TO_LAUNCH
    core.succeeded(Action.RETURN_TO_LAUNCH, 20.0)
    core.observe([sample(90.0, alt_m=0.0, mode="RTL", armed=False, landed=True)], 90.0)
    assert core.outcome is not None
    assert core.outcome.message == "battery: 10% remaining; vehicle said: 'Battery 1 is low'"


def test_a_vehicle_that_goes_home_by_itself_is_not_commanded() -> None:
    core = core_flying()
    core.observe([sample(20.0, mode="RTL")], 20.0)
    assert core.next_action() is Action.POLL
    assert core.outcome is None
    core.observe([sample(90.0, alt_m=0.0, mode="RTL", armed=False, landed=True)], 90.0)
    assert core.outcome is not None
    assert "left AUTO for RTL" in core.outcome.message


def test_samples_queued_before_arming_do_not_count_as_a_disarm() -> None:
    core = FlightCore(mission_from_plan(plan_doc(), 1, "p.json"))
    for action in (*GROUND_STEPS, Action.ARM_AND_TAKEOFF):
        core.succeeded(action, 0.0)
    core.observe([sample(0.5, alt_m=0.0, mode="STABILIZE", armed=False, landed=True)], 1.0)
    assert core.outcome is None
    core.observe([sample(1.0, alt_m=1.0, mode="GUIDED")], 1.0)
    core.observe([sample(2.0, alt_m=0.0, mode="GUIDED", armed=False, landed=True)], 2.0)
    assert core.outcome is not None
    assert "disarmed" in core.outcome.message


def test_a_lost_link_in_the_air_tries_rtl_then_fails() -> None:
    core = core_flying()
    core.observe([LinkLost(3.2)], 30.0)
    assert core.next_action() is Action.RETURN_TO_LAUNCH
    core.failed(Action.RETURN_TO_LAUNCH, AutopilotError("return to launch", "unconfirmed"), 31)
    assert core.outcome is not None
    assert core.outcome.message.startswith("heartbeat: no HEARTBEAT from the vehicle for 3.2 s")


def test_a_vehicle_that_never_lands_after_the_mission_is_a_failure() -> None:
    core = core_flying()
    for seq in range(1, 8):
        core.observe([ItemReached(seq)], 11.0)
    core.observe([sample(1e6)], 1e6)
    assert core.next_action() is Action.RETURN_TO_LAUNCH
    core.succeeded(Action.RETURN_TO_LAUNCH, 1e6)
    core.observe([sample(2e6)], 2e6)
    assert core.outcome is not None
    assert not core.outcome.ok
    assert "landing" in core.outcome.message


def test_a_vehicle_that_stops_getting_closer_is_stuck_well_before_the_leg_timeout() -> None:
    core = core_flying()
    core.observe([ItemReached(1)], 11.0)
    short = (45.0009, 7.601)  # about 11 m short of PoI 3's waypoint, hovering
    for t in range(12, 40):
        core.observe([sample(float(t), lat_lon=short)], float(t))
        assert core.next_action() is Action.POLL
    core.observe([sample(45.0, lat_lon=short)], 45.0)
    assert core.next_action() is Action.RETURN_TO_LAUNCH
    core.succeeded(Action.RETURN_TO_LAUNCH, 45.0)
    core.observe([sample(99.0, alt_m=0.0, mode="RTL", armed=False, landed=True)], 99.0)
    assert core.outcome is not None
    assert core.outcome.message.startswith(
        "waypoint: mission item 2 (PoI 3) not reached: no progress for 33 s, 11 m short")


def test_a_vehicle_getting_closer_is_not_stuck() -> None:
    core = core_flying()
    core.observe([ItemReached(1)], 11.0)
    for t in range(12, 100):
        here = (45.0 + 0.00001 * (t - 12), 7.601)  # 1.1 m/s towards PoI 3
        core.observe([sample(float(t), lat_lon=here)], float(t))
    assert core.next_action() is Action.POLL


# ------------------------------------------------------------------ core + shell loop on the fake


def fly_on_fake(**faults: Any) -> tuple[Any, list[str]]:
    from uavcov.onboard.autopilot import FakeAutopilot, FakeFaults
    from uavcov.onboard.fly import fly

    mission = mission_from_plan(plan_doc(), 1, "p.json")
    fake = FakeAutopilot(*HOME, faults=FakeFaults(**faults))
    lines: list[str] = []
    outcome = fly(FlightCore(mission), fake, lambda: fake.time_s, lines.append)
    return outcome, lines


def test_the_loop_flies_the_fake_to_a_clean_landing() -> None:
    outcome, lines = fly_on_fake()
    assert outcome.ok, lines
    assert outcome.visited_poi_ids == (3, 2, 1, 0)
    assert lines[-1] == "landed and disarmed"


def test_the_loop_reports_the_step_that_failed_on_the_fake() -> None:
    outcome, _ = fly_on_fake(arm_refuse="PreArm: Throttle below failsafe")
    assert not outcome.ok
    assert outcome.message == "arm: MAV_RESULT_FAILED; vehicle said: " \
                              "'PreArm: Throttle below failsafe'"


def test_the_loop_enables_the_fence_on_the_fake() -> None:
    from uavcov.onboard.autopilot import FakeAutopilot
    from uavcov.onboard.fly import fly

    fake = FakeAutopilot(*HOME)
    lines: list[str] = []
    outcome = fly(FlightCore(mission_from_plan(plan_doc(), 1, "p.json")), fake,
                  lambda: fake.time_s, lines.append)
    assert outcome.ok, lines
    assert fake.fence_enabled
    assert "fence enabled" in lines


def test_the_loop_flies_without_a_fence_the_fake_will_not_enable() -> None:
    outcome, lines = fly_on_fake(fence_enable_refuse=True)
    assert outcome.ok, lines
    assert any(ln.startswith("warning: fence not enabled (fence enable: MAV_RESULT_FAILED")
               for ln in lines)


def test_the_loop_brings_a_stuck_fake_home() -> None:
    outcome, lines = fly_on_fake(stuck_waypoint_seq=4)
    assert not outcome.ok
    assert outcome.message.startswith("waypoint: mission item 4")
    assert outcome.visited_poi_ids == (3,)
    assert "RTL: returning to launch" in lines


# ------------------------------------------------------------------ holding and re-plans


def hold_mission(pois: tuple[int, ...] = (5, 6), *, takeoff: bool = True,
                 timeout_s: float = 100.0) -> FlightMission:
    items = [MissionItem(ItemKind.TAKEOFF, *HOME, 40.0)] if takeoff else []
    items += [MissionItem(ItemKind.WAYPOINT, 45.001 + 0.001 * k, 7.601, 40.0, p)
              for k, p in enumerate(pois)]
    items.append(MissionItem(ItemKind.WAYPOINT, *HOME, 40.0, None))  # the hold point
    fence = (((45.002, 7.603), (45.002, 7.604), (45.003, 7.604)),)
    return FlightMission(1, *HOME, 40.0, 10.0, tuple(items), fence, hold_for_clearance=True,
                         hold_timeout_s=timeout_s)


def test_a_hold_mission_waits_over_home_until_the_landing_is_granted() -> None:
    core = core_flying(hold_mission())
    for seq in (1, 2, 3):
        core.observe([ItemReached(seq)], 10.0 + seq)
    assert core.visited_poi_ids == (5, 6)
    assert not core.holding
    lines = core.observe([ItemReached(4)], 20.0)
    assert core.holding
    assert lines[-1].startswith("holding over the base at 40 m")
    assert core.next_action() is Action.POLL
    assert core.grant_landing(25.0) == ["landing clearance received; RTL"]
    assert core.next_action() is Action.RETURN_TO_LAUNCH
    assert core.succeeded(Action.RETURN_TO_LAUNCH, 25.0) == ["RTL: landing"]
    core.observe([sample(60.0, alt_m=0.0, armed=False, landed=True)], 60.0)
    assert core.outcome is not None
    assert core.outcome.ok


def test_without_a_grant_the_hold_ends_at_its_timeout_or_on_a_low_battery() -> None:
    core = core_flying(hold_mission(timeout_s=30.0))
    for seq in (1, 2, 3, 4):
        core.observe([ItemReached(seq)], 11.0)
    core.observe([sample(30.0)], 30.0)
    assert core.holding
    lines = core.observe([sample(42.0)], 42.0)
    assert any("no landing clearance after 31 s" in ln for ln in lines)
    assert core.next_action() is Action.RETURN_TO_LAUNCH

    core = core_flying(hold_mission())
    for seq in (1, 2, 3, 4):
        core.observe([ItemReached(seq)], 11.0)
    lines = core.observe([sample(12.0, battery_pct=15.0)], 12.0)
    assert any("battery 15% while holding" in ln for ln in lines)
    assert core.next_action() is Action.RETURN_TO_LAUNCH


def test_an_amended_mission_keeps_what_was_visited_and_flies_the_new_pois() -> None:
    core = core_flying(hold_mission((5, 6)))
    core.observe([ItemReached(1), ItemReached(2)], 12.0)  # TAKEOFF, PoI 5
    assert core.amendable
    lines = core.replace_mission(hold_mission((6, 9), takeoff=False), 13.0)
    assert lines == ["mission amended in flight: 2 PoIs to go (3 items)"]
    core.observe([ItemReached(1), ItemReached(2)], 14.0)  # PoI 6, PoI 9
    assert core.visited_poi_ids == (5, 6, 9)
    core.observe([ItemReached(3)], 15.0)
    assert core.holding
    with pytest.raises(ValueError, match="cannot amend"):
        FlightCore(hold_mission()).replace_mission(hold_mission(), 0.0)


# ------------------------------------------------------------------ resuming in flight


def test_a_core_resumed_at_item_k_counts_the_items_before_it_and_flies_on() -> None:
    mission = mission_from_plan(plan_doc(), 1, "plan.json")  # 1 takeoff, 2 PoI 3, 3 detour..
    core = FlightCore(mission)
    lines = core.resume_in_flight(4, "AUTO", 100.0)
    assert lines == ["resumed in flight at mission item 4 of 7 (AUTO): 1/4 PoIs already "
                     "visited; mission not re-uploaded"]
    assert core.visited_poi_ids == (3,)
    assert core.next_action() is Action.POLL  # no upload, no arming, no take-off
    assert core.observe([ItemReached(2), MissionCurrent(4)], 101.0) == []  # old news
    assert core.observe([ItemReached(4)], 102.0) == ["PoI 2/4 visited: id 2 (mission item 4)"]
    core.observe([ItemReached(5)], 103.0)
    lines = core.observe([ItemReached(6)], 104.0)
    assert lines[-1] == "every PoI visited; RTL"
    core.observe([sample(150.0, alt_m=0.0, mode="RTL", armed=False, landed=True)], 150.0)
    assert core.outcome is not None
    assert core.outcome.ok
    assert core.outcome.visited_poi_ids == (3, 2, 1, 0)


def test_a_resumed_core_notices_the_vehicle_leaving_auto() -> None:
    core = FlightCore(mission_from_plan(plan_doc(), 1, "plan.json"))
    core.resume_in_flight(3, "AUTO", 0.0)
    lines = core.observe([sample(1.0, mode="LOITER")], 1.0)
    assert lines == ["fault: mode: the vehicle left AUTO for LOITER; sending the vehicle home"]


def test_a_core_resumed_while_climbing_starts_the_mission_once_up() -> None:
    core = FlightCore(mission_from_plan(plan_doc(), 1, "plan.json"))
    core.resume_in_flight(1, "GUIDED", 0.0)
    assert core.visited_poi_ids == ()
    core.observe([sample(1.0, mode="GUIDED", alt_m=39.0)], 1.0)
    assert core.next_action() is Action.START_MISSION


def test_a_core_resumed_at_the_hold_point_holds_without_a_reached_message() -> None:
    core = FlightCore(hold_mission())
    lines = core.resume_in_flight(4, "AUTO", 0.0)  # 1 takeoff, 2-3 PoIs, 4 the hold point
    assert lines[-1] == "every PoI visited; to the hold point over the base"
    assert not core.holding
    lines = core.observe([sample(1.0, lat_lon=(HOME[0] + 1e-5, HOME[1]))], 1.0)  # ~1 m off
    assert core.holding
    assert lines == ["holding over the base at 40 m for landing clearance"]


def test_a_core_resumed_in_rtl_with_pois_left_waits_for_the_landing_then_fails() -> None:
    core = FlightCore(mission_from_plan(plan_doc(), 1, "plan.json"))
    lines = core.resume_in_flight(3, "RTL", 0.0)
    assert lines[-1] == ("fault: resume: the vehicle was already going home in RTL with 3 "
                         "PoIs unvisited; the vehicle is going home by itself")
    assert core.next_action() is Action.POLL  # not commanded
    core.observe([sample(50.0, alt_m=0.0, mode="RTL", armed=False, landed=True)], 50.0)
    assert core.outcome is not None
    assert not core.outcome.ok
    assert core.outcome.visited_poi_ids == (3,)


def test_a_core_resumed_in_another_mode_fails_without_touching_the_vehicle() -> None:
    core = FlightCore(mission_from_plan(plan_doc(), 1, "plan.json"))
    lines = core.resume_in_flight(3, "LOITER", 0.0)
    assert lines[-1].startswith("flight failed: resume: the vehicle is armed in mode LOITER")
    assert core.next_action() is Action.FINISH


def test_only_a_fresh_core_can_resume() -> None:
    core = core_flying()
    with pytest.raises(ValueError, match="cannot resume"):
        core.resume_in_flight(2, "AUTO", 20.0)


def test_the_loop_resumes_on_the_fake_without_uploading_or_arming_again() -> None:
    from uavcov.onboard.autopilot import FakeAutopilot
    from uavcov.onboard.fly import fly

    mission = mission_from_plan(plan_doc(), 1, "p.json")
    fake = FakeAutopilot(*HOME)
    fake.upload_mission(mission.items)
    fake.arm_and_takeoff(40.0)
    fake.start_mission()
    reached = [e.seq for _ in range(3) for e in fake.poll(0.0) if isinstance(e, ItemReached)]
    assert reached == [1, 2, 3]  # the first agent died here
    fake.upload_mission = None  # type: ignore[assignment, method-assign]  # must not be called
    fake.arm_and_takeoff = None  # type: ignore[assignment, method-assign]
    stored = fake.download_mission()
    core = FlightCore(mission)
    lines = core.resume_in_flight(stored.current_seq, fake.status().mode, fake.time_s)
    outcome = fly(core, fake, lambda: fake.time_s, lines.append)
    assert outcome.ok, lines
    assert outcome.visited_poi_ids == (3, 2, 1, 0)
    assert lines[0].startswith("resumed in flight at mission item 4 of 7 (AUTO): 1/4 PoIs")
    assert [ln for ln in lines if "visited: id 3" in ln] == []  # not reported again


# ------------------------------------------------------------------ operator commands


def paused_in_brake(core: FlightCore, now_s: float) -> None:
    """Pause a flying core at ``now_s``: accepted, BRAKE sent and confirmed."""
    answer = core.command("pause", now_s)
    assert (answer.accepted, answer.lines) == (True, ())
    assert answer.message.startswith("pausing: BRAKE")
    assert core.next_action() is Action.PAUSE
    assert core.succeeded(Action.PAUSE, now_s) == [
        "paused: BRAKE, holding position until resumed"]
    assert core.next_action() is Action.POLL


def test_a_pause_in_flight_is_brake_and_stops_the_leg_and_stall_clocks() -> None:
    core = core_flying()
    core.observe([ItemReached(1)], 12.0)  # up: the 111 m leg to PoI 3 (item 2) runs
    paused_in_brake(core, 20.0)
    assert core.paused
    here = (45.0005, 7.6)
    for t in range(21, 1000, 5):  # far past the stall (30 s) and leg (~93 s) limits
        assert core.observe([sample(float(t), mode="BRAKE", lat_lon=here)], float(t)) == []
    assert core.outcome is None
    assert core.next_action() is Action.POLL


def test_resume_is_auto_again_and_the_clocks_start_from_the_resume() -> None:
    core = core_flying()
    core.observe([ItemReached(1)], 12.0)
    paused_in_brake(core, 20.0)
    core.observe([sample(500.0, mode="BRAKE")], 500.0)
    answer = core.command("resume", 600.0)
    assert (answer.accepted, answer.message) == (True, "resuming: AUTO from the current "
                                                       "mission item")
    assert core.next_action() is Action.RESUME_MISSION
    assert core.succeeded(Action.RESUME_MISSION, 600.0) == ["resumed: AUTO from mission item 2"]
    assert not core.paused
    assert core.next_action() is Action.POLL
    # a sample queued before the switch still says BRAKE: not a mode change
    assert core.observe([sample(600.1, mode="BRAKE")], 600.1) == []
    assert core.observe([sample(620.0)], 620.0) == []  # the stall clock runs from 600.1 s
    lines = core.observe([sample(631.5)], 631.5)
    assert any("not reached: no progress for 31 s" in ln for ln in lines), lines


def test_the_leg_clock_restarts_at_the_resume() -> None:
    core = core_flying()
    core.observe([ItemReached(1)], 12.0)
    paused_in_brake(core, 20.0)
    core.command("resume", 300.0)
    core.succeeded(Action.RESUME_MISSION, 300.0)
    leg_limit = 60.0 + 3.0 * core.mission.leg_m(2) / 10.0
    assert core.observe([sample(300.0 + leg_limit - 1.0)], 300.0 + leg_limit - 1.0) == []
    lines = core.observe([sample(300.0 + leg_limit + 1.0)], 300.0 + leg_limit + 1.0)
    assert any(ln.startswith("fault: waypoint: mission item 2 (PoI 3) not reached after")
               for ln in lines), lines


def test_a_re_plan_waits_while_paused_and_is_taken_after_the_resume() -> None:
    core = core_flying(hold_mission((5, 6)))
    core.observe([ItemReached(1)], 12.0)
    assert core.amendable
    core.command("pause", 13.0)
    assert not core.amendable  # BRAKE not even sent yet
    core.succeeded(Action.PAUSE, 13.0)
    assert not core.amendable
    with pytest.raises(ValueError, match="cannot amend"):
        core.replace_mission(hold_mission((6, 9), takeoff=False), 14.0)
    core.command("resume", 20.0)
    assert not core.amendable  # AUTO not sent yet
    core.succeeded(Action.RESUME_MISSION, 20.0)
    assert core.amendable
    assert core.replace_mission(hold_mission((6, 9), takeoff=False), 21.0) == [
        "mission amended in flight: 2 PoIs to go (3 items)"]


def test_a_pause_the_vehicle_refuses_is_a_warning_and_the_mission_goes_on() -> None:
    core = core_flying()
    core.command("pause", 20.0)
    lines = core.failed(Action.PAUSE, AutopilotError("set mode BRAKE", "MAV_RESULT_DENIED"),
                        20.5)
    assert lines == ["warning: pause refused (set mode BRAKE: MAV_RESULT_DENIED); flying on"]
    assert not core.paused
    assert core.amendable
    assert core.next_action() is Action.POLL


def test_a_resume_before_brake_was_sent_cancels_the_pause() -> None:
    core = core_flying()
    core.command("pause", 20.0)
    answer = core.command("resume", 20.1)
    assert answer.accepted
    assert answer.lines == ("resumed: the pause was not sent yet; flying on",)
    assert core.next_action() is Action.POLL
    assert not core.paused


def test_pause_and_resume_repeated_or_out_of_turn_are_harmless() -> None:
    core = core_flying()
    assert core.command("resume", 15.0) == CommandAnswer(True, "not paused")
    paused_in_brake(core, 20.0)
    assert core.command("pause", 21.0) == CommandAnswer(True, "already paused")
    assert core.next_action() is Action.POLL
    core.command("resume", 22.0)
    assert core.command("pause", 22.5) == CommandAnswer(True, "already paused")
    assert core.next_action() is Action.POLL  # the resume was taken back: still in BRAKE
    with pytest.raises(ValueError, match="unknown command 'hover'"):
        core.command("hover", 23.0)


def test_a_pause_before_take_off_keeps_the_uav_on_the_ground_until_resumed() -> None:
    core = FlightCore(mission_from_plan(plan_doc(), 1, "plan.json"))
    answer = core.command("pause", 0.0)
    assert answer.accepted
    assert answer.lines == ("paused on the ground: no take-off until resumed",)
    for action in GROUND_STEPS:  # the preparations go on
        assert core.next_action() is action
        core.succeeded(action, 1.0)
    for t in (2.0, 50.0, 500.0):
        core.observe([sample(t, alt_m=0.0, mode="STABILIZE", armed=False, landed=True)], t)
        assert core.next_action() is Action.POLL  # no arming
    assert core.command("resume", 600.0).lines == ("resumed: the start goes on",)
    assert core.next_action() is Action.ARM_AND_TAKEOFF


def test_a_pause_during_the_climb_holds_at_take_off_altitude_without_auto() -> None:
    core = FlightCore(mission_from_plan(plan_doc(), 1, "plan.json"))
    for action in (*GROUND_STEPS, Action.ARM_AND_TAKEOFF):
        core.succeeded(action, 0.0)
    answer = core.command("pause", 2.0)
    assert answer.lines == ("paused: holding at the take-off altitude (GUIDED) until resumed",)
    assert core.observe([sample(8.0, mode="GUIDED")], 8.0) == ["took off: 40.0 m"]
    for t in (10.0, 100.0, 400.0):
        assert core.observe([sample(t, mode="GUIDED")], t) == []
        assert core.next_action() is Action.POLL  # no AUTO while paused
    lines = core.observe([sample(401.0, mode="GUIDED", battery_pct=19.0)], 401.0)
    assert lines[0].startswith("fault: battery: 19% remaining")  # still watched

    core = FlightCore(mission_from_plan(plan_doc(), 1, "plan.json"))
    for action in (*GROUND_STEPS, Action.ARM_AND_TAKEOFF):
        core.succeeded(action, 0.0)
    core.command("pause", 2.0)
    core.observe([sample(8.0, mode="GUIDED")], 8.0)
    assert core.command("resume", 9.0).lines == ("resumed: AUTO once at the take-off altitude",)
    assert core.next_action() is Action.START_MISSION


@pytest.mark.parametrize(("situation", "says"), [
    ("holding", "already holding over its pad: nothing to pause"),
    ("to the hold point", "already returning to the hold point over its pad: nothing to pause"),
    ("after a fault", "already returning: nothing to pause"),
    ("after the last PoI", "already returning: nothing to pause"),
    ("landing", "already landing: nothing to pause"),
    ("done", "already done: nothing to pause"),
])
def test_a_pause_on_the_way_home_is_refused_saying_why(situation: str, says: str) -> None:
    core = in_situation(situation)
    answer = core.command("pause", 100.0)
    assert (answer.accepted, answer.message, answer.lines) == (False, says, ())
    assert not core.paused


def in_situation(situation: str) -> FlightCore:
    """A core on its way home (or home) in one of the ways it can be."""
    if situation in ("holding", "to the hold point", "landing"):
        core = core_flying(hold_mission())
        core.observe([ItemReached(1), ItemReached(2), ItemReached(3)], 20.0)
        if situation != "to the hold point":
            core.observe([ItemReached(4)], 30.0)
        if situation == "landing":
            core.grant_landing(31.0)
            core.succeeded(Action.RETURN_TO_LAUNCH, 31.0)
        return core
    core = core_flying()
    if situation == "after a fault":
        core.observe([sample(20.0, battery_pct=10.0)], 20.0)
    else:
        core.observe([ItemReached(seq) for seq in range(1, 7)], 20.0)
        if situation == "done":
            core.observe([sample(90.0, alt_m=0.0, armed=False, landed=True)], 90.0)
            assert core.outcome is not None
    return core


def test_rtl_in_flight_sends_the_vehicle_home_and_ends_recalled_once_landed() -> None:
    core = core_flying()
    core.observe([ItemReached(1), ItemReached(2)], 20.0)  # PoI 3
    answer = core.command("rtl", 25.0)
    assert answer == CommandAnswer(True, "returning to launch",
                                   ("recalled by the operator; RTL",))
    assert core.next_action() is Action.RETURN_TO_LAUNCH
    assert core.succeeded(Action.RETURN_TO_LAUNCH, 25.0) == [
        "RTL: returning to launch (operator's command)"]
    assert not core.amendable
    core.observe([sample(40.0, mode="RTL")], 40.0)  # not a mode fault
    assert core.outcome is None
    assert core.observe([sample(80.0, mode="RTL", alt_m=0.0, armed=False, landed=True)],
                        80.0) == ["landed and disarmed"]
    assert core.outcome == Outcome(False, "returned on the operator's command: 1/4 PoIs "
                                          "visited", (3,), recalled=True, landed=True)
    assert core.next_action() is Action.FINISH
    assert core.command("rtl", 81.0) == CommandAnswer(True, "already home: no change")


def test_rtl_while_paused_goes_home_too() -> None:
    core = core_flying()
    paused_in_brake(core, 20.0)
    core.command("rtl", 30.0)
    assert not core.paused
    assert core.next_action() is Action.RETURN_TO_LAUNCH
    core.succeeded(Action.RETURN_TO_LAUNCH, 30.0)
    core.observe([sample(60.0, mode="RTL", alt_m=0.0, armed=False, landed=True)], 60.0)
    assert core.outcome is not None
    assert core.outcome.recalled


def test_a_long_way_home_keeps_the_time_it_was_given_from_its_farthest_point() -> None:
    """1.5 km out when recalled: 180 s + 3 x 150 s to land; the limit does not shrink to
    the margin alone as the vehicle nears home (it used to: a long RTL failed over the
    pad, descending)."""
    core = core_flying()
    core.command("rtl", 20.0)
    core.succeeded(Action.RETURN_TO_LAUNCH, 20.0)
    far = (HOME[0] + 1500.0 / 111_195.0, HOME[1])
    assert core.observe([sample(21.0, mode="RTL", lat_lon=far)], 21.0) == []
    for t in range(30, 230, 10):  # flying home, then descending over the pad
        north_m = max(0.0, 1500.0 - 10.0 * (t - 21))
        lines = core.observe([sample(float(t), mode="RTL", alt_m=40.0 if north_m else 5.0,
                                     lat_lon=(HOME[0] + north_m / 111_195.0, HOME[1]))],
                             float(t))
        assert lines == [], (t, lines)
    core.observe([sample(235.0, mode="RTL", alt_m=0.0, armed=False, landed=True)], 235.0)
    assert core.outcome is not None
    assert core.outcome.recalled
    # and a vehicle that never lands still fails, once past that limit
    core = core_flying()
    core.command("rtl", 20.0)
    core.succeeded(Action.RETURN_TO_LAUNCH, 20.0)
    core.observe([sample(21.0, mode="RTL", lat_lon=far)], 21.0)
    core.observe([sample(600.0, mode="RTL", alt_m=5.0)], 600.0)
    assert core.outcome is None
    lines = core.observe([sample(652.0, mode="RTL", alt_m=5.0)], 652.0)
    assert lines[-1].startswith("flight failed: landing: not landed 632 s after RTL"), lines


def test_rtl_before_take_off_ends_the_flight_at_once_without_flying() -> None:
    core = FlightCore(mission_from_plan(plan_doc(), 1, "plan.json"))
    core.succeeded(Action.UPLOAD_MISSION, 0.0)
    core.command("pause", 0.5)
    answer = core.command("rtl", 1.0)
    assert answer.accepted
    assert answer.message == "recalled before take-off: 0/4 PoIs visited; not flying"
    assert core.outcome == Outcome(False, answer.message, (), recalled=True)
    assert core.next_action() is Action.FINISH
    # a step that was under way when it came (the take-off stagger) changes nothing
    assert core.succeeded(Action.WAIT_READY, 2.0) == []
    assert core.next_action() is Action.FINISH


@pytest.mark.parametrize(("situation", "says"), [
    ("holding", "already home: no change"),
    ("landing", "already landing: no change"),
    ("after a fault", "already returning: no change"),
    ("to the hold point", "already returning to the hold point over its pad: no change"),
    ("done", "already home: no change"),
])
def test_rtl_on_the_way_home_is_accepted_and_changes_nothing(situation: str, says: str) -> None:
    core = in_situation(situation)
    action = core.next_action()
    answer = core.command("rtl", 100.0)
    assert (answer.accepted, answer.message, answer.lines) == (True, says, ())
    assert core.next_action() is action
    if situation == "holding":  # it still waits for its landing clearance
        assert core.holding


def test_the_vehicle_leaving_brake_while_paused() -> None:
    core = core_flying()
    paused_in_brake(core, 20.0)
    core.observe([sample(21.0, mode="BRAKE")], 21.0)
    # the pilot switched it back to AUTO: resumed
    assert core.observe([sample(30.0)], 30.0) == ["resumed: the vehicle is back in AUTO"]
    assert not core.paused

    core = core_flying()
    paused_in_brake(core, 20.0)
    core.observe([sample(21.0, mode="BRAKE")], 21.0)
    lines = core.observe([sample(30.0, mode="RTL")], 30.0)  # a failsafe: home by itself
    assert lines == ["fault: mode: the vehicle left BRAKE for RTL while paused; the vehicle "
                     "is going home by itself"]
    core = core_flying()
    paused_in_brake(core, 20.0)
    core.observe([sample(21.0, mode="BRAKE")], 21.0)
    lines = core.observe([sample(30.0, mode="LOITER")], 30.0)
    assert lines[0].startswith("fault: mode: the vehicle left BRAKE for LOITER while paused")
    assert core.next_action() is Action.RETURN_TO_LAUNCH


def test_the_last_poi_passed_while_braking_counts_and_the_way_home_starts_on_resume() -> None:
    core = core_flying()
    core.observe([ItemReached(seq) for seq in range(1, 6)], 20.0)  # up to PoI 1
    paused_in_brake(core, 21.0)
    lines = core.observe([ItemReached(6)], 22.0)  # PoI 0, passed while braking
    assert lines == ["PoI 4/4 visited: id 0 (mission item 6)"]
    assert core.next_action() is Action.POLL
    core.command("resume", 30.0)
    assert core.succeeded(Action.RESUME_MISSION, 30.0) == [
        "resumed: AUTO from mission item 7", "every PoI visited; RTL"]
    core.observe([sample(90.0, alt_m=0.0, armed=False, landed=True)], 90.0)
    assert core.outcome is not None
    assert core.outcome.ok


def test_land_before_the_hold_is_kept_and_while_holding_lands() -> None:
    core = core_flying(hold_mission())
    assert core.command("land", 15.0) == CommandAnswer(
        True, "clearance kept: it lands on reaching the hold point")
    core = in_situation("holding")
    answer = core.command("land", 40.0)
    assert (answer.accepted, answer.message) == (True, "landing: RTL onto its pad")
    assert answer.lines == ("landing clearance received; RTL",)
    assert core.next_action() is Action.RETURN_TO_LAUNCH


def test_a_vehicle_found_in_brake_by_a_restarted_agent_is_paused() -> None:
    core = FlightCore(mission_from_plan(plan_doc(), 1, "plan.json"))
    lines = core.resume_in_flight(3, "BRAKE", 50.0)
    assert lines[-1] == "paused: the vehicle is in BRAKE; holding position until resumed"
    assert core.paused
    assert core.observe([sample(500.0, mode="BRAKE")], 500.0) == []
    core.command("resume", 510.0)
    assert core.next_action() is Action.RESUME_MISSION


def test_stale_telemetry_from_a_starved_vehicle_is_no_timeout_and_fresh_is() -> None:
    """The agent's clock (wall x speedup) ran far ahead while the simulator got no CPU:
    its samples still carry old stamps. Neither the leg limit nor the stall limit runs
    out on them; once the vehicle's own clock passes the limits, both do."""
    core = core_flying()
    core.observe([ItemReached(1), sample(12.0)], 12.0)
    leg_limit = 60.0 + 3.0 * core.mission.leg_m(2) / 10.0
    lines = core.observe([sample(13.0), sample(14.0)], 12.0 + 10 * leg_limit)
    assert lines == []
    assert core.next_action() is Action.POLL
    lines = core.observe([sample(12.0 + leg_limit + 1.0)], 12.0 + 11 * leg_limit)
    assert any(ln.startswith("fault: waypoint: mission item 2 (PoI 3) not reached")
               for ln in lines), lines
    assert core.next_action() is Action.RETURN_TO_LAUNCH


def test_a_vehicle_clock_that_goes_back_leaves_the_agents_clock_in_charge() -> None:
    core = core_flying()
    core.observe([ItemReached(1), sample(500.0)], 12.0)
    leg_limit = 60.0 + 3.0 * core.mission.leg_m(2) / 10.0
    lines = core.observe([sample(3.0)], 12.0 + leg_limit + 1.0)  # rebooted: stamps from 0
    assert any("not reached" in ln for ln in lines), lines

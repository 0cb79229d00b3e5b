"""The photo at each PoI, on the vehicle's side: the mission items with a camera (hold,
yaw, DIGICAM after each PoI, the mount pitched down after TAKEOFF), the item <-> PoI
mapping with DO items interleaved (visits, in-flight amendment, resume), and the core's
captures (logged, PoIs captured within the tolerance, the missing ones named)."""

from __future__ import annotations

import math
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uavcov.common.errors import InputError
from uavcov.onboard.autopilot import (
    AutopilotError,
    Capture,
    FakeAutopilot,
    FakeFaults,
    ItemKind,
    ItemReached,
    MissionCurrent,
    MissionItem,
)
from uavcov.onboard.flight import (
    Action,
    FlightCore,
    FlightLimits,
    FlightMission,
    mission_from_plan,
)
from uavcov.onboard.fly import fly
from uavcov.onboard.mission_items import CameraSettings, camera_items

HOME = (45.0, 7.6)
CAMERA = {"name": "test", "altitude_m": 40.0, "gsd_cm": 1.5, "yaw_deg": 0.0, "hold_s": 3.0,
          "trigger": "digicam", "sensor_width_mm": 13.2, "image_footprint_m": [60.0, 40.0],
          "footprint_m": [40.0, 30.0]}


def plan_doc(camera: dict[str, Any] | None = CAMERA) -> dict[str, Any]:
    """A plan.json with one UAV: PoIs 3, 2 (a detour point between), 1, 0."""
    wps: list[dict[str, Any]] = []
    for k in range(4):
        wps.append({"lat_deg": 45.001 + 0.001 * k, "lon_deg": 7.601, "alt_m": 40.0,
                    "poi_id": 3 - k})
        if k == 0:
            wps.append({"lat_deg": 45.0015, "lon_deg": 7.602, "alt_m": 40.0, "poi_id": None})
    mission: dict[str, Any] = {"base": {"x_m": 0.0, "y_m": 0.0, "lat_deg": HOME[0],
                                        "lon_deg": HOME[1]}, "no_fly": []}
    if camera is not None:
        mission["camera"] = camera
    return {"version": 1, "kind": "uavcov.plan", "mission": mission,
            "uavs": [{"id": 1, "speed_mps": 10.0, "altitude_m": 40.0,
                      "tour": {"poi_ids": [3, 2, 1, 0], "waypoints": wps}}]}


def camera_mission() -> FlightMission:
    return mission_from_plan(plan_doc(), 1, "plan.json")


# ------------------------------------------------------------------ the items


def test_every_poi_waypoint_holds_faces_north_and_is_followed_by_its_shot() -> None:
    m = camera_mission()
    kinds = [it.kind for it in m.items]
    W, C = ItemKind.WAYPOINT, ItemKind.CAMERA_TRIGGER  # noqa: N806
    assert kinds == [ItemKind.TAKEOFF, ItemKind.MOUNT_PITCH, W, C, W, W, C, W, C, W, C,
                     ItemKind.RETURN_TO_LAUNCH]
    assert m.items[1].pitch_deg == -90.0
    for k, it in enumerate(m.items):
        if it.kind is W and it.poi_id is not None:
            assert (it.hold_s, it.yaw_deg) == (3.0, 0.0)
            assert m.items[k + 1].kind is C
        elif it.kind is W:  # the detour point: no hold, no shot after it
            assert (it.hold_s, it.yaw_deg) == (0.0, None)
            assert m.items[k + 1].kind is W
    assert m.camera == CameraSettings(hold_s=3.0, yaw_deg=0.0)


def test_without_a_camera_the_mission_is_as_before() -> None:
    for doc in (plan_doc(None), {**plan_doc(None), "mission": {
            **plan_doc(None)["mission"], "camera": None}}):
        m = mission_from_plan(doc, 1, "plan.json")
        assert [it.kind for it in m.items] == [ItemKind.TAKEOFF, *[ItemKind.WAYPOINT] * 5,
                                               ItemKind.RETURN_TO_LAUNCH]
        assert all(it.hold_s == 0.0 and it.yaw_deg is None for it in m.items)
        assert m.camera is None


def test_the_poi_and_the_next_navigation_item_of_each_seq() -> None:
    m = camera_mission()
    # seq 1 takeoff, 2 mount, 3 PoI 3, 4 shot, 5 detour, 6 PoI 2, 7 shot, 8 PoI 1, 9 shot,
    # 10 PoI 0, 11 shot, 12 RTL
    assert [m.poi_at(s) for s in range(1, 13)] == [None, None, 3, None, None, 2, None, 1,
                                                   None, 0, None, None]
    assert [m.next_nav_seq(s) for s in (0, 1, 3, 5, 6, 10, 12)] == [1, 3, 5, 6, 8, 12, 13]


@pytest.mark.parametrize(("key", "value"), [("hold_s", -1.0), ("hold_s", "2"),
                                            ("yaw_deg", None), ("trigger", "mavlink")])
def test_a_bad_camera_field_is_an_input_error_naming_it(key: str, value: Any) -> None:
    doc = plan_doc({**CAMERA, key: value})
    with pytest.raises(InputError, match=f"mission.camera.{key}"):
        mission_from_plan(doc, 1, "plan.json")


def test_camera_items_keeps_detours_and_other_items() -> None:
    tour = [MissionItem(ItemKind.WAYPOINT, 45.0, 7.6, 30.0, 7),
            MissionItem(ItemKind.WAYPOINT, 45.1, 7.6, 30.0, None),
            MissionItem(ItemKind.RETURN_TO_LAUNCH)]
    out = camera_items(tour, CameraSettings(hold_s=1.5, yaw_deg=90.0))
    assert [it.kind for it in out] == [ItemKind.WAYPOINT, ItemKind.CAMERA_TRIGGER,
                                       ItemKind.WAYPOINT, ItemKind.RETURN_TO_LAUNCH]
    assert (out[0].hold_s, out[0].yaw_deg) == (1.5, 90.0)
    assert out[2] == tour[1]


# ------------------------------------------------------------------ the item <-> PoI mapping


def core_flying(mission: FlightMission) -> FlightCore:
    core = FlightCore(mission)
    for action in (Action.UPLOAD_MISSION, Action.WAIT_READY, Action.ARM_AND_TAKEOFF):
        assert core.next_action() is action
        core.succeeded(action, 0.0)
    core.observe([sample(5.0, mode="GUIDED")], 5.0)
    assert core.next_action() is Action.START_MISSION
    core.succeeded(Action.START_MISSION, 10.0)
    return core


def sample(t_s: float, **kw: Any) -> Any:
    from uavcov.onboard.autopilot import TelemetrySample

    fields: dict[str, Any] = {"alt_m": 40.0, "mode": "AUTO", "armed": True, "landed": False,
                              "lat_lon": HOME, **kw}
    lat, lon = fields["lat_lon"]
    return TelemetrySample(t_s, lat, lon, fields["alt_m"], 0.0, 0.0, 0.0, fields["mode"],
                           fields["armed"], 80.0, fields["landed"])


def test_mission_current_skipping_the_do_items_counts_the_pois_visited() -> None:
    core = core_flying(camera_mission())
    lines: list[str] = []
    # ArduPilot's MISSION_CURRENT shows navigation items only: 1, 3, 5, 6, 8, 10, 12
    for t, seq in enumerate((1, 3, 5, 6, 8, 10, 12)):
        lines += core.observe([MissionCurrent(seq)], 20.0 + t)
    assert core.visited_poi_ids == (3, 2, 1, 0)
    assert "PoI 1/4 visited: id 3 (mission item 3)" in lines
    assert "PoI 2/4 visited: id 2 (mission item 6)" in lines


def test_a_reached_poi_waits_for_the_next_waypoint_not_for_its_shot() -> None:
    """After PoI 3 (seq 3) the next item to watch is the detour (seq 5), not the shot:
    no leg timeout of a DO item while the vehicle flies the next leg."""
    core = core_flying(camera_mission())
    core.observe([ItemReached(1), ItemReached(3)], 12.0)
    far = (45.0015, 7.602)
    lines = core.observe([sample(70.0, lat_lon=far)], 70.0)  # 58 s later: within the leg
    assert not any(ln.startswith("fault") for ln in lines), lines
    lines = core.observe([sample(200.0, lat_lon=(45.0012, 7.6015))], 200.0)
    assert any("mission item 5 (a detour point)" in ln for ln in lines), lines


def test_an_amended_camera_mission_maps_its_items_to_pois() -> None:
    core = core_flying(camera_mission())
    core.observe([ItemReached(1), ItemReached(3)], 12.0)
    assert core.visited_poi_ids == (3,)
    tour = [MissionItem(ItemKind.WAYPOINT, 45.003, 7.601, 40.0, 1),
            MissionItem(ItemKind.WAYPOINT, 45.002, 7.601, 40.0, 2),
            MissionItem(ItemKind.WAYPOINT, 45.004, 7.601, 40.0, 0),
            MissionItem(ItemKind.RETURN_TO_LAUNCH)]
    amended = FlightMission(1, *HOME, 40.0, 10.0,
                            tuple(camera_items(tour, CameraSettings())),
                            camera=CameraSettings())
    assert core.replace_mission(amended, 13.0) == [
        "mission amended in flight: 3 PoIs to go (7 items)"]
    lines: list[str] = []
    for t, seq in enumerate((1, 3, 5, 7)):
        lines += core.observe([MissionCurrent(seq)], 14.0 + t)
    assert list(core.visited_poi_ids) == [3, 1, 2, 0]
    assert "PoI 2/3 visited: id 1 (mission item 1)" in lines
    assert any(ln.endswith("visited: id 0 (mission item 5)") for ln in lines)


def test_resume_at_the_nav_item_after_a_shot_counts_the_pois_before_it() -> None:
    m = camera_mission()
    core = FlightCore(m)
    lines = core.resume_in_flight(6, "AUTO", 100.0)  # PoI 2's waypoint is next
    assert lines[0] == ("resumed in flight at mission item 6 of 12 (AUTO): 1/4 PoIs already "
                        "visited; mission not re-uploaded")
    assert core.visited_poi_ids == (3,)
    lines = core.observe([MissionCurrent(6), MissionCurrent(8)], 101.0)
    assert lines == ["PoI 2/4 visited: id 2 (mission item 6)"]


# ------------------------------------------------------------------ captures


def capture(k: int, lat_lon: tuple[float, float]) -> Capture:
    return Capture(k, lat_lon[0], lat_lon[1], 40.0, 0.0, 0.0, 0.0, 30.0 + k)


def test_a_capture_within_the_tolerance_marks_its_poi_captured() -> None:
    core = core_flying(camera_mission())
    poi_3 = (45.001, 7.601)
    near = (45.001 + 1.2 / 111_195.0, 7.601)  # 1.2 m north of PoI 3
    assert core.observe([capture(1, near)], 30.0) == ["photo 1 at PoI 3 (1.2 m from it)"]
    assert core.captured_poi_ids == (3,)
    assert core.uncaptured_poi_ids == (2, 1, 0)
    far = (poi_3[0] - 8.0 / 111_195.0, poi_3[1])  # 8 m south
    assert core.observe([capture(2, far)], 31.0) == [
        "photo 2 at no PoI (the nearest, PoI 3, is 8.0 m away)"]
    assert core.captured_poi_ids == (3,)
    assert [c.image_index for c in core.captures] == [1, 2]


def fly_fake(drop: frozenset[int] = frozenset()) -> tuple[FlightCore, FakeAutopilot, list[str]]:
    core = FlightCore(camera_mission())
    fake = FakeAutopilot(*HOME, faults=FakeFaults(drop_shots=drop))
    lines: list[str] = []
    outcome = fly(core, fake, lambda: fake.time_s, lines.append)
    assert outcome.ok, lines
    return core, fake, lines


def test_the_fake_confirms_one_photo_per_poi_and_the_core_captures_them_all() -> None:
    core, fake, lines = fly_fake()
    assert core.captured_poi_ids == (3, 2, 1, 0)
    assert [c.image_index for c in core.captures] == [1, 2, 3, 4]
    assert fake.mount_pitch_deg == -90.0
    assert "photos: 4/4 PoIs captured (4 photos confirmed)" in lines
    assert not any(ln.startswith("warning: no confirmed photo") for ln in lines)


def test_a_dropped_shot_is_retaken_before_the_uav_flies_on() -> None:
    core, fake, lines = fly_fake(frozenset({2, 4}))
    # PoI 2's first shot (trigger 2) and PoI 1's first (trigger 4) took nothing
    assert fake.triggers == 6
    assert core.captured_poi_ids == (3, 2, 1, 0)
    retakes = [ln for ln in lines if ln.startswith("retaking")]
    assert retakes == ["retaking the photo at PoI 2: back to mission item 6",
                       "retaking the photo at PoI 1: back to mission item 8"]
    # each retake comes before the next PoI is visited
    assert lines.index(retakes[0]) < lines.index("PoI 3/4 visited: id 1 (mission item 8)")
    assert lines[-1] == "photos: 4/4 PoIs captured (4 photos confirmed)"


def test_the_last_pois_missed_shot_is_retaken_on_the_way_home() -> None:
    core, fake, lines = fly_fake(frozenset({4}))
    assert "retaking the photo at PoI 0: back to mission item 10" in lines
    assert core.captured_poi_ids == (3, 2, 1, 0)
    assert fake.triggers == 5
    assert lines[-2:] == ["landed and disarmed",
                          "photos: 4/4 PoIs captured (4 photos confirmed)"]


def test_a_poi_whose_retakes_all_fail_is_named_and_the_flight_goes_on() -> None:
    core, fake, lines = fly_fake(frozenset({2, 3, 4}))  # PoI 2: its shot and two retakes
    assert "warning: no photo confirmed at PoI 2 after 3 shots; flying on without it" in lines
    assert core.captured_poi_ids == (3, 1, 0)
    assert fake.triggers == 6
    assert lines[-2:] == ["photos: 3/4 PoIs captured (3 photos confirmed)",
                          "warning: no confirmed photo at PoI 2"]


def test_a_late_retake_flies_back_to_the_poi_then_on_from_where_the_vehicle_was() -> None:
    # the miss is only known 12 vehicle s after PoI 3's shot: the vehicle (5 s a step)
    # has flown on past PoIs 2 and 1 by then
    core = FlightCore(camera_mission(), FlightLimits(shot_wait_s=12.0))
    fake = FakeAutopilot(*HOME, faults=FakeFaults(drop_shots=frozenset({1})))
    lines: list[str] = []
    assert fly(core, fake, lambda: fake.time_s, lines.append).ok, lines
    assert core.captured_poi_ids == (3, 2, 1, 0)
    retake = next(ln for ln in lines if ln.startswith("retaking the photo at PoI 3"))
    done = next(ln for ln in lines if ln.startswith("retake done: on from mission item"))
    assert lines.index(retake) > lines.index("PoI 2/4 visited: id 2 (mission item 6)")
    assert lines.index(done) > lines.index(retake)
    assert fake.triggers == 5  # four PoIs and the one retake: none flown twice else
    assert lines[-1] == "photos: 4/4 PoIs captured (4 photos confirmed)"


def test_without_retakes_a_dropped_shot_is_given_up_at_once() -> None:
    core = FlightCore(camera_mission(), FlightLimits(max_retakes=0))
    fake = FakeAutopilot(*HOME, faults=FakeFaults(drop_shots=frozenset({1})))
    lines: list[str] = []
    assert fly(core, fake, lambda: fake.time_s, lines.append).ok
    assert fake.triggers == 4
    assert "warning: no photo confirmed at PoI 3 after 1 shot; flying on without it" in lines
    assert core.uncaptured_poi_ids == (3,)


class _NoJumps(FakeAutopilot):
    def set_current(self, seq: int) -> None:
        raise AutopilotError("set current item", "MISSION_CURRENT never showed item "
                                                 f"{seq} after 3 tries")


def test_a_refused_retake_is_a_warning_and_the_flight_goes_on() -> None:
    core = FlightCore(camera_mission())
    fake = _NoJumps(*HOME, faults=FakeFaults(drop_shots=frozenset({1})))
    lines: list[str] = []
    assert fly(core, fake, lambda: fake.time_s, lines.append).ok
    assert ("warning: retake at PoI 3 refused (set current item: MISSION_CURRENT never "
            "showed item 3 after 3 tries); flying on") in lines
    assert core.uncaptured_poi_ids == (3,)


def test_a_shot_is_missed_only_once_the_vehicles_own_clock_passed_the_wait() -> None:
    """The wait runs on the telemetry stamps, not on the agent's clock: a photo that
    comes late in wall time (a busy link) but ahead of the telemetry is no miss."""
    core = core_flying(camera_mission())
    core.observe([sample(20.0)], 20.0)
    assert core.observe([ItemReached(1), ItemReached(3)], 21.0) == [
        "PoI 1/4 visited: id 3 (mission item 3)"]
    assert core.observe([sample(21.9)], 40.0) == []  # the agent's clock ran ahead
    assert core.next_action() is Action.POLL
    near = (45.001, 7.601)
    assert core.observe([capture(1, near), sample(23.0)], 41.0) == [
        "photo 1 at PoI 3 (0.0 m from it)"]
    assert core.next_action() is Action.POLL
    core.observe([ItemReached(5), ItemReached(6)], 42.0)   # PoI 2: no photo
    assert core.observe([sample(24.9)], 43.0) == []
    assert core.observe([sample(25.1)], 43.1) == [
        "no photo confirmed at PoI 2 after 1 shot: retaking it"]
    assert core.next_action() is Action.RETAKE_PHOTO
    assert core.retake_seq == 6
    assert not core.amendable  # no re-plan swaps the mission under a retake


def test_a_missed_shot_while_the_vehicle_left_auto_is_not_retaken() -> None:
    core = core_flying(camera_mission())
    core.observe([sample(20.0), ItemReached(1), ItemReached(3)], 21.0)
    lines = core.observe([sample(23.0, mode="RTL")], 23.0)
    assert "warning: no photo confirmed at PoI 3 after 1 shot; flying on without it" in lines
    assert core.next_action() is not Action.RETAKE_PHOTO


@settings(max_examples=60, deadline=None)
@given(drops=st.sets(st.integers(min_value=1, max_value=12), max_size=8),
       max_retakes=st.integers(min_value=0, max_value=3))
def test_every_poi_ends_photographed_or_named(drops: set[int], max_retakes: int) -> None:
    core = FlightCore(camera_mission(), FlightLimits(max_retakes=max_retakes))
    fake = FakeAutopilot(*HOME, faults=FakeFaults(drop_shots=frozenset(drops)))
    lines: list[str] = []
    assert fly(core, fake, lambda: fake.time_s, lines.append).ok, lines
    named = [int(p) for ln in lines if ln.startswith("warning: no confirmed photo at PoI")
             for p in ln.rsplit("PoI ", 1)[1].split(", ")]
    assert sorted(named) == sorted(core.uncaptured_poi_ids)
    assert set(core.captured_poi_ids) | set(named) == {0, 1, 2, 3}
    assert fake.images == len(core.captures)
    # a PoI is shot at most 1 + max_retakes times, and given up only after all of them
    assert fake.triggers <= 4 * (1 + max_retakes) + 3  # + PoIs flown again after a retake
    for poi in named:
        assert f"after {1 + max_retakes} shot" in next(
            ln for ln in lines if ln.startswith(f"warning: no photo confirmed at PoI {poi} "))


def test_without_a_camera_no_photo_line_and_no_capture() -> None:
    core = FlightCore(mission_from_plan(plan_doc(None), 1, "plan.json"))
    fake = FakeAutopilot(*HOME)
    lines: list[str] = []
    assert fly(core, fake, lambda: fake.time_s, lines.append).ok
    assert lines[-1] == "landed and disarmed"
    assert core.captures == ()
    assert core.uncaptured_poi_ids == ()
    assert fake.triggers == 0


def test_the_fake_reads_the_camera_items_back_as_stored() -> None:
    fake = FakeAutopilot(*HOME)
    m = camera_mission()
    fake.upload_mission(m.items)
    stored = fake.download_mission().items
    assert [it.kind for it in stored] == [it.kind for it in m.items]
    assert [it.hold_s for it in stored] == [it.hold_s for it in m.items]
    assert math.isclose(stored[1].pitch_deg, -90.0)

"""MissionControl: the ground's pure view of a flying mission, fed with decoded messages."""

from __future__ import annotations

from dataclasses import replace

import pytest
from shapely.geometry import Polygon, box

from uavcov.common.footprint import parse_footprint
from uavcov.common.geometry import EnuFrame
from uavcov.common.mission import Mission, NoFlyZone, RoutingSettings, UavSpec
from uavcov.common.schema import Assignment, Progress, Telemetry, Tour, decode, encode
from uavcov.ground.fleet_plan import FleetSettings, cruise_altitudes, make_assignments
from uavcov.ground.mission_control import MissionControl
from uavcov.ground.plan_model import Plan
from uavcov.ground.planner import plan_mission

FRAME = EnuFrame(45.0, 5.0)


@pytest.fixture(scope="module")
def plan() -> Plan:
    from uavcov.common.mission import AllocationSettings, MeshSettings

    mission = Mission(
        name="mc", source="mc.toml", frame=FRAME,
        area=Polygon([(0, 0), (800, 0), (800, 600), (0, 600)]),
        no_fly=(NoFlyZone("mast", box(300, 200, 400, 300)),), base_m=(-50.0, -50.0),
        footprint=parse_footprint("circle:90"), mesh=MeshSettings(pois=24),
        allocation=AllocationSettings(mode="kmeans"),
        fleet=tuple(UavSpec(i, 10.0, 900.0, 40.0) for i in (1, 2, 3)), seed=2,
        routing=RoutingSettings(ga="paper"))
    return plan_mission(mission)


@pytest.fixture
def assignments(plan: Plan) -> dict[int, Assignment]:
    return make_assignments(plan, "mc-1", FleetSettings(altitude_separation_m=5.0,
                                                        takeoff_stagger_s=8.0))


def test_assignments_give_each_uav_its_share_distinct_altitudes_and_staggered_takeoffs(
        plan: Plan, assignments: dict[int, Assignment]) -> None:
    assert sorted(assignments) == [1, 2, 3]
    for share in plan.shares:
        a = assignments[share.uav.id]
        assert a.poi_ids == share.poi_ids
        assert a.pois_enu_m[0] == pytest.approx(tuple(plan.pois_m[share.poi_ids[0]]))
        assert a.base_enu_m == (-50.0, -50.0)
        assert len(a.no_fly_enu_m) == 1
        assert len(a.no_fly_enu_m[0]) == 4
        assert decode(encode(a)) == a
    assert [assignments[i].altitude_m for i in (1, 2, 3)] == [40.0, 45.0, 50.0]
    assert [assignments[i].takeoff_delay_s for i in (1, 2, 3)] == [0.0, 8.0, 16.0]


def test_cruise_altitudes_keep_the_separation_and_never_lower_a_uav() -> None:
    assert cruise_altitudes([40.0, 40.0, 60.0, 61.0], 5.0) == [40.0, 45.0, 60.0, 65.0]


def telemetry(a: Assignment, t_s: float, east_m: float, visited: tuple[int, ...] = (),
              mission_id: str | None = None) -> Telemetry:
    lat, lon, _ = FRAME.to_geodetic([[east_m, 0.0]])[0]
    return Telemetry(uav=a.uav, mission=a.mission, mission_id=mission_id or a.mission_id,
                     t_s=t_s, lat_deg=float(lat), lon_deg=float(lon), alt_m=40.0,
                     vel_enu_mps=(10.0, 0.0, 0.0), pos_std_m=0.3, vel_std_mps=0.2,
                     mode="AUTO", armed=True, battery_pct=90.0, current_seq=2,
                     visited=visited, sent_unix_s=1.0)


def progress(a: Assignment, seq: int, state: str, event: str = "state",
             poi: int | None = None, visited: tuple[int, ...] = ()) -> Progress:
    return Progress(uav=a.uav, mission_id=a.mission_id, revision=0, seq=seq, event=event,
                    state=state, poi_id=poi, visited=visited, message="", t_s=float(seq),
                    sent_unix_s=1.0)


def tour_of(a: Assignment, order: tuple[int, ...] | None = None) -> Tour:
    return Tour(uav=a.uav, mission_id=a.mission_id, revision=0,
                poi_order=order if order is not None else a.poi_ids,
                path_enu_m=(a.base_enu_m, *a.pois_enu_m, a.base_enu_m), length_m=1234.0,
                flight_time_s=123.4, solve_s=0.01, generations=100, history_m=(1300.0, 1234.0))


def test_a_mission_completes_when_every_uav_is_done_and_the_report_counts_each_poi_once(
        assignments: dict[int, Assignment]) -> None:
    mc = MissionControl(assignments, started_s=100.0)
    for uid, a in assignments.items():
        mc.on_alive(uid, True, 101.0)
        assert [e.kind for e in mc.on_tour(tour_of(a), 102.0)] == ["tour_received"]
        mc.on_progress(progress(a, 1, "flying"), 103.0)
        half = a.poi_ids[: len(a.poi_ids) // 2]
        events = mc.on_telemetry(telemetry(a, 10.0, 0.0, half), 104.0)
        assert [e.data["poi"] for e in events] == list(half)
        mc.on_telemetry(telemetry(a, 11.0, 30.0, half), 105.0)  # 30 m flown east
        # the same PoIs again, from progress, and then all of them: each counted once
        mc.on_progress(progress(a, 2, "flying", "visited", half[0], half), 106.0)
        assert not mc.finished
        mc.on_progress(progress(a, 3, "done", visited=a.poi_ids), 107.0)
    assert mc.finished
    assert mc.coverage_fraction == 1.0
    report = mc.report(110.0)
    assert report["complete"]
    assert report["pois_visited"] == report["pois"] == 24
    assert report["duration_s"] == pytest.approx(10.0)
    for row in report["uavs"]:
        assert row["pois_visited"] == row["pois_assigned"]
        assert row["flown_distance_m"] == pytest.approx(30.0, abs=0.1)
        assert row["planned_tour_m"] == 1234.0
        assert row["state"] == "done"


def test_messages_of_another_mission_or_uav_and_wrong_tours_are_dropped(
        assignments: dict[int, Assignment]) -> None:
    mc = MissionControl(assignments, started_s=0.0)
    a = assignments[1]
    assert mc.on_telemetry(telemetry(a, 1.0, 0.0, a.poi_ids, mission_id="old"), 1.0) == []
    assert mc.coverage_fraction == 0.0
    (ev,) = mc.on_progress(replace(progress(a, 1, "done"), mission_id="old"), 1.0)
    assert ev.kind == "dropped"
    assert "'old'" in ev.text
    assert mc.uavs[1].state == "waiting"
    (ev,) = mc.on_tour(tour_of(a, a.poi_ids[:-1]), 1.0)
    assert ev.kind == "bad_tour"
    assert mc.uavs[1].tour is None
    (ev,) = mc.on_alive(9, True, 1.0)
    assert ev.kind == "unknown_agent"


def test_out_of_order_telemetry_is_ignored(assignments: dict[int, Assignment]) -> None:
    mc = MissionControl(assignments, started_s=0.0)
    a = assignments[2]
    mc.on_telemetry(telemetry(a, 5.0, 0.0), 1.0)
    mc.on_telemetry(telemetry(a, 4.0, 100.0), 1.0)
    assert mc.uavs[2].flown_m == 0.0
    assert len(mc.uavs[2].track) == 1


def test_the_track_keeps_a_fix_every_half_second_and_the_distance_counts_all(
        assignments: dict[int, Assignment]) -> None:
    mc = MissionControl(assignments, started_s=0.0)
    a = assignments[1]
    for k in range(21):  # 10 Hz for 2 s at 10 m/s east
        mc.on_telemetry(telemetry(a, 10.0 + k * 0.1, k * 1.0), 1.0 + k * 0.1)
    st = mc.uavs[1]
    assert [round(row[0], 1) for row in st.track] == [10.0, 10.5, 11.0, 11.5, 12.0]
    assert st.flown_m == pytest.approx(20.0, abs=0.01)


def test_telemetry_on_a_new_vehicle_clock_is_a_new_life_not_stale(
        assignments: dict[int, Assignment]) -> None:
    # a restarted agent with a new simulator: its vehicle time starts again near 0
    mc = MissionControl(assignments, started_s=0.0)
    a = assignments[2]
    mc.on_telemetry(telemetry(a, 300.0, 0.0), 1.0)
    mc.on_telemetry(telemetry(a, 2.0, 100.0), 2.0)
    assert mc.uavs[2].last is not None
    assert mc.uavs[2].last.t_s == 2.0
    assert mc.uavs[2].flown_m == 0.0  # no jump between the two lives
    assert mc.uavs[2].last_rx_s == 2.0


def test_a_uav_presumed_lost_comes_back_as_the_same_uav_and_a_new_vehicle_clock_counts(
        assignments: dict[int, Assignment]) -> None:
    mc = MissionControl(assignments, started_s=0.0, fleet=FleetSettings(lost_after_s=0.0))
    for uid in assignments:
        mc.on_alive(uid, True, 1.0)
    a = assignments[3]
    mc.on_telemetry(telemetry(a, 400.0, 50.0), 2.0)
    mc.on_alive(3, False, 3.0)  # lost_after 0: presumed lost at once, its PoIs re-planned
    assert mc.uavs[3].state == "lost"
    (joined, back) = mc.on_alive(3, True, 4.0)
    assert (joined.kind, back.kind) == ("agent_joined", "rejoined")
    st = mc.uavs[3]
    assert st.state == "waiting"  # as it was when it went
    assert st.reconcile
    mc.on_telemetry(telemetry(st.assignment, 1.0, 0.0), 5.0)  # a restarted vehicle's clock
    assert st.last is not None
    assert st.last.t_s == 1.0


def test_an_agent_gone_longer_than_lost_after_is_given_up_and_ends_the_wait(
        assignments: dict[int, Assignment]) -> None:
    mc = MissionControl(assignments, started_s=0.0, fleet=FleetSettings(lost_after_s=5.0))
    for uid, a in assignments.items():
        mc.on_alive(uid, True, 1.0)
        if uid != 3:
            mc.on_progress(progress(a, 1, "done", visited=a.poi_ids), 2.0)
    ev, away = mc.on_alive(3, False, 3.0)
    assert (ev.kind, away.kind) == ("agent_lost", "out_of_contact")
    assert away.data["grace_s"] == 5.0
    assert mc.tick(7.9) == []
    assert not mc.finished
    mc.on_alive(3, True, 4.0)  # it came back: the clock restarts
    mc.on_alive(3, False, 6.0)
    assert mc.tick(10.9) == []
    lost, replan = mc.tick(11.0)
    assert lost.kind == "uav_lost"
    assert replan.kind == "replan"  # nobody left to take the PoIs
    assert replan.data["unassigned"] == list(assignments[3].poi_ids)
    assert mc.finished
    report = mc.report(12.0)
    assert not report["complete"]
    assert report["uavs"][2]["unvisited"] == list(assignments[3].poi_ids)


def test_an_agent_restarted_within_lost_after_rejoins_and_keeps_its_uav(
        assignments: dict[int, Assignment]) -> None:
    mc = MissionControl(assignments, started_s=0.0, fleet=FleetSettings(lost_after_s=20.0))
    a = assignments[1]
    mc.on_alive(1, True, 1.0)
    mc.on_progress(progress(a, 1, "flying"), 1.0)
    first = a.poi_ids[0]
    mc.on_telemetry(telemetry(a, 10.0, 5.0, visited=(first,)), 2.0)
    mc.on_alive(1, False, 3.0)  # SIGKILLed: no telemetry from here on
    assert mc.tick(15.0) == []  # silent for 13 s, but gone less than lost_after
    joined, rejoined = mc.on_alive(1, True, 16.0)
    assert joined.kind == "agent_joined"
    assert rejoined.kind == "rejoined"
    assert rejoined.text == ("UAV 1 agent is back after 13.0 s (flying): it resumes its "
                             "assignment")
    assert mc.tick(20.0) == []  # its telemetry clock started again when it came back
    # the restarted agent re-announces what the vehicle visited: counted once
    events = mc.on_progress(progress(a, 1, "flying", event="visited", poi=first,
                                     visited=(first,)), 21.0)
    assert [e.kind for e in events] == []
    assert mc.uavs[1].visited == [first]
    assert mc.uavs[1].assignment.revision == 0
    assert mc.replans == []


def test_a_terminal_state_is_not_undone_by_a_late_message(
        assignments: dict[int, Assignment]) -> None:
    mc = MissionControl(assignments, started_s=0.0)
    a = assignments[1]
    mc.on_progress(progress(a, 5, "done"), 1.0)
    mc.on_progress(progress(a, 4, "flying"), 2.0)
    assert mc.uavs[1].state == "done"


def test_status_text_shows_every_uav_and_the_fleet_coverage(
        assignments: dict[int, Assignment]) -> None:
    mc = MissionControl(assignments, started_s=0.0)
    a = assignments[1]
    mc.on_alive(1, True, 0.5)
    mc.on_telemetry(telemetry(a, 1.0, 0.0, a.poi_ids[:2]), 1.0)
    text = mc.status_text(3.0)
    lines = text.splitlines()
    assert len(lines) == 4
    assert lines[0].split()[:3] == ["UAV", "1", "waiting"]
    assert f"PoIs    2/{len(a.poi_ids)}" in lines[0]
    assert "90%" in lines[0]
    assert "not joined" in lines[1]
    assert "coverage   8.3 % (2/24 PoIs)" in lines[3]


def test_each_uav_gets_its_own_pad_on_a_grid_at_the_base(
        assignments: dict[int, Assignment]) -> None:
    pads = [assignments[i].pad_enu_m for i in (1, 2, 3)]
    assert pads == [(-50.0, -50.0), (-45.0, -50.0), (-50.0, -45.0)]
    assert all(a.land_on_clearance for a in assignments.values())


def test_a_pad_inside_a_no_fly_zone_is_refused_naming_the_uav(plan: Plan) -> None:
    from uavcov.common.errors import InfeasibleMissionError

    zone = NoFlyZone("shed", box(-47.0, -60.0, -40.0, -40.0))  # covers UAV 2's pad only
    bad = replace(plan, mission=replace(plan.mission, no_fly=(zone,)))
    with pytest.raises(InfeasibleMissionError, match=r"UAV 2's pad .* no-fly zone 'shed'"):
        make_assignments(bad, "x", FleetSettings())


def test_landings_are_cleared_one_at_a_time_in_arrival_order(
        assignments: dict[int, Assignment]) -> None:
    mc = MissionControl(assignments, started_s=0.0, fleet=FleetSettings(resend_s=2.0))
    a1, a2, a3 = (assignments[i] for i in (1, 2, 3))
    assert mc.landing_clearances(1.0) == []
    mc.on_progress(progress(a3, 1, "holding"), 1.0)
    mc.on_progress(progress(a1, 1, "holding"), 1.5)
    (ev,) = mc.landing_clearances(2.0)
    assert (ev.kind, ev.uav) == ("landing_cleared", 3)
    mc.on_progress(progress(a2, 1, "holding"), 2.5)
    assert mc.landing_clearances(3.0) == []          # UAV 3 has not acted on it yet
    (again,) = mc.landing_clearances(4.0)            # ... so it is sent again
    assert again.uav == 3
    assert again.data["resend"] is True
    mc.on_progress(progress(a3, 2, "landing"), 4.5)
    assert mc.landing_clearances(9.0) == []          # one at a time
    mc.on_progress(progress(a3, 3, "landed"), 10.0)
    (ev,) = mc.landing_clearances(10.0)
    assert ev.uav == 1
    mc.on_progress(progress(a1, 2, "failed"), 11.0)  # a failure frees the base too
    (ev,) = mc.landing_clearances(11.0)
    assert ev.uav == 2


def test_a_camera_plan_gives_every_assignment_the_cameras_shot(plan: Plan) -> None:
    from uavcov.common.camera import PRESETS, camera_plan

    cam = replace(camera_plan(PRESETS["dji-phantom-4-pro"], 40.0,
                                          front_overlap=0.7, side_overlap=0.6),
                              hold_s=3.5, yaw_deg=-90.0)
    with_camera = replace(plan, mission=replace(plan.mission, camera=cam))
    out = make_assignments(with_camera, "mc-1", FleetSettings())
    for a in out.values():
        assert a.camera is not None
        assert (a.camera.hold_s, a.camera.yaw_deg, a.camera.trigger) == (3.5, 270.0, "digicam")
        assert a.camera.altitude_m == 40.0
        assert a.camera.gsd_cm == pytest.approx(cam.gsd_cm)
        assert decode(encode(a)) == a
    assert all(a.camera is None for a in make_assignments(plan, "mc-1", FleetSettings()).values())

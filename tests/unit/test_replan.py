"""Re-planning after a UAV loss: the greedy reallocation and MissionControl's use of it."""

from __future__ import annotations

import math

import pytest

from uavcov.common.geometry import EnuFrame
from uavcov.common.schema import Assignment, Progress, Telemetry
from uavcov.ground.mission_control import FleetSettings, MissionControl
from uavcov.ground.replan import Recipient, path_length_m, reallocate

FRAME = EnuFrame(45.0, 5.0)


def test_path_length_is_a_nearest_neighbour_walk_to_the_end() -> None:
    assert path_length_m((0, 0), [(10, 0), (5, 0)], (0, 0)) == pytest.approx(20.0)
    assert path_length_m((0, 0), [], (3, 4)) == pytest.approx(5.0)


def test_orphans_go_to_the_nearest_uav_with_time_left_and_never_beyond_endurance() -> None:
    pois = {1: (100.0, 0.0), 2: (110.0, 0.0), 3: (-100.0, 0.0), 4: (5000.0, 0.0)}
    east = Recipient(7, (90.0, 0.0), (0.0, 0.0), (), 10.0, 200.0)
    west = Recipient(8, (-90.0, 0.0), (0.0, 0.0), (), 10.0, 200.0)
    out = reallocate([1, 2, 3, 4], pois, [east, west])
    assert out.gained == {7: (1, 2), 8: (3,)}
    assert out.unassigned == (4,)       # 10 km away: nobody has the battery
    for uav, r in ((7, east), (8, west)):
        assert out.estimated_s[uav] <= r.remaining_endurance_s


def test_the_longest_remaining_flight_is_kept_short() -> None:
    # both are equally near; the busy one should not get the orphans
    pois = {i: (0.0, 100.0 + i) for i in range(6)} | {10: (0.0, 300.0)}
    busy = Recipient(1, (0.0, 0.0), (0.0, 0.0), (10,), 10.0, 1e4)
    idle = Recipient(2, (1.0, 0.0), (0.0, 0.0), (), 10.0, 1e4)
    out = reallocate(list(range(6)), pois, [busy, idle])
    assert out.gained == {2: tuple(range(6))}


def assignment(uav: int, ids: tuple[int, ...], xs: tuple[float, ...]) -> Assignment:
    return Assignment(
        uav=uav, mission="rp", mission_id="rp-1", revision=0, origin_lat_deg=45.0,
        origin_lon_deg=5.0, origin_alt_m=0.0, base_enu_m=(0.0, 0.0),
        pad_enu_m=(5.0 * (uav - 1), 0.0), poi_ids=ids,
        pois_enu_m=tuple((x, 100.0) for x in xs), no_fly_enu_m=(), altitude_m=30.0 + uav,
        speed_mps=10.0, endurance_s=1000.0, takeoff_delay_s=0.0, land_on_clearance=True,
        hold_timeout_s=900.0, ga="paper", population=None, generations=None,
        time_budget_s=None, clearance_m=10.0, seed=1)


def fleet() -> dict[int, Assignment]:
    return {1: assignment(1, (0, 1, 2), (-100.0, -110.0, -120.0)),
            2: assignment(2, (3, 4, 5), (100.0, 110.0, 120.0)),
            3: assignment(3, (6, 7, 8), (0.0, 10.0, 20.0))}


def telemetry(a: Assignment, t_s: float, x: float, visited: tuple[int, ...] = (),
              battery: float = 90.0) -> Telemetry:
    lat, lon, _ = FRAME.to_geodetic([[x, 0.0]])[0]
    return Telemetry(uav=a.uav, mission="rp", mission_id="rp-1", t_s=t_s, lat_deg=float(lat),
                     lon_deg=float(lon), alt_m=30.0, vel_enu_mps=(0.0, 0.0, 0.0),
                     pos_std_m=0.3, vel_std_mps=0.1, mode="AUTO", armed=True,
                     battery_pct=battery, current_seq=1, visited=visited, sent_unix_s=1.0)


def progress(a: Assignment, seq: int, state: str, event: str = "state",
             message: str = "") -> Progress:
    return Progress(uav=a.uav, mission_id="rp-1", revision=0, seq=seq, event=event,
                    state=state, poi_id=None, visited=(), message=message, t_s=float(seq),
                    sent_unix_s=1.0)


def flying(mc: MissionControl, now_s: float) -> None:
    for uid, a in mc.uavs.items():
        mc.on_alive(uid, True, now_s)
        mc.on_progress(progress(a.assignment, 1, "flying"), now_s)


def test_a_killed_agent_has_its_unvisited_pois_replanned_onto_the_others_at_once() -> None:
    mc = MissionControl(fleet(), started_s=0.0)
    flying(mc, 1.0)
    a = mc.uavs
    mc.on_telemetry(telemetry(a[1].assignment, 5.0, -100.0, visited=(0,)), 2.0)
    mc.on_telemetry(telemetry(a[2].assignment, 5.0, 100.0), 2.0)
    mc.on_telemetry(telemetry(a[3].assignment, 5.0, 0.0), 2.0)

    events = mc.on_alive(1, False, 3.0)

    kinds = [e.kind for e in events]
    assert kinds == ["agent_lost", "uav_lost", "replan"]
    replan = events[-1].data
    moved = {int(u): ids for u, ids in replan["moved"].items()}
    assert sorted(i for ids in moved.values() for i in ids) == [1, 2]  # PoI 0 was visited
    assert replan["unassigned"] == []
    new = {x.uav: x for x in mc.take_outbox()}
    assert set(new) == set(moved)
    for uav, x in new.items():
        assert x.revision == 1
        assert set(moved[uav]) <= set(x.poi_ids)
        assert set(mc.uavs[uav].assignment.poi_ids) == set(x.poi_ids)
        assert x.pois_enu_m == tuple(mc.pois_m[i] for i in x.poi_ids)
    assert mc.take_outbox() == []
    report = mc.report(4.0)
    assert report["replans"][0]["from_uav"] == 1
    assert "liveliness" in report["replans"][0]["reason"]


def test_a_frozen_agent_is_given_up_when_its_telemetry_stops() -> None:
    mc = MissionControl(fleet(), started_s=0.0, fleet=FleetSettings(telemetry_timeout_s=2.0))
    flying(mc, 0.0)
    for st in mc.uavs.values():
        mc.on_telemetry(telemetry(st.assignment, 1.0, 0.0), 1.0)
    for uid in (1, 3):
        mc.on_telemetry(telemetry(mc.uavs[uid].assignment, 2.0, 0.0), 2.5)
    assert mc.tick(2.9) == []
    events = mc.tick(3.1)  # UAV 2 silent for 2.1 s
    assert [e.kind for e in events] == ["uav_lost", "replan"]
    assert events[0].uav == 2
    assert mc.uavs[2].state == "lost"


def test_an_abort_replans_and_a_returning_agent_is_a_fresh_uav() -> None:
    mc = MissionControl(fleet(), started_s=0.0)
    flying(mc, 0.0)
    abort = progress(mc.uavs[3].assignment, 2, "failed", "failed",
                     "battery: 15% remaining; vehicle said: 'Battery 1 is low'")
    events = mc.on_progress(abort, 1.0)
    assert [e.kind for e in events][-2:] == ["uav_lost", "replan"]
    assert mc.uavs[3].state == "failed"
    assert "battery" in events[-1].text
    # everyone else leaves: their PoIs cannot go anywhere
    mc.take_outbox()
    mc.on_alive(1, False, 2.0)
    mc.on_alive(2, False, 2.0)
    assert set(mc.unassigned) == set(range(9))
    mc.take_outbox()
    # UAV 2 comes back: it gets what nobody could fly
    mc.on_alive(2, True, 3.0)
    (new,) = mc.take_outbox()
    assert new.uav == 2
    assert set(new.poi_ids) == set(range(9))
    assert mc.uavs[2].state == "waiting"
    assert not math.isnan(mc.coverage_fraction)


def test_a_snapshot_restores_the_mission_and_absent_agents_are_given_up_after_a_grace(
) -> None:
    import json

    settings = FleetSettings(rejoin_grace_s=10.0)
    mc = MissionControl(fleet(), started_s=0.0, fleet=settings)
    flying(mc, 1.0)
    mc.on_telemetry(telemetry(mc.uavs[1].assignment, 5.0, -100.0, visited=(0, 1)), 2.0)
    mc.on_alive(3, False, 3.0)  # lost: re-planned onto 1 and 2
    doc = json.loads(json.dumps(mc.snapshot()))  # as stored
    back = MissionControl.restore(doc, fleet=settings, tracks={1: [(5.0,) * 7]}, now_s=100.0)

    assert back.mission_id == mc.mission_id
    assert back.visited == mc.visited == frozenset({0, 1})
    assert back.replans == mc.replans
    assert back.poi_ids == mc.poi_ids
    for uid in (1, 2, 3):
        assert back.uavs[uid].state == mc.uavs[uid].state
        assert back.uavs[uid].assignment == mc.uavs[uid].assignment
        assert not back.uavs[uid].alive
    assert len(back.uavs[1].track) == 1
    back.on_alive(1, True, 101.0)
    assert back.tick(109.0) == []
    events = back.tick(110.5)  # UAV 2 never came back; UAV 3 was already lost
    assert [e.kind for e in events] == ["uav_lost", "replan"]
    assert events[0].uav == 2
    assert "restarted" in events[0].text

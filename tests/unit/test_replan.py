"""Re-planning after a UAV loss: the greedy reallocation and MissionControl's use of it."""

from __future__ import annotations

import math

import pytest

from uavcov.common.geometry import EnuFrame
from uavcov.common.schema import Assignment, Progress, Telemetry
from uavcov.ground.contact import ContactPolicy, grace_s, remaining_flight_s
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


def test_with_lost_after_0_a_killed_agents_unvisited_pois_are_replanned_at_once() -> None:
    mc = MissionControl(fleet(), started_s=0.0, fleet=FleetSettings(lost_after_s=0.0))
    flying(mc, 1.0)
    a = mc.uavs
    mc.on_telemetry(telemetry(a[1].assignment, 5.0, -100.0, visited=(0,)), 2.0)
    mc.on_telemetry(telemetry(a[2].assignment, 5.0, 100.0), 2.0)
    mc.on_telemetry(telemetry(a[3].assignment, 5.0, 0.0), 2.0)

    events = mc.on_alive(1, False, 3.0)

    kinds = [e.kind for e in events]
    assert kinds == ["agent_lost", "out_of_contact", "uav_lost", "replan"]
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
    mc = MissionControl(fleet(), started_s=0.0,
                        fleet=FleetSettings(telemetry_timeout_s=2.0, lost_after_s=0.0))
    flying(mc, 0.0)
    for st in mc.uavs.values():
        mc.on_telemetry(telemetry(st.assignment, 1.0, 0.0), 1.0)
    for uid in (1, 3):
        mc.on_telemetry(telemetry(mc.uavs[uid].assignment, 2.0, 0.0), 2.5)
    assert mc.tick(2.9) == []
    events = mc.tick(3.1)  # UAV 2 silent for 2.1 s
    assert [e.kind for e in events] == ["out_of_contact", "uav_lost", "replan"]
    assert events[0].uav == 2
    assert mc.uavs[2].state == "lost"


def test_an_abort_replans_and_a_returning_agent_takes_what_nobody_could_fly() -> None:
    mc = MissionControl(fleet(), started_s=0.0, fleet=FleetSettings(lost_after_s=0.0))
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
    # UAV 2 comes back and reports: it gets what nobody could fly
    mc.on_alive(2, True, 3.0)
    assert mc.take_outbox() == []  # not before it has said what it did while away
    mc.on_progress(progress(mc.uavs[2].assignment, 5, "waiting"), 3.5)
    (new,) = mc.take_outbox()
    assert new.uav == 2
    assert set(new.poi_ids) == set(range(9))
    assert mc.uavs[2].state == "waiting"
    assert not math.isnan(mc.coverage_fraction)


def test_a_snapshot_restores_the_mission_and_absent_agents_are_given_up_after_a_grace(
) -> None:
    import json

    settings = FleetSettings(rejoin_grace_s=10.0, lost_after_s=0.0)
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


# ---- out of contact: a UAV whose link dropped is not a lost UAV -------------------------


def test_the_grace_is_the_remaining_flight_in_wall_seconds_plus_a_margin_capped() -> None:
    auto = ContactPolicy(margin_s=60.0, cap_s=900.0)
    assert grace_s(auto, 400.0, 1.0) == pytest.approx(460.0)
    assert grace_s(auto, 400.0, 20.0) == pytest.approx(80.0)  # a simulator at 20x
    assert grace_s(auto, 1e6, 1.0) == 900.0
    assert grace_s(auto, 400.0, 0.0) == pytest.approx(460.0)  # no rate measured: 1
    assert grace_s(auto, 400.0, 1.0, failing=True) == 0.0
    assert grace_s(ContactPolicy(fixed_s=7.0), 400.0, 20.0) == 7.0
    # out and back at 10 m/s, 2 s at each of the two PoIs
    assert remaining_flight_s((0.0, 0.0), [(100.0, 0.0), (200.0, 0.0)], (0.0, 0.0), 10.0,
                              hold_s=2.0) == pytest.approx(44.0)
    with pytest.raises(ValueError, match="speed"):
        remaining_flight_s((0.0, 0.0), [], (0.0, 0.0), 0.0)


def test_a_uav_out_of_contact_keeps_its_pois_and_comes_back_the_same_uav() -> None:
    mc = MissionControl(fleet(), started_s=0.0,
                        fleet=FleetSettings(lost_margin_s=30.0, telemetry_timeout_s=100.0))
    flying(mc, 0.0)
    for st in mc.uavs.values():
        mc.on_telemetry(telemetry(st.assignment, 1.0, 0.0), 1.0)
    _, away = mc.on_alive(1, False, 2.0)
    assert away.kind == "out_of_contact"
    # at (0, 0), its PoIs at (-100..-120, 100) and back to its pad (0, 0): 317.6 m at
    # 10 m/s, plus the 30 s margin
    assert away.data["grace_s"] == pytest.approx(31.76 + 30.0, abs=0.05)
    assert away.data["unvisited"] == [0, 1, 2]
    assert mc.status_rows(12.0)[0]["state"] == "flying, out of contact 10 s"
    assert mc.tick(50.0) == []  # within its grace: nobody takes its PoIs
    assert mc.take_outbox() == []
    mc.on_alive(1, True, 51.0)
    # what it did while away arrives once it is back: its visits count, nothing re-planned
    mc.on_progress(progress(mc.uavs[1].assignment, 2, "flying", "visited"), 51.5)
    mc.on_telemetry(telemetry(mc.uavs[1].assignment, 60.0, -120.0, visited=(0, 1, 2)), 52.0)
    assert mc.report(53.0)["replans"] == []
    assert mc.visited == frozenset({0, 1, 2})
    assert mc.flown_twice == []


def test_past_its_grace_a_uav_is_presumed_lost_and_when_back_its_pois_are_re_split() -> None:
    mc = MissionControl(fleet(), started_s=0.0,
                        fleet=FleetSettings(lost_after_s=5.0, telemetry_timeout_s=100.0))
    flying(mc, 0.0)
    for st in mc.uavs.values():
        mc.on_telemetry(telemetry(st.assignment, 1.0, 0.0), 1.0)
    mc.on_alive(1, False, 2.0)
    lost, replan = mc.tick(7.0)
    assert (lost.kind, replan.kind) == ("uav_lost", "replan")
    took = {u: x for u, x in ((x.uav, x) for x in mc.take_outbox())}
    holder = next(u for u, x in took.items() if 0 in x.poi_ids)
    # UAV 1 flew on in the dark and visited PoI 0; it comes back and says so
    _, back = mc.on_alive(1, True, 20.0)
    assert back.kind == "rejoined"
    assert mc.uavs[1].state == "flying"
    events = mc.on_progress(Progress(
        uav=1, mission_id="rp-1", revision=0, seq=3, event="visited", state="flying",
        poi_id=0, visited=(0,), message="", t_s=30.0, sent_unix_s=5.0), 20.5)
    assert "reconciled" in [e.kind for e in events]
    new = {x.uav: x for x in mc.take_outbox()}
    assert 1 in new  # the same UAV takes part of its old share back
    pool = {1, 2}
    assert pool <= {i for x in new.values() for i in x.poi_ids}
    for x in new.values():
        assert 0 not in x.poi_ids  # visited: nobody flies it again
    assert sum(len(pool & set(x.poi_ids)) for x in new.values()) == len(pool)  # once each
    # the holder had visited PoI 0 too before it heard: counted as flown twice
    mc.on_telemetry(telemetry(mc.uavs[holder].assignment, 2.0, 0.0, visited=(0,)), 21.0)
    assert mc.flown_twice == [0]
    assert mc.report(22.0)["pois_flown_twice"] == 1


def test_a_poi_another_uav_visited_is_cancelled_from_an_assignment_by_the_tick() -> None:
    mc = MissionControl(fleet(), started_s=0.0, fleet=FleetSettings(lost_after_s=0.0))
    flying(mc, 0.0)
    mc.on_alive(3, False, 1.0)  # UAV 3's PoIs 6, 7, 8 go to 1 and 2
    mc.take_outbox()
    holder = next(u for u in (1, 2) if 6 in mc.uavs[u].assignment.poi_ids)
    other = 3 - holder
    # the other UAV happens to visit PoI 6 (a straggler's duplicate)
    mc.on_telemetry(telemetry(mc.uavs[other].assignment, 5.0, 0.0, visited=(6,)), 2.0)
    events = mc.tick(2.5)
    cancelled = [e for e in events if e.kind == "duplicates_cancelled"]
    assert [e.uav for e in cancelled] == [holder]
    assert cancelled[0].data["cancelled"] == [6]
    (new,) = mc.take_outbox()
    assert new.uav == holder
    assert 6 not in new.poi_ids
    assert mc.tick(3.0) == []  # once


def test_a_uav_silent_after_reporting_a_fault_is_presumed_lost_at_once() -> None:
    mc = MissionControl(fleet(), started_s=0.0)
    flying(mc, 0.0)
    mc.on_progress(progress(mc.uavs[2].assignment, 2, "returning", "warning",
                            "fault: battery: 15% remaining; sending the vehicle home"), 1.0)
    events = mc.on_alive(2, False, 2.0)
    assert [e.kind for e in events] == ["agent_lost", "out_of_contact", "uav_lost", "replan"]
    assert events[1].data["grace_s"] == 0.0


def test_telemetry_that_stops_and_starts_again_is_out_of_contact_and_back() -> None:
    mc = MissionControl(fleet(), started_s=0.0, fleet=FleetSettings(telemetry_timeout_s=2.0))
    flying(mc, 0.0)
    for k in range(12):  # 20 vehicle s per wall s, measured over ~2 wall s
        mc.on_telemetry(telemetry(mc.uavs[3].assignment, 1.0 + 10.0 * k, 0.0), 0.5 * k)
    assert mc.uavs[3].clock_rate == pytest.approx(20.0)
    (away,) = [e for e in mc.tick(8.0) if e.uav == 3]
    assert away.kind == "out_of_contact"
    assert away.data["last_heard_s"] == pytest.approx(2.5)
    # (0, 0) -> PoIs 6, 7, 8 at y = 100 -> its pad (10, 0): 220.5 m, 22 vehicle s, at 20x
    # 1.1 wall s, plus the 60 s margin
    assert away.data["grace_s"] == pytest.approx(60.0 + 220.5 / 10.0 / 20.0, abs=0.05)
    (back,) = mc.on_telemetry(telemetry(mc.uavs[3].assignment, 200.0, 5.0), 9.0)
    assert back.kind == "back_in_contact"
    assert back.data["away_s"] == pytest.approx(3.5)
    assert not mc.uavs[3].out_of_contact

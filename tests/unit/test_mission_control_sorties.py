"""MissionControl on a mission flown in sorties: each sortie kept once, in the report and
across a ground restart; swapping is neither lost nor done; the operator's rtl in the air
cuts a sortie (the UAV keeps its PoIs), while it swaps it recalls the UAV for good."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest

from uavcov.common.schema import (
    Assignment,
    AssignmentEnergy,
    Progress,
    Sortie,
    Telemetry,
)
from uavcov.ground.fleet_plan import FleetSettings
from uavcov.ground.mission_control import MissionControl
from uavcov.ground.mission_views import sortie_rows, status_text

ENERGY = AssignmentEnergy(battery_wh=60.0, reserve_fraction=0.25, p_hover_w=120.0,
                          p_cruise_w=110.0, cruise_mps=8.0, climb_j_per_m=40.0,
                          descent_fraction=0.8, wind_mps=3.0, wind_from_deg=200.0,
                          swap_s=90.0)


def assignment(uav: int, ids: tuple[int, ...]) -> Assignment:
    """UAV ``uav``'s share of a mission near the antimeridian, in the north."""
    return Assignment(
        uav=uav, mission="farm", mission_id="f-1", revision=0, origin_lat_deg=64.8,
        origin_lon_deg=179.9, origin_alt_m=30.0, base_enu_m=(0.0, 0.0),
        pad_enu_m=(5.0 * uav, 0.0), poi_ids=ids,
        pois_enu_m=tuple((100.0 * i, 50.0) for i in ids), no_fly_enu_m=(),
        altitude_m=40.0 + 5 * uav, speed_mps=8.0, endurance_s=1500.0, takeoff_delay_s=0.0,
        land_on_clearance=True, hold_timeout_s=600.0, ga="enhanced", population=None,
        generations=None, time_budget_s=None, clearance_m=10.0, seed=3, energy=ENERGY)


def control() -> MissionControl:
    mc = MissionControl({1: assignment(1, (0, 1, 2, 3)), 2: assignment(2, (4, 5, 6, 7))},
                        started_s=0.0, fleet=FleetSettings())
    for uav in (1, 2):
        mc.on_alive(uav, True, 1.0)
    return mc


def sortie(uav: int, index: int, state: str, pois: tuple[int, ...],
           visited: tuple[int, ...] = (), used: float | None = None) -> Sortie:
    return Sortie(uav=uav, mission_id="f-1", revision=0, index=index, state=state,
                  poi_ids=pois, visited=visited, predicted_wh=30.0, used_wh=used,
                  start_t_s=10.0 * index, end_t_s=None if state == "flying" else
                  10.0 * index + 8.0, sent_unix_s=float(index))


def progress(uav: int, seq: int, state: str) -> Progress:
    return Progress(uav=uav, mission_id="f-1", revision=0, seq=seq, event="state",
                    state=state, poi_id=None, visited=(), message="", t_s=float(seq),
                    sent_unix_s=float(seq))


def test_each_sortie_is_kept_once_and_its_pois_count_as_visited() -> None:
    mc = control()
    start = sortie(1, 1, "flying", (0, 1))
    end = sortie(1, 1, "done", (0, 1), visited=(0, 1), used=28.5)
    events = mc.on_sortie(start, 2.0)
    assert [e.kind for e in events] == ["sortie_started"]
    assert [e.kind for e in mc.on_sortie(end, 3.0)][-1] == "sortie_ended"
    assert mc.on_sortie(end, 4.0) == []            # a copy delivered again
    assert mc.on_sortie(start, 5.0) == []          # its start after its end
    assert {0, 1} <= set(mc.visited)
    (row,) = sortie_rows(mc)
    assert row["uav"] == 1
    assert row["index"] == 1
    assert row["state"] == "done"
    assert row["used_over_predicted"] == pytest.approx(28.5 / 30.0, abs=1e-4)
    assert mc.report(6.0)["sorties"] == [row]
    assert "sortie 1/1" in status_text(mc, 6.0)
    other = replace(end, mission_id="old")
    assert [e.kind for e in mc.on_sortie(other, 7.0)] != ["sortie_ended"]


def test_a_swapping_uav_is_neither_done_nor_lost_and_can_take_over_pois() -> None:
    mc = control()
    for seq, state in enumerate(("flying", "returning", "landed", "swapping"), 1):
        mc.on_progress(progress(1, seq, state), float(seq))
    assert mc.uavs[1].state == "swapping"
    assert not mc.finished
    # its telemetry may stop while it waits on the ground: it is not airborne
    assert all(e.kind != "out_of_contact" for e in mc.tick(60.0))
    assert not mc.uavs[1].terminal


def test_the_operators_rtl_cuts_a_sortie_in_the_air_and_recalls_for_good_on_the_pad() -> None:
    mc = control()
    mc.on_progress(progress(1, 1, "flying"), 1.0)
    events = mc.recall(1, 2.0)
    assert [e.kind for e in events] == ["sortie_cut"]
    assert mc.uavs[1].assignment.poi_ids == (0, 1, 2, 3)  # it keeps its share
    assert not mc.uavs[1].recalled
    for seq, state in enumerate(("returning", "landed", "swapping"), 2):
        mc.on_progress(progress(1, seq, state), float(seq))
    events = mc.recall(1, 6.0)  # now on its pad: for good
    assert "recalled" in [e.kind for e in events]
    assert mc.uavs[1].recalled
    assert set(mc.uavs[2].assignment.poi_ids) >= {0, 1, 2, 3}  # UAV 2 took them


def test_a_lost_uavs_pois_go_to_one_flying_in_sorties_beyond_its_battery() -> None:
    mc = control()
    # UAV 1 is low (10 %): one battery could not take them, its next sorties can
    mc.on_progress(progress(1, 1, "flying"), 1.0)
    lat, lon, _ = mc.frame.to_geodetic([[5.0, 0.0]])[0]
    mc.on_telemetry(Telemetry(uav=1, mission="farm", mission_id="f-1", t_s=100.0,
                              lat_deg=float(lat), lon_deg=float(lon), alt_m=40.0,
                              vel_enu_mps=(0.0, 0.0, 0.0), pos_std_m=0.3, vel_std_mps=0.1,
                              mode="AUTO", armed=True, battery_pct=10.0, current_seq=1,
                              visited=(), sent_unix_s=1.0), 1.5)
    mc.on_alive(2, False, 2.0)
    events = mc.tick(2.0 + 2000.0)
    assert "uav_lost" in [e.kind for e in events]
    assert set(mc.uavs[1].assignment.poi_ids) >= {4, 5, 6, 7}


def test_a_uav_that_says_recalled_before_the_ground_had_the_ack_gives_its_pois_away() -> None:
    mc = control()
    mc.on_progress(progress(2, 1, "swapping"), 1.0)
    mc.on_progress(progress(2, 2, "recalled"), 2.0)
    assert mc.uavs[2].recalled
    assert set(mc.uavs[1].assignment.poi_ids) >= {4, 5, 6, 7}
    assert mc.recall(2, 3.0) == []  # the ack after it changes nothing


def test_the_sorties_survive_a_ground_restart() -> None:
    mc = control()
    mc.on_sortie(sortie(2, 1, "done", (4, 5), visited=(4, 5), used=31.0), 1.0)
    mc.on_sortie(sortie(2, 2, "flying", (6, 7)), 2.0)
    doc = json.loads(json.dumps(mc.snapshot()))  # as the store keeps it
    back = MissionControl.restore(doc, fleet=FleetSettings(), tracks={}, now_s=10.0)
    assert back.uavs[2].sorties == mc.uavs[2].sorties
    assert sortie_rows(back) == sortie_rows(mc)
    assert back.on_sortie(sortie(2, 1, "done", (4, 5), visited=(4, 5), used=31.0), 11.0) == []


def test_the_dashboard_shows_the_sortie_and_the_swap_can_be_asked_for() -> None:
    from uavcov.common.schema import Tour
    from uavcov.ground.dashboard.frames import FrameBuilder
    from uavcov.ground.fleet_commands import parse_request

    mc = control()
    builder = FrameBuilder(mc)
    a = mc.uavs[1].assignment
    mc.on_tour(Tour(uav=1, mission_id="f-1", revision=0, poi_order=(0, 1, 2, 3),
                    path_enu_m=((5.0, 0.0), (0.0, 50.0), (100.0, 50.0), (5.0, 0.0),
                                (200.0, 50.0), (300.0, 50.0), (5.0, 0.0)),
                    length_m=900.0, flight_time_s=300.0, solve_s=0.1, generations=10,
                    history_m=(900.0,), sorties=((0, 1), (2, 3)),
                    sortie_energy_wh=(20.0, 30.0)), 1.0)
    mc.on_sortie(sortie(1, 1, "flying", (0, 1)), 2.0)
    for seq, state in enumerate(("flying", "returning", "landed", "swapping"), 1):
        mc.on_progress(progress(1, seq, state), 2.0 + seq)
    frame = builder.frame(10.0, [], "flying")
    (row,) = [u for u in frame["view"]["uavs"] if u["id"] == 1]
    assert row["state"] == "swapping"
    assert row["sortie"] == "sortie 1/2"
    assert frame["tours"]["1"]["sorties"] == [[0, 1], [2, 3]]
    assert a.energy is not None
    assert parse_request({"command": "battery_swapped", "uavs": [1]}, (1, 2), "x") == \
        ("battery_swapped", (1,))


def test_the_eta_counts_each_sortie_from_the_pad_and_the_swaps_between() -> None:
    from uavcov.common.schema import Tour
    from uavcov.ground.dashboard.frames import FrameBuilder

    mc = control()
    builder = FrameBuilder(mc)
    pad = (5.0, 0.0)  # UAV 1's
    mc.on_tour(Tour(uav=1, mission_id="f-1", revision=0, poi_order=(0, 1, 2, 3),
                    path_enu_m=(pad, pad), length_m=0.0, flight_time_s=0.0, solve_s=0.1,
                    generations=1, history_m=(0.0,), sorties=((0, 1), (2, 3)),
                    sortie_energy_wh=(20.0, 30.0)), 1.0)
    lat, lon, _ = mc.frame.to_geodetic([list(pad)])[0]

    def fix(t_s: float) -> Telemetry:
        return Telemetry(uav=1, mission="farm", mission_id="f-1", t_s=t_s, lat_deg=float(lat),
                         lon_deg=float(lon), alt_m=0.0, vel_enu_mps=(0.0, 0.0, 0.0),
                         pos_std_m=0.3, vel_std_mps=0.1, mode="GUIDED", armed=False,
                         battery_pct=100.0, current_seq=0, visited=(), sent_unix_s=1.0)

    mc.on_telemetry(fix(10.0), 10.0)
    builder.frame(10.0, [], "flying")
    mc.on_telemetry(fix(16.0), 16.0)  # the vehicle clock at the wall's rate
    (row,) = [u for u in builder.frame(16.0, [], "flying")["view"]["uavs"] if u["id"] == 1]
    # PoIs at (100 i, 50): pad -> 0 -> 1 -> pad, then pad -> 2 -> 3 -> pad, at 8 m/s,
    # and one battery swap (90 s) between the two sorties
    def leg(p: tuple[float, float], q: tuple[float, float]) -> float:
        return float(((p[0] - q[0]) ** 2 + (p[1] - q[1]) ** 2) ** 0.5)

    pts = [(100.0 * i, 50.0) for i in range(4)]
    dist = (leg(pad, pts[0]) + leg(pts[0], pts[1]) + leg(pts[1], pad)
            + leg(pad, pts[2]) + leg(pts[2], pts[3]) + leg(pts[3], pad))
    assert row["eta_s"] == pytest.approx(dist / 8.0 + 90.0, abs=0.2)

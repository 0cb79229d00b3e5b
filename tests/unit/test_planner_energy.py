"""The planner with an energy model: shares longer than one battery, flown in sorties."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from uavcov.common.errors import InfeasibleMissionError
from uavcov.common.mission import EnergySettings, Mission
from uavcov.common.mission_file import load_mission
from uavcov.common.planning.energy import EnergyModel
from uavcov.common.schema import AssignmentEnergy, decode, encode
from uavcov.ground import planner
from uavcov.ground.fleet_plan import FleetSettings, make_assignments
from uavcov.ground.plan_model import Plan
from uavcov.ground.planner import plan_mission

#: A small survey on Svalbard (78.2 N) with a battery a third of each share: two UAVs of
#: different speeds and altitudes, a hut to fly around, a wind from the west-south-west.
SVALBARD = """\
version = 1
name = "svalbard-sorties"
seed = 5

[frame]
coordinates = "local"
origin_lat_deg = 78.22
origin_lon_deg = 15.65

[region]
outer = [[0.0, 0.0], [800.0, 0.0], [800.0, 500.0], [0.0, 500.0]]

[[no_fly]]
name = "hut"
polygon = [[380.0, 220.0], [430.0, 220.0], [430.0, 270.0], [380.0, 270.0]]

[base]
position = [-30.0, -30.0]

[sensor]
footprint = "circle:90"

[meshing]
pois = 18

[routing]
time_budget_s = 0.5

[energy]
battery_wh = 12.0
p_hover_w = 120.0
p_cruise_w = 110.0
cruise_mps = 8.0
climb_j_per_m = 30.0
descent_fraction = 0.5
wind_mps = 3.0
wind_from_deg = 250.0
swap_s = 60.0

[[uav]]
id = 1
speed_mps = 8.0
altitude_m = 40.0

[[uav]]
id = 2
speed_mps = 7.0
altitude_m = 45.0
"""


@pytest.fixture(scope="module")
def mission(tmp_path_factory: pytest.TempPathFactory) -> Mission:
    path = tmp_path_factory.mktemp("energy") / "svalbard.toml"
    path.write_text(SVALBARD, encoding="utf-8")
    return load_mission(path)


@pytest.fixture(scope="module")
def plan(mission: Mission) -> Plan:
    return plan_mission(mission)


def with_model(mission: Mission, **changes: float) -> Mission:
    assert mission.energy is not None
    model = dataclasses.replace(mission.energy.model, **changes)
    return dataclasses.replace(mission, energy=EnergySettings(model, mission.energy.swap_s))


def test_every_share_is_split_into_sorties_within_one_battery(plan: Plan) -> None:
    energy = plan.mission.energy
    assert energy is not None
    counts = []
    for share in plan.shares:
        sorties = share.sorties
        assert sorties is not None
        counts.append(sorties.count)
        flown = [i for order in sorties.poi_orders for i in order]
        assert sorted(flown) == list(share.poi_ids)
        assert tuple(flown) == share.tour.poi_order
        assert all(0.0 < wh <= energy.model.usable_wh for wh in sorties.energy_wh)
        for path, tags in zip(sorties.paths_m, sorties.path_pois, strict=True):
            assert np.allclose(path[0], plan.mission.base_m)
            assert np.allclose(path[-1], plan.mission.base_m)
            assert tags[0] == tags[-1] == -2
        # the tour is the sorties one after the other, through the base
        assert int(np.sum(share.tour.path_poi == -2)) == sorties.count + 1
        assert share.estimated_tour_m == pytest.approx(sum(sorties.lengths_m))
        assert share.tour.flight_time_s == pytest.approx(sum(sorties.flight_s))
        assert share.estimated_flight_s == pytest.approx(
            sum(sorties.flight_s) + energy.swap_s * (sorties.count - 1))
        assert share.sortie_count == sorties.count
    assert max(counts) >= 2  # the battery is too small for one flight
    assert "sorties_s" in plan.timings_s


def test_a_share_over_one_battery_is_planned_where_the_flat_endurance_refuses_it(
        mission: Mission, plan: Plan) -> None:
    # the endurance derived from the battery is below every share's mission time: with the
    # energy model it is flown in sorties, without it the plan is refused
    assert all(s.estimated_flight_s > s.uav.endurance_s for s in plan.shares)
    with pytest.raises(InfeasibleMissionError, match="cannot cover the region within its "
                                                     "endurance"):
        plan_mission(dataclasses.replace(mission, energy=None))


def test_the_allocation_balances_mission_time_with_the_wind_and_the_swaps(
        mission: Mission) -> None:
    assert mission.energy is not None
    still = EnergySettings(EnergyModel(battery_wh=100.0, p_hover_w=100.0, p_cruise_w=100.0,
                                       cruise_mps=10.0), swap_s=0.0)
    fleet = mission.fleet
    speeds = planner._mission_speeds(fleet, still)
    assert speeds == pytest.approx([u.speed_mps for u in fleet])  # no wind, free swaps
    windy = planner._mission_speeds(fleet, dataclasses.replace(still, model=dataclasses.replace(
        still.model, wind_mps=4.0)))
    assert np.all(windy < speeds)  # a closed tour loses more upwind than it gains downwind
    slow_swaps = planner._mission_speeds(fleet, dataclasses.replace(still, swap_s=600.0))
    # each battery's usable 80 Wh (20 % reserve) lasts 2880 s at 100 W; then a 600 s swap
    assert slow_swaps == pytest.approx(speeds / (1.0 + 600.0 / 2880.0))


def test_a_poi_out_of_the_batterys_reach_is_one_line_naming_battery_uav_poi_and_distance(
        mission: Mission) -> None:
    small = with_model(mission, battery_wh=3.0)
    with pytest.raises(InfeasibleMissionError) as info:
        plan_mission(small)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{mission.source}: energy.battery_wh: 3 (usable 2.4 Wh) "
                              "cannot take UAV ")
    assert "(nor any other UAV of the fleet) out to PoI " in message
    assert " m from the base, and back: that takes " in message
    assert "its reach on that bearing is " in message


def test_a_battery_that_cannot_even_climb_to_the_cruise_altitude_is_refused(
        mission: Mission) -> None:
    with pytest.raises(InfeasibleMissionError,
                       match=r"energy\.battery_wh: 12 \(usable 9\.6 Wh\) cannot take UAV 1 "
                             r"\(nor any other UAV of the fleet\) up to its 40 m and back "
                             r"down: that alone takes 1[0-9.]+ Wh; take a larger battery or "
                             r"fly lower$"):
        plan_mission(with_model(mission, climb_j_per_m=700.0))


def test_a_splitter_refusal_becomes_one_line_naming_the_battery_and_the_uav(
        mission: Mission, monkeypatch: pytest.MonkeyPatch) -> None:
    import uavcov.common.planning.sorties as sorties

    def refuse(*args: object, **kwargs: object) -> None:
        raise ValueError("battery_wh 12 cannot reach PoI 7 and come back")

    monkeypatch.setattr(sorties, "solve_sorties", refuse)
    with pytest.raises(InfeasibleMissionError) as info:
        plan_mission(mission)
    assert str(info.value) == (f"{mission.source}: energy.battery_wh: UAV 1: cannot split its "
                               "share into sorties: battery_wh 12 cannot reach PoI 7 and come "
                               "back")


def test_assignments_carry_the_energy_model_and_survive_the_wire(plan: Plan) -> None:
    energy = plan.mission.energy
    assert energy is not None
    m = energy.model
    assignments = make_assignments(plan, "m-1", FleetSettings())
    expected = AssignmentEnergy(
        battery_wh=12.0, reserve_fraction=0.2, p_hover_w=120.0, p_cruise_w=110.0,
        cruise_mps=8.0, climb_j_per_m=30.0, descent_fraction=0.5, wind_mps=3.0,
        wind_from_deg=250.0, swap_s=60.0)
    assert m.usable_wh == pytest.approx(9.6)
    for a in assignments.values():
        assert a.energy == expected
        assert decode(encode(a)) == a
    plain = dataclasses.replace(plan, mission=dataclasses.replace(plan.mission, energy=None))
    assert all(a.energy is None for a in make_assignments(plain, "m-1", FleetSettings()).values())

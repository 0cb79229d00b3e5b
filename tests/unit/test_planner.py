"""plan_mission: the whole planning core on a small mission."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, Polygon, box

from uavcov.common.camera import PRESETS, camera_plan
from uavcov.common.errors import InfeasibleMissionError
from uavcov.common.footprint import parse_footprint
from uavcov.common.geometry import EnuFrame
from uavcov.common.mission import (
    AllocationSettings,
    MeshSettings,
    Mission,
    NoFlyZone,
    RoutingSettings,
    UavSpec,
)
from uavcov.common.planning.tour_time import tour_flight_s
from uavcov.ground.planner import plan_mission

AREA = Polygon([(0, 0), (1200, 0), (1200, 500), (600, 500), (600, 900), (0, 900)])
NO_FLY = NoFlyZone("mast", box(1000, 300, 1300, 450))  # bites the region's edge


def small_mission(**changes: object) -> Mission:
    mission = Mission(
        name="small",
        source="small.toml",
        frame=EnuFrame(45.0, 5.0),
        area=AREA,
        no_fly=(NO_FLY,),
        base_m=(-100.0, -100.0),
        footprint=parse_footprint("circle:90"),
        mesh=MeshSettings(pois=40),
        allocation=AllocationSettings(mode="kmeans"),
        fleet=tuple(UavSpec(i, 10.0, 900.0, 40.0 + 5 * i) for i in (1, 2, 3)),
        seed=4,
    )
    return replace(mission, **changes)  # type: ignore[arg-type]


def test_every_poi_is_inside_the_region_and_assigned_exactly_once() -> None:
    plan = plan_mission(small_mission())
    region = small_mission().region
    assert plan.pois_m.shape == (40, 2)
    assert shapely.contains_xy(region, plan.pois_m[:, 0], plan.pois_m[:, 1]).all()
    assert not shapely.intersects_xy(NO_FLY.polygon, plan.pois_m[:, 0], plan.pois_m[:, 1]).any()
    ids = sorted(i for share in plan.shares for i in share.poi_ids)
    assert ids == list(range(40))
    assert [share.uav.id for share in plan.shares] == [1, 2, 3]
    for j, share in enumerate(plan.shares):
        assert np.flatnonzero(plan.labels == j).tolist() == list(share.poi_ids)
    # Lat/lon of the PoIs come from the mission's frame.
    back = small_mission().frame.to_enu(plan.pois_geo[:, 0], plan.pois_geo[:, 1], 0.0)
    assert np.allclose(back[:, :2], plan.pois_m, atol=1e-3)


def test_the_same_mission_gives_the_same_plan_bit_for_bit() -> None:
    a = plan_mission(small_mission())
    b = plan_mission(small_mission())
    assert np.array_equal(a.pois_m, b.pois_m)
    assert np.array_equal(a.labels, b.labels)
    assert a.coverage_fraction == b.coverage_fraction


def test_auto_mode_covers_the_region_completely() -> None:
    plan = plan_mission(small_mission(mesh=MeshSettings(pois=None)))
    assert plan.coverage_fraction >= 1.0 - 1e-9
    assert plan.pois_m.shape[0] >= plan.lower_bound_pois
    assert plan.pois_m.shape[0] <= 1.5 * plan.lower_bound_pois


def test_balanced_mode_sizes_shares_by_autonomy() -> None:
    fleet = (UavSpec(1, 10.0, 600.0, 40.0), UavSpec(2, 10.0, 1200.0, 45.0),
             UavSpec(3, 15.0, 1200.0, 50.0))
    plan = plan_mission(small_mission(fleet=fleet,
                                      allocation=AllocationSettings(mode="balanced")))
    sizes = [len(s.poi_ids) for s in plan.shares]
    assert sizes == [7, 13, 20]  # 6 km : 12 km : 18 km of autonomy, 40 PoIs


def test_a_fleet_that_cannot_fly_its_shares_is_refused_with_the_numbers() -> None:
    weak = (UavSpec(1, 5.0, 120.0, 40.0),)
    with pytest.raises(InfeasibleMissionError) as err:
        plan_mission(small_mission(fleet=weak))
    text = str(err.value)
    assert "small.toml" in text
    assert "UAV 1" in text
    assert "km" in text
    assert "96 s" in text  # 120 s minus the 20 % reserve


def test_auto_mode_with_a_tiny_footprint_is_refused_before_meshing() -> None:
    with pytest.raises(InfeasibleMissionError, match="at least"):
        plan_mission(small_mission(mesh=MeshSettings(pois=None),
                                   footprint=parse_footprint("circle:2")))


def _legs(path: np.ndarray) -> list[LineString]:
    return [LineString([path[i], path[i + 1]]) for i in range(path.shape[0] - 1)]


def test_every_tour_starts_and_ends_at_the_base_and_visits_its_share_once() -> None:
    plan = plan_mission(small_mission())
    for share in plan.shares:
        tour = share.tour
        assert sorted(tour.poi_order) == list(share.poi_ids)
        assert tuple(tour.path_poi[tour.path_poi >= 0].tolist()) == tour.poi_order
        assert tour.path_poi[0] == -2
        assert tour.path_poi[-1] == -2
        assert np.allclose(tour.path_m[0], small_mission().base_m)
        assert np.allclose(tour.path_m[-1], small_mission().base_m)
        assert tour.flight_time_s == pytest.approx(tour.length_m / share.uav.speed_mps)


def test_no_leg_of_any_tour_crosses_a_no_fly_zone() -> None:
    # A wall of no-fly zone between the base and the region forces detours.
    wall_shape = box(-400, -20, 500, 60).difference(AREA)
    assert isinstance(wall_shape, Polygon)
    wall = NoFlyZone("wall", wall_shape)
    mission = small_mission(no_fly=(wall, NO_FLY), base_m=(100.0, -250.0))
    plan = plan_mission(mission)
    detours = 0
    for share in plan.shares:
        detours += int((share.tour.path_poi == -1).sum())
        for leg in _legs(share.tour.path_m):
            for zone in mission.no_fly:
                assert not leg.relate_pattern(zone.polygon, "T********"), (share.uav.id, leg)
    assert detours > 0


def test_makespan_allocation_shortens_the_longest_tour() -> None:
    kmeans = plan_mission(small_mission(allocation=AllocationSettings(mode="kmeans")))
    makespan = plan_mission(small_mission(allocation=AllocationSettings(mode="makespan")))
    longest = max(s.tour.flight_time_s for s in kmeans.shares)
    assert max(s.tour.flight_time_s for s in makespan.shares) <= longest + 1e-9
    ids = sorted(i for s in makespan.shares for i in s.poi_ids)
    assert ids == list(range(40))


def test_the_paper_ga_runs_its_generations() -> None:
    plan = plan_mission(small_mission(routing=RoutingSettings(ga="paper", population=20,
                                                              generations=30)))
    assert all(s.tour.generations == 30 for s in plan.shares)
    assert all(s.tour.history_m.shape == (30,) for s in plan.shares)


def test_a_camera_mission_meshes_with_the_overlap_rectangle_and_covers_everything() -> None:
    # A Phantom 4 Pro at 100 m: 150 x 100 m images, 45 x 30 m left by 70 / 70 % overlap.
    cam = camera_plan(PRESETS["dji-phantom-4-pro"], 100.0, front_overlap=0.7,
                      side_overlap=0.7, preset="dji-phantom-4-pro")
    area = Polygon([(0, 0), (400, 0), (400, 250), (0, 250)])
    mission = small_mission(area=area, no_fly=(), footprint=cam.footprint, camera=cam,
                            mesh=MeshSettings(pois=None),
                            fleet=tuple(UavSpec(i, 10.0, 900.0, 100.0) for i in (1, 2)))
    plan = plan_mission(mission)
    footprint = plan.mission.footprint
    assert footprint.shape == "rect"
    assert (footprint.length_m, footprint.width_m) == pytest.approx((45.0, 30.0))
    assert plan.coverage_fraction >= 1.0 - 1e-9
    assert plan.pois_m.shape[0] >= plan.lower_bound_pois == math.ceil(400 * 250 / (45 * 30))
    # every cell lies in the 45 x 30 m rectangle centred on its PoI (east x north)
    for poi, cell in zip(plan.pois_m, plan.cells, strict=True):
        x0, y0, x1, y1 = cell.bounds
        assert max(abs(x0 - poi[0]), abs(x1 - poi[0])) <= 22.5 + 1e-6
        assert max(abs(y0 - poi[1]), abs(y1 - poi[1])) <= 15.0 + 1e-6


def test_the_stop_and_hover_at_each_poi_count_against_the_endurance_once() -> None:
    cam = camera_plan(PRESETS["dji-phantom-4-pro"], 100.0, front_overlap=0.7,
                      side_overlap=0.7, hold_s=2.0)
    mission = small_mission(area=Polygon([(0, 0), (400, 0), (400, 250), (0, 250)]), no_fly=(),
                            footprint=cam.footprint, camera=cam, mesh=MeshSettings(pois=60),
                            fleet=(UavSpec(1, 10.0, 900.0, 100.0),))
    share = plan_mission(mission).shares[0]
    tour = share.tour
    # the estimate is the tour flown with a stop and a 2 s hover at each of the 60 PoIs
    assert share.estimated_flight_s == tour.flight_time_s == tour_flight_s(
        tour.path_m, tour.path_poi >= 0, speed_mps=10.0, hold_s=2.0)
    assert share.estimated_flight_s > tour.length_m / 10.0 + 60 * 2.0 + 60 * 1.0
    # each second more of hold is 60 s more: within the 720 s left after the 20 % reserve
    # a hold that just fits plans (the hover is not counted twice), one just over does not
    spare_s = 0.8 * 900.0 - share.estimated_flight_s
    assert spare_s > 60.0
    plan_mission(replace(mission, camera=replace(cam, hold_s=2.0 + (spare_s - 6.0) / 60)))
    said = r"s stopping at each PoI \+ [0-9]+ s hovering \([0-9.]+ s at each PoI\)"
    with pytest.raises(InfeasibleMissionError, match=said):
        plan_mission(replace(mission, camera=replace(cam, hold_s=2.0 + (spare_s + 6.0) / 60)))

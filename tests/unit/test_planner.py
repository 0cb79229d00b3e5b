"""plan_mission: the whole planning core on a small mission."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon, box

from uavcov.common.errors import InfeasibleMissionError
from uavcov.common.footprint import parse_footprint
from uavcov.common.geometry import EnuFrame
from uavcov.common.mission import (
    AllocationSettings,
    MeshSettings,
    Mission,
    NoFlyZone,
    UavSpec,
)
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
        allocation=AllocationSettings(),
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

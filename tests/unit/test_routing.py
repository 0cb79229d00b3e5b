"""solve_route / flyable_route: one UAV's closed flyable tour, as the ground and the agent
solve it."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, Polygon, box

from uavcov.common.mission import RoutingSettings
from uavcov.common.planning.flyable import FlyableSpace
from uavcov.common.planning.routing import (
    BASE_VERTEX,
    DETOUR_VERTEX,
    flyable_route,
    solve_open_route,
    solve_route,
    tour_solver,
)
from uavcov.common.planning.tsp_ga import TourResult

ZONE = box(150.0, -20.0, 250.0, 120.0)
BASE = (0.0, 0.0)
POIS = np.array([[100.0, 0.0], [100.0, 100.0], [0.0, 100.0], [300.0, 50.0], [350.0, -50.0],
                 [50.0, 200.0]])
IDS = [40, 7, 13, 2, 99, 5]
FAST = RoutingSettings(time_budget_s=0.2)


def test_route_is_a_closed_flyable_tour_through_every_poi_once() -> None:
    route = solve_route(BASE, POIS, IDS, [ZONE], FAST, np.random.default_rng(1))
    assert sorted(route.poi_order) == sorted(IDS)
    assert route.path_poi[0] == BASE_VERTEX
    assert route.path_poi[-1] == BASE_VERTEX
    np.testing.assert_array_equal(route.path_m[0], BASE)
    np.testing.assert_array_equal(route.path_m[-1], BASE)
    inner = route.path_poi[1:-1]
    assert BASE_VERTEX not in inner
    assert tuple(int(t) for t in inner if t != DETOUR_VERTEX) == route.poi_order
    for tag, xy in zip(route.path_poi, route.path_m, strict=True):  # PoI vertices sit on PoIs
        if tag >= 0:
            np.testing.assert_array_equal(xy, POIS[IDS.index(int(tag))])
    assert DETOUR_VERTEX in inner  # (300, 50) is behind the zone: some leg needs a detour
    for a, b in zip(route.path_m[:-1], route.path_m[1:], strict=True):
        assert not shapely.relate_pattern(LineString([a, b]), ZONE, "T********")
    legs = np.hypot(*np.diff(route.path_m, axis=0).T).sum()
    assert route.length_m == pytest.approx(float(legs))
    assert route.history_m.shape == (route.generations,)


def test_same_seed_gives_the_same_route() -> None:
    a = solve_route(BASE, POIS, IDS, [ZONE], FAST, np.random.default_rng([7, 3, 1]))
    b = solve_route(BASE, POIS, IDS, [ZONE], FAST, np.random.default_rng([7, 3, 1]))
    assert a.poi_order == b.poi_order
    np.testing.assert_array_equal(a.path_m, b.path_m)


def test_zones_may_be_given_as_rings() -> None:
    ring = [(float(x), float(y)) for x, y in list(ZONE.exterior.coords)[:-1]]
    a = solve_route(BASE, POIS, IDS, [ZONE], FAST, np.random.default_rng(2))
    b = solve_route(BASE, POIS, IDS, [ring], FAST, np.random.default_rng(2))
    assert a.poi_order == b.poi_order
    assert a.length_m == pytest.approx(b.length_m)


def test_paper_ga_runs_exactly_its_generations() -> None:
    settings = RoutingSettings(ga="paper", population=8, generations=30)
    route = solve_route(BASE, POIS, IDS, [], settings, np.random.default_rng(0))
    assert route.generations == 30
    assert sorted(route.poi_order) == sorted(IDS)
    assert DETOUR_VERTEX not in route.path_poi  # no zone, no detour


def test_no_poi_gives_the_base_alone() -> None:
    route = solve_route(BASE, np.zeros((0, 2)), [], [ZONE], FAST, np.random.default_rng(0))
    assert route.poi_order == ()
    assert route.length_m == 0.0
    assert route.generations == 0
    assert list(route.path_poi) == [BASE_VERTEX, BASE_VERTEX]


def test_one_poi_is_out_and_back() -> None:
    route = solve_route(BASE, POIS[:1], IDS[:1], [], FAST, np.random.default_rng(0))
    assert route.poi_order == (40,)
    assert route.length_m == pytest.approx(200.0)


def test_a_poi_inside_a_zone_is_refused_by_id() -> None:
    pois = np.vstack([POIS, [[200.0, 50.0]]])
    with pytest.raises(ValueError, match="PoI 77"):
        solve_route(BASE, pois, [*IDS, 77], [ZONE], FAST, np.random.default_rng(0))


def test_ids_and_positions_must_agree() -> None:
    with pytest.raises(ValueError, match="5 poi_ids for 6"):
        solve_route(BASE, POIS, IDS[:5], [], FAST, np.random.default_rng(0))


def test_flyable_route_without_ids_tags_poi_indices() -> None:
    space = FlyableSpace([Polygon(ZONE)], clearance_m=10.0)
    nodes = np.vstack([np.array([BASE]), POIS])
    result = TourResult(np.arange(7, dtype=np.intp), 1.0, np.array([1.0]), 1, 0.5)
    order = np.array([3, 0, 1, 2, 4, 5], dtype=np.intp)
    route = flyable_route(order, result, space, nodes)
    assert route.poi_order == (3, 0, 1, 2, 4, 5)
    assert tuple(int(t) for t in route.path_poi if t >= 0) == route.poi_order
    assert route.solve_s == 0.5
    assert route.generations == 1


def test_the_planner_uses_the_shared_solver() -> None:
    from uavcov.ground import planner

    assert planner.tour_solver is tour_solver


def test_an_open_route_runs_from_the_start_through_every_poi_to_the_end() -> None:
    rng = np.random.default_rng(4)
    pois = rng.uniform(0.0, 500.0, (12, 2))
    ids = list(range(40, 52))
    zone = [(200.0, 200.0), (300.0, 200.0), (300.0, 300.0), (200.0, 300.0)]
    r = solve_open_route((-50.0, 0.0), (600.0, 600.0), pois, ids, [zone],
                         RoutingSettings(ga="paper"), rng)
    assert tuple(r.path_m[0]) == (-50.0, 0.0)
    assert tuple(r.path_m[-1]) == (600.0, 600.0)
    assert r.path_poi[0] == r.path_poi[-1] == BASE_VERTEX
    assert sorted(r.poi_order) == ids
    tagged = [int(t) for t in r.path_poi if t >= 0]
    assert tagged == list(r.poi_order)
    assert r.length_m == pytest.approx(float(np.hypot(*np.diff(r.path_m, axis=0).T).sum()))
    # no leg crosses the zone
    assert not LineString(r.path_m).crosses(Polygon(zone).buffer(-0.5))
    # shorter than the closed tour from the start (which must come back)
    closed = solve_route((-50.0, 0.0), pois, ids, [zone], RoutingSettings(ga="paper"),
                         np.random.default_rng(4))
    assert r.length_m < closed.length_m + math.dist((-50.0, 0.0), (600.0, 600.0))


def test_an_open_route_without_pois_goes_straight_to_the_end() -> None:
    r = solve_open_route((0.0, 0.0), (30.0, 40.0), np.zeros((0, 2)), [], [],
                         RoutingSettings(), np.random.default_rng(0))
    assert r.length_m == pytest.approx(50.0)
    assert r.poi_order == ()

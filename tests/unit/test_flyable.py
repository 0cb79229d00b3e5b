"""Obstacle-aware distances: paths go around no-fly zones and their lengths are the distances."""

from __future__ import annotations

from collections.abc import Sequence
from itertools import pairwise

import numpy as np
import pytest
import shapely
from numpy.typing import NDArray
from shapely.geometry import Point, Polygon, box

from uavcov.common.planning.flyable import FlyableSpace

FloatArray = NDArray[np.float64]

SQUARE = box(-50.0, -50.0, 50.0, 50.0)
U_SHAPE = Polygon([(0, 0), (300, 0), (300, 300), (220, 300), (220, 80), (80, 80), (80, 300),
                   (0, 300)])
OVERLAPPING = [box(400, 0, 520, 200), box(480, 150, 650, 260), Point(620, 330).buffer(70)]
SCENES = {
    "u_shape": [U_SHAPE],
    "overlapping": OVERLAPPING,
    "several": [U_SHAPE, *OVERLAPPING, box(100, 420, 420, 470), Point(750, 80).buffer(40)],
}


def crosses_interior(a_m: FloatArray, b_m: FloatArray, zone: Polygon) -> bool:
    """Whether the segment a -> b meets the zone's interior (touching its boundary is fine)."""
    seg = shapely.LineString([a_m, b_m]) if np.any(a_m != b_m) else shapely.Point(a_m)
    return bool(seg.relate_pattern(zone, "T********"))


def assert_polyline_clear(line_m: FloatArray, zones: Sequence[Polygon]) -> None:
    for a, b in pairwise(line_m):
        for z, zone in enumerate(zones):
            assert not crosses_interior(a, b, zone), f"leg {a} -> {b} crosses zone {z}"


def polyline_length(line_m: FloatArray) -> float:
    return float(np.sum(np.hypot(*np.diff(line_m, axis=0).T)))


def euclidean(points_m: FloatArray) -> FloatArray:
    diff = points_m[:, None, :] - points_m[None, :, :]
    return np.asarray(np.hypot(diff[..., 0], diff[..., 1]))


def free_points(zones: Sequence[Polygon], n: int, seed: int) -> FloatArray:
    """n seeded points around the zones, none inside one."""
    rng = np.random.default_rng(seed)
    minx, miny, maxx, maxy = shapely.union_all(zones).buffer(120).bounds
    pts = rng.uniform((minx, miny), (maxx, maxy), size=(8 * n, 2))
    inside = np.zeros(len(pts), dtype=bool)
    for zone in zones:
        inside |= shapely.contains_xy(zone, pts[:, 0], pts[:, 1])
    return np.asarray(pts[~inside][:n])


def test_without_zones_distances_are_plain_euclidean() -> None:
    pts = np.random.default_rng(0).uniform(-500, 500, size=(40, 2))
    space = FlyableSpace([])
    np.testing.assert_array_equal(space.distances(pts), euclidean(pts))
    assert space.path(pts[0], pts[1]).shape == (2, 2)


def test_square_between_two_points_forces_a_clear_detour_as_long_as_the_distance() -> None:
    a, b = np.array([-200.0, 10.0]), np.array([200.0, -5.0])
    space = FlyableSpace([SQUARE], clearance_m=10.0)
    d = space.distances(np.vstack([a, b]))
    path = space.path(a, b)
    assert not space.leg_is_clear(a, b)
    assert d[0, 1] > np.hypot(*(b - a)) + 1.0
    assert path.shape[0] > 2
    np.testing.assert_array_equal(path[0], a)
    np.testing.assert_array_equal(path[-1], b)
    assert_polyline_clear(path, [SQUARE])
    assert polyline_length(path) == pytest.approx(d[0, 1], abs=1e-6)
    # the mitred corners keep the clearance: every waypoint is >= 10 m from the square
    assert min(SQUARE.distance(Point(p)) for p in path[1:-1]) >= 10.0 - 1e-9


def test_touching_a_vertex_or_running_along_an_edge_is_not_blocking() -> None:
    space = FlyableSpace([SQUARE])
    assert space.leg_is_clear(np.array([-100.0, -50.0]), np.array([100.0, -50.0]))  # edge
    assert space.leg_is_clear(np.array([0.0, -100.0]), np.array([100.0, 0.0]))  # corner
    assert not space.leg_is_clear(np.array([-100.0, -100.0]), np.array([100.0, 100.0]))
    assert not space.leg_is_clear(np.array([-100.0, 0.0]), np.array([0.0, 0.0]))  # ends inside


def test_clear_leg_is_a_two_point_path() -> None:
    space = FlyableSpace([SQUARE])
    path = space.path(np.array([-100.0, 80.0]), np.array([100.0, 80.0]))
    assert path.shape == (2, 2)


def test_no_detour_waypoint_lies_inside_a_raw_zone() -> None:
    zones = SCENES["several"]
    space = FlyableSpace(zones, clearance_m=15.0)
    assert space.nodes_m.shape[0] > 0
    for p in space.nodes_m:
        assert not any(zone.contains(Point(p)) for zone in zones)


@pytest.mark.parametrize("scene", sorted(SCENES))
def test_every_pair_path_is_clear_and_as_long_as_its_distance(scene: str) -> None:
    zones = SCENES[scene]
    pts = free_points(zones, 30, seed=7)
    space = FlyableSpace(zones, clearance_m=10.0)
    d = space.distances(pts)
    e = euclidean(pts)
    np.testing.assert_array_equal(d, d.T)
    np.testing.assert_array_equal(np.diag(d), 0.0)
    assert np.all(d >= e - 1e-9)
    detours = 0
    for i in range(len(pts)):
        for j in range(i + 1, len(pts)):
            path = space.path(pts[i], pts[j])
            assert_polyline_clear(path, zones)
            assert polyline_length(path) == pytest.approx(d[i, j], abs=1e-6)
            detours += path.shape[0] > 2
    assert detours > 0  # the scene does force some detours


def test_point_inside_the_clearance_band_connects_to_what_it_sees() -> None:
    near = np.array([-55.0, 0.0])  # 5 m from the square, inside its 10 m buffer
    far = np.array([200.0, 0.0])
    space = FlyableSpace([SQUARE], clearance_m=10.0)
    d = space.distances(np.vstack([near, far]))
    path = space.path(near, far)
    assert_polyline_clear(path, [SQUARE])
    assert polyline_length(path) == pytest.approx(d[0, 1], abs=1e-6)


@pytest.mark.parametrize("scene", sorted(SCENES))
def test_without_clearance_distances_obey_the_triangle_inequality(scene: str) -> None:
    # With clearance 0 the graph is the zones' exact visibility graph, so the distances are
    # the free space's shortest-path metric. With a clearance a direct leg may graze a zone
    # inside its band while detours keep the band, so the inequality only holds roughly.
    zones = SCENES[scene]
    d = FlyableSpace(zones, clearance_m=0.0).distances(free_points(zones, 40, seed=3))
    slack = d[:, :, None] + d[None, :, :] - d[:, None, :]  # d(i,j) + d(j,k) - d(i,k)
    assert slack.min() >= -1e-6


def test_route_is_closed_visits_points_in_order_and_never_crosses_a_zone() -> None:
    zones = SCENES["several"]
    pts = free_points(zones, 25, seed=11)
    order = list(np.random.default_rng(5).permutation(len(pts)))
    space = FlyableSpace(zones, clearance_m=10.0)
    line, index = space.route(pts, order)
    assert line.shape == (index.shape[0], 2)
    np.testing.assert_array_equal(line[0], pts[order[0]])
    np.testing.assert_array_equal(line[-1], pts[order[0]])
    visited = index[index >= 0]
    assert visited.tolist() == [*order, order[0]]
    np.testing.assert_array_equal(line[index >= 0], pts[visited])
    assert np.any(index == -1)
    assert_polyline_clear(line, zones)
    d = space.distances(pts)
    tour_m = sum(d[a, b] for a, b in zip(order, [*order[1:], order[0]], strict=True))
    assert polyline_length(line) == pytest.approx(tour_m, abs=1e-6)


def test_check_points_names_the_point_inside_a_zone() -> None:
    space = FlyableSpace([box(0, 0, 10, 10), SQUARE])
    pts = np.array([[200.0, 0.0], [12.5, -7.25]])
    with pytest.raises(ValueError, match=r"poi-7 at \(12\.5, -7\.2\) m .*no-fly zone 1"):
        space.check_points(pts, ["base", "poi-7"])
    space.check_points(np.array([[50.0, 0.0], [200.0, 0.0]]), ["on-edge", "far"])


def test_point_enclosed_by_a_ring_of_zones_has_no_flyable_path() -> None:
    ring = [box(0, 0, 100, 10), box(0, 90, 100, 100), box(0, 0, 10, 100), box(90, 0, 100, 100)]
    pts = np.array([[300.0, 300.0], [50.0, 50.0]])
    space = FlyableSpace(ring, clearance_m=5.0)
    with pytest.raises(ValueError, match=r"poi-1 at \(50\.0, 50\.0\) m has no flyable path"):
        space.distances(pts, names=["base", "poi-1"])
    with pytest.raises(ValueError, match=r"point 1 at \(50\.0, 50\.0\) m"):
        space.distances(pts)
    with pytest.raises(ValueError, match="no flyable path"):
        space.path(pts[0], pts[1])

"""Meshing invariants: exact clipped cells, PoIs inside the region, convergence, seeds."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon, box

from uavcov.common.planning.lloyd import hex_lattice_points_in, mesh, random_points_in
from uavcov.common.planning.voronoi import Domain, PriorityZone, clipped_voronoi

L_SHAPE = Polygon([(0, 0), (2000, 0), (2000, 1000), (1000, 1000), (1000, 1900), (0, 1900)])
# A non-convex region with a hole and a no-fly zone bitten out of its edge.
HOLED = Polygon(
    [(0, 0), (1500, 0), (1500, 600), (700, 600), (700, 1200), (0, 1200)],
    holes=[[(200, 200), (450, 200), (450, 420), (200, 420)]],
).difference(box(1300, -50, 1600, 250))


def test_cells_tile_the_region_exactly() -> None:
    domain = Domain(HOLED)
    z = random_points_in(domain, 60, np.random.default_rng(3))
    mom = clipped_voronoi(z, domain, with_cells=True)
    assert mom.cells is not None
    assert mom.mass.sum() == pytest.approx(HOLED.area, rel=1e-9)
    union = shapely.union_all(mom.cells)
    assert union.symmetric_difference(HOLED).area < 1e-6 * HOLED.area
    # Cell moments agree with shapely's own area and centroid of each clipped cell.
    assert np.allclose(mom.mass, shapely.area(mom.cells), rtol=1e-9)
    assert np.allclose(mom.centroid, shapely.get_coordinates(shapely.centroid(mom.cells)),
                       atol=1e-6)


def test_energy_of_a_single_square_cell_is_the_polar_moment() -> None:
    domain = Domain(box(0, 0, 10, 10))
    # Three far generators leave the first one's cell as the square's left half-ish;
    # use one generator: its cell is the whole square, energy about the centre = a^4/6.
    mom = clipped_voronoi(np.array([[5.0, 5.0]]), domain)
    assert mom.energy[0] == pytest.approx(10**4 / 6.0, rel=1e-12)
    assert mom.centroid[0] == pytest.approx([5.0, 5.0])


def test_priority_zone_weights_the_mass() -> None:
    zone = box(0, 0, 500, 500)
    domain = Domain(L_SHAPE, (PriorityZone(zone, 4.0),))
    z = random_points_in(domain, 40, np.random.default_rng(1))
    mom = clipped_voronoi(z, domain)
    assert mom.mass.sum() == pytest.approx(L_SHAPE.area + 3.0 * zone.area, rel=1e-9)


def test_priority_zone_attracts_pois() -> None:
    zone = box(0, 0, 800, 800)
    plain = mesh(Domain(L_SHAPE), 80, np.random.default_rng(5))
    dense = mesh(Domain(L_SHAPE, (PriorityZone(zone, 6.0),)), 80, np.random.default_rng(5))

    def inside(points: np.ndarray) -> int:
        return int(shapely.contains_xy(zone, points[:, 0], points[:, 1]).sum())

    assert inside(dense.pois_m) >= 1.25 * inside(plain.pois_m)


@pytest.mark.parametrize("method", ["lloyd", "lbfgs"])
def test_mesh_converges_with_every_poi_inside_the_region(method: str) -> None:
    domain = Domain(HOLED)
    result = mesh(domain, 50, np.random.default_rng(7), method=method,  # type: ignore[arg-type]
                  max_iterations=3000, tolerance_m=0.1)
    assert result.converged
    assert result.max_move_m <= 0.1
    assert result.pois_m.shape == (50, 2)
    assert shapely.contains_xy(HOLED, result.pois_m[:, 0], result.pois_m[:, 1]).all()
    assert len(np.unique(result.pois_m, axis=0)) == 50
    # A converged CVT: each PoI sits at its cell's centroid.
    mom = clipped_voronoi(result.pois_m, domain)
    assert np.max(np.hypot(*(mom.centroid - result.pois_m).T)) <= 0.1


def test_iteration_cap_is_respected() -> None:
    result = mesh(Domain(L_SHAPE), 60, np.random.default_rng(0), method="lloyd",
                  max_iterations=12)
    assert result.iterations == 12
    assert not result.converged


def test_energy_decreases_under_lloyd() -> None:
    result = mesh(Domain(L_SHAPE), 40, np.random.default_rng(2), method="lloyd",
                  max_iterations=60)
    assert np.all(np.diff(result.energy_history) <= 1e-6 * result.energy_history[0])


def test_quasi_newton_reaches_lower_or_equal_energy_than_its_lattice_start() -> None:
    domain = Domain(L_SHAPE)
    start = hex_lattice_points_in(domain, 120, np.random.default_rng(4), aligned=True)
    start_energy = float(clipped_voronoi(start, domain).energy.sum())
    result = mesh(domain, 120, np.random.default_rng(4), initial_m=start)
    assert result.converged
    assert result.energy <= start_energy


def test_same_seed_gives_the_same_pois_bit_for_bit() -> None:
    a = mesh(Domain(HOLED), 45, np.random.default_rng(11))
    b = mesh(Domain(HOLED), 45, np.random.default_rng(11))
    c = mesh(Domain(HOLED), 45, np.random.default_rng(12))
    assert np.array_equal(a.pois_m, b.pois_m)
    assert not np.array_equal(a.pois_m, c.pois_m)


def test_centroid_outside_a_non_convex_region_is_brought_back_in() -> None:
    # A thin U: the centroid of a cell spanning both arms lies in the gap.
    u_shape = Polygon([(0, 0), (300, 0), (300, 300), (200, 300), (200, 40), (100, 40),
                       (100, 300), (0, 300)])
    domain = Domain(u_shape)
    result = mesh(domain, 2, np.random.default_rng(0), method="lloyd", max_iterations=50,
                  initial_m=np.array([[150.0, 20.0], [250.0, 250.0]]))
    assert shapely.contains_xy(u_shape, result.pois_m[:, 0], result.pois_m[:, 1]).all()


def test_hex_lattice_start_has_exactly_n_distinct_points_inside() -> None:
    domain = Domain(HOLED)
    for n in (7, 64, 333):
        pts = hex_lattice_points_in(domain, n, np.random.default_rng(n))
        assert pts.shape == (n, 2)
        assert len(np.unique(pts, axis=0)) == n
        assert domain.contains(pts).all()


def test_project_inside_moves_outside_points_to_the_region() -> None:
    domain = Domain(L_SHAPE)
    outside = np.array([[1500.0, 1500.0], [-10.0, 500.0]])
    fallback = np.array([[500.0, 500.0], [500.0, 500.0]])
    moved = domain.project_inside(outside, fallback)
    assert domain.contains(moved).all()
    # (1500, 1500) sits in the L's notch: its nearest region points lie on the notch edges.
    nearest = min(math.dist(moved[0], (1000.0, 1500.0)), math.dist(moved[0], (1500.0, 1000.0)))
    assert nearest < 1.0

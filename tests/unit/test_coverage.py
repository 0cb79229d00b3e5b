"""Full coverage in auto mode: every point of the region is seen, with few PoIs."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon, box

from uavcov.common.footprint import parse_footprint, union_coverage
from uavcov.common.planning.coverage import cover_region, minimax_refine, worst_cover_ratio
from uavcov.common.planning.lloyd import mesh
from uavcov.common.planning.voronoi import Domain

REGION = Polygon([(0, 0), (1400, 0), (1400, 700), (700, 700), (700, 1300), (0, 1300)]).difference(
    box(300, 300, 420, 420)
)


@pytest.mark.parametrize("spec", ["circle:120", "square:180", "rect:240x150"])
def test_auto_count_covers_the_whole_region(spec: str) -> None:
    footprint = parse_footprint(spec)
    domain = Domain(REGION)
    found = cover_region(domain, footprint, np.random.default_rng(0))
    n = found.pois_m.shape[0]
    assert found.cover_ratio <= 1.0
    assert n >= found.lower_bound
    covered, overlap = union_coverage(REGION, footprint.polygons_at(found.pois_m))
    assert covered >= 1.0 - 1e-9
    assert overlap > 0.0
    assert shapely.contains_xy(REGION, found.pois_m[:, 0], found.pois_m[:, 1]).all()


def test_auto_count_stays_close_to_the_hexagonal_bound_for_circles() -> None:
    found = cover_region(Domain(REGION), parse_footprint("circle:100"), np.random.default_rng(1))
    assert found.pois_m.shape[0] <= 1.4 * found.lower_bound


def test_minimax_refinement_shrinks_the_worst_cell() -> None:
    domain = Domain(REGION)
    footprint = parse_footprint("circle:100")
    cvt = mesh(domain, 60, np.random.default_rng(2))
    before, _ = worst_cover_ratio(cvt.pois_m, domain, footprint)
    refined, after, _ = minimax_refine(cvt.pois_m, domain, footprint)
    assert after < before
    assert worst_cover_ratio(refined, domain, footprint)[0] == pytest.approx(after)


def test_a_fixed_count_too_small_reports_partial_coverage() -> None:
    footprint = parse_footprint("circle:60")
    cvt = mesh(Domain(REGION), 20, np.random.default_rng(0))
    covered, _ = union_coverage(REGION, footprint.polygons_at(cvt.pois_m))
    assert 0.0 < covered < 0.9

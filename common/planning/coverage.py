"""Full coverage: how many PoIs, and where, so that the footprints cover the whole region.

A CVT minimises the mean squared distance to the PoIs, not the worst cell, so after
meshing a few *minimax* steps move each generator toward its cell's Chebyshev centre
for the footprint's own metric (the centre of the cell's minimum enclosing circle for a
circular footprint, the centre of its bounding box for a square or rectangle). Coverage
is then exact: a cell lies inside the convex footprint centred on its PoI iff all its
vertices do, and every point of the region belongs to some cell.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray

from ..footprint import Footprint
from .lloyd import MeshMethod, MeshResult, mesh
from .progress import ProgressFn
from .voronoi import Domain, clipped_voronoi

__all__ = ["CoverageSearch", "cover_region", "minimax_refine", "worst_cover_ratio"]

FloatArray = NDArray[np.float64]


def worst_cover_ratio(
    generators_m: FloatArray, domain: Domain, footprint: Footprint
) -> tuple[float, NDArray[np.object_]]:
    """Largest cell size relative to the footprint (<= 1 means full coverage), and cells.

    The ratio is ``max_i (1 - slack_i)`` from :meth:`Footprint.cover_slack`.
    """
    mom = clipped_voronoi(generators_m, domain, with_cells=True)
    assert mom.cells is not None
    slack = footprint.cover_slack(mom.max_vertex_distance, mom.max_vertex_offset)
    return float(np.max(1.0 - slack)), mom.cells


def _chebyshev_centres(cells: NDArray[np.object_], footprint: Footprint) -> FloatArray:
    """Per cell, the point minimising the largest footprint-metric distance to it (n, 2)."""
    if footprint.shape == "circle":
        return np.asarray(shapely.get_coordinates(shapely.centroid(
            shapely.minimum_bounding_circle(cells))), dtype=float)
    b = shapely.bounds(cells)
    return np.column_stack([(b[:, 0] + b[:, 2]) / 2.0, (b[:, 1] + b[:, 3]) / 2.0])


def minimax_refine(
    generators_m: FloatArray,
    domain: Domain,
    footprint: Footprint,
    *,
    steps: int = 60,
    step_fraction: float = 0.5,
) -> tuple[FloatArray, float, int]:
    """Move generators toward their cells' Chebyshev centres to shrink the worst cell.

    Returns the best generators seen (n, 2), their worst cover ratio, and the Voronoi
    evaluations used. Stops early once the ratio stops improving for 15 steps.
    """
    z = generators_m.copy()
    best_z, best_ratio = z, math.inf
    stall = 0
    evaluations = 0
    for _ in range(steps):
        ratio, cells = worst_cover_ratio(z, domain, footprint)
        evaluations += 1
        if ratio < best_ratio - 1e-6:
            best_z, best_ratio, stall = z, ratio, 0
        else:
            stall += 1
            if stall >= 15:
                break
        target = _chebyshev_centres(cells, footprint)
        moved = z + step_fraction * (target - z)
        z = domain.project_inside(moved, z)
    return best_z, best_ratio, evaluations


@dataclass(frozen=True)
class CoverageSearch:
    """Outcome of :func:`cover_region`.

    pois_m: (n, 2) the covering PoIs; mesh: the CVT they were refined from;
    cover_ratio: worst cell size / footprint (<= 1: covered); lower_bound: the
    hexagonal bound; tried: (count, ratio) per candidate count, in order.
    """

    pois_m: FloatArray
    mesh: MeshResult
    cover_ratio: float
    lower_bound: int
    tried: tuple[tuple[int, float], ...]
    evaluations: int


def cover_region(
    domain: Domain,
    footprint: Footprint,
    rng: np.random.Generator,
    *,
    method: MeshMethod = "lbfgs",
    max_iterations: int = 1000,
    tolerance_m: float = 0.1,
    max_pois: int = 20_000,
    min_pois: int = 1,
    minimax_steps: int = 60,
    progress: ProgressFn | None = None,
) -> CoverageSearch:
    """Find close to the fewest PoIs whose footprints cover ``domain`` completely.

    Searches the count from the hexagonal lower bound upward (then bisects), meshing each
    candidate (CVT) and refining it with minimax steps. Each candidate gets its own
    generator spawned from ``rng``, so the outcome depends only on the seed.
    ``minimax_steps = 0`` keeps the plain CVT (the reference the benchmark compares with).
    ``progress`` is given to every :func:`~.lloyd.mesh` run (one per PoI count tried).
    Raises ValueError when even ``max_pois`` PoIs do not cover the region.
    """
    bound = footprint.lower_bound_pois(domain.area_m2)
    if bound > max_pois:
        raise ValueError(
            f"covering {domain.area_m2 / 1e6:.3f} km^2 with footprint {footprint.spec()} needs"
            f" at least {bound} PoIs, more than the limit of {max_pois}"
        )
    seeds = rng.spawn(64)
    tried: list[tuple[int, float]] = []
    results: dict[int, tuple[FloatArray, MeshResult, float]] = {}
    evaluations = 0

    def attempt(n: int) -> float:
        nonlocal evaluations
        sub = seeds[len(tried) % len(seeds)]
        m = mesh(domain, n, sub, method=method, max_iterations=max_iterations,
                 tolerance_m=tolerance_m, progress=progress)
        if minimax_steps > 0:
            z, ratio, used = minimax_refine(m.pois_m, domain, footprint, steps=minimax_steps)
        else:
            z, used = m.pois_m, 1
            ratio = worst_cover_ratio(z, domain, footprint)[0]
        evaluations += m.iterations + used
        tried.append((n, ratio))
        results[n] = (z, m, ratio)
        return ratio

    good: int | None = None
    bad = max(min_pois, bound) - 1  # fewer PoIs than the bound can never cover
    n = max(min_pois, math.ceil(bound * 1.12))
    while good is None:
        if n > max_pois:
            raise ValueError(
                f"{max_pois} PoIs do not cover the region with footprint {footprint.spec()}"
            )
        ratio = attempt(n)
        if ratio <= 1.0:
            good = n
        else:
            bad = n
            n = min(max_pois + 1, max(n + 1, math.ceil(n * ratio * ratio * 1.02)))
    # Bisect between the largest failing and the smallest covering count.
    while good - bad > max(1, good // 100):
        mid = (good + bad) // 2
        if attempt(mid) <= 1.0:
            good = mid
        else:
            bad = mid
    z, m, ratio = results[good]
    return CoverageSearch(pois_m=z, mesh=m, cover_ratio=ratio, lower_bound=bound,
                          tried=tuple(tried), evaluations=evaluations)

"""Exact Voronoi cells of generators, clipped to a polygonal domain, with their moments.

This is the kernel that every Lloyd / quasi-Newton step of the mesher calls, so it is
written for speed: cells lying well inside the domain are integrated directly from their
Voronoi vertices with numpy; only cells near the domain boundary (or a priority zone's
boundary) are clipped with shapely. All coordinates are local ENU metres.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely
from numpy.typing import NDArray
from scipy.spatial import Delaunay
from shapely.geometry.base import BaseGeometry

__all__ = ["CellMoments", "Domain", "PriorityZone", "clipped_voronoi", "polygon_moments"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class PriorityZone:
    """A polygon where the density sigma is ``weight`` instead of 1 (paper's sigma)."""

    polygon: BaseGeometry
    weight: float


class Domain:
    """The region to mesh (area minus no-fly zones) prepared for repeated cell clipping.

    ``region`` is a shapely Polygon or MultiPolygon in ENU metres; ``zones`` give a
    piecewise-constant density: 1 outside every zone, ``1 + sum(weight - 1)`` inside.
    """

    def __init__(self, region: BaseGeometry, zones: tuple[PriorityZone, ...] = ()) -> None:
        if region.is_empty or region.area <= 0.0:
            raise ValueError("domain region is empty")
        self.region = region
        self.zones = zones
        self.boundary = region.boundary
        shapely.prepare(self.region)
        shapely.prepare(self.boundary)
        self._zone_boundaries = [z.polygon.boundary for z in zones]
        for zb in self._zone_boundaries:
            shapely.prepare(zb)
        for z in zones:
            shapely.prepare(z.polygon)
        minx, miny, maxx, maxy = region.bounds
        centre = np.array([(minx + maxx) / 2.0, (miny + maxy) / 2.0])
        span = max(maxx - minx, maxy - miny)
        self.span_m = float(span)
        # Four far-away sentinels make every real generator's Voronoi cell bounded.
        far = 20.0 * span
        corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float)
        self._sentinels: FloatArray = centre + far * corners

    @property
    def area_m2(self) -> float:
        """Area of the region in square metres."""
        return float(self.region.area)

    def contains(self, points_m: FloatArray) -> NDArray[np.bool_]:
        """Whether each point of ``points_m`` (n, 2) lies inside the region (boundary included)."""
        return np.asarray(
            shapely.intersects_xy(self.region, points_m[:, 0], points_m[:, 1]), dtype=bool
        )

    def project_inside(self, points_m: FloatArray, fallback_m: FloatArray) -> FloatArray:
        """Bring points lying outside the region back in.

        A point outside moves to its nearest boundary point, nudged 1 mm inwards; if even
        that is not inside (a needle of the region), it takes ``fallback_m`` (n, 2), a
        known inside position. Returns a new (n, 2) array.
        """
        out = points_m.copy()
        outside = ~self.contains(points_m)
        if not outside.any():
            return out
        idx = np.flatnonzero(outside)
        pts = shapely.points(points_m[idx])
        boundary: Any = self.boundary
        s = shapely.line_locate_point(boundary, pts)
        nearest = shapely.get_coordinates(shapely.line_interpolate_point(boundary, s))
        direction = nearest - points_m[idx]
        norm = np.linalg.norm(direction, axis=1, keepdims=True)
        norm[norm == 0.0] = 1.0
        nudged = nearest + 1e-3 * direction / norm
        ok = self.contains(nudged)
        nudged[~ok] = fallback_m[idx][~ok]
        out[idx] = nudged
        return out

    def sentinels(self) -> FloatArray:
        """(4, 2) far points appended to the generators before calling Qhull."""
        return self._sentinels

    def zone_boundaries(self) -> list[BaseGeometry]:
        """Prepared boundaries of the priority zones, in zone order."""
        return self._zone_boundaries


@dataclass(frozen=True)
class CellMoments:
    """Integrals over each generator's clipped Voronoi cell.

    mass: (n,) integral of sigma (m^2 when sigma = 1); centroid: (n, 2) sigma-weighted
    centroid in metres (the generator itself for an empty cell); energy: (n,) integral of
    sigma * |x - z_i|^2 (m^4); max_vertex_offset: (n, 2) per cell, the largest |dx| and
    |dy| of its vertices from the generator; max_vertex_distance: (n,) the largest vertex
    distance from the generator (m). ``cells`` holds the shapely polygons when requested.
    """

    mass: FloatArray
    centroid: FloatArray
    energy: FloatArray
    max_vertex_distance: FloatArray
    max_vertex_offset: FloatArray
    cells: NDArray[np.object_] | None


def polygon_moments(
    coords: FloatArray, ring_of_vertex: NDArray[np.intp], owner_of_ring: NDArray[np.intp], n: int
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Area, first and second moments of oriented polygon rings, summed per owner.

    coords: (k, 2) ring vertices relative to the owner's generator, each ring closed
    (last vertex repeats the first), exteriors counter-clockwise and holes clockwise;
    ring_of_vertex: (k,) ring index of each vertex; owner_of_ring: (r,) owner of each
    ring in [0, n). Returns area (n,), first moment (n, 2) and polar second moment (n,).
    """
    x0, y0 = coords[:-1, 0], coords[:-1, 1]
    x1, y1 = coords[1:, 0], coords[1:, 1]
    same_ring = ring_of_vertex[:-1] == ring_of_vertex[1:]
    cross = np.where(same_ring, x0 * y1 - x1 * y0, 0.0)
    owner = owner_of_ring[ring_of_vertex[:-1]]
    area = np.bincount(owner, weights=cross, minlength=n) / 2.0
    first = np.empty((n, 2))
    first[:, 0] = np.bincount(owner, weights=(x0 + x1) * cross, minlength=n) / 6.0
    first[:, 1] = np.bincount(owner, weights=(y0 + y1) * cross, minlength=n) / 6.0
    second_terms = (x0 * x0 + x0 * x1 + x1 * x1 + y0 * y0 + y0 * y1 + y1 * y1) * cross
    second = np.bincount(owner, weights=second_terms, minlength=n) / 12.0
    return area, first, second


def _geometry_moments(
    geoms: NDArray[np.object_], owners: NDArray[np.intp], origins_m: FloatArray, n: int
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """Moments (area, first, second) of arbitrary areal geometries about per-owner origins.

    Also returns per owner the largest vertex distance (n,) and largest |dx|, |dy| (n, 2).
    """
    parts, part_idx = shapely.get_parts(geoms, return_index=True)
    is_poly = shapely.get_type_id(parts) == shapely.GeometryType.POLYGON
    parts, part_owner = parts[is_poly], owners[part_idx[is_poly]]
    parts = shapely.orient_polygons(parts, exterior_cw=False)
    rings, ring_part = shapely.get_rings(parts, return_index=True)
    ring_owner = part_owner[ring_part]
    coords, ring_of_vertex = shapely.get_coordinates(rings, return_index=True)
    coords = coords - origins_m[ring_owner[ring_of_vertex]]
    area, first, second = polygon_moments(coords, ring_of_vertex, ring_owner, n)
    dist = np.full(n, 0.0)
    offset = np.zeros((n, 2))
    vertex_owner = ring_owner[ring_of_vertex]
    np.maximum.at(dist, vertex_owner, np.hypot(coords[:, 0], coords[:, 1]))
    np.maximum.at(offset[:, 0], vertex_owner, np.abs(coords[:, 0]))
    np.maximum.at(offset[:, 1], vertex_owner, np.abs(coords[:, 1]))
    return area, first, second, dist, offset


def _voronoi_rings(
    generators_m: FloatArray, sentinels_m: FloatArray
) -> tuple[FloatArray, NDArray[np.intp], FloatArray]:
    """Voronoi cell rings of the generators, from the dual Delaunay triangulation.

    Each triangle's circumcentre is a Voronoi vertex of its three corners' cells; sorting
    the (cell, vertex) pairs by angle around the generator gives counter-clockwise rings.
    Returns ring vertices (k, 2) in metres, the cell of each (k,) sorted ascending, and
    the vertices relative to their generator (k, 2).
    """
    n = generators_m.shape[0]
    pts = np.vstack([generators_m, sentinels_m])
    tri = Delaunay(pts, qhull_options="Qbb Qc Qz")
    simplices = tri.simplices
    a = pts[simplices[:, 0]]
    b = pts[simplices[:, 1]] - a
    c = pts[simplices[:, 2]] - a
    d = 2.0 * (b[:, 0] * c[:, 1] - b[:, 1] * c[:, 0])
    b2 = (b * b).sum(axis=1)
    c2 = (c * c).sum(axis=1)
    centre = a + np.column_stack(
        [(c[:, 1] * b2 - b[:, 1] * c2) / d, (b[:, 0] * c2 - c[:, 0] * b2) / d]
    )
    owner = simplices.ravel()
    tri_index = np.repeat(np.arange(simplices.shape[0]), 3)
    real = owner < n
    owner, tri_index = owner[real], tri_index[real]
    vertices = centre[tri_index]
    rel = vertices - generators_m[owner]
    order = np.lexsort((np.arctan2(rel[:, 1], rel[:, 0]), owner))
    return vertices[order], owner[order], rel[order]


def clipped_voronoi(
    generators_m: FloatArray, domain: Domain, *, with_cells: bool = False
) -> CellMoments:
    """Voronoi cells of ``generators_m`` (n, 2) clipped exactly to ``domain``, with moments.

    Generators must be distinct. A generator outside the region gets whatever part of the
    region is nearest to it (possibly nothing: mass 0, centroid = generator).
    """
    n = generators_m.shape[0]
    vertices, cell_of, rel = _voronoi_rings(generators_m, domain.sentinels())
    lengths = np.bincount(cell_of, minlength=n)
    if np.any(lengths < 3):
        raise ValueError("generators must be distinct: a Voronoi cell is degenerate")
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])

    radius = np.maximum.reduceat(np.hypot(rel[:, 0], rel[:, 1]), starts)
    pts = shapely.points(generators_m)
    clear = shapely.distance(domain.boundary, pts)
    interior = (clear > radius) & domain.contains(generators_m)
    for zone_boundary in domain.zone_boundaries():
        interior &= shapely.distance(zone_boundary, pts) > radius

    mass = np.zeros(n)
    first = np.zeros((n, 2))
    second = np.zeros(n)
    max_dist = np.zeros(n)
    max_off = np.zeros((n, 2))
    cells: NDArray[np.object_] | None = np.empty(n, dtype=object) if with_cells else None

    # Interior cells: close each ring by appending its first vertex, then integrate.
    inside_idx = np.flatnonzero(interior)
    if inside_idx.size:
        sel = interior[cell_of]
        ring_rel = rel[sel]
        ring_cell = cell_of[sel]
        ring_start = np.flatnonzero(np.r_[True, ring_cell[1:] != ring_cell[:-1]])
        ring_end = np.r_[ring_start[1:], ring_rel.shape[0]]
        closed = np.insert(ring_rel, ring_end, ring_rel[ring_start], axis=0)
        closed_owner = np.insert(ring_cell, ring_end, ring_cell[ring_start])
        owners_ring = np.unique(closed_owner)
        ring_index = np.searchsorted(owners_ring, closed_owner)
        a, f, s = polygon_moments(closed, ring_index, owners_ring, n)
        mass += a
        first += f
        second += s
        max_dist[inside_idx] = radius[inside_idx]
        np.maximum.at(max_off[:, 0], ring_cell, np.abs(ring_rel[:, 0]))
        np.maximum.at(max_off[:, 1], ring_cell, np.abs(ring_rel[:, 1]))

    raw_cells: NDArray[np.object_] | None = None
    edge_idx = np.flatnonzero(~interior)
    if edge_idx.size or with_cells:
        raw_cells = np.asarray(shapely.polygons(shapely.linearrings(vertices, indices=cell_of)))
    if edge_idx.size and raw_cells is not None:
        edge_cells = raw_cells[edge_idx]
        # Nearly co-circular generators give circumcentres a rounding error apart, which
        # can cross into a microscopic bow-tie; repair those before the overlay.
        broken = ~shapely.is_valid(edge_cells)
        if broken.any():
            edge_cells = edge_cells.copy()
            edge_cells[broken] = shapely.make_valid(edge_cells[broken])
        clipped: NDArray[np.object_] = np.asarray(shapely.intersection(edge_cells, domain.region))
        a, f, s, d, o = _geometry_moments(clipped, edge_idx, generators_m, n)
        mass += a
        first += f
        second += s
        max_dist = np.maximum(max_dist, d)
        max_off = np.maximum(max_off, o)
        if cells is not None:
            cells[edge_idx] = clipped
    if cells is not None and raw_cells is not None:
        cells[inside_idx] = raw_cells[inside_idx]

    # Priority zones: a cell clear of every zone boundary lies wholly inside or outside each
    # zone, so its moments scale by the density there; a cell crossing a zone boundary adds
    # (weight - 1) times the moments of its part inside the zone.
    if domain.zones:
        scale = np.ones(n)
        for zone in domain.zones:
            in_zone = interior & shapely.intersects_xy(
                zone.polygon, generators_m[:, 0], generators_m[:, 1]
            )
            scale[in_zone] += zone.weight - 1.0
        mass *= scale
        first *= scale[:, None]
        second *= scale
        if edge_idx.size:
            for zone in domain.zones:
                hit = shapely.intersects(clipped, zone.polygon)
                if not hit.any():
                    continue
                part = shapely.intersection(clipped[hit], zone.polygon)
                a, f, s, _, _ = _geometry_moments(part, edge_idx[hit], generators_m, n)
                mass += (zone.weight - 1.0) * a
                first += (zone.weight - 1.0) * f
                second += (zone.weight - 1.0) * s

    safe = np.where(mass > 0.0, mass, 1.0)
    centroid = generators_m + np.where(mass[:, None] > 0.0, first / safe[:, None], 0.0)
    return CellMoments(
        mass=mass,
        centroid=centroid,
        energy=second,
        max_vertex_distance=max_dist,
        max_vertex_offset=max_off,
        cells=cells,
    )


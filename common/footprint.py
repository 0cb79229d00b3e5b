"""Sensor footprints (circle, square, rectangle) and the coverage tests they imply.

A footprint is the ground patch the sensor sees from a PoI, centred on it, in metres.
Rectangles are axis-aligned with the ENU frame: ``length_m`` along east (x), ``width_m``
along north (y).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry.base import BaseGeometry

__all__ = [
    "CIRCLE_SEGMENTS",
    "Footprint",
    "format_coverage",
    "parse_footprint",
    "union_coverage",
]

FootprintShape = Literal["circle", "square", "rect"]

#: Circles become regular polygons with this many sides when shapely measures coverage.
#: Coverage tests use the polygon's inradius so that the shapely figures never disagree.
CIRCLE_SEGMENTS = 128


@dataclass(frozen=True)
class Footprint:
    """A sensor footprint. Circle: ``length_m = width_m = radius_m * 2``."""

    shape: FootprintShape
    length_m: float
    width_m: float

    @property
    def radius_m(self) -> float:
        """Circle radius (m); for square/rect, half the diagonal."""
        if self.shape == "circle":
            return self.length_m / 2.0
        return math.hypot(self.length_m, self.width_m) / 2.0

    @property
    def area_m2(self) -> float:
        """Ground area seen from one PoI (m^2)."""
        if self.shape == "circle":
            return math.pi * self.radius_m**2
        return self.length_m * self.width_m

    @property
    def tile_area_m2(self) -> float:
        """Area of the largest hexagon that fits in the footprint (m^2).

        For a circle, the regular inscribed hexagon (3 sqrt(3) / 2 R^2); a square or a
        rectangle is itself the limit of the hexagons it contains, so its own area.
        """
        if self.shape == "circle":
            return 1.5 * math.sqrt(3.0) * self.radius_m**2
        return self.length_m * self.width_m

    def lower_bound_pois(self, region_area_m2: float) -> int:
        """Geometric lower bound on the PoIs that can cover an area: ceil(area / tile)."""
        return max(1, math.ceil(region_area_m2 / self.tile_area_m2))

    def covers(self, max_vertex_distance_m: NDArray[np.float64],
               max_vertex_offset_m: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Whether the footprint centred on each generator contains its whole cell.

        Exact for polygon cells: a polygon lies in a convex footprint iff all its vertices
        do. Takes the per-cell largest vertex distance (n,) and largest |dx|, |dy| (n, 2).
        """
        slack = self.cover_slack(max_vertex_distance_m, max_vertex_offset_m)
        return np.asarray(slack >= 0.0, dtype=bool)

    def cover_slack(self, max_vertex_distance_m: NDArray[np.float64],
                    max_vertex_offset_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """Per cell, how far (as a fraction of the footprint size) the cell is inside it.

        ``>= 0`` means covered. For a circle, ``1 - d / r_in``; for a rectangle,
        ``1 - max(|dx| / (L/2), |dy| / (W/2))`` (shape (n,)).
        """
        if self.shape == "circle":
            r_in = self.radius_m * math.cos(math.pi / CIRCLE_SEGMENTS)
            return np.asarray(1.0 - max_vertex_distance_m / r_in, dtype=float)
        ratio = np.maximum(max_vertex_offset_m[:, 0] / (self.length_m / 2.0),
                           max_vertex_offset_m[:, 1] / (self.width_m / 2.0))
        return np.asarray(1.0 - ratio, dtype=float)

    def polygons_at(self, points_m: NDArray[np.float64]) -> NDArray[np.object_]:
        """Footprint polygons centred at ``points_m`` (n, 2), as a shapely array (n,)."""
        pts = shapely.points(points_m)
        if self.shape == "circle":
            return np.asarray(shapely.buffer(pts, self.radius_m,
                                             quad_segs=CIRCLE_SEGMENTS // 4))
        hl, hw = self.length_m / 2.0, self.width_m / 2.0
        return np.asarray(shapely.box(points_m[:, 0] - hl, points_m[:, 1] - hw,
                                      points_m[:, 0] + hl, points_m[:, 1] + hw))

    def spec(self) -> str:
        """The footprint as written on the command line: ``circle:R``, ``square:S``, ``rect:LxW``.
        """
        if self.shape == "circle":
            return f"circle:{self.radius_m:g}"
        if self.shape == "square":
            return f"square:{self.length_m:g}"
        return f"rect:{self.length_m:g}x{self.width_m:g}"


def parse_footprint(text: str) -> Footprint:
    """Parse ``circle:R``, ``square:S`` or ``rect:LxW`` (metres).

    Raises ValueError with a message naming the problem; callers wrap it in InputError.
    """
    shape, sep, size = text.strip().partition(":")
    shape = shape.lower()
    if not sep:
        raise ValueError(f"footprint {text!r} is not circle:R, square:S or rect:LxW (metres)")
    if shape not in ("circle", "square", "rect"):
        raise ValueError(f"unknown footprint shape {shape!r} in {text!r}: "
                         "use circle:R, square:S or rect:LxW (metres)")
    parts = size.lower().split("x") if shape == "rect" else [size]
    if len(parts) != (2 if shape == "rect" else 1):
        raise ValueError(f"footprint {text!r} has a malformed size {size!r}: "
                         "a rectangle is rect:LxW, e.g. rect:120x80")
    try:
        values = [float(v) for v in parts]
    except ValueError:
        raise ValueError(f"footprint {text!r} has a malformed size {size!r}") from None
    if shape == "circle":
        dims = (2 * values[0], 2 * values[0])
    elif shape == "square":
        dims = (values[0], values[0])
    else:
        dims = (values[0], values[1])
    if not all(math.isfinite(d) and 0.0 < d <= 100_000.0 for d in dims):
        raise ValueError(f"footprint {text!r}: sizes must be positive metres up to 100 km")
    return Footprint(shape=shape, length_m=dims[0], width_m=dims[1])  # type: ignore[arg-type]


def format_coverage(fraction: float) -> str:
    """A covered fraction as a percentage that never rounds a gap up to 100 %.

    ``0.9999986`` gives ``"99.99 %"``; anything within 1e-9 of 1 gives ``"100 %"``.
    """
    if fraction >= 1.0 - 1e-9:
        return "100 %"
    return f"{math.floor(fraction * 10_000) / 100:.2f} %"


def union_coverage(region: BaseGeometry, footprints: NDArray[np.object_]) -> tuple[float, float]:
    """(covered fraction, overlap fraction) of ``region`` by the footprint polygons.

    covered = area(region ∩ union) / area(region); overlap = (sum_i area(region ∩ F_i) -
    area(region ∩ union)) / area(region): the share of the region seen more than once,
    counted with multiplicity.
    """
    area = region.area
    union = shapely.union_all(footprints)
    covered = shapely.intersection(region, union).area
    seen = float(np.sum(shapely.area(shapely.intersection(footprints, region))))
    return covered / area, (seen - covered) / area

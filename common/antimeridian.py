"""Longitudes across the antimeridian (±180°), for the lon/lat edges of the system.

Planning never sees this: it runs in the ENU frame (:mod:`uavcov.common.geometry`), where
a field astride ±180° is as continuous as any other. Only lon/lat geometry needs care:

* **Writing** GeoJSON (RFC 7946 §3.1.9): a geometry that crosses the antimeridian is cut
  in two along it, each part with longitudes inside [-180, 180]. :func:`unwrap_lon`
  first makes the longitudes of a small geometry continuous around a reference (they may
  then pass ±180), :func:`split_at_antimeridian` cuts and shifts the parts back.
* **Reading** GeoJSON: the parts of such a cut geometry touch along ±180°; converted to
  ENU they are neighbours again, and :func:`merge_cut_parts` joins them into one polygon.
  A ring whose longitudes simply jump from +179.9 to -179.9 needs nothing: converted
  point by point to ENU it is the small polygon it describes, never a band round the globe.

See docs/mission-file.md ("Anywhere on Earth").
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from shapely.geometry.base import BaseGeometry

__all__ = ["geojson_line", "merge_cut_parts", "split_at_antimeridian", "touches_antimeridian",
           "unwrap_lon", "wrap_lon"]

FloatArray = NDArray[np.float64]

#: Distance (m) within which the vertices of two ENU pieces of a geometry cut at ±180° are
#: snapped together before they are joined: the two sides of the cut land a few nanometres
#: apart after the conversion.
MERGE_SNAP_M = 1e-3


def wrap_lon(lon_deg: ArrayLike) -> FloatArray:
    """Longitudes (deg) into [-180, 180]; values already inside are returned unchanged."""
    lon = np.asarray(lon_deg, dtype=float)
    return np.where(np.abs(lon) <= 180.0, lon, (lon + 180.0) % 360.0 - 180.0)


def unwrap_lon(lon_deg: ArrayLike, ref_lon_deg: float) -> FloatArray:
    """Longitudes (deg) moved by whole turns to lie within 180° of ``ref_lon_deg``: the
    vertices of a geometry smaller than half the globe become continuous (they may pass
    ±180)."""
    lon = np.asarray(lon_deg, dtype=float)
    turns = np.round((ref_lon_deg - lon) / 360.0)
    out: FloatArray = lon + 360.0 * turns  # exact where no turn is needed
    return out


def split_at_antimeridian(geom: BaseGeometry) -> BaseGeometry:
    """A lon/lat geometry with continuous longitudes (some maybe past ±180, see
    :func:`unwrap_lon`) cut along the antimeridian into parts inside [-180, 180].

    Returned unchanged when it does not cross; otherwise a Multi* of the parts (east of
    -180 first). Works for (Multi)Polygons, (Multi)LineStrings and points.
    """
    if geom.is_empty:
        return geom
    x0, _, x1, _ = geom.bounds
    if x0 >= -180.0 and x1 <= 180.0:
        return geom
    parts: list[BaseGeometry] = []
    for turn in range(int(np.floor((x0 + 180.0) / 360.0)), int(np.ceil((x1 - 180.0) / 360.0)) + 1):
        lo = -180.0 + 360.0 * turn
        strip = shapely.box(lo, -90.0, lo + 360.0, 90.0)
        piece = shapely.intersection(geom, strip)
        if piece.is_empty:
            continue
        shifted = shapely.transform(piece, _shift_by(-360.0 * turn))
        parts += [p for p in shapely.get_parts(shifted) if not p.is_empty and
                  p.geom_type == _single(geom.geom_type)]
    if not parts:
        return geom
    if len(parts) == 1:
        return parts[0]
    polygons = [p for p in parts if isinstance(p, shapely.Polygon)]
    lines = [p for p in parts if isinstance(p, shapely.LineString)]
    if polygons:
        return shapely.MultiPolygon(polygons)
    if lines:
        return shapely.MultiLineString(lines)
    return shapely.MultiPoint([p for p in parts if isinstance(p, shapely.Point)])


def _single(geom_type: str) -> str:
    return geom_type.removeprefix("Multi")


def _shift_by(dlon_deg: float) -> Callable[[FloatArray], FloatArray]:
    """A coordinate transform moving (n, 2) lon/lat by ``dlon_deg`` in longitude."""
    def shift(xy: FloatArray) -> FloatArray:
        return np.asarray(xy + np.array([dlon_deg, 0.0]), dtype=np.float64)
    return shift


def touches_antimeridian(lon_deg: ArrayLike) -> bool:
    """Whether any longitude (deg) lies on ±180: the mark of a geometry cut there."""
    lon = np.asarray(lon_deg, dtype=float)
    return bool(lon.size) and bool(np.any(np.isclose(np.abs(lon), 180.0, rtol=0.0, atol=1e-9)))


def merge_cut_parts(parts_enu: Sequence[BaseGeometry]) -> BaseGeometry:
    """ENU polygons, the pieces of one area cut at ±180°, joined into one geometry: each
    piece's vertices are snapped onto what is merged so far (within
    :data:`MERGE_SNAP_M`) before the union; pieces that do not touch stay apart."""
    merged: BaseGeometry = parts_enu[0]
    for part in parts_enu[1:]:
        merged = shapely.union(merged, shapely.snap(part, merged, MERGE_SNAP_M))
    return merged


def geojson_line(lonlat: FloatArray) -> dict[str, Any]:
    """A polyline (m >= 2, 2 or 3 columns: lon_deg, lat_deg[, alt]) as an RFC 7946
    LineString, or a MultiLineString cut at the antimeridian when it crosses it (its
    longitudes are made continuous around the first vertex's first)."""
    pts = np.array(lonlat, dtype=float)
    pts[:, 0] = unwrap_lon(pts[:, 0], float(pts[0, 0]))
    if pts[:, 0].min() >= -180.0 and pts[:, 0].max() <= 180.0:
        return {"type": "LineString", "coordinates": np.asarray(lonlat).tolist()}
    cut = split_at_antimeridian(shapely.LineString(pts))
    lines = [np.asarray(g.coords).tolist() for g in shapely.get_parts(cut)]
    if len(lines) == 1:
        return {"type": "LineString", "coordinates": lines[0]}
    return {"type": "MultiLineString", "coordinates": lines}

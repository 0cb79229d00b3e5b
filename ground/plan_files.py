"""Writing a :class:`~uavcov.ground.plan_model.Plan` out: plan.json, plan.geojson, plan.png.

The two serialisers are pure (a Plan in, a JSON-ready dict of plain Python values out);
:func:`write_plan_outputs` is the only function here that touches the file system. The
formats are documented in ``docs/plan-format.md``.

Determinism: the same Plan gives byte-identical plan.json and plan.geojson (except the
``timings_s`` member of plan.json, which records wall-clock time). Every latitude and
longitude is rounded to :data:`DEG_DECIMALS` decimals (1e-9 deg, about 0.1 mm) and every
ENU position or length in metres to :data:`M_DECIMALS` decimals (0.1 mm); nothing else is
rounded and nothing is sorted.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry.base import BaseGeometry

from uavcov.common.geometry import EnuFrame

from .plan_model import Plan

__all__ = [
    "DEG_DECIMALS",
    "GEOJSON_NAME",
    "JSON_NAME",
    "M_DECIMALS",
    "PLAN_FORMAT_VERSION",
    "PNG_NAME",
    "plan_to_geojson",
    "plan_to_json",
    "write_plan_outputs",
]

#: Version of the plan.json / plan.geojson formats (``"version"`` member of both).
PLAN_FORMAT_VERSION = 1
#: Decimals kept on latitudes and longitudes (1e-9 deg).
DEG_DECIMALS = 9
#: Decimals kept on ENU positions and lengths in metres (1e-4 m).
M_DECIMALS = 4

JSON_NAME = "plan.json"
GEOJSON_NAME = "plan.geojson"
PNG_NAME = "plan.png"

FloatArray = NDArray[np.float64]


# --------------------------------------------------------------------------- plan.json


def plan_to_json(plan: Plan) -> dict[str, Any]:
    """The plan.json document (format version 1) as plain Python values.

    Raises ValueError naming the field if any number in the plan is NaN or infinite.
    """
    mission = plan.mission
    frame = mission.frame
    n = int(plan.pois_m.shape[0])
    base_geo = frame.to_geodetic(np.asarray([mission.base_m], dtype=float))[0]
    lower_bound = int(plan.lower_bound_pois)
    history = np.asarray(plan.energy_history, dtype=float)

    doc: dict[str, Any] = {
        "version": PLAN_FORMAT_VERSION,
        "kind": "uavcov.plan",
        "mission": {
            "name": mission.name,
            "source": mission.source,
            "seed": int(mission.seed),
            "footprint": mission.footprint.spec(),
            "pois_requested": "auto" if mission.mesh.pois is None else int(mission.mesh.pois),
            "method": mission.mesh.method,
            "allocation": mission.allocation.mode,
            "reserve_fraction": float(mission.allocation.reserve_fraction),
            "origin": {
                "lat_deg": _deg(frame.origin_lat_deg),
                "lon_deg": _deg(frame.origin_lon_deg),
                "alt_m": _m(frame.origin_alt_m),
            },
            "base": {
                "x_m": _m(mission.base_m[0]),
                "y_m": _m(mission.base_m[1]),
                "lat_deg": _deg(base_geo[0]),
                "lon_deg": _deg(base_geo[1]),
            },
            "no_fly": [
                {"name": zone.name, "polygon_lonlat": _exterior_lonlat(frame, zone.polygon)}
                for zone in mission.no_fly
            ],
        },
        "pois": [
            {
                "id": i,
                "x_m": _m(plan.pois_m[i, 0]),
                "y_m": _m(plan.pois_m[i, 1]),
                "lat_deg": _deg(plan.pois_geo[i, 0]),
                "lon_deg": _deg(plan.pois_geo[i, 1]),
            }
            for i in range(n)
        ],
        "uavs": [
            {
                "id": int(share.uav.id),
                "speed_mps": float(share.uav.speed_mps),
                "endurance_s": float(share.uav.endurance_s),
                "altitude_m": _m(share.uav.altitude_m),
                "poi_ids": [int(i) for i in share.poi_ids],
                "poi_count": len(share.poi_ids),
                "centroid": {"x_m": _m(share.centroid_m[0]), "y_m": _m(share.centroid_m[1])},
                "estimated_tour_m": _m(share.estimated_tour_m),
                "estimated_flight_s": float(share.estimated_flight_s),
                "autonomy_m": _m(share.uav.autonomy_m),
            }
            for share in plan.shares
        ],
        "coverage": {
            "covered_fraction": float(plan.coverage_fraction),
            "overlap_fraction": float(plan.overlap_fraction),
            "lower_bound_pois": lower_bound,
            "pois_per_bound": n / lower_bound if lower_bound > 0 else None,
        },
        "meshing": {
            "iterations": int(plan.mesh_iterations),
            "converged": bool(plan.mesh_converged),
            "final_energy_m4": float(history[-1]) if history.size else None,
        },
        "timings_s": {str(k): float(v) for k, v in plan.timings_s.items()},
    }
    result = _plain(doc, "plan")
    assert isinstance(result, dict)
    return result


# ------------------------------------------------------------------------ plan.geojson


def plan_to_geojson(plan: Plan) -> dict[str, Any]:
    """The plan as an RFC 7946 FeatureCollection in WGS84 lon/lat.

    Features, in this order, by ``properties.role``: ``area`` (the region of interest,
    holes kept), ``no_fly`` (one per zone), ``base``, ``cell`` (one per PoI, by id),
    ``poi`` (by id), ``cluster_centroid`` (one per UAV, in plan order). Polygon exteriors
    are counter-clockwise, holes clockwise. An empty cell has ``"geometry": null``.
    """
    mission = plan.mission
    frame = mission.frame
    n = int(plan.pois_m.shape[0])
    uav_of_poi = [int(plan.shares[int(k)].uav.id) for k in plan.labels]

    # One vectorised ENU -> lon/lat pass over every areal geometry of the plan.
    k = len(mission.no_fly)
    areal = np.empty(1 + k + n, dtype=object)
    areal[0] = mission.area
    areal[1 : 1 + k] = [zone.polygon for zone in mission.no_fly]
    areal[1 + k :] = list(plan.cells)
    lonlat = _areal_to_lonlat(frame, areal)
    area_ll, zones_ll, cells_ll = lonlat[0], lonlat[1 : 1 + k], lonlat[1 + k :]

    points_m = np.vstack(
        [
            np.asarray([mission.base_m], dtype=float),
            np.asarray([s.centroid_m for s in plan.shares], dtype=float).reshape(-1, 2),
        ]
    )
    points_ll = _enu_to_lonlat(frame, points_m)
    base_ll, centroids_ll = points_ll[0], points_ll[1:]
    pois_ll = np.round(plan.pois_geo[:, [1, 0]].astype(float), DEG_DECIMALS)

    features: list[dict[str, Any]] = [
        _feature(_geometry(area_ll), {"role": "area", "name": mission.name}),
    ]
    features += [
        _feature(_geometry(geom), {"role": "no_fly", "name": zone.name})
        for zone, geom in zip(mission.no_fly, zones_ll, strict=True)
    ]
    features.append(_feature(_point(base_ll), {"role": "base"}))
    features += [
        _feature(_geometry(cells_ll[i]), {"role": "cell", "poi_id": i, "uav_id": uav_of_poi[i]})
        for i in range(n)
    ]
    features += [
        _feature(_point(pois_ll[i]), {"role": "poi", "id": i, "uav_id": uav_of_poi[i]})
        for i in range(n)
    ]
    features += [
        _feature(_point(centroids_ll[k]), {"role": "cluster_centroid", "uav_id": int(s.uav.id)})
        for k, s in enumerate(plan.shares)
    ]
    doc: dict[str, Any] = {
        "type": "FeatureCollection",
        "version": PLAN_FORMAT_VERSION,
        "kind": "uavcov.plan.geojson",
        "name": mission.name,
        "features": features,
    }
    result = _plain(doc, "geojson")
    assert isinstance(result, dict)
    return result


# ------------------------------------------------------------------------------ output


def write_plan_outputs(
    plan: Plan, out_dir: Path, *, figure: Callable[[Plan, Path], None] | None
) -> list[Path]:
    """Write plan.json, plan.geojson and (if ``figure`` is given) plan.png into ``out_dir``.

    All-or-nothing: everything is serialised and rendered into a temporary directory
    beside ``out_dir`` first (``figure(plan, path)`` must write a PNG to ``path``), then
    each file is moved in with :func:`os.replace`. If anything fails, no file of this run
    is left in ``out_dir``: files already moved are taken back and any previous
    plan.json / plan.geojson / plan.png is restored. Other files in ``out_dir`` are never
    touched; ``out_dir`` (and its parents) are created if missing. Returns the written
    paths in the order json, geojson, png.
    """
    out_dir = Path(out_dir)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", suffix=".tmp",
                                    dir=out_dir.parent))
    try:
        names = [JSON_NAME, GEOJSON_NAME]
        _write_bytes(staging / JSON_NAME, _json_bytes(plan_to_json(plan)))
        _write_bytes(staging / GEOJSON_NAME, _geojson_bytes(plan_to_geojson(plan)))
        if figure is not None:
            png = staging / PNG_NAME
            figure(plan, png)
            if not png.is_file():
                raise FileNotFoundError(f"figure function did not write {png}")
            _fsync(png)
            names.append(PNG_NAME)
        out_dir.mkdir(parents=True, exist_ok=True)
        _commit(staging, out_dir, names)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return [out_dir / name for name in names]


def _commit(staging: Path, out_dir: Path, names: list[str]) -> None:
    """Move ``staging/name`` to ``out_dir/name`` for every name, or roll all of them back."""
    backups = staging / ".previous"
    backups.mkdir()
    moved: list[str] = []
    try:
        for name in names:
            dest = out_dir / name
            if dest.exists():
                _backup(dest, backups / name)
            os.replace(staging / name, dest)
            moved.append(name)
    except BaseException:
        for name in reversed(moved):
            dest = out_dir / name
            with contextlib.suppress(OSError):
                if (backups / name).exists():
                    os.replace(backups / name, dest)
                else:
                    dest.unlink()
        raise
    _fsync_dir(out_dir)


def _backup(src: Path, dst: Path) -> None:
    """Keep a copy of ``src`` at ``dst`` (a hard link if the file system allows it)."""
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def _write_bytes(path: Path, data: bytes) -> None:
    with path.open("wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())


def _fsync(path: Path) -> None:
    with path.open("rb") as fh:
        os.fsync(fh.fileno())


def _fsync_dir(path: Path) -> None:
    """Persist a directory's entries (POSIX only; a no-op where directories can't be opened)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _json_bytes(doc: dict[str, Any]) -> bytes:
    """plan.json text: UTF-8, keys in schema order, two-space indent, trailing newline.

    An object or array holding only scalars is written on one line (one PoI, one
    [lon, lat] pair, a UAV's poi_ids), everything else one member per line.
    """
    return (_pretty(doc, "") + "\n").encode()


def _pretty(value: Any, pad: str) -> str:
    def scalar(v: Any) -> bool:
        return not isinstance(v, dict | list)

    def dump(v: Any) -> str:
        return json.dumps(v, ensure_ascii=False, allow_nan=False)

    inner = pad + "  "
    if isinstance(value, dict):
        if all(scalar(v) for v in value.values()):
            return dump(value)
        items = [f"{inner}{dump(k)}: {_pretty(v, inner)}" for k, v in value.items()]
        return "{\n" + ",\n".join(items) + "\n" + pad + "}"
    if isinstance(value, list):
        if all(scalar(v) for v in value):
            return dump(value)
        return "[\n" + ",\n".join(inner + _pretty(v, inner) for v in value) + "\n" + pad + "]"
    return dump(value)


def _geojson_bytes(doc: dict[str, Any]) -> bytes:
    """plan.geojson text: compact JSON with one feature per line (diff-friendly)."""
    def dump(value: Any) -> str:
        return json.dumps(value, ensure_ascii=False, allow_nan=False, separators=(",", ":"))

    head = {k: v for k, v in doc.items() if k != "features"}
    lines = [dump(f) for f in doc["features"]]
    text = dump(head)[:-1] + ',"features":[\n' + ",\n".join(lines) + "\n]}\n"
    return text.encode()


# ----------------------------------------------------------------------------- helpers


def _deg(value: float) -> float:
    return round(float(value), DEG_DECIMALS)


def _m(value: float) -> float:
    return round(float(value), M_DECIMALS)


def _enu_to_lonlat(frame: EnuFrame, xy_m: FloatArray) -> FloatArray:
    """ENU metres (n, 2) -> (n, 2) lon_deg, lat_deg, rounded to DEG_DECIMALS."""
    if xy_m.shape[0] == 0:
        return np.empty((0, 2))
    geo = frame.to_geodetic(xy_m[:, :2])
    return np.round(geo[:, [1, 0]], DEG_DECIMALS)


def _areal_to_lonlat(frame: EnuFrame, geoms: NDArray[np.object_]) -> NDArray[np.object_]:
    """Polygonal parts of ENU geometries as lon/lat (Multi)Polygons, RFC 7946 oriented.

    Non-areal parts (the points and lines a clip can leave) are dropped; a geometry with
    no areal part becomes an empty Polygon. Rounding can, very rarely, make a ring touch
    itself; such a geometry is repaired with ``make_valid`` (deterministically).
    """
    polys = np.asarray([_polygonal(g) for g in geoms], dtype=object)
    ll = np.asarray(
        shapely.transform(polys, lambda xy: _enu_to_lonlat(frame, np.asarray(xy))),
        dtype=object,
    )
    bad = ~np.asarray(shapely.is_valid(ll), dtype=bool)
    if bad.any():
        fixed = shapely.make_valid(ll[bad])
        ll[bad] = [_polygonal(g) for g in np.atleast_1d(fixed)]
    return np.asarray(shapely.orient_polygons(ll, exterior_cw=False), dtype=object)


def _polygonal(geom: BaseGeometry | None) -> BaseGeometry:
    """The Polygon / MultiPolygon part of ``geom`` (an empty Polygon if none)."""
    if geom is None or geom.is_empty:
        return shapely.Polygon()
    if isinstance(geom, shapely.Polygon | shapely.MultiPolygon):
        return geom
    parts = shapely.get_parts(geom)
    kept = [p for p in parts if isinstance(p, shapely.Polygon) and not p.is_empty]
    if not kept:
        return shapely.Polygon()
    return kept[0] if len(kept) == 1 else shapely.MultiPolygon(kept)


def _ring(ring: Any) -> list[list[float]]:
    return np.asarray(ring.coords, dtype=float)[:, :2].tolist()  # type: ignore[no-any-return]


def _polygon_rings(poly: shapely.Polygon) -> list[list[list[float]]]:
    return [_ring(poly.exterior)] + [_ring(r) for r in poly.interiors]


def _geometry(geom: BaseGeometry) -> dict[str, Any] | None:
    """A lon/lat (Multi)Polygon as a GeoJSON geometry object (None when empty)."""
    if geom.is_empty:
        return None
    if isinstance(geom, shapely.Polygon):
        return {"type": "Polygon", "coordinates": _polygon_rings(geom)}
    if isinstance(geom, shapely.MultiPolygon):
        return {"type": "MultiPolygon",
                "coordinates": [_polygon_rings(p) for p in geom.geoms]}
    raise TypeError(f"unexpected geometry type {geom.geom_type}")


def _point(lonlat: FloatArray) -> dict[str, Any]:
    return {"type": "Point", "coordinates": [float(lonlat[0]), float(lonlat[1])]}


def _feature(geometry: dict[str, Any] | None, properties: dict[str, Any]) -> dict[str, Any]:
    return {"type": "Feature", "properties": properties, "geometry": geometry}


def _exterior_lonlat(frame: EnuFrame, polygon: BaseGeometry) -> list[list[float]]:
    """Counter-clockwise closed exterior ring of a no-fly polygon, as [lon, lat] pairs."""
    poly = _areal_to_lonlat(frame, np.asarray([polygon], dtype=object))[0]
    if poly.is_empty:
        return []
    if isinstance(poly, shapely.MultiPolygon):
        poly = max(poly.geoms, key=lambda p: p.area)
    return _ring(poly.exterior)


def _plain(value: Any, where: str) -> Any:
    """``value`` with numpy scalars made Python ones; ValueError on a non-finite float."""
    if isinstance(value, dict):
        return {str(k): _plain(v, f"{where}.{k}") for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v, f"{where}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        f = float(value)
        if not math.isfinite(f):
            raise ValueError(f"{where} is {f}: plan files hold finite numbers only")
        return f
    if value is None or isinstance(value, str):
        return value
    raise TypeError(f"{where}: cannot serialise {type(value).__name__}")

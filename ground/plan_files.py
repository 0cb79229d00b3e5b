"""Writing a :class:`~uavcov.ground.plan_model.Plan` out: plan.json, plan.geojson, plan.png
and each UAV's flight exports (``uav-<id>.plan``, ``uav-<id>.waypoints``).

The serialisers and :func:`flight_plans` are pure (a Plan in, plain Python values out);
:func:`write_plan_outputs` is the only function here that touches the file system. The
formats are documented in ``docs/plan-format.md`` and ``docs/flight-exports.md``.

Determinism: the same Plan gives byte-identical files (except the ``timings_s`` member of
plan.json, which records wall-clock time, GA solve times included). Every latitude and
longitude is rounded to :data:`DEG_DECIMALS` decimals (1e-9 deg, about 0.1 mm) and every
ENU position, altitude or length in metres to :data:`M_DECIMALS` decimals (0.1 mm); nothing
else is rounded and nothing is sorted. The flight plans carry the same rounded values as
plan.json's ``tour.waypoints``, so the two agree exactly.
"""

from __future__ import annotations

import contextlib
import itertools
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

from uavcov.common.antimeridian import geojson_line, split_at_antimeridian, unwrap_lon, wrap_lon
from uavcov.common.camera import CameraPlan
from uavcov.common.flight_plan import CameraSettings, FlightPlan, Waypoint
from uavcov.common.geometry import EnuFrame
from uavcov.common.mission import EnergySettings, NoFlyZone

from .exports import plan_file_name, qgc_plan_text, waypoints_file, waypoints_file_name
from .plan_model import Plan, UavShare

__all__ = [
    "DEG_DECIMALS",
    "GEOJSON_NAME",
    "JSON_NAME",
    "M_DECIMALS",
    "PLAN_FORMAT_VERSION",
    "PNG_NAME",
    "flight_plans",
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

#: At most this many entries in a tour's ``convergence_m`` (longer GA histories are thinned).
CONVERGENCE_MAX = 500

JSON_NAME = "plan.json"
GEOJSON_NAME = "plan.geojson"
PNG_NAME = "plan.png"

FloatArray = NDArray[np.float64]

# UavTour.path_poi tags of the vertices that are not PoIs.
_DETOUR = -1
_BASE = -2


# ------------------------------------------------------------------------ flight plans


def flight_plans(plan: Plan) -> tuple[FlightPlan, ...]:
    """One :class:`FlightPlan` per flight: UAV by UAV in fleet order, and for a UAV flying
    in sorties one per sortie, in order (:func:`flights_by_uav` groups them).

    Waypoints are the flight's path vertices without the base at both ends (PoIs and detour
    points, ``poi_id`` None for a detour), at the UAV's cruise altitude; home is the base,
    ``home_alt_m`` the frame origin's altitude; the fence holds every no-fly zone's exterior
    ring (counter-clockwise, open); ``camera`` the mission camera's hold and yaw (None
    without a camera). Latitudes and longitudes are rounded to DEG_DECIMALS and
    altitudes to M_DECIMALS, exactly as in plan.json. One vectorised ENU -> WGS84 pass.

    Raises ValueError naming the UAV if a tour's path and tags disagree in length, the base
    is not at both ends, or the PoIs along the path are not ``poi_order`` or not the
    cluster's ``poi_ids`` (and likewise for each sortie).
    """
    return tuple(fp for flights in flights_by_uav(plan) for fp in flights)


def flights_by_uav(plan: Plan) -> tuple[tuple[FlightPlan, ...], ...]:
    """:func:`flight_plans` grouped per UAV, in fleet order: one flight for a share without
    sorties (and for a UAV with no PoI), one per sortie otherwise."""
    mission = plan.mission
    legs_m: list[FloatArray] = []
    tags: list[list[NDArray[np.intp]]] = []
    for share in plan.shares:
        flights = []
        for path_m, poi in _checked_flights(share):
            inner = poi != _BASE
            legs_m.append(path_m[inner])
            flights.append(poi[inner])
        tags.append(flights)
    stacked = np.vstack([np.asarray([mission.base_m], dtype=float).reshape(1, 2), *legs_m])
    geo = mission.frame.to_geodetic(stacked)
    lat = [_deg(v) for v in geo[:, 0]]
    lon = [_deg(v) for v in geo[:, 1]]
    fence = _fence(mission.frame, mission.no_fly)
    camera = (None if mission.camera is None else
              CameraSettings(hold_s=float(mission.camera.hold_s),
                             yaw_deg=float(mission.camera.yaw_deg)))

    out: list[tuple[FlightPlan, ...]] = []
    start = 1
    for share, flights in zip(plan.shares, tags, strict=True):
        alt_m = _m(share.uav.altitude_m)
        plans: list[FlightPlan] = []
        for poi in flights:
            waypoints = tuple(
                Waypoint(lat[start + j], lon[start + j], alt_m, None if p == _DETOUR else int(p))
                for j, p in enumerate(poi)
            )
            start += len(poi)
            plans.append(
                FlightPlan(
                    uav_id=int(share.uav.id),
                    home_lat_deg=lat[0],
                    home_lon_deg=lon[0],
                    home_alt_m=_m(mission.frame.origin_alt_m),
                    takeoff_alt_m=alt_m,
                    cruise_speed_mps=float(share.uav.speed_mps),
                    waypoints=waypoints,
                    fence=fence,
                    camera=camera,
                )
            )
        out.append(tuple(plans))
    return tuple(out)


def _camera_json(camera: CameraPlan | None) -> dict[str, Any] | None:
    """plan.json's ``mission.camera``: the camera, its altitude, GSD and footprints."""
    if camera is None:
        return None
    cam = camera.camera
    return {
        "name": cam.name,
        "preset": camera.preset,
        "sensor_width_mm": float(cam.sensor_width_mm),
        "sensor_height_mm": float(cam.sensor_height_mm),
        "focal_length_mm": float(cam.focal_length_mm),
        "image_width_px": int(cam.image_width_px),
        "image_height_px": int(cam.image_height_px),
        "altitude_m": _m(camera.altitude_m),
        "gsd_cm": float(camera.gsd_cm),
        "front_overlap": float(camera.front_overlap),
        "side_overlap": float(camera.side_overlap),
        "image_footprint_m": [_m(v) for v in camera.image_footprint_m],
        "footprint_m": [_m(v) for v in camera.footprint_m],
        "yaw_deg": float(camera.yaw_deg),
        "hold_s": float(camera.hold_s),
        "trigger": "digicam",
    }


def _checked_path(share: UavShare) -> tuple[FloatArray, NDArray[np.intp]]:
    """The tour's (m, 2) path and (m,) tags, checked against the tour and the cluster
    (a share flown in sorties visits the base between them)."""
    tour = share.tour
    path_m, poi = _checked_tags(share, "tour", tour.path_m, tour.path_poi,
                                tour.poi_order, inner_base=share.sorties is not None)
    if sorted(int(p) for p in tour.poi_order) != sorted(int(p) for p in share.poi_ids):
        raise ValueError(f"UAV {share.uav.id}: the tour does not visit exactly the cluster's "
                         "poi_ids")
    return path_m, poi


def _checked_flights(share: UavShare) -> list[tuple[FloatArray, NDArray[np.intp]]]:
    """Each flight's (m, 2) path and (m,) tags: the tour, or each sortie, checked."""
    tour_path = _checked_path(share)
    sorties = share.sorties
    if sorties is None:
        return [tour_path]
    flights = [_checked_tags(share, f"sortie {k + 1}", path, tags, order, inner_base=False)
               for k, (path, tags, order) in enumerate(zip(sorties.paths_m, sorties.path_pois,
                                                           sorties.poi_orders, strict=True))]
    if [p for o in sorties.poi_orders for p in o] != [int(p) for p in share.tour.poi_order]:
        raise ValueError(f"UAV {share.uav.id}: the sorties do not fly tour.poi_order")
    return flights


def _checked_tags(share: UavShare, what: str, path: FloatArray, tags: NDArray[np.intp],
                  order: tuple[int, ...] | list[int],
                  *, inner_base: bool) -> tuple[FloatArray, NDArray[np.intp]]:
    """One flight's path and tags: as long as each other, the base at both ends (and,
    with ``inner_base``, allowed between them), its PoIs ``order``."""
    path_m = np.asarray(path, dtype=float).reshape(-1, 2)
    poi = np.asarray(tags).astype(np.intp).reshape(-1)
    who = f"UAV {share.uav.id}"
    field = "tour." if what == "tour" else f"{what} "
    if path_m.shape[0] != poi.shape[0]:
        raise ValueError(f"{who}: {field}path_m has {path_m.shape[0]} vertices but "
                         f"{field}path_poi {poi.shape[0]} tags")
    if poi.shape[0] < 2 or poi[0] != _BASE or poi[-1] != _BASE:
        raise ValueError(f"{who}: {field}path_poi must start and end at the base (-2)")
    middle = poi[1:-1]
    if np.any((middle < 0) & (middle != _DETOUR) & ((middle != _BASE) | (not inner_base))):
        raise ValueError(f"{who}: {field}path_poi holds a tag other than a PoI id, -1 or -2 "
                         "between its ends")
    visited = [int(p) for p in middle if p >= 0]
    if visited != [int(p) for p in order]:
        raise ValueError(f"{who}: the PoIs along {field}path_m are not "
                         f"{'tour.poi_order' if what == 'tour' else 'its poi_order'}")
    return path_m, poi


def _fence(frame: EnuFrame,
           zones: tuple[NoFlyZone, ...]) -> tuple[tuple[tuple[float, float], ...], ...]:
    """Each zone's exterior ring as open (lat_deg, lon_deg) vertices, counter-clockwise."""
    rings = []
    for ring in _exteriors_lonlat(frame, [z.polygon for z in zones]):
        if len(ring) >= 4:  # closed: at least 3 distinct vertices
            rings.append(tuple((lat, lon) for lon, lat in ring[:-1]))
    return tuple(rings)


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
    routing = mission.routing
    flights = flights_by_uav(plan)
    timings: dict[str, Any] = {str(k): float(v) for k, v in plan.timings_s.items()}
    timings["tour_solve_s"] = {str(int(s.uav.id)): float(s.tour.solve_s) for s in plan.shares}

    doc: dict[str, Any] = {
        "version": PLAN_FORMAT_VERSION,
        "kind": "uavcov.plan",
        "mission": {
            "name": mission.name,
            "source": mission.source,
            "seed": int(mission.seed),
            "footprint": mission.footprint.spec(),
            "camera": _camera_json(mission.camera),
            "pois_requested": "auto" if mission.mesh.pois is None else int(mission.mesh.pois),
            "method": mission.mesh.method,
            "allocation": mission.allocation.mode,
            "reserve_fraction": float(mission.allocation.reserve_fraction),
            "routing": {
                "ga": routing.ga,
                "population": None if routing.population is None else int(routing.population),
                "generations": None if routing.generations is None else int(routing.generations),
                "time_budget_s": (None if routing.time_budget_s is None
                                  else float(routing.time_budget_s)),
                "clearance_m": _m(routing.clearance_m),
            },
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
                {"name": zone.name, "polygon_lonlat": ring}
                for zone, ring in zip(
                    mission.no_fly,
                    _exteriors_lonlat(frame, [z.polygon for z in mission.no_fly]),
                    strict=True,
                )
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
            _uav_json(share, fps, energy=mission.energy is not None)
            for share, fps in zip(plan.shares, flights, strict=True)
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
        "timings_s": timings,
    }
    if mission.energy is not None:
        doc["mission"]["energy"] = _energy_json(mission.energy)
    result = _plain(doc, "plan")
    assert isinstance(result, dict)
    return result


def _energy_json(energy: EnergySettings) -> dict[str, Any]:
    """plan.json's ``mission.energy``: the battery model, the wind and the swap time."""
    model = energy.model
    return {
        "battery_wh": float(model.battery_wh),
        "reserve_fraction": float(model.reserve_fraction),
        "usable_wh": float(model.usable_wh),
        "p_hover_w": float(model.p_hover_w),
        "p_cruise_w": float(model.p_cruise_w),
        "cruise_mps": float(model.cruise_mps),
        "climb_j_per_m": float(model.climb_j_per_m),
        "descent_fraction": float(model.descent_fraction),
        "wind_mps": float(model.wind_mps),
        "wind_from_deg": float(model.wind_from_deg),
        "swap_s": float(energy.swap_s),
    }


def _uav_json(share: UavShare, flights: tuple[FlightPlan, ...], *,
              energy: bool) -> dict[str, Any]:
    """One ``uavs[]`` entry; ``sorties`` only in a mission with an ``energy`` model (empty
    for a UAV with no PoI)."""
    doc: dict[str, Any] = {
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
        "tour": _tour_json(share, _tour_waypoints(flights)),
    }
    sorties = share.sorties
    if energy:
        doc["sorties"] = []
    if sorties is not None:
        doc["sorties"] = [
            {
                "index": k + 1,
                "poi_ids": [int(i) for i in sorties.poi_orders[k]],
                "energy_wh": float(sorties.energy_wh[k]),
                "flight_s": float(sorties.flight_s[k]),
                "length_m": _m(sorties.lengths_m[k]),
                "waypoints": _waypoints_json(fp.waypoints),
                "leg_speeds_mps": [float(v) for v in np.asarray(sorties.leg_speeds_mps[k])],
            }
            for k, fp in enumerate(flights)
        ]
    return doc


def _tour_waypoints(flights: tuple[FlightPlan, ...]) -> tuple[Waypoint, ...]:
    """The waypoints of the flights one after the other, the base between two of them."""
    out: list[Waypoint] = []
    for k, fp in enumerate(flights):
        if k:
            out.append(Waypoint(fp.home_lat_deg, fp.home_lon_deg, fp.takeoff_alt_m, None))
        out.extend(fp.waypoints)
    return tuple(out)


def _waypoints_json(waypoints: tuple[Waypoint, ...]) -> list[dict[str, Any]]:
    return [{"lat_deg": w.lat_deg, "lon_deg": w.lon_deg, "alt_m": w.alt_m, "poi_id": w.poi_id}
            for w in waypoints]


def _tour_json(share: UavShare, waypoints: tuple[Waypoint, ...]) -> dict[str, Any]:
    tour = share.tour
    return {
        "poi_ids": [int(i) for i in tour.poi_order],
        "waypoints": _waypoints_json(waypoints),
        "length_m": _m(tour.length_m),
        "flight_time_s": float(tour.flight_time_s),
        "generations": int(tour.generations),
        "convergence_m": [_m(v) for v in _thin(np.asarray(tour.history_m, dtype=float))],
    }


def _thin(history: FloatArray) -> FloatArray:
    """At most CONVERGENCE_MAX entries of ``history``, evenly spaced, first and last kept.

    Entry k of a thinned history of L entries out of G is ``history[k * (G - 1) // (L - 1)]``.
    """
    g = history.shape[0]
    if g <= CONVERGENCE_MAX:
        return history
    k = np.arange(CONVERGENCE_MAX)
    thinned: FloatArray = history[k * (g - 1) // (CONVERGENCE_MAX - 1)]
    return thinned


# ------------------------------------------------------------------------ plan.geojson


def plan_to_geojson(plan: Plan) -> dict[str, Any]:
    """The plan as an RFC 7946 FeatureCollection in WGS84 lon/lat.

    Features, in this order, by ``properties.role``: ``area`` (the region of interest,
    holes kept), ``no_fly`` (one per zone), ``base``, ``cell`` (one per PoI, by id),
    ``poi`` (by id), ``cluster_centroid`` (one per UAV, in plan order), ``tour`` (one
    LineString per UAV, base -> ... -> base, in plan order; with sorties through the base
    between them), ``sortie`` (one LineString per sortie, UAV by UAV, in flight order; only
    in a mission with an energy model) and ``detour`` (one Point per detour vertex, UAV by
    UAV in flight order). Polygon exteriors are counter-clockwise,
    holes clockwise. An empty cell, or a tour with fewer than two distinct vertices, has
    ``"geometry": null``.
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

    # One pass for every point and tour vertex too.
    paths_m = [_checked_path(s)[0] for s in plan.shares]
    sorties = [(s, k) for s in plan.shares if s.sorties is not None
               for k in range(s.sorties.count)]
    sortie_paths_m = [path for s in plan.shares if s.sorties is not None
                      for path, _ in _checked_flights(s)]
    detour_of = [np.asarray(s.tour.path_poi).reshape(-1) == _DETOUR for s in plan.shares]
    u = len(plan.shares)
    points_m = np.vstack(
        [
            np.asarray([mission.base_m], dtype=float),
            np.asarray([s.centroid_m for s in plan.shares], dtype=float).reshape(-1, 2),
            *paths_m,
            *sortie_paths_m,
        ]
    )
    points_ll = _enu_to_lonlat(frame, points_m)
    base_ll, centroids_ll = points_ll[0], points_ll[1 : 1 + u]
    bounds = np.cumsum([1 + u] + [p.shape[0] for p in (*paths_m, *sortie_paths_m)])
    all_ll = [points_ll[a:b] for a, b in itertools.pairwise(bounds)]
    paths_ll, sortie_paths_ll = all_ll[:u], all_ll[u:]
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
    features += [
        _feature(_line(paths_ll[k]), {"role": "tour", "uav_id": int(s.uav.id),
                                      "length_m": _m(s.tour.length_m),
                                      "poi_count": len(s.tour.poi_order)})
        for k, s in enumerate(plan.shares)
    ]
    features += [
        _feature(_line(line), _sortie_properties(s, k))
        for (s, k), line in zip(sorties, sortie_paths_ll, strict=True)
    ]
    features += [
        _feature(_point(lonlat), {"role": "detour", "uav_id": int(s.uav.id)})
        for k, s in enumerate(plan.shares)
        for lonlat in paths_ll[k][detour_of[k]]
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


def _sortie_properties(share: UavShare, k: int) -> dict[str, Any]:
    """plan.geojson's properties of sortie ``k`` (0-based) of ``share``."""
    plan = share.sorties
    assert plan is not None
    return {"role": "sortie", "uav_id": int(share.uav.id), "index": k + 1,
            "of": int(plan.count), "poi_count": len(plan.poi_orders[k]),
            "length_m": _m(plan.lengths_m[k]), "energy_wh": float(plan.energy_wh[k]),
            "flight_s": float(plan.flight_s[k])}


# ------------------------------------------------------------------------------ output


def write_plan_outputs(
    plan: Plan,
    out_dir: Path,
    *,
    figure: Callable[[Plan, Path], None] | None,
    flight_exports: bool = True,
) -> list[Path]:
    """Write plan.json, plan.geojson, plan.png (if ``figure`` is given) and, if
    ``flight_exports``, ``uav-<id>.plan`` and ``uav-<id>.waypoints`` for every UAV into
    ``out_dir`` (for a UAV flying in sorties, ``uav-<id>-sortie-<k>.plan`` and
    ``.waypoints`` for each sortie k = 1, 2, ... instead).

    All-or-nothing: everything is serialised and rendered into a temporary directory
    beside ``out_dir`` first (``figure(plan, path)`` must write a PNG to ``path``), then
    each file is moved in with :func:`os.replace`. If anything fails, no file of this run
    is left in ``out_dir``: files already moved are taken back and any previous version of
    them is restored. Other files in ``out_dir`` are never touched; ``out_dir`` (and its
    parents) are created if missing. Returns the written paths in the order json,
    geojson, png, then ``.plan`` and ``.waypoints`` UAV by UAV in fleet order (sortie by
    sortie).

    Raises ValueError if two UAVs share an id, and
    :class:`~uavcov.ground.exports.PlanFileError` (a ValueError) for a flight plan that
    cannot be exported, before anything is written.
    """
    out_dir = Path(out_dir)
    texts: list[tuple[str, bytes]] = [
        (JSON_NAME, _json_bytes(plan_to_json(plan))),
        (GEOJSON_NAME, _geojson_bytes(plan_to_geojson(plan))),
    ]
    exports: list[tuple[str, bytes]] = []
    if flight_exports:
        seen: set[int] = set()
        for share, flights in zip(plan.shares, flights_by_uav(plan), strict=True):
            uav_id = int(share.uav.id)
            if uav_id in seen:
                raise ValueError(f"UAV id {uav_id} appears twice in the plan")
            seen.add(uav_id)
            for k, fp in enumerate(flights):
                sortie = None if share.sorties is None else k + 1
                exports.append((plan_file_name(uav_id, sortie), qgc_plan_text(fp).encode()))
                exports.append((waypoints_file_name(uav_id, sortie),
                                waypoints_file(fp).encode()))

    out_dir.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", suffix=".tmp",
                                    dir=out_dir.parent))
    try:
        names = [name for name, _ in texts]
        for name, data in texts:
            _write_bytes(staging / name, data)
        if figure is not None:
            png = staging / PNG_NAME
            figure(plan, png)
            if not png.is_file():
                raise FileNotFoundError(f"figure function did not write {png}")
            _fsync(png)
            names.append(PNG_NAME)
        for name, data in exports:
            _write_bytes(staging / name, data)
            names.append(name)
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
    """ENU metres (n, 2) -> (n, 2) lon_deg, lat_deg, rounded to DEG_DECIMALS; longitudes
    continuous around the origin's (past ±180 beside the antimeridian: the GeoJSON
    writers cut or wrap them, see :mod:`uavcov.common.antimeridian`)."""
    if xy_m.shape[0] == 0:
        return np.empty((0, 2))
    geo = frame.to_geodetic(xy_m[:, :2])
    lon = unwrap_lon(geo[:, 1], frame.origin_lon_deg)
    return np.asarray(np.round(np.column_stack([lon, geo[:, 0]]), DEG_DECIMALS), dtype=np.float64)


def _areal_to_lonlat(frame: EnuFrame, geoms: NDArray[np.object_]) -> NDArray[np.object_]:
    """Polygonal parts of ENU geometries as lon/lat (Multi)Polygons, RFC 7946 oriented and
    cut at the antimeridian.

    Non-areal parts (the points and lines a clip can leave) are dropped; a geometry with
    no areal part becomes an empty Polygon. Rounding can, very rarely, make a ring touch
    itself; such a geometry is repaired with ``make_valid`` (deterministically).
    """
    polys = np.asarray([_polygonal(g) for g in geoms], dtype=object)
    ll = np.asarray(
        shapely.transform(polys, lambda xy: _enu_to_lonlat(frame, np.asarray(xy))),
        dtype=object,
    )
    x0, _, x1, _ = shapely.total_bounds(ll)
    if x0 < -180.0 or x1 > 180.0:  # astride the antimeridian: cut there (RFC 7946 3.1.9)
        ll = np.asarray([_polygonal(split_at_antimeridian(g)) for g in ll], dtype=object)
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
    return {"type": "Point", "coordinates": [float(wrap_lon(lonlat[0])), float(lonlat[1])]}


def _line(lonlat: FloatArray) -> dict[str, Any] | None:
    """A (m, 2) lon/lat polyline (continuous longitudes) as a GeoJSON LineString, or a
    MultiLineString when it crosses the antimeridian (None unless 2+ distinct vertices)."""
    if np.unique(lonlat, axis=0).shape[0] < 2:
        return None
    return geojson_line(lonlat)


def _feature(geometry: dict[str, Any] | None, properties: dict[str, Any]) -> dict[str, Any]:
    return {"type": "Feature", "properties": properties, "geometry": geometry}


def _exteriors_lonlat(frame: EnuFrame,
                      polygons: list[BaseGeometry]) -> list[list[list[float]]]:
    """Counter-clockwise closed exterior ring of each no-fly polygon, as [lon, lat] pairs
    ([] for an empty one; the largest part's for a MultiPolygon)."""
    rings: list[list[list[float]]] = []
    for geom in polygons:
        poly = _polygonal(geom)
        if poly.is_empty:
            rings.append([])
            continue
        parts = poly.geoms if isinstance(poly, shapely.MultiPolygon) else [poly]
        outer = shapely.orient_polygons(max(parts, key=lambda p: p.area), exterior_cw=False)
        assert isinstance(outer, shapely.Polygon)
        ll = _enu_to_lonlat(frame, np.asarray(outer.exterior.coords, dtype=np.float64))
        ll[:, 0] = wrap_lon(ll[:, 0])  # a vertex list for autopilots: each in [-180, 180]
        rings.append(ll.tolist())
    return rings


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

"""What the dashboard shows, as plain JSON-able data (pure): the map and the frames.

* :func:`static_map` is the part fixed for the mission: region, no-fly zones, base, each
  PoI with its Voronoi cell and sensor footprint, the UAVs' colours and pads (ENU m of the
  mission frame, rounded to 0.1 m).
* :class:`FrameBuilder` turns the ground station's
  :class:`~uavcov.ground.mission_control.MissionControl` into **frames**: what changed
  since the previous frame. A frame holds the current ``view`` (every UAV's position,
  heading, mode, battery, uncertainty, state, the owners of the PoIs, coverage and ETA)
  and the new ``events``, ``visits`` (``[poi, uav, t]``), ``photos`` (:data:`PHOTO_FIELDS`),
  track points per UAV and tours (planned path and GA convergence) since the previous
  frame. On a camera mission the view also counts the photos and the PoIs still without
  one, and each UAV's row its photos; the map carries the camera (GSD, altitude,
  footprint). Without a camera neither appears, and ``photos`` stays empty.
* :class:`DashboardModel` folds frames into the whole picture and hands any reader the
  frame that brings it up to date from its :class:`Cursor` (from nothing: the full state).
  The live dashboard, the recorded ``dashboard.jsonl`` and the replay all use it.

Times ``t`` are the ground's wall clock (Unix s); nothing here reads a clock.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from shapely.geometry.base import BaseGeometry

from uavcov.common.camera import CameraPlan
from uavcov.common.schema import Capture

from ..mission_control import MissionControl, UavStatus
from ..mission_views import sortie_text
from ..plan_model import Plan

__all__ = ["PHOTO_FIELDS", "PHOTO_STATUS", "Cursor", "DashboardModel", "FrameBuilder",
           "static_map", "uav_colours"]

#: Track points closer than this to the previous one of the same UAV are left out (m).
TRACK_STEP_M = 2.0
#: The vehicle-clock rate (vehicle s per wall s) is measured over about this long (wall s).
RATE_WINDOW_S = 5.0
#: A frame's ``photos``: one list per photo the vehicles confirmed, in arrival order, sent
#: once (ENU m of the mission frame; ``poi`` the PoI the agent named, None when it named
#: none of this mission's; ``distance_m`` from that PoI as the ground measures it, else
#: the agent's distance to its nearest PoI, None if unknown; ``status`` a
#: :data:`PHOTO_STATUS` key).
PHOTO_FIELDS = ("uav", "image_index", "poi", "e_m", "n_m", "distance_m", "status")
#: What a photo did for its PoI (the ground's 5 m rule, :mod:`uavcov.ground.captures`).
PHOTO_STATUS = {
    "c": "confirms its PoI (the PoI's photo)",
    "r": "at its PoI, which an earlier photo had confirmed",
    "f": "names a PoI but is farther from it than the tolerance: confirms nothing",
    "n": "at no PoI of the mission",
}


def _r(x: float) -> float:
    return round(float(x), 1)


def _ring(coords: Iterable[Sequence[float]]) -> list[list[float]]:
    pts = [[_r(x), _r(y)] for x, y, *_ in coords]
    return pts[:-1] if len(pts) > 1 and pts[0] == pts[-1] else pts


def _polygons(geom: BaseGeometry) -> list[list[list[list[float]]]]:
    """Each polygon of ``geom`` as rings (exterior first, then holes) of [x, y]."""
    parts = getattr(geom, "geoms", [geom])
    out = []
    for p in parts:
        if p.is_empty or p.geom_type != "Polygon":
            continue
        out.append([_ring(p.exterior.coords)] + [_ring(h.coords) for h in p.interiors])
    return out


def uav_colours(k: int) -> list[str]:
    """``k`` CSS colours, one per UAV in id order (those of the plan and flight figures)."""
    from matplotlib import colormaps
    from matplotlib.colors import to_hex

    size = 10 if k <= 10 else 20
    cmap = colormaps["tab10" if k <= 10 else "tab20"]
    return [to_hex(cmap(i % size)) for i in range(k)]


def _camera(cam: CameraPlan | None) -> dict[str, Any] | None:
    """The map's ``camera``: what the header shows (None without a camera)."""
    if cam is None:
        return None
    return {
        "name": cam.camera.name, "preset": cam.preset, "gsd_cm": round(float(cam.gsd_cm), 2),
        "altitude_m": _r(cam.altitude_m),
        "footprint_m": [_r(v) for v in cam.footprint_m],
        "image_footprint_m": [_r(v) for v in cam.image_footprint_m],
        "front_overlap_pct": _r(100.0 * cam.front_overlap),
        "side_overlap_pct": _r(100.0 * cam.side_overlap),
    }


def static_map(plan: Plan, mission_id: str, pads: dict[int, tuple[float, float]]) -> dict[str,
                                                                                      Any]:
    """The mission's fixed map; ``pads``: UAV id -> its pad (ENU m). ``camera``: the
    survey camera's name, preset, GSD (cm/px), altitude (m), footprint and image
    footprint ([east, north] m) and overlaps (%), or None without one."""
    m = plan.mission
    minx, miny, maxx, maxy = m.area.bounds
    for z in m.no_fly:
        zx0, zy0, zx1, zy1 = z.polygon.bounds
        minx, miny, maxx, maxy = min(minx, zx0), min(miny, zy0), max(maxx, zx1), max(maxy, zy1)
    bx, by = m.base_m
    minx, miny, maxx, maxy = min(minx, bx), min(miny, by), max(maxx, bx), max(maxy, by)
    footprints = m.footprint.polygons_at(plan.pois_m)
    ids = sorted(pads)
    colours = uav_colours(len(ids))
    return {
        "mission": m.name, "mission_id": mission_id,
        "origin": {"lat_deg": m.frame.origin_lat_deg, "lon_deg": m.frame.origin_lon_deg},
        "bounds": [_r(minx), _r(miny), _r(maxx), _r(maxy)],
        "area": _polygons(m.area),
        "no_fly": [{"name": z.name, "polygons": _polygons(z.polygon)} for z in m.no_fly],
        "base": [_r(bx), _r(by)],
        "pois": [[_r(x), _r(y)] for x, y in plan.pois_m],
        "cells": [_ring(c.exterior.coords) if not c.is_empty else [] for c in plan.cells],
        "footprints": [_ring(f.exterior.coords) for f in footprints],
        "uavs": [{"id": u, "colour": colours[k], "pad": [_r(pads[u][0]), _r(pads[u][1])]}
                 for k, u in enumerate(ids)],
        "camera": _camera(m.camera),
    }


@dataclass
class Cursor:
    """How much of a :class:`DashboardModel` a reader has seen."""

    events: int = 0
    visits: int = 0
    tracks: dict[int, int] = field(default_factory=dict)
    tours: dict[int, int] = field(default_factory=dict)  # uav -> tour serial seen
    photos: int = 0


class DashboardModel:
    """Frames folded into the whole picture (see the module docstring)."""

    def __init__(self, static: dict[str, Any]) -> None:
        self.static = static
        self.view: dict[str, Any] = {}
        self.events: list[dict[str, Any]] = []
        self.visits: list[list[Any]] = []
        self.photos: list[list[Any]] = []
        self.tracks: dict[int, list[list[float]]] = {}
        self.tours: dict[int, dict[str, Any]] = {}   # each with its "serial"
        self.t = 0.0

    def apply(self, frame: dict[str, Any]) -> None:
        """Fold ``frame`` in (a frame from :class:`FrameBuilder` or :meth:`since`). A
        ``reset`` frame (the first of a ground station run: after a restart it repeats
        the tracks and photos restored) replaces the tracks, visits, photos and tours;
        events accumulate."""
        if frame.get("reset"):
            self.visits, self.photos, self.tracks, self.tours = [], [], {}, {}
        self.t = float(frame.get("t", self.t))
        if frame.get("view"):
            self.view = frame["view"]
        self.events += frame.get("events", [])
        self.visits += frame.get("visits", [])
        self.photos += frame.get("photos", [])  # recordings from before photos: none
        for uav, pts in frame.get("tracks", {}).items():
            self.tracks.setdefault(int(uav), []).extend(pts)
        for uav, tour in frame.get("tours", {}).items():
            self.tours[int(uav)] = tour

    def since(self, cursor: Cursor) -> tuple[dict[str, Any], Cursor]:
        """The frame that brings a reader at ``cursor`` up to date, and its new cursor
        (``Cursor()``: everything, i.e. the full state)."""
        tracks = {str(u): pts[cursor.tracks.get(u, 0):] for u, pts in self.tracks.items()
                  if len(pts) > cursor.tracks.get(u, 0)}
        tours = {str(u): t for u, t in self.tours.items()
                 if t["serial"] != cursor.tours.get(u)}
        frame = {"t": self.t, "reset": cursor == Cursor(), "view": self.view,
                 "events": self.events[cursor.events:],
                 "visits": self.visits[cursor.visits:],
                 "photos": self.photos[cursor.photos:], "tracks": tracks, "tours": tours}
        return frame, Cursor(len(self.events), len(self.visits),
                             {u: len(p) for u, p in self.tracks.items()},
                             {u: t["serial"] for u, t in self.tours.items()},
                             len(self.photos))


@dataclass
class _Seen:
    """What :class:`FrameBuilder` has already put in frames of one UAV."""

    track: int = 0
    last_point: tuple[float, float] | None = None
    tour: object = None
    tour_serial: int = 0
    rate_ref: tuple[float, float] | None = None  # (wall s, vehicle s) of the rate window
    rate: float | None = None                    # vehicle s per wall s
    photos: int = 0          # photos of this UAV sent so far
    photographed: int = 0    # PoIs its photos confirmed


class FrameBuilder:
    """Frames from a :class:`MissionControl` (see the module docstring). The station
    calls :meth:`frame` a few times a second with the events it emitted since."""

    def __init__(self, core: MissionControl) -> None:
        self.core = core
        self._seen: dict[int, _Seen] = {u: _Seen() for u in core.uavs}
        self._visited: set[int] = set()
        self._photos = 0  # photos of core.photos (append-only) already in frames
        self._first = True

    def frame(self, now_s: float, events: Sequence[dict[str, Any]],
              mission_state: str) -> dict[str, Any]:
        """The frame at ground wall time ``now_s``; ``events``: Event.to_dict() of the
        events since the previous frame (``poi_visited`` ones become ``visits``)."""
        core = self.core
        visits = []
        for uid, st in core.uavs.items():
            for poi in st.visited:
                if poi not in self._visited and poi in core.poi_ids:
                    self._visited.add(poi)
                    visits.append([poi, uid, round(now_s, 2)])
        photos = self._new_photos() if core.camera else []
        tracks: dict[str, list[list[float]]] = {}
        tours: dict[str, dict[str, Any]] = {}
        uavs = []
        etas = []
        for uid, st in core.uavs.items():
            seen = self._seen[uid]
            pts = self._new_track(st, seen)
            if pts:
                tracks[str(uid)] = pts
            if st.tour is not seen.tour:
                seen.tour = st.tour
                seen.tour_serial += 1
                tours[str(uid)] = self._tour(st, seen.tour_serial)
            row, eta = self._uav(st, seen, now_s)
            uavs.append(row)
            if eta is not None:
                etas.append(eta)
        active = [st for st in core.uavs.values() if not st.terminal]
        eta_s = None if not active or len(etas) < len(active) or core.paused else max(etas)
        owners = [0] * (max(core.poi_ids) + 1 if core.poi_ids else 0)
        for uid, st in core.uavs.items():
            for i in st.assignment.poi_ids:
                owners[i] = uid
        for uid, st in core.uavs.items():  # a PoI visited keeps the colour of its visitor
            for i in st.visited:
                if 0 <= i < len(owners):
                    owners[i] = uid
        view = {
            "t": round(now_s, 3), "elapsed_s": round(now_s - core.started_s, 2),
            "state": mission_state, "paused": core.paused,
            "coverage": round(core.coverage_fraction, 5),
            "visited": len(core.visited), "pois": len(core.poi_ids),
            "unassigned": len(set(core.unassigned) - core.visited),
            "eta_s": None if eta_s is None else round(eta_s, 1),
            "owners": owners, "uavs": uavs,
        }
        if core.camera:
            confirmed = core.poi_ids.intersection(core.photos.confirmed)
            view.update(photos=len(core.photos.photos), photographed=len(confirmed),
                        no_photo=len(core.poi_ids) - len(confirmed),
                        visited_no_photo=len(core.visited - confirmed))
        first, self._first = self._first, False
        return {"t": round(now_s, 3), "reset": first, "view": view,
                "events": [e for e in events if e.get("kind") != "poi_visited"],
                "visits": visits, "photos": photos, "tracks": tracks, "tours": tours}

    # ---- photos -----------------------------------------------------------------------

    def _new_photos(self) -> list[list[Any]]:
        """The photos received since the previous frame, as :data:`PHOTO_FIELDS` lists
        (what a photo confirms is decided when it arrives, so each is sent once)."""
        book = self.core.photos
        new = book.photos[self._photos:]
        self._photos = len(book.photos)
        out = []
        for c in new:
            row = self._photo(c)
            out.append(row)
            seen = self._seen.get(c.uav)
            if seen is not None:
                seen.photos += 1
                if row[6] == "c":
                    seen.photographed += 1
        return out

    def _photo(self, c: Capture) -> list[Any]:
        core = self.core
        e, n, _ = core.frame.point_to_enu(c.lat_deg, c.lon_deg)
        poi = c.poi_id if c.poi_id in core.pois_m else None
        if poi is None:
            dist, status = c.distance_m, "n"
        else:
            pe, pn = core.pois_m[poi]
            dist = math.hypot(e - pe, n - pn)
            status = ("c" if core.photos.confirmed.get(poi) is c else
                      "r" if dist <= core.photos.tolerance_m else "f")
        return [c.uav, c.image_index, poi, _r(e), _r(n),
                None if dist is None else _r(dist), status]

    # ---- per UAV ----------------------------------------------------------------------

    @staticmethod
    def _new_track(st: UavStatus, seen: _Seen) -> list[list[float]]:
        if len(st.track) < seen.track:  # restored or restarted: start over
            seen.track = 0
        out = []
        for p in st.track[seen.track:]:
            e, n = p[1], p[2]
            last = seen.last_point
            if last is None or math.hypot(e - last[0], n - last[1]) >= TRACK_STEP_M:
                seen.last_point = (e, n)
                out.append([_r(e), _r(n)])
        seen.track = len(st.track)
        return out

    @staticmethod
    def _tour(st: UavStatus, serial: int) -> dict[str, Any]:
        t = st.tour
        if t is None:
            return {"serial": serial, "revision": None, "path": [], "history_m": [],
                    "length_m": None, "solve_s": None, "generations": None}
        return {"serial": serial, "revision": t.revision,
                "path": [[_r(x), _r(y)] for x, y in t.path_enu_m],
                "poi_order": list(t.poi_order),
                "history_m": [round(h, 1) for h in t.history_m],
                "length_m": round(t.length_m, 1), "solve_s": round(t.solve_s, 4),
                "generations": t.generations,
                "sorties": None if t.sorties is None else [list(x) for x in t.sorties]}

    def _uav(self, st: UavStatus, seen: _Seen, now_s: float) -> tuple[dict[str, Any],
                                                                       float | None]:
        last = st.last
        row: dict[str, Any] = {
            "id": st.uav, "state": st.state, "alive": st.alive, "recalled": st.recalled,
            # seconds since it was last heard while out of contact, else None
            "contact_s": None if not st.out_of_contact else
            round(now_s - (st.contact_lost_s or now_s), 1),
            "visited": len(set(st.visited) & st.assigned_ever),
            "assigned": len(st.assigned_ever), "flown_km": round(st.flown_m / 1000, 3),
            "message": st.message, "sortie": sortie_text(st),
        }
        if self.core.camera:
            row.update(photos=seen.photos, photographed=seen.photographed)
        if last is None or st.last_enu_m is None:
            row.update(pos=None, mode="", battery_pct=None)
            return row, self._eta(st, seen, None)
        ve, vn, vu = last.vel_enu_mps
        speed = math.hypot(ve, vn)
        row.update(
            pos=[_r(st.last_enu_m[0]), _r(st.last_enu_m[1])], alt_m=_r(last.alt_m),
            heading_deg=None if speed < 0.3 else round(math.degrees(math.atan2(ve, vn)) % 360,
                                                       1),
            speed_mps=_r(speed), climb_mps=_r(vu), mode=last.mode, armed=last.armed,
            battery_pct=None if last.battery_pct is None else _r(last.battery_pct),
            pos_std_m=round(last.pos_std_m, 2), vehicle_t_s=_r(last.t_s))
        if st.last_rx_s is not None:
            if seen.rate_ref is None or last.t_s < seen.rate_ref[1]:
                seen.rate_ref = (st.last_rx_s, last.t_s)
            elif st.last_rx_s - seen.rate_ref[0] >= RATE_WINDOW_S:
                seen.rate = (last.t_s - seen.rate_ref[1]) / (st.last_rx_s - seen.rate_ref[0])
                seen.rate_ref = (st.last_rx_s, last.t_s)
        eta = self._eta(st, seen, np.asarray(st.last_enu_m, dtype=float))
        row["eta_s"] = None if eta is None else round(eta, 1)
        return row, eta

    def _eta(self, st: UavStatus, seen: _Seen, here: np.ndarray | None) -> float | None:
        """Wall seconds until ``st`` has visited its PoIs left and is back over its pad,
        at cruise speed along its tour's order (None: unknown, e.g. no tour yet); flown
        in sorties, each of those left from the pad and back, with a battery swap
        (``swap_s``) between two."""
        if st.terminal:
            return 0.0
        if st.tour is None or seen.rate is None or seen.rate <= 0:
            return None
        a = st.assignment
        left = self.core.unvisited(st.uav)
        todo = set(left)
        flights = [list(s) for s in st.tour.sorties] if st.tour.sorties else \
            [list(st.tour.poi_order)]
        flights = [[i for i in f if i in todo] for f in flights]
        flights = [f for f in flights if f]
        stray = sorted(todo - {i for f in flights for i in f})
        if stray:
            flights = [*flights[:-1], [*(flights[-1] if flights else []), *stray]]
        pad = np.asarray(a.pad_enu_m, dtype=float)
        start = here if here is not None else pad
        dist = 0.0
        for k, f in enumerate(flights or [[]]):  # each sortie from the pad back to it
            pts = [self.core.pois_m[i] for i in f] + [a.pad_enu_m]
            path = np.vstack([(start if k == 0 else pad)[None, :],
                              np.asarray(pts, dtype=float)])
            dist += float(np.hypot(*np.diff(path, axis=0).T).sum())
        swaps = 0.0 if a.energy is None else a.energy.swap_s * max(len(flights) - 1, 0)
        return (dist / a.speed_mps + swaps) / seen.rate

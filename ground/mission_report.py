"""``ground-station report STATE_DIR``: mission-report.png and mission-report.md from a
recorded mission (:func:`~uavcov.ground.mission_record.load_record`).

:func:`uav_rows`, :func:`coverage` and :func:`report_markdown` are pure (a
:class:`~uavcov.ground.mission_record.MissionRecord` in, plain values or text out);
:func:`mission_figure` draws the figure to one PNG and :func:`write_mission_report`
does the whole job. docs/report.md describes the panels and the sections.

The figure (matplotlib's object API on an Agg canvas, as :mod:`uavcov.ground.figures`):
(a) each UAV's planned tours (dashed: the last revision; dotted: earlier ones) and flown
track (solid) over the region, the no-fly zones and the base; (b) the coverage map: each
PoI's sensor footprint filled in the colour of the UAV that visited it, unvisited ones
outlined red and cross-hatched (on a camera mission: filled in the colour of the UAV
whose photo confirmed it, the PoIs visited without a photo hatched orange, and every
photo a small diamond); (c) a timeline per UAV: its states over mission time as bars,
ticks for PoI visits, re-plans as vertical lines, losses and warnings as markers. UAV
colours are those of plan.png and flight.png (tab10 in fleet order).

On a camera mission the Markdown also names the camera (GSD, altitude, footprint,
overlaps), counts each UAV's photos and lists the PoIs without a confirmed photo; a
mission without a camera is reported as before.
"""

from __future__ import annotations

import datetime as dt
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection, PathCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.path import Path as MplPath
from matplotlib.ticker import MaxNLocator
from numpy.typing import NDArray
from shapely.geometry.base import BaseGeometry

from uavcov.common.footprint import format_coverage

from .captures import CAPTURE_TOLERANCE_M
from .figures import _draw_base, _draw_context, _outline, _paths, _uav_colours
from .flight_outputs import _limits, _style_map
from .mission_record import CameraRecord, MissionRecord, load_record

__all__ = [
    "FIGURE_DPI",
    "FIGURE_NAME",
    "MARKDOWN_NAME",
    "STATE_COLOURS",
    "Coverage",
    "UavRow",
    "camera_text",
    "coverage",
    "figure_size_in",
    "mission_figure",
    "report_markdown",
    "uav_rows",
    "unphotographed",
    "write_mission_report",
]

Rgba = tuple[float, float, float, float]

FIGURE_NAME = "mission-report.png"
MARKDOWN_NAME = "mission-report.md"
FIGURE_DPI = 100

#: Timeline colour of each UAV state (any other state is drawn grey); the states in
#: :data:`_HATCHED` are hatched too (no agent, or given up).
STATE_COLOURS: dict[str, str] = {
    "not joined": "#f0f0f0", "offline": "#ffffff", "waiting": "#d9d9d9",
    "solving": "#fdd49e", "uploading": "#fdae6b", "ready": "#c7e9c0", "flying": "#41ab5d",
    "paused": "#ffd92f", "returning": "#6baed6", "holding": "#9ecae1",
    "landing": "#2171b5", "landed": "#9e9ac8", "done": "#6a51a3", "recalled": "#fd8d3c",
    "failed": "#d62728", "lost": "#fcbba1",
}
_OTHER_STATE = "#969696"
_HATCHED: dict[str, tuple[str | None, str]] = {"offline": ("///", "#bdbdbd"),
                                               "lost": ("xx", "#67000d")}
_UNVISITED_RED = "#d62728"
_NO_PHOTO_AMBER = "#e69f00"   # visited, but no photo of it was confirmed
_FIG_WIDTH_IN = 16.0
_MAPS_IN = 6.9          # height of the map row
_TOP_IN, _GAP_IN, _BOTTOM_IN = 0.95, 1.0, 1.25
_ROW_IN = 0.36          # timeline height per UAV
_TITLE_Y = 1.015
_MAX_TRACK_POINTS = 10000
_MAX_LISTED = 20        # problems listed one by one per kind in the Markdown
_LEGEND_UAVS = 10       # larger fleets get no per-UAV legend lines on the maps


# ------------------------------------------------------------------------ pure views


@dataclass(frozen=True)
class UavRow:
    """One UAV's line of the report: ``state``, PoIs assigned (every revision) and
    visited, ``planned_tour_m`` (its last tour), ``flown_m``, ``ga_solve_s`` (last
    tour), ``battery_end_pct``, ``revision`` (last assignment); None when unknown. On a
    camera mission ``photos`` (its photos the ground received) and ``pois_photographed``
    (the PoIs they confirmed); None without a camera."""

    uav: int
    state: str
    pois_assigned: int
    pois_visited: int
    planned_tour_m: float | None
    flown_m: float
    ga_solve_s: float | None
    battery_end_pct: float | None
    revision: int
    photos: int | None = None
    pois_photographed: int | None = None


@dataclass(frozen=True)
class Coverage:
    """PoIs ``visited`` of ``total``; on a camera mission ``photographed`` (the PoIs with
    a confirmed photo: what covers a PoI there; None without a camera). ``area_fraction``:
    the share of the region less its no-fly zones that the covered PoIs' footprints
    cover (None without region or footprint)."""

    visited: int
    total: int
    area_fraction: float | None
    photographed: int | None = None

    @property
    def covered(self) -> int:
        """The PoIs covered: photographed on a camera mission, else visited."""
        return self.visited if self.photographed is None else self.photographed

    @property
    def fraction(self) -> float:
        return self.covered / self.total if self.total else 1.0


def _final(record: MissionRecord) -> bool:
    """Whether report.json describes the record's current state (not a running mission's
    stale report of an earlier interruption)."""
    return record.report is not None and record.state != "running"


def uav_rows(record: MissionRecord) -> list[UavRow]:
    """One row per UAV in fleet order: report.json's figures when the mission has ended
    or was interrupted, else computed from the record."""
    reported = {}
    if _final(record) and record.report is not None:
        reported = {u["uav"]: u for u in record.report.get("uavs") or ()
                    if isinstance(u, dict) and isinstance(u.get("uav"), int)}
    spans = record.state_spans()
    visits = record.visits()
    camera = record.camera is not None
    by_photo = record.photographed_by() if camera else {}
    rows = []
    for uav in record.uav_ids:
        r = reported.get(uav)
        photos: int | None = None
        confirmed: int | None = None
        if camera:
            photos = sum(1 for p in record.photos if p.uav == uav)
            confirmed = sum(1 for u in by_photo.values() if u == uav)
            if r is not None and isinstance(r.get("captures"), int):
                photos = int(r["captures"])
                if isinstance(r.get("pois_captured"), int):
                    confirmed = int(r["pois_captured"])
        if r is not None:
            rows.append(UavRow(
                uav=uav, state=str(r.get("state", "?")),
                pois_assigned=int(r.get("pois_assigned", 0)),
                pois_visited=int(r.get("pois_visited", 0)),
                planned_tour_m=_opt_float(r.get("planned_tour_m")),
                flown_m=float(r.get("flown_distance_m") or 0.0),
                ga_solve_s=_opt_float(r.get("ga_solve_s")),
                battery_end_pct=_opt_float(r.get("battery_end_pct")),
                revision=int(r.get("revision", 0)), photos=photos,
                pois_photographed=confirmed))
            continue
        assigned = record.assigned_ever(uav)
        tours = record.tours.get(uav, ())
        track = record.tracks.get(uav)
        revs = record.assignments.get(uav, ())
        own = {v.poi for v in visits if v.uav == uav}
        rows.append(UavRow(
            uav=uav, state=spans[uav][-1].state if spans.get(uav) else "?",
            pois_assigned=len(assigned), pois_visited=len(own & assigned),
            planned_tour_m=tours[-1].length_m if tours else None,
            flown_m=track.flown_m if track is not None else 0.0,
            ga_solve_s=tours[-1].solve_s if tours else None,
            battery_end_pct=track.battery_end_pct if track is not None else None,
            revision=revs[-1].revision if revs else 0, photos=photos,
            pois_photographed=confirmed))
    return rows


def coverage(record: MissionRecord) -> Coverage:
    """The mission's coverage: report.json's PoI counts when final, else the record's
    (on a camera mission the photographed PoIs too; the area is theirs then)."""
    camera = record.camera is not None
    photographed = len(record.photographed_by()) if camera else None
    if _final(record) and record.report is not None and isinstance(
            record.report.get("pois"), int):
        visited, total = int(record.report.get("pois_visited", 0)), int(record.report["pois"])
        if camera and isinstance(record.report.get("pois_captured"), int):
            photographed = int(record.report["pois_captured"])
    else:
        visited, total = len(record.visited_by()), len(record.poi_ids)
    area = None
    st = record.static
    foot = st.footprints_m() if st is not None else None
    if st is not None and st.region_m is not None and foot is not None and st.region_m.area:
        seen = set(record.photographed_by() if camera else record.visited_by())
        rows = [k for k, i in enumerate(st.poi_ids) if i in seen]
        union = shapely.union_all(foot[rows]) if rows else shapely.Polygon()
        # what must be covered: the region less its no-fly zones (as the planner's figure)
        must = shapely.difference(st.region_m,
                                  shapely.union_all([z.polygon for z in st.no_fly]))
        area = float(shapely.intersection(must, union).area / must.area) if must.area else 1.0
    return Coverage(visited, total, area, photographed)


def camera_text(cam: CameraRecord) -> str:
    """One line on the camera: its name (and preset), then the GSD at the altitude, the
    footprint the overlaps leave (and a photo's), the overlaps and the hold, each left
    out when unknown."""
    if cam == CameraRecord():
        return "unknown (report.json says the mission had one)"
    name = cam.name or "camera"
    head = f"{name} (preset `{cam.preset}`)" if cam.preset else name
    parts = []
    if cam.gsd_cm is not None:
        at = "" if cam.altitude_m is None else f" at {cam.altitude_m:.1f} m above the base"
        parts.append(f"GSD {cam.gsd_cm:.2f} cm/px{at}")
    elif cam.altitude_m is not None:
        parts.append(f"{cam.altitude_m:.1f} m above the base")
    if cam.footprint_m is not None:
        foot = f"footprint {cam.footprint_m[0]:.1f} x {cam.footprint_m[1]:.1f} m (east x north)"
        if cam.image_footprint_m is not None:
            foot += (f" of a {cam.image_footprint_m[0]:.1f} x {cam.image_footprint_m[1]:.1f}"
                     " m photo")
        parts.append(foot)
    if cam.front_overlap is not None and cam.side_overlap is not None:
        parts.append(f"overlaps {100 * cam.front_overlap:.0f} % front, "
                     f"{100 * cam.side_overlap:.0f} % side")
    if cam.hold_s is not None:
        parts.append(f"hold {cam.hold_s:g} s before each shot")
    return head + (": " + ", ".join(parts) if parts else "")


def _opt_float(v: object) -> float | None:
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else None


def _km(m: float | None) -> str:
    return "-" if m is None else f"{m / 1000:.2f}"


def _clock(s: float) -> str:
    if not math.isfinite(s):
        return "?"
    whole = round(s)
    return f"{whole // 3600}:{whole % 3600 // 60:02d}:{whole % 60:02d}"


def _cell(text: str) -> str:
    """Text safe inside a Markdown table cell."""
    return text.replace("|", "\\|").replace("\n", " ")


def report_markdown(record: MissionRecord, figure_name: str | None = FIGURE_NAME) -> str:
    """The Markdown summary (see docs/report.md); ``figure_name``: the PNG to link
    (relative to the Markdown file), None for none."""
    cov = coverage(record)
    started = (dt.datetime.fromtimestamp(record.started_unix_s, dt.UTC)
               .strftime("%Y-%m-%d %H:%M:%S UTC") if math.isfinite(record.started_unix_s)
               else "unknown")
    state = record.state
    if state == "running":
        state = ("running (no end recorded: the mission is still flying, or the ground "
                 "station stopped without writing its report)")
    area = "" if cov.area_fraction is None else (
        f"; footprints cover {format_coverage(cov.area_fraction)} of the region")
    cam = record.camera
    if cov.photographed is None:
        covered = f"{cov.visited} of {cov.total} PoIs ({format_coverage(cov.fraction)}){area}"
    else:
        covered = (f"{cov.photographed} of {cov.total} PoIs photographed "
                   f"({format_coverage(cov.fraction)}), {cov.visited} visited{area}")
    out = [
        f"# Mission report: {record.mission}", "",
        "| | |", "|---|---|",
        f"| Mission | {_cell(record.mission)} |",
        f"| Mission id | `{record.mission_id}` |",
        f"| Started | {started} |",
        f"| Duration | {record.duration_s:.1f} s ({_clock(record.duration_s)}) |",
        f"| Final state | {state} |",
        f"| Coverage | {covered} |",
    ]
    if cam is not None:
        out += [f"| Camera | {_cell(camera_text(cam))} |",
                f"| Photos | {_photo_count(record)} confirmed by the vehicles |"]
    out += [
        f"| UAVs | {len(record.uav_ids)} |", "",
    ]
    if figure_name is not None:
        out += [f"![tours, coverage and timeline]({figure_name})", ""]
    photo_cols = ("", "") if cam is None else (" photos | PoIs photographed |", "---:|---:|")
    out += ["## UAVs", "",
            "| UAV | state | revision | PoIs assigned | PoIs visited |" + photo_cols[0]
            + " planned tour (km) | flown (km) | GA solve (s) | battery at end (%) |",
            "|---:|---|---:|---:|---:|" + photo_cols[1] + "---:|---:|---:|---:|"]
    for r in uav_rows(record):
        solve = "-" if r.ga_solve_s is None else f"{r.ga_solve_s:.3f}"
        batt = "-" if r.battery_end_pct is None else f"{r.battery_end_pct:.0f}"
        photos = "" if cam is None else (
            f" {_opt(r.photos)} | {_opt(r.pois_photographed)} |")
        out.append(f"| {r.uav} | {r.state} | {r.revision} | {r.pois_assigned} | "
                   f"{r.pois_visited} |{photos} {_km(r.planned_tour_m)} | {_km(r.flown_m)} | "
                   f"{solve} | {batt} |")
    if cam is not None:
        out += ["", "## Photos", ""]
        out += _photo_lines(record)
    out += ["", "## Re-plans", ""]
    replans = record.replans()
    if not replans:
        out.append("None.")
    else:
        out += ["| at (s) | why | PoIs moved | nobody could take |", "|---:|---|---|---|"]
        for rp in replans:
            moved = ", ".join(f"{len(ids)} to UAV {u} ({', '.join(map(str, ids))})"
                              for u, ids in rp.moved.items()) or "none"
            left = ", ".join(map(str, rp.unassigned)) or "-"
            out.append(f"| {rp.at_s:.1f} | {_cell(rp.reason)} | {moved} | {left} |")
    unassigned = (record.report or {}).get("unassigned") if _final(record) else None
    if unassigned:
        out += ["", f"PoIs never flown by anyone: {', '.join(map(str, unassigned))}."]
    twice = (record.report or {}).get("flown_twice") if _final(record) else None
    if twice:
        out += ["", f"PoIs flown by two UAVs (one out of contact and its stand-in): "
                    f"{len(twice)} ({', '.join(map(str, twice))})."]
    out += ["", "## Warnings, failures and losses", ""]
    out += _problem_lines(record)
    out += ["", "## Operator commands", ""]
    out += _command_lines(record)
    out += ["", "## Record", "",
            f"Read from `{record.state_dir}`: "
            + ", ".join(f"`{name}`" for name in record.sources) + "."]
    for w in record.warnings:
        out.append(f"* warning: {_cell(w)}")
    return "\n".join(out) + "\n"


def _opt(n: int | None) -> str:
    return "-" if n is None else str(n)


def _final_report(record: MissionRecord, key: str) -> object:
    """report.json's ``key`` once the mission has ended or was interrupted, else None."""
    return record.report.get(key) if _final(record) and record.report is not None else None


def _photo_count(record: MissionRecord) -> int:
    """The photos the ground received: report.json's count when final, else the record's."""
    n = _final_report(record, "captures")
    return n if isinstance(n, int) and not isinstance(n, bool) else len(record.photos)


def unphotographed(record: MissionRecord) -> list[int]:
    """The PoIs without a confirmed photo: report.json's ``uncaptured`` when final, else
    the record's."""
    listed = _final_report(record, "uncaptured")
    if isinstance(listed, list) and all(isinstance(i, int) for i in listed):
        return sorted(listed)
    return list(record.unphotographed())


def _photo_lines(record: MissionRecord) -> list[str]:
    """The Photos section: the PoIs without a confirmed photo (who visited each, the
    nearest photo), the photos that confirmed nothing, the files for photogrammetry."""
    missing = unphotographed(record)
    lines: list[str] = []
    if not missing:
        lines.append("Every PoI photographed.")
    else:
        lines += [f"PoIs without a confirmed photo ({len(missing)}): "
                  + ", ".join(map(str, missing)) + ".", "",
                  "| PoI | visited by | nearest photo |", "|---:|---|---|"]
        visited = record.visited_by()
        where = {}
        if record.static is not None:
            where = {i: (float(p[0]), float(p[1]))
                     for i, p in zip(record.static.poi_ids, record.static.pois_m, strict=True)}
        for poi in missing[:_MAX_LISTED]:
            who = f"UAV {visited[poi]}" if poi in visited else "nobody"
            lines.append(f"| {poi} | {who} | {_nearest_photo(record, where.get(poi))} |")
        if len(missing) > _MAX_LISTED:
            lines += ["", f"Not listed: {len(missing) - _MAX_LISTED} more."]
    idle = [p for p in record.photos if p.confirms is None]
    if idle:
        lines += ["", f"{len(idle)} of {len(record.photos)} photos confirmed no PoI (at none, "
                  f"farther than {CAPTURE_TOLERANCE_M:g} m from the one they name, or of a "
                  "PoI photographed already)."]
    files = [name for name in ("photos.geojson", "geo.txt")
             if (record.state_dir / name).is_file()]
    if files:
        lines += ["", "Every photo, for GIS and photogrammetry: "
                  + ", ".join(f"`{name}`" for name in files) + " (see docs/report.md)."]
    return lines


def _nearest_photo(record: MissionRecord, poi_m: tuple[float, float] | None) -> str:
    """The photo taken nearest to ``poi_m`` (ENU m), as UAV, image and distance."""
    if poi_m is None:
        return "-"
    best = min(((math.hypot(p.enu_m[0] - poi_m[0], p.enu_m[1] - poi_m[1]), p)
                for p in record.photos if p.enu_m is not None),
               key=lambda dp: dp[0], default=None)
    if best is None:
        return "none"
    d, p = best
    return f"UAV {p.uav} image {p.image_index}, {d:.1f} m away"


def _command_lines(record: MissionRecord) -> list[str]:
    """The operator's commands (dashboard or CLI) and how each ended, in time order."""
    rows = [e for e in record.events if e.kind in ("command", "command_result", "recalled")]
    if not rows:
        return ["None."]
    lines = ["| at (s) | UAV | what |", "|---:|---:|---|"]
    for e in rows:
        who = "fleet" if e.uav == 0 else str(e.uav)
        lines.append(f"| {record.mission_s(e.t_unix_s):.1f} | {who} | {_cell(e.text)} |")
    return lines


def _problem_lines(record: MissionRecord) -> list[str]:
    problems = record.problems()
    if not problems:
        return ["None."]
    lines = ["| at (s) | UAV | kind | what |", "|---:|---:|---|---|"]
    shown: dict[str, int] = {}
    for e in problems:
        shown[e.kind] = shown.get(e.kind, 0) + 1
        if shown[e.kind] <= _MAX_LISTED:
            who = "fleet" if e.uav == 0 else str(e.uav)
            lines.append(f"| {record.mission_s(e.t_unix_s):.1f} | {who} | {e.kind} | "
                         f"{_cell(e.text)} |")
    more = {k: n - _MAX_LISTED for k, n in shown.items() if n > _MAX_LISTED}
    if more:
        lines += ["", "Not listed: " + ", ".join(f"{n} more {k}" for k, n in more.items())
                  + " (see events.jsonl)."]
    return lines


# ------------------------------------------------------------------------ the figure


def figure_size_in(n_uavs: int) -> tuple[float, float]:
    """(width, height) of mission-report.png in inches for a fleet of ``n_uavs``; the
    pixels are these times :data:`FIGURE_DPI`."""
    return _FIG_WIDTH_IN, _TOP_IN + _MAPS_IN + _GAP_IN + _timeline_in(n_uavs) + _BOTTOM_IN


def _timeline_in(n_uavs: int) -> float:
    return min(max(0.8 + _ROW_IN * n_uavs, 2.2), 20.0)


def mission_figure(record: MissionRecord, path: Path) -> None:
    """Draw panels (a), (b) and (c) of ``record`` (module docstring) to a PNG at ``path``."""
    uavs = list(record.uav_ids)
    colour_of = {u: _rgba(c) for u, c in zip(uavs, _uav_colours(len(uavs)), strict=True)}
    width, height = figure_size_in(len(uavs))
    fig = Figure(figsize=(width, height), dpi=FIGURE_DPI)
    FigureCanvasAgg(fig)
    maps_top = 1.0 - _TOP_IN / height
    maps_bottom = maps_top - _MAPS_IN / height
    line_top = maps_bottom - _GAP_IN / height
    grid = fig.add_gridspec(1, 2, left=0.05, right=0.985, bottom=maps_bottom, top=maps_top,
                            wspace=0.12)
    ax_tours = fig.add_subplot(grid[0, 0])
    ax_cover = fig.add_subplot(grid[0, 1])
    ax_time = fig.add_axes((0.05, _BOTTOM_IN / height, 0.935,
                            line_top - _BOTTOM_IN / height))

    st = record.static
    region = st.region_m if st is not None and st.region_m is not None else shapely.Polygon()
    outline = _outline(region)
    zones = _paths([z.polygon for z in st.no_fly]) if st is not None else []
    base = np.asarray(st.base_m if st is not None else (0.0, 0.0), dtype=float)
    pois = st.pois_m if st is not None else np.zeros((0, 2))
    drawn = _draw_tours(ax_tours, record, colour_of, outline, zones)
    _draw_base(ax_tours, (float(base[0]), float(base[1])))
    cov = coverage(record)
    _draw_coverage(ax_cover, record, colour_of, outline, zones, cov)
    _draw_base(ax_cover, (float(base[0]), float(base[1])))
    xlim, ylim = _limits(region, base, drawn, pois, fig, ax_tours)
    for ax in (ax_tours, ax_cover):
        _style_map(ax, xlim, ylim)
    _draw_timeline(ax_time, record, colour_of)
    what = "PoIs" if cov.photographed is None else "PoIs photographed"
    fig.suptitle(f"{record.mission} ({record.mission_id}): {record.state}, "
                 f"{record.duration_s:.1f} s, {cov.covered}/{cov.total} {what}",
                 parse_math=False, y=1.0 - 0.25 / height)
    tmp = path.with_name(f".{path.name}.tmp")
    fig.savefig(tmp, format="png", dpi=FIGURE_DPI)
    os.replace(tmp, path)


def _rgba(colour: NDArray[np.float64]) -> Rgba:
    return (float(colour[0]), float(colour[1]), float(colour[2]), float(colour[3]))


def _draw_tours(ax: Axes, record: MissionRecord, colour_of: dict[int, Rgba],
                outline: list[NDArray[np.float64]], zones: list[MplPath]
                ) -> list[NDArray[np.float64]]:
    """(a): planned tours and flown tracks; the polylines drawn (for the limits)."""
    _draw_context(ax, outline, zones)
    st = record.static
    if st is not None and st.pois_m.shape[0]:
        ax.plot(st.pois_m[:, 0], st.pois_m[:, 1], "o", color="#555555", markersize=2.2,
                zorder=4)
    drawn: list[NDArray[np.float64]] = []
    handles: list[Line2D] = []
    for uav, colour in colour_of.items():
        tours = [t.path_m for t in record.tours.get(uav, ()) if t.path_m.shape[0] >= 2]
        if not tours and st is not None and uav in st.planned_m:
            tours = [st.planned_m[uav]]
        if len(tours) > 1:
            ax.add_collection(LineCollection(tours[:-1], colors=[colour], linewidths=0.9,
                                             linestyles=":", alpha=0.45, zorder=4.5))
        if tours:
            ax.add_collection(LineCollection([tours[-1]], colors=[colour], linewidths=1.2,
                                             linestyles="--", alpha=0.75, zorder=5))
        drawn += tours
        track = record.tracks.get(uav)
        flown = 0.0
        if track is not None and track.enu_m.shape[0]:
            xy = track.enu_m[:: max(1, track.enu_m.shape[0] // _MAX_TRACK_POINTS), :2]
            xy = xy[np.isfinite(xy).all(axis=1)]
            if xy.shape[0]:
                ax.plot(xy[:, 0], xy[:, 1], "-", color=colour, linewidth=1.5, zorder=6)
                ax.plot([xy[-1, 0]], [xy[-1, 1]], "o", color=colour, markersize=5,
                        markeredgecolor="black", markeredgewidth=0.6, zorder=6.5)
                drawn.append(xy)
            flown = track.flown_m
        planned = record.tours[uav][-1].length_m if record.tours.get(uav) else None
        handles.append(Line2D([], [], color=colour, linewidth=1.5,
                              label=f"UAV {uav}: planned {_km(planned)} km, "
                              f"flown {flown / 1000:.2f} km"))
    if len(handles) > _LEGEND_UAVS:
        handles = []  # a large fleet: the timeline's coloured labels name the UAVs
    handles += [Line2D([], [], color="black", linestyle="--", linewidth=1.2,
                       label="planned tour (last revision)"),
                Line2D([], [], color="black", linewidth=1.5, label="flown track")]
    if any(len(v) > 1 for v in record.tours.values()):
        handles.append(Line2D([], [], color="black", linestyle=":", linewidth=0.9,
                              label="earlier revisions"))
    ax.legend(handles=handles, loc="upper left", fontsize="small", framealpha=0.85)
    ax.set_title("(a) Planned tours vs flown tracks", y=_TITLE_Y, parse_math=False)
    return drawn


def _draw_coverage(ax: Axes, record: MissionRecord, colour_of: dict[int, Rgba],
                   outline: list[NDArray[np.float64]], zones: list[MplPath],
                   cov: Coverage) -> None:
    """(b): footprints by visiting UAV, unvisited ones hatched red. On a camera mission by
    the UAV whose photo confirmed them, those visited without a photo hatched orange, and
    the photos as diamonds (hollow: one that confirmed no PoI)."""
    st = record.static
    camera = cov.photographed is not None
    visited = record.visited_by()
    by = record.photographed_by() if camera else visited
    no_photo = np.zeros(0, dtype=bool)
    if st is not None and st.pois_m.shape[0]:
        shapes = _footprint_shapes(record)
        seen = np.asarray([i in by for i in st.poi_ids], dtype=bool)
        # visited, but without a confirmed photo (camera missions only)
        no_photo = np.asarray([camera and i in visited and i not in by for i in st.poi_ids],
                              dtype=bool)
        missed = ~seen & ~no_photo
        grey = (0.55, 0.55, 0.55, 1.0)
        colours = np.asarray([colour_of.get(by[i], grey) if i in by else grey
                              for i in st.poi_ids], dtype=float).reshape(-1, 4)
        if shapes is not None:
            paths = _paths(list(shapes))
            fill = colours.copy()
            fill[:, 3] = 0.32
            edge = colours.copy()
            edge[:, 3] = 0.9
            idx = np.flatnonzero(seen)
            if idx.size:
                ax.add_collection(PathCollection([paths[k] for k in idx],
                                                 facecolors=fill[idx], edgecolors=edge[idx],
                                                 linewidths=0.6, zorder=2))
            idx = np.flatnonzero(no_photo)
            if idx.size:
                ax.add_collection(PathCollection([paths[k] for k in idx],
                                                 facecolors=(1.0, 0.93, 0.85, 0.6),
                                                 edgecolors=_NO_PHOTO_AMBER, hatch="///",
                                                 linewidths=1.4, zorder=3.4))
            idx = np.flatnonzero(missed)
            if idx.size:
                ax.add_collection(PathCollection([paths[k] for k in idx],
                                                 facecolors=(1.0, 0.9, 0.9, 0.5),
                                                 edgecolors=_UNVISITED_RED, hatch="xxx",
                                                 linewidths=1.4, zorder=3.5))
        pts = st.pois_m
        if seen.any():
            ax.scatter(pts[seen, 0], pts[seen, 1], s=10.0, c=colours[seen], linewidths=0,
                       zorder=5)
        if no_photo.any():
            ax.plot(pts[no_photo, 0], pts[no_photo, 1], "o", color=_NO_PHOTO_AMBER,
                    markerfacecolor="none", markersize=7, markeredgewidth=1.6, zorder=5.5)
        if missed.any():
            ax.plot(pts[missed, 0], pts[missed, 1], "x", color=_UNVISITED_RED, markersize=6,
                    markeredgewidth=1.6, zorder=5.5)
    if camera:
        _draw_photos(ax, record, colour_of)
    _draw_context(ax, outline, zones)
    done = "photographed" if camera else "PoIs"
    counts = {u: sum(1 for v in by.values() if v == u) for u in colour_of}
    handles: list[Patch | Line2D] = [
        Patch(facecolor=(*c[:3], 0.32), edgecolor=c, label=f"UAV {u}: {counts[u]} {done}")
        for u, c in colour_of.items()] if len(colour_of) <= _LEGEND_UAVS else []
    if no_photo.any():
        handles.append(Patch(facecolor=(1.0, 0.93, 0.85, 0.6), edgecolor=_NO_PHOTO_AMBER,
                             hatch="///", label=f"visited, no photo ({int(no_photo.sum())})"))
    missing = cov.total - len(by) - int(no_photo.sum())
    if missing > 0:
        handles.append(Patch(facecolor=(1.0, 0.9, 0.9, 0.5), edgecolor=_UNVISITED_RED,
                             hatch="xxx", label=f"unvisited ({missing})"))
    if camera and record.photos:
        handles.append(Line2D([], [], color="black", marker="D", markersize=4,
                              markerfacecolor="black", linestyle="none",
                              label=f"photo ({len(record.photos)})"))
    if handles:
        ax.legend(handles=handles, loc="upper left", fontsize="small", framealpha=0.85)
    area = "" if cov.area_fraction is None else (
        f", area {format_coverage(cov.area_fraction)}")
    what = "PoIs" if not camera else "PoIs photographed"
    ax.set_title(f"(b) Coverage: {cov.covered}/{cov.total} {what} "
                 f"({format_coverage(cov.fraction)}){area}", y=_TITLE_Y, parse_math=False)


def _draw_photos(ax: Axes, record: MissionRecord, colour_of: dict[int, Rgba]) -> None:
    """Every photo placed in the frame: a diamond in its UAV's colour, hollow when it
    confirmed no PoI."""
    grey: Rgba = (0.55, 0.55, 0.55, 1.0)
    for confirmed in (True, False):
        ps = [p for p in record.photos
              if p.enu_m is not None and (p.confirms is not None) == confirmed]
        if not ps:
            continue
        xy = np.asarray([p.enu_m for p in ps], dtype=float).reshape(-1, 2)
        col = [colour_of.get(p.uav, grey) for p in ps]
        if confirmed:
            ax.scatter(xy[:, 0], xy[:, 1], s=14.0, marker="D", c=col, edgecolors="black",
                       linewidths=0.5, zorder=6)
        else:
            ax.scatter(xy[:, 0], xy[:, 1], s=16.0, marker="D", facecolors="white",
                       edgecolors=col, linewidths=1.2, zorder=6)


def _footprint_shapes(record: MissionRecord) -> Sequence[BaseGeometry] | None:
    """Each PoI's footprint, else its Voronoi cell, else None (points only)."""
    st = record.static
    if st is None:
        return None
    foot = st.footprints_m()
    if foot is not None:
        return list(foot)
    if st.cells_m is not None:
        return [c if c is not None else shapely.Polygon() for c in st.cells_m]
    return None


def _state_style(state: str) -> tuple[str, str, str | None]:
    """Face colour, edge colour and hatch of a state's timeline bars."""
    hatch, edge = _HATCHED.get(state, (None, "#bdbdbd" if state == "not joined" else "none"))
    return STATE_COLOURS.get(state, _OTHER_STATE), edge, hatch


def _state_rank(state: str) -> int:
    """Legend order: the states of a flight in :data:`STATE_COLOURS` order, then others."""
    order = list(STATE_COLOURS)
    return order.index(state) if state in STATE_COLOURS else len(order)


def _draw_timeline(ax: Axes, record: MissionRecord, colour_of: dict[int, Rgba]) -> None:
    """(c): state bars per UAV (first UAV on top), visits, re-plans, losses, warnings."""
    uavs = list(colour_of)
    row = {u: len(uavs) - 1 - k for k, u in enumerate(uavs)}
    used: dict[str, None] = {}
    for uav, spans in record.state_spans().items():
        if uav not in row:
            continue
        for s in spans:
            used[s.state] = None
            face, edge, hatch = _state_style(s.state)
            ax.broken_barh([(record.mission_s(s.start_unix_s), s.end_unix_s - s.start_unix_s)],
                           (row[uav] - 0.35, 0.7),
                           facecolors=face, edgecolors=edge, hatch=hatch, linewidth=0.5,
                           zorder=2)
    visits = [v for v in record.visits() if v.uav in row and math.isfinite(v.t_unix_s)]
    if visits:
        ax.plot([record.mission_s(v.t_unix_s) for v in visits], [row[v.uav] for v in visits],
                "|", color="black", markersize=9, markeredgewidth=0.9, zorder=4)
    handles: list[Patch | Line2D] = [
        Patch(facecolor=face, edgecolor=edge, hatch=hatch, label=s)
        for s in sorted(used, key=_state_rank) for face, edge, hatch in [_state_style(s)]]
    if visits:
        handles.append(Line2D([], [], color="black", marker="|", linestyle="none",
                              markersize=9, label="PoI visited"))
    replans = [rp for rp in record.replans() if math.isfinite(rp.at_s)]
    for rp in replans:
        ax.axvline(rp.at_s, color="#d62728", linestyle="--", linewidth=1.2, zorder=5)
        ax.annotate(f"re-plan: UAV {rp.from_uav}", (rp.at_s, 1.0), xycoords=("data",
                    "axes fraction"), xytext=(2, 3), textcoords="offset points", ha="left",
                    fontsize="small", color="#d62728", parse_math=False, zorder=6)
    if replans:
        handles.append(Line2D([], [], color="#d62728", linestyle="--", label="re-plan"))
    for kinds, marker, colour, label in ((("uav_lost",), "X", "#67000d", "UAV given up"),
                                         (("warning", "failed"), "^", "#ff7f0e",
                                          "warning / failure")):
        evs = [e for e in record.events if e.kind in kinds and e.uav in row]
        if evs:
            ax.plot([record.mission_s(e.t_unix_s) for e in evs],
                    [row[e.uav] + 0.38 for e in evs], marker, color=colour, markersize=8,
                    markeredgecolor="white", markeredgewidth=0.6, linestyle="none",
                    zorder=6)
            handles.append(Line2D([], [], color=colour, marker=marker, linestyle="none",
                                  markersize=8, label=label))
    ax.set_yticks(range(len(uavs)), [f"UAV {u}" for u in reversed(uavs)])
    for tick, u in zip(ax.get_yticklabels(), reversed(uavs), strict=True):
        tick.set_color(colour_of[u])
        tick.set_fontweight("bold")
    ax.set_ylim(-0.6, len(uavs) - 0.4)
    ax.set_xlim(0.0, max(record.duration_s, record.mission_s(record.last_unix_s), 1e-3))
    ax.xaxis.set_major_locator(MaxNLocator(12))
    ax.set_xlabel("mission time (s)")
    ax.grid(True, axis="x", linewidth=0.3, alpha=0.6)
    ax.set_title("(c) UAV states over the mission", y=_TITLE_Y, loc="left",
                 parse_math=False)
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.5 / max(
        _timeline_in(len(uavs)) - 0.2, 1.0)), ncols=min(len(handles), 10), fontsize="small",
        frameon=False)


# ------------------------------------------------------------------------ the job


def write_mission_report(state_dir: Path, out_dir: Path | None = None) -> list[Path]:
    """Read the mission in ``state_dir`` and write mission-report.png and
    mission-report.md into ``out_dir`` (default ``state_dir``); the paths written.
    InputError (see :func:`load_record`) on a missing or malformed record."""
    record = load_record(state_dir)
    out = Path(out_dir) if out_dir is not None else Path(state_dir)
    out.mkdir(parents=True, exist_ok=True)
    png = out / FIGURE_NAME
    mission_figure(record, png)
    md = out / MARKDOWN_NAME
    link = os.path.relpath(png, md.parent)
    tmp = md.with_name(f".{md.name}.tmp")
    tmp.write_text(report_markdown(record, link), encoding="utf-8")
    os.replace(tmp, md)
    return [png, md]

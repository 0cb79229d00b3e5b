"""plan.png: the plan drawn like the paper's Figure 6, plus the meshing convergence.

Top row, maps in ENU metres: (a) "Meshing": region outline with holes, no-fly zones
hatched red, the clipped Voronoi cells, the PoIs and the base; (b) "Clusters": cells
tinted per UAV, PoIs coloured by cluster, cluster centroids as black crosses; (c) "Planned
paths": each UAV's tour in its colour from the base through its PoIs and detour points
(white diamonds) back to the base (a UAV flying in sorties: each sortie in its own dash
pattern, numbered at its farthest point). Bottom row: (d) the GA's best tour length (TPL, km) per
generation for each UAV, the paper's Figure 6 (d), with the legend; (e) CVT energy per
meshing iteration.

Uses matplotlib's object API only (a :class:`~matplotlib.figure.Figure` on an Agg
canvas): no pyplot, no global rcParams change, no mathtext, so it is safe in servers and
threads. Rendering cost is dominated by tick and text layout and by PNG encoding, so the
layout is fixed (no layout engine), titles are placed by hand and the three maps share
the same limits, widened to fill their panels (y ticks on the first only).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import shapely
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection, PathCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.path import Path as MplPath
from matplotlib.ticker import MaxNLocator, NullLocator
from numpy.typing import NDArray
from shapely.geometry.base import BaseGeometry

from uavcov.common.footprint import format_coverage

from .plan_model import Plan

__all__ = ["FIGURE_DPI", "render_plan_figure"]

#: Resolution of plan.png (dots per inch); the figure is 13 x 8 inches.
FIGURE_DPI = 100
_FIGSIZE_IN = (13.0, 8.0)
_NO_FLY_RED = "#d62728"
_CELL_GREY = "#8c8c8c"
_TITLE_Y = 1.015  # an explicit title height skips matplotlib's costly auto-placement
_DETOUR = -1
#: Dash patterns of a UAV's sorties, in flight order (then again)
_SORTIE_DASHES = ("solid", (0, (5, 2)), (0, (1, 1.5)), (0, (6, 2, 1, 2)), (0, (2, 2)),
                  (0, (8, 2, 1, 2, 1, 2)))


def render_plan_figure(plan: Plan, path: Path) -> None:
    """Draw ``plan`` to a PNG file at ``path`` (overwritten)."""
    # A fixed layout: the constrained layout engine would triple the rendering time.
    fig = Figure(figsize=_FIGSIZE_IN, dpi=FIGURE_DPI)
    FigureCanvasAgg(fig)
    rows = fig.add_gridspec(2, 1, height_ratios=(1.3, 1.0), left=0.055, right=0.985,
                            bottom=0.075, top=0.905, hspace=0.32)
    maps = rows[0].subgridspec(1, 3, wspace=0.12)
    plots = rows[1].subgridspec(1, 2, width_ratios=(2.0, 1.0), wspace=0.2)
    ax_mesh = fig.add_subplot(maps[0, 0])
    ax_clusters = fig.add_subplot(maps[0, 1])
    ax_paths = fig.add_subplot(maps[0, 2])
    ax_tpl = fig.add_subplot(plots[0, 0])
    ax_energy = fig.add_subplot(plots[0, 1])

    mission = plan.mission
    n = int(plan.pois_m.shape[0])
    cell_paths = _paths(list(plan.cells))
    colours = _uav_colours(len(plan.shares))
    labels = np.asarray(plan.labels, dtype=np.intp)
    zones = _paths([z.polygon for z in mission.no_fly])
    outline = _outline(mission.area)

    # (a) Meshing.
    _draw_context(ax_mesh, outline, zones)
    ax_mesh.add_collection(PathCollection(cell_paths, facecolors="none",
                                          edgecolors=_CELL_GREY, linewidths=0.5, zorder=2))
    ax_mesh.plot(plan.pois_m[:, 0], plan.pois_m[:, 1], "o", color="#1f3b73",
                 markersize=2.5, zorder=4)
    _draw_base(ax_mesh, mission.base_m)
    _title(ax_mesh, "(a) Meshing")

    # (b) Clusters.
    light = 0.65 * np.ones((len(plan.shares), 4)) + 0.35 * colours
    light[:, 3] = 1.0
    ax_clusters.add_collection(
        PathCollection(cell_paths, facecolors=light[labels] if n else "none",
                       edgecolors="white", linewidths=0.6, zorder=1))
    _draw_context(ax_clusters, outline, zones)
    if n:
        ax_clusters.scatter(plan.pois_m[:, 0], plan.pois_m[:, 1], s=12.0,
                            c=colours[labels], linewidths=0, zorder=4)
    if plan.shares:
        centroids = np.asarray([s.centroid_m for s in plan.shares], dtype=float)
        ax_clusters.plot(centroids[:, 0], centroids[:, 1], "x", color="black", markersize=9,
                         markeredgewidth=2.0, zorder=5)
    _draw_base(ax_clusters, mission.base_m)
    _title(ax_clusters, "(b) Clusters")

    # (c) Planned paths.
    _draw_context(ax_paths, outline, zones)
    _draw_tours(ax_paths, plan, colours, labels)
    _draw_base(ax_paths, mission.base_m)
    _title(ax_paths, "(c) Planned paths")

    # The same limits on the three maps (not shared axes: those would share the locators
    # too, and (b) and (c) need no y ticks).
    xlim, ylim = _map_limits(plan, fig, ax_mesh)
    for ax in (ax_mesh, ax_clusters, ax_paths):
        ax.set_xlim(*xlim)
        ax.set_ylim(*ylim)
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("east (m)")
        ax.xaxis.set_major_locator(MaxNLocator(5))
    ax_mesh.yaxis.set_major_locator(MaxNLocator(5))
    ax_mesh.set_ylabel("north (m)")
    for ax in (ax_clusters, ax_paths):
        ax.yaxis.set_major_locator(NullLocator())

    # (d) Tour length per GA generation, (e) convergence of the meshing.
    _draw_tpl(ax_tpl, plan, colours)
    _draw_energy(ax_energy, np.asarray(plan.energy_history, dtype=float),
                 float(mission.region.area), plan.mesh_iterations, plan.mesh_converged)
    for ax in (ax_tpl, ax_energy):
        ax.xaxis.set_major_locator(MaxNLocator(6, integer=True))
        ax.yaxis.set_major_locator(MaxNLocator(5))

    fig.suptitle(f"{mission.name}: {n} PoIs, {len(plan.shares)} UAVs, coverage "
                 f"{format_coverage(plan.coverage_fraction)} (overlap "
                 f"{100.0 * plan.overlap_fraction:.1f} %)", parse_math=False)
    fig.savefig(path, format="png", dpi=FIGURE_DPI)


def _map_limits(plan: Plan, fig: Figure,
                ax: Axes) -> tuple[tuple[float, float], tuple[float, float]]:
    """x and y limits (ENU m) around the area, the base and the tours, widened along one
    axis so that at equal aspect they fill ``ax``'s panel."""
    minx, miny, maxx, maxy = plan.mission.area.bounds
    pts = [np.asarray([plan.mission.base_m], dtype=float)]
    pts += [np.asarray(s.tour.path_m, dtype=float).reshape(-1, 2) for s in plan.shares]
    xy = np.vstack(pts)
    minx, maxx = min(minx, float(xy[:, 0].min())), max(maxx, float(xy[:, 0].max()))
    miny, maxy = min(miny, float(xy[:, 1].min())), max(maxy, float(xy[:, 1].max()))
    pad = 0.04 * max(maxx - minx, maxy - miny, 1.0)
    width, height = maxx - minx + 2 * pad, maxy - miny + 2 * pad
    box = ax.get_position()
    fig_w, fig_h = fig.get_size_inches()
    box_aspect = (box.height * fig_h) / max(box.width * fig_w, 1e-9)  # height / width
    if height / width < box_aspect:
        height = width * box_aspect
    else:
        width = height / box_aspect
    cx, cy = (minx + maxx) / 2, (miny + maxy) / 2
    return (cx - width / 2, cx + width / 2), (cy - height / 2, cy + height / 2)


def _title(ax: Axes, text: str) -> None:
    ax.set_title(text, y=_TITLE_Y, parse_math=False)


def _outline(area: BaseGeometry) -> list[NDArray[np.float64]]:
    """Every ring of the region of interest (holes included) as (m, 2) vertex arrays."""
    rings = shapely.get_rings(shapely.get_parts(_polygonal_parts(area)))
    return [np.asarray(r.coords)[:, :2] for r in rings]


def _draw_context(ax: Axes, outline: list[NDArray[np.float64]], zones: list[MplPath]) -> None:
    """The region outline (every ring, holes included) and the hatched no-fly zones."""
    ax.add_collection(LineCollection(outline, colors="black", linewidths=1.2, zorder=3))
    if zones:
        ax.add_collection(PathCollection(zones, facecolors=(1.0, 0.85, 0.85, 0.6),
                                         edgecolors=_NO_FLY_RED, hatch="////",
                                         linewidths=1.0, zorder=2.5))


def _draw_base(ax: Axes, base_m: tuple[float, float]) -> None:
    ax.plot([base_m[0]], [base_m[1]], "^", color="black", markersize=9, zorder=7)
    ax.annotate("base", base_m, xytext=(7, -4), textcoords="offset points",
                fontsize="small", zorder=7, parse_math=False)


def _draw_tours(ax: Axes, plan: Plan, colours: NDArray[np.float64],
                labels: NDArray[np.intp]) -> None:
    """Each UAV's tour polyline in its colour, its PoIs, and the detour points; a UAV
    flying in sorties has each drawn in its own dash pattern, numbered at its farthest
    point from the base."""
    paths = [np.asarray(s.tour.path_m, dtype=float).reshape(-1, 2) for s in plan.shares]
    single = [k for k, s in enumerate(plan.shares) if s.sorties is None]
    if single:
        ax.add_collection(LineCollection([paths[k] for k in single], colors=colours[single],
                                         linewidths=1.4, zorder=5))
    base = np.asarray(plan.mission.base_m, dtype=float)
    for k, share in enumerate(plan.shares):
        if share.sorties is None:
            continue
        sortie_paths = [np.asarray(p, dtype=float).reshape(-1, 2) for p in share.sorties.paths_m]
        ax.add_collection(LineCollection(
            sortie_paths, colors=[colours[k]], linewidths=1.4, zorder=5,
            linestyles=[_SORTIE_DASHES[j % len(_SORTIE_DASHES)]
                        for j in range(len(sortie_paths))]))
        for j, path in enumerate(sortie_paths):
            far = path[int(np.argmax(np.hypot(*(path - base).T)))]
            ax.annotate(str(j + 1), far, xytext=(3, 3), textcoords="offset points",
                        fontsize="x-small", fontweight="bold", color=colours[k], zorder=7,
                        parse_math=False)
    if plan.pois_m.shape[0]:
        ax.scatter(plan.pois_m[:, 0], plan.pois_m[:, 1], s=10.0, c=colours[labels],
                   linewidths=0, zorder=6)
    for k, (share, path_m) in enumerate(zip(plan.shares, paths, strict=True)):
        detours = path_m[np.asarray(share.tour.path_poi).reshape(-1) == _DETOUR]
        if detours.shape[0]:
            ax.plot(detours[:, 0], detours[:, 1], "D", markersize=4.5, markerfacecolor="white",
                    markeredgecolor=colours[k], markeredgewidth=1.1, zorder=6.5)


def _draw_tpl(ax: Axes, plan: Plan, colours: NDArray[np.float64]) -> None:
    """Best tour length (km) after each GA generation, one line per UAV, and the legend."""
    handles: list[Line2D] = []
    for k, share in enumerate(plan.shares):
        history = np.asarray(share.tour.history_m, dtype=float).reshape(-1)
        label = (f"UAV {share.uav.id} ({len(share.poi_ids)} PoIs, "
                 f"{share.tour.length_m / 1000.0:.2f} km flyable)")
        if share.sorties is not None:
            label = (f"UAV {share.uav.id} ({len(share.poi_ids)} PoIs, "
                     f"{share.tour.length_m / 1000.0:.2f} km in {share.sortie_count} sorties, "
                     f"{share.estimated_flight_s / 60.0:.0f} min with swaps)")
        if history.size:
            (line,) = ax.plot(np.arange(1, history.size + 1), history / 1000.0, "-",
                              color=colours[k], linewidth=1.3, label=label)
        else:
            line = Line2D([], [], color=colours[k], linewidth=1.3, label=label)
        handles.append(line)
    if not any(np.size(s.tour.history_m) for s in plan.shares):
        ax.text(0.5, 0.5, "no routing data", transform=ax.transAxes, ha="center")
    _title(ax, "(d) Tour length (TPL) per GA generation")
    ax.set_xlabel("generation")
    ax.set_ylabel("TPL (km)")
    ax.grid(True, linewidth=0.3, alpha=0.5)
    if handles:
        ax.legend(handles=handles, loc="upper right", ncols=1 if len(handles) <= 4 else 2,
                  fontsize="small", frameon=False)


def _draw_energy(ax: Axes, history: NDArray[np.float64], region_area_m2: float,
                 iterations: int, converged: bool) -> None:
    """CVT energy per accepted meshing iterate, as a mean squared distance (m^2)."""
    if history.size:
        steps = np.arange(1, history.size + 1)
        ax.plot(steps, history / max(region_area_m2, 1e-9), "-", color="#1f77b4",
                linewidth=1.2)
    else:
        ax.text(0.5, 0.5, "no meshing data", transform=ax.transAxes, ha="center")
    state = "converged" if converged else "not converged"
    _title(ax, "(e) Meshing convergence")
    ax.text(0.97, 0.95, f"{iterations} Voronoi evaluations\n{state}", transform=ax.transAxes,
            ha="right", va="top", fontsize="small")
    ax.set_xlabel("iterate")
    ax.set_ylabel("CVT energy / area (m\u00b2)")
    ax.grid(True, linewidth=0.3, alpha=0.5)


def _uav_colours(k: int) -> NDArray[np.float64]:
    """(k, 4) RGBA, one distinct colour per UAV (tab10, then tab20 for larger fleets)."""
    cmap = colormaps["tab10" if k <= 10 else "tab20"]
    size = 10 if k <= 10 else 20
    return np.asarray([cmap(i % size) for i in range(k)], dtype=float).reshape(k, 4)


def _polygonal_parts(geom: BaseGeometry | None) -> BaseGeometry:
    """Polygons of ``geom`` as one (Multi)Polygon, exteriors CCW and holes CW."""
    if geom is None or geom.is_empty:
        return shapely.Polygon()
    parts = [p for p in shapely.get_parts(geom)
             if isinstance(p, shapely.Polygon) and not p.is_empty]
    multi = shapely.MultiPolygon(parts) if parts else shapely.Polygon()
    oriented: BaseGeometry = shapely.orient_polygons(multi, exterior_cw=False)
    return oriented


def _paths(geoms: Sequence[BaseGeometry]) -> list[MplPath]:
    """One compound matplotlib Path per geometry (all its polygons, holes cut out)."""
    out: list[MplPath] = []
    for geom in geoms:
        rings = shapely.get_rings(shapely.get_parts(_polygonal_parts(geom)))
        if len(rings) == 0:
            out.append(MplPath(np.zeros((0, 2))))
            continue
        verts = [np.asarray(r.coords)[:, :2] for r in rings]
        codes = []
        for v in verts:
            c = np.full(v.shape[0], MplPath.LINETO, dtype=MplPath.code_type)
            c[0] = MplPath.MOVETO
            c[-1] = MplPath.CLOSEPOLY
            codes.append(c)
        out.append(MplPath(np.vstack(verts), np.concatenate(codes)))
    return out

"""plan.png: the plan drawn like the paper's Figure 6 (a)-(b), plus the meshing convergence.

Panels: (a) "Meshing" — region outline with holes, no-fly zones hatched red, the clipped
Voronoi cells, the PoIs and the base; (b) "Allocation" — cells tinted per UAV, PoIs
coloured by cluster, cluster centroids as black crosses; (c) CVT energy per meshing
iteration (log scale). Coordinates are ENU metres.

Uses matplotlib's object API only (a :class:`~matplotlib.figure.Figure` on an Agg
canvas): no pyplot, no global rcParams change, so it is safe in servers and threads.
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
from matplotlib.ticker import MaxNLocator
from numpy.typing import NDArray
from shapely.geometry.base import BaseGeometry

from uavcov.common.footprint import format_coverage

from .plan_model import Plan

__all__ = ["FIGURE_DPI", "render_plan_figure"]

#: Resolution of plan.png (dots per inch); the figure is 13 x 5 inches.
FIGURE_DPI = 110
_FIGSIZE_IN = (13.0, 5.0)
_NO_FLY_RED = "#d62728"
_CELL_GREY = "#8c8c8c"


def render_plan_figure(plan: Plan, path: Path) -> None:
    """Draw ``plan`` to a PNG file at ``path`` (overwritten)."""
    # A fixed layout: the constrained layout engine would triple the rendering time.
    fig = Figure(figsize=_FIGSIZE_IN, dpi=FIGURE_DPI)
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(1, 3, width_ratios=(1.0, 1.0, 0.62), left=0.055, right=0.985,
                            bottom=0.12, top=0.86, wspace=0.25)
    ax_mesh = fig.add_subplot(grid[0, 0])
    ax_alloc = fig.add_subplot(grid[0, 1])
    ax_energy = fig.add_subplot(grid[0, 2])

    mission = plan.mission
    n = int(plan.pois_m.shape[0])
    cell_paths = _paths(list(plan.cells))
    colours = _uav_colours(len(plan.shares))
    labels = np.asarray(plan.labels, dtype=np.intp)

    # (a) Meshing.
    _draw_context(ax_mesh, plan)
    ax_mesh.add_collection(PathCollection(cell_paths, facecolors="none",
                                          edgecolors=_CELL_GREY, linewidths=0.5, zorder=2))
    ax_mesh.plot(plan.pois_m[:, 0], plan.pois_m[:, 1], "o", color="#1f3b73",
                 markersize=2.5, zorder=4)
    _draw_base(ax_mesh, mission.base_m)
    ax_mesh.set_title("(a) Meshing")

    # (b) Allocation.
    light = 0.65 * np.ones((len(plan.shares), 4)) + 0.35 * colours
    light[:, 3] = 1.0
    ax_alloc.add_collection(PathCollection(cell_paths, facecolors=light[labels] if n else "none",
                                           edgecolors="white", linewidths=0.6, zorder=1))
    _draw_context(ax_alloc, plan)
    handles: list[Line2D] = []
    for k, share in enumerate(plan.shares):
        mine = labels == k
        (line,) = ax_alloc.plot(plan.pois_m[mine, 0], plan.pois_m[mine, 1], "o",
                                color=colours[k], markersize=3.5, zorder=4,
                                label=f"UAV {share.uav.id} ({len(share.poi_ids)} PoIs)")
        handles.append(line)
    if plan.shares:
        centroids = np.asarray([s.centroid_m for s in plan.shares], dtype=float)
        ax_alloc.plot(centroids[:, 0], centroids[:, 1], "x", color="black", markersize=9,
                      markeredgewidth=2.0, zorder=5)
    _draw_base(ax_alloc, mission.base_m)
    ax_alloc.set_title("(b) Allocation")
    if handles:
        ax_alloc.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.16),
                        ncols=min(len(handles), 4), fontsize="small", frameon=False,
                        handletextpad=0.2, columnspacing=1.0)

    minx, miny, maxx, maxy = mission.area.bounds
    bx, by = mission.base_m
    pad = 0.04 * max(maxx - minx, maxy - miny, 1.0)
    for ax in (ax_mesh, ax_alloc):
        ax.set_xlim(min(minx, bx) - pad, max(maxx, bx) + pad)
        ax.set_ylim(min(miny, by) - pad, max(maxy, by) + pad)
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("east (m)")
        ax.set_ylabel("north (m)")

    # (c) Convergence of the meshing.
    _draw_energy(ax_energy, np.asarray(plan.energy_history, dtype=float),
                 float(mission.region.area), plan.mesh_iterations, plan.mesh_converged)
    for ax in (ax_mesh, ax_alloc, ax_energy):
        ax.xaxis.set_major_locator(MaxNLocator(5))
        ax.yaxis.set_major_locator(MaxNLocator(5))

    fig.suptitle(f"{mission.name}: {n} PoIs, coverage {format_coverage(plan.coverage_fraction)}"
                 f" (overlap {100.0 * plan.overlap_fraction:.1f} %)")
    fig.savefig(path, format="png", dpi=FIGURE_DPI)


def _draw_context(ax: Axes, plan: Plan) -> None:
    """The region outline (every ring, holes included) and the hatched no-fly zones."""
    rings = shapely.get_rings(shapely.get_parts(_polygonal_parts(plan.mission.area)))
    segments = [np.asarray(r.coords)[:, :2] for r in rings]
    ax.add_collection(LineCollection(segments, colors="black", linewidths=1.2, zorder=3))
    zones = [z.polygon for z in plan.mission.no_fly]
    if zones:
        ax.add_collection(PathCollection(_paths(zones), facecolors=(1.0, 0.85, 0.85, 0.6),
                                         edgecolors=_NO_FLY_RED, hatch="////",
                                         linewidths=1.0, zorder=2.5))


def _draw_base(ax: Axes, base_m: tuple[float, float]) -> None:
    ax.plot([base_m[0]], [base_m[1]], "^", color="black", markersize=9, zorder=6)
    ax.annotate("base", base_m, xytext=(7, -4), textcoords="offset points",
                fontsize="small", zorder=6)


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
    ax.set_title("(c) Meshing convergence")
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

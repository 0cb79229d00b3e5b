"""One UAV's closed, flyable tour from the base (paper step 3), as the ground and the agent
both solve it (pure).

:func:`tour_solver` picks the GA the ``[routing]`` settings ask for;
:func:`flyable_route` expands a solved tour into the polyline actually flown (detour
points around the no-fly zones included); :func:`solve_route` does both for a base and a
set of PoIs: the shortest *flyable* distances (:class:`~.flyable.FlyableSpace`), the GA
on them, and the expansion. The ground planner routes every cluster with the first two;
the onboard agent re-solves its own assignment with the third.

Everything is ENU metres; the randomness comes from the injected generator alone (the GA's
wall time, ``solve_s``, is the only figure that is not reproducible).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from shapely.geometry import Polygon

from uavcov.common.mission import RoutingSettings

from .flyable import FlyableSpace
from .progress import ProgressFn
from .tsp_ga import TourResult, solve_enhanced, solve_paper

__all__ = ["BASE_VERTEX", "DETOUR_VERTEX", "RouteResult", "TourSolver", "flyable_route",
           "solve_route", "tour_solver"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
TourSolver = Callable[[FloatArray, np.random.Generator], TourResult]
"""``solver(dist (k, k), rng) -> TourResult``: a closed tour from node 0 (the base)."""

#: ``path_poi`` tag of the base (the first and the last vertex of a route)
BASE_VERTEX = -2
#: ``path_poi`` tag of a detour point around a no-fly zone
DETOUR_VERTEX = -1


@dataclass(frozen=True)
class RouteResult:
    """A closed tour base -> PoIs -> base, made flyable.

    ``poi_order``: PoI ids in flight order; ``path_m``: (m, 2) ENU polyline from the base
    back to the base, detour points included; ``path_poi``: (m,) the PoI id at each vertex,
    :data:`DETOUR_VERTEX` (-1) for a detour point and :data:`BASE_VERTEX` (-2) for the base;
    ``length_m``: the polyline's length; ``solve_s``: GA wall time; ``generations``: GA
    generations run; ``history_m``: (generations,) best tour length after each (on the
    flyable distances, so its last value is ``length_m`` up to rounding).
    """

    poi_order: tuple[int, ...]
    path_m: FloatArray
    path_poi: IntArray
    length_m: float
    solve_s: float
    generations: int
    history_m: FloatArray


def tour_solver(routing: RoutingSettings, progress: ProgressFn | None = None) -> TourSolver:
    """The GA the routing settings ask for, as ``solver(dist, rng) -> TourResult``;
    every solve reports to ``progress`` (see :mod:`.progress`)."""
    if routing.ga == "paper":
        population = routing.population or 20
        generations = routing.generations or 100

        def paper(dist: FloatArray, rng: np.random.Generator) -> TourResult:
            return solve_paper(dist, rng, population=population, generations=generations,
                               progress=progress)

        return paper
    population = routing.population or 8
    max_generations = routing.generations or 100_000
    budget = routing.time_budget_s

    def enhanced(dist: FloatArray, rng: np.random.Generator) -> TourResult:
        return solve_enhanced(dist, rng, population=population,
                              max_generations=max_generations, time_budget_s=budget,
                              progress=progress)

    return enhanced


def flyable_route(order: NDArray[np.integer], result: TourResult, space: FlyableSpace,
                  nodes_m: FloatArray, poi_ids: Sequence[int] | None = None) -> RouteResult:
    """Expand a solved tour into the flown path with its detours.

    ``nodes_m``: (n + 1, 2) the base then the n PoIs; ``order``: PoI indices (0-based, into
    the n PoIs) in flight order; ``result``: the GA's answer (for its timings and
    history); ``poi_ids``: (n,) the PoIs' ids (default: their indices). Raises ValueError
    when a leg has no flyable path.
    """
    idx = np.asarray(order, dtype=np.intp)
    cycle = np.concatenate([[0], idx + 1]).astype(np.intp)
    path, vertex_node = space.route(nodes_m, [int(i) for i in cycle])
    if poi_ids is None:
        poi_of_node = vertex_node - 1
        poi_order = tuple(int(i) for i in idx)
    else:
        ids = np.asarray(poi_ids, dtype=np.intp).reshape(-1)
        if ids.shape[0] != nodes_m.shape[0] - 1:
            raise ValueError(f"{ids.shape[0]} poi_ids for {nodes_m.shape[0] - 1} PoIs")
        poi_of_node = ids[np.clip(vertex_node - 1, 0, None)] if ids.size else vertex_node - 1
        poi_order = tuple(int(i) for i in ids[idx])
    path_poi = np.where(vertex_node > 0, poi_of_node,
                        np.where(vertex_node == 0, BASE_VERTEX, DETOUR_VERTEX))
    length = float(np.hypot(*np.diff(path, axis=0).T).sum()) if path.shape[0] > 1 else 0.0
    return RouteResult(
        poi_order=poi_order,
        path_m=path,
        path_poi=np.asarray(path_poi, dtype=np.intp),
        length_m=length,
        solve_s=result.seconds,
        generations=result.generations,
        history_m=result.history,
    )


def solve_route(base_m: ArrayLike, pois_m: ArrayLike, poi_ids: Sequence[int],
                no_fly: Sequence[Polygon | Sequence[tuple[float, float]]],
                routing: RoutingSettings, rng: np.random.Generator, *,
                progress: ProgressFn | None = None) -> RouteResult:
    """The closed flyable tour from ``base_m`` (2,) through ``pois_m`` (n, 2).

    ``poi_ids`` (n,) name the PoIs; ``no_fly`` holds the no-fly zones as shapely polygons
    or rings of (x, y) vertices (ENU m); ``routing`` picks the GA and the detour clearance;
    ``rng`` is the only source of randomness. With no PoI the route is the base alone
    (length 0, no generation); ``progress`` follows the GA (see :mod:`.progress`).
    Raises ValueError naming the point when the base or a PoI lies inside a zone or
    cannot be reached, or when the inputs disagree in shape.
    """
    base = np.asarray(base_m, dtype=np.float64).reshape(2)
    pois, ids, space = _inputs(pois_m, poi_ids, no_fly, routing)
    nodes_m = np.vstack([base[None, :], pois])
    names = ["base", *(f"PoI {i}" for i in ids)]
    space.check_points(nodes_m, names)
    if not ids:  # nothing to visit: base -> base, as the planner routes an empty cluster
        empty = TourResult(np.zeros(1, dtype=np.intp), 0.0, np.zeros(0), 0, 0.0)
        return flyable_route(np.zeros(0, dtype=np.intp), empty, space, nodes_m, ids)
    dist = space.distances(nodes_m, names)
    result = tour_solver(routing, progress)(dist, rng)
    order = np.asarray(result.order[1:], dtype=np.intp) - 1
    return flyable_route(order, result, space, nodes_m, ids)


def _inputs(pois_m: ArrayLike, poi_ids: Sequence[int],
            no_fly: Sequence[Polygon | Sequence[tuple[float, float]]],
            routing: RoutingSettings) -> tuple[FloatArray, list[int], FlyableSpace]:
    """The PoIs as an (n, 2) array, their ids, and the flyable space around the zones;
    ValueError when ids and positions disagree in number."""
    pois = np.asarray(pois_m, dtype=np.float64).reshape(-1, 2)
    ids = [int(i) for i in poi_ids]
    if len(ids) != pois.shape[0]:
        raise ValueError(f"{len(ids)} poi_ids for {pois.shape[0]} PoI positions")
    zones = [z if isinstance(z, Polygon) else Polygon(z) for z in no_fly]
    return pois, ids, FlyableSpace(zones, clearance_m=routing.clearance_m)


def solve_open_route(start_m: ArrayLike, end_m: ArrayLike, pois_m: ArrayLike,
                     poi_ids: Sequence[int],
                     no_fly: Sequence[Polygon | Sequence[tuple[float, float]]],
                     routing: RoutingSettings, rng: np.random.Generator, *,
                     progress: ProgressFn | None = None) -> RouteResult:
    """The flyable path from ``start_m`` (2,) through ``pois_m`` (n, 2) to ``end_m`` (2,),
    e.g. from where a UAV is when it is re-planned in flight, to its pad.

    Solved as a closed tour in which the edge end -> start is forced (every other edge at
    either of them costs a constant more, so a tour without it costs more than any tour
    with it). ``path_m`` runs start -> ... -> end; its first and last vertices are tagged
    :data:`BASE_VERTEX`. ``progress`` and ValueError as for :func:`solve_route`.
    """
    start = np.asarray(start_m, dtype=np.float64).reshape(2)
    end = np.asarray(end_m, dtype=np.float64).reshape(2)
    pois, ids, space = _inputs(pois_m, poi_ids, no_fly, routing)
    nodes_m = np.vstack([start[None, :], end[None, :], pois])
    names = ["the UAV's position", "its pad", *(f"PoI {i}" for i in ids)]
    space.check_points(nodes_m, names)
    if ids:
        dist = space.distances(nodes_m, names)
        forced = dist.copy()
        big = float(dist.max()) * nodes_m.shape[0] + 1.0
        forced[:2, 2:] += big
        forced[2:, :2] += big
        forced[0, 1] = forced[1, 0] = 0.0
        result = tour_solver(routing, progress)(forced, rng)
        cycle = [int(i) for i in result.order]
        rest = cycle[1:]
        if rest and rest[0] == 1:  # the forced edge is first: fly the cycle the other way
            rest = rest[::-1]
        order = [0, *(i for i in rest if i != 1), 1]
    else:
        result = TourResult(np.zeros(1, dtype=np.intp), 0.0, np.zeros(0), 0, 0.0)
        order = [0, 1]
    path, vertex_node = space.route(nodes_m, order)
    last = int(np.flatnonzero(vertex_node == 1)[-1])  # drop the closing leg end -> start
    path, vertex_node = path[:last + 1], vertex_node[:last + 1]
    ids_arr = np.asarray(ids, dtype=np.intp)
    poi_of_node = ids_arr[np.clip(vertex_node - 2, 0, None)] if ids else vertex_node
    path_poi = np.where(vertex_node >= 2, poi_of_node,
                        np.where(vertex_node >= 0, BASE_VERTEX, DETOUR_VERTEX))
    length = float(np.hypot(*np.diff(path, axis=0).T).sum()) if path.shape[0] > 1 else 0.0
    return RouteResult(
        poi_order=tuple(int(ids_arr[i - 2]) for i in order[1:-1]),
        path_m=path, path_poi=np.asarray(path_poi, dtype=np.intp), length_m=length,
        solve_s=result.seconds, generations=result.generations, history_m=result.history)

"""Planning a mission (pure): mesh the region, split the PoIs among the fleet, route each UAV.

``plan_mission`` reads no file and opens no socket; its clock is injected (only for the
timings it reports) and its randomness comes from ``mission.seed`` alone, so the same
mission gives the same PoIs, clusters and tours bit for bit.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from uavcov.common.camera import CameraPlan
from uavcov.common.errors import InfeasibleMissionError
from uavcov.common.footprint import union_coverage
from uavcov.common.mission import Mission
from uavcov.common.planning.allocation import AllocateFn, allocate
from uavcov.common.planning.coverage import cover_region
from uavcov.common.planning.flyable import FlyableSpace
from uavcov.common.planning.lloyd import mesh
from uavcov.common.planning.makespan import balance_makespan, solve_cluster_tours
from uavcov.common.planning.progress import PlanProgress
from uavcov.common.planning.routing import TourSolver, flyable_route, tour_solver
from uavcov.common.planning.tour_time import estimated_flight_s
from uavcov.common.planning.tsp_ga import TourResult
from uavcov.common.planning.voronoi import Domain, PriorityZone, clipped_voronoi

from .plan_model import Plan, UavShare, UavTour

__all__ = ["plan_mission", "tour_solver"]  # tour_solver lives in common.planning.routing

FloatArray = NDArray[np.float64]

NO_PROGRESS = PlanProgress()


def _nothing() -> None:
    pass


def plan_mission(
    mission: Mission,
    *,
    clock: Callable[[], float] = time.perf_counter,
    allocate_fn: AllocateFn = allocate,
    progress: PlanProgress = NO_PROGRESS,
    solver_ready: Callable[[], None] = _nothing,
) -> Plan:
    """Mesh, cluster and route a mission. Raises InfeasibleMissionError with the numbers.

    ``allocate_fn`` computes the K-means clusters (by default :func:`allocate`, in this
    process); ``progress`` follows the meshing and every GA solve (nothing by default);
    ``solver_ready`` is called once after meshing, before the first tour is solved (the
    shell waits there for the route solver's compiled kernels, see
    :mod:`uavcov.common.solver_warmup`).
    """
    timings: dict[str, float] = {}
    t0 = clock()
    zones = tuple(PriorityZone(p.polygon, p.weight) for p in mission.priority)
    domain = Domain(mission.region, zones)
    rng = np.random.default_rng(mission.seed)
    settings = mission.mesh
    if settings.pois is None:
        try:
            search = cover_region(domain, mission.footprint, rng, method=settings.method,
                                  max_iterations=settings.max_iterations,
                                  tolerance_m=settings.tolerance_m, min_pois=len(mission.fleet),
                                  progress=progress.mesh)
        except ValueError as exc:
            raise InfeasibleMissionError(f"{mission.source}: meshing.pois: auto: {exc};"
                                         " use a larger footprint or split the region") from None
        pois_m, mesh_result = search.pois_m, search.mesh
    else:
        mesh_result = mesh(domain, settings.pois, rng, method=settings.method,
                           max_iterations=settings.max_iterations,
                           tolerance_m=settings.tolerance_m, progress=progress.mesh)
        pois_m = mesh_result.pois_m
    if pois_m is mesh_result.pois_m:
        cells = mesh_result.cells
    else:  # the coverage search moved the PoIs after meshing
        moments = clipped_voronoi(pois_m, domain, with_cells=True)
        assert moments.cells is not None
        cells = moments.cells
    t1 = clock()
    timings["meshing_s"] = t1 - t0

    covered, overlap = union_coverage(domain.region, mission.footprint.polygons_at(pois_m))
    t2 = clock()
    timings["coverage_s"] = t2 - t1

    space = FlyableSpace([z.polygon for z in mission.no_fly],
                         clearance_m=mission.routing.clearance_m)
    nodes_m = np.vstack([np.asarray(mission.base_m, dtype=float)[None, :], pois_m])
    names = ["base", *(f"PoI {i}" for i in range(pois_m.shape[0]))]
    try:
        space.check_points(nodes_m, names)
        dist = space.distances(nodes_m, names)
    except ValueError as exc:
        raise InfeasibleMissionError(f"{mission.source}: no_fly: {exc}") from None
    timings["flyable_distances_s"] = clock() - t2

    solver_ready()
    t3 = clock()

    labels, shares = _allocate_and_route(mission, pois_m, dist, space, nodes_m, allocate_fn,
                                         tour_solver(mission.routing, progress.route))
    timings["allocation_and_routing_s"] = clock() - t3
    _check_flyable(mission, shares)

    return Plan(
        mission=mission,
        pois_m=pois_m,
        pois_geo=mission.frame.to_geodetic(pois_m),
        cells=cells,
        labels=labels,
        shares=shares,
        mesh_iterations=mesh_result.iterations,
        mesh_converged=mesh_result.converged,
        energy_history=mesh_result.energy_history,
        coverage_fraction=covered,
        overlap_fraction=overlap,
        lower_bound_pois=mission.footprint.lower_bound_pois(domain.area_m2),
        timings_s=timings,
    )


def _allocate_and_route(
    mission: Mission, pois_m: FloatArray, dist: FloatArray, space: FlyableSpace,
    nodes_m: FloatArray, allocate_fn: AllocateFn, solver: TourSolver,
) -> tuple[NDArray[np.intp], tuple[UavShare, ...]]:
    """Cluster the PoIs, give each cluster to a UAV, solve (``solver``) and expand each
    UAV's tour."""
    fleet = mission.fleet
    k = len(fleet)
    autonomy = np.array([u.autonomy_m for u in fleet])
    speeds = np.array([u.speed_mps for u in fleet])
    reserve = mission.allocation.reserve_fraction
    limits = np.array([u.endurance_s for u in fleet]) * (1.0 - reserve)
    rng = np.random.default_rng([mission.seed, 3])  # the routing stream
    mode = mission.allocation.mode
    alloc = allocate_fn(pois_m, autonomy, mission.seed,
                        "balanced" if mode == "balanced" else "kmeans")
    if mode == "balanced":
        labels = alloc.labels.copy()
        tours, orders = solve_cluster_tours(dist, labels, k, rng, solver)
    else:
        tours, orders = solve_cluster_tours(dist, alloc.labels, k, rng, solver)
        cluster_of_uav = _match_clusters(tours, autonomy)
        uav_of_cluster = np.argsort(cluster_of_uav)
        labels = uav_of_cluster[alloc.labels]
        tours = tuple(tours[c] for c in cluster_of_uav)
        orders = tuple(orders[c] for c in cluster_of_uav)
        if mode == "makespan":
            base = np.asarray(mission.base_m, dtype=float)
            angles = np.arctan2(pois_m[:, 1] - base[1], pois_m[:, 0] - base[0])
            balanced = balance_makespan(dist, labels, speeds, limits, rng, solver=solver,
                                        angles_rad=angles)
            labels, tours, orders = balanced.labels, balanced.tours, balanced.orders
    shares = []
    for j, uav in enumerate(fleet):
        ids = np.flatnonzero(labels == j)
        centre = pois_m[ids].mean(axis=0) if ids.size else np.asarray(mission.base_m)
        shares.append(UavShare(
            uav=uav,
            poi_ids=tuple(int(i) for i in ids),
            centroid_m=(float(centre[0]), float(centre[1])),
            tour=_flyable_tour(orders[j], tours[j], uav.speed_mps, mission.camera, space,
                               nodes_m),
        ))
    return np.asarray(labels, dtype=np.intp), tuple(shares)


def _flyable_tour(order: NDArray[np.intp], result: TourResult, speed_mps: float,
                  camera: CameraPlan | None, space: FlyableSpace,
                  nodes_m: FloatArray) -> UavTour:
    """Expand a tour (PoI indices in flight order) into the flown path with detours."""
    route = flyable_route(order, result, space, nodes_m)
    return UavTour(
        poi_order=route.poi_order,
        path_m=route.path_m,
        path_poi=route.path_poi,
        length_m=route.length_m,
        flight_time_s=estimated_flight_s(route.path_m, route.path_poi >= 0, route.length_m,
                                         speed_mps, None if camera is None else camera.hold_s),
        solve_s=route.solve_s,
        generations=route.generations,
        history_m=route.history_m,
    )


def _match_clusters(tours: tuple[TourResult, ...], autonomy: FloatArray) -> NDArray[np.intp]:
    """Cluster of each UAV: the longest cluster tour goes to the UAV with the most autonomy."""
    lengths = np.array([t.length for t in tours])
    clusters_by_length = np.argsort(-lengths, kind="stable")
    uavs_by_autonomy = np.argsort(-autonomy, kind="stable")
    cluster_of_uav = np.empty(autonomy.shape[0], dtype=np.intp)
    cluster_of_uav[uavs_by_autonomy] = clusters_by_length
    return cluster_of_uav


def _check_flyable(mission: Mission, shares: tuple[UavShare, ...]) -> None:
    """Refuse a plan whose estimated tours exceed any UAV's usable endurance.

    The estimate is :attr:`UavShare.estimated_flight_s`: with a camera, it holds the stop
    and the hover before each shot (``camera.hold_s``) at every PoI already.
    """
    reserve = mission.allocation.reserve_fraction
    hold_s = mission.camera.hold_s if mission.camera is not None else 0.0
    problems = []
    for share in shares:
        usable_s = share.uav.endurance_s * (1.0 - reserve)
        flight_s = share.estimated_flight_s
        if flight_s > usable_s:
            cruise_s = share.estimated_tour_m / share.uav.speed_mps
            parts = ""
            if mission.camera is not None:
                hover_s = hold_s * len(share.poi_ids)
                parts = (f" + {flight_s - cruise_s - hover_s:.0f} s stopping at each PoI"
                         f" + {hover_s:.0f} s hovering ({hold_s:g} s at each PoI)"
                         f" = {flight_s:.0f} s")
            problems.append(
                f"UAV {share.uav.id}: {len(share.poi_ids)} PoIs,"
                f" tour {share.estimated_tour_m / 1000:.2f} km"
                f" = {cruise_s:.0f} s at {share.uav.speed_mps:g} m/s{parts}"
                f" > usable endurance {usable_s:.0f} s"
                f" ({share.uav.endurance_s:g} s minus {reserve:.0%} reserve)"
            )
    if problems:
        if mission.camera is None:
            need = sum(s.estimated_tour_m for s in shares)
            have = sum(s.uav.speed_mps * s.uav.endurance_s * (1.0 - reserve) for s in shares)
            total = f"tours {need / 1000:.2f} km vs usable range {have / 1000:.2f} km"
        else:  # the stops and hovers make it a matter of time, not range
            need = sum(s.estimated_flight_s for s in shares)
            have = sum(s.uav.endurance_s * (1.0 - reserve) for s in shares)
            total = f"flights {need:.0f} s vs usable endurance {have:.0f} s"
        raise InfeasibleMissionError(
            f"{mission.source}: fleet: cannot cover the region within its endurance: "
            + "; ".join(problems)
            + f". Fleet total: {total}."
            " Add UAVs, raise endurance or speed, lower the reserve"
            + ("" if mission.allocation.mode == "balanced" else
               ", or balance the shares (allocation.mode = \"balanced\", --allocation balanced)")
            + "."
        )

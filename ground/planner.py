"""Planning a mission (pure): mesh the region, split the PoIs among the fleet, route each UAV.

``plan_mission`` reads no file and opens no socket; its clock is injected (only for the
timings it reports) and its randomness comes from ``mission.seed`` alone, so the same
mission gives the same PoIs, clusters and tours bit for bit.

With an energy model (``mission.energy``, the mission file's ``[energy]``) a UAV's share
may be longer than one battery: the allocation is not bound by the flat endurance, it
balances every UAV's estimated mission time with sorties (:func:`_mission_speeds`), and
each routed share is then split into sorties from the base and back
(:func:`~uavcov.common.planning.sorties.solve_sorties`, from the share's GA tour). A PoI
no UAV's battery can reach and come back from is refused before any routing
(:func:`_check_reach`).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from uavcov.common.camera import CameraPlan
from uavcov.common.errors import InfeasibleMissionError
from uavcov.common.footprint import union_coverage
from uavcov.common.mission import EnergySettings, Mission, UavSpec
from uavcov.common.planning.allocation import AllocateFn, allocate
from uavcov.common.planning.coverage import cover_region
from uavcov.common.planning.energy import (
    EnergyModel,
    ground_speeds_mps,
    longest_out_and_back_m,
    tour_energy_wh,
)
from uavcov.common.planning.flyable import FlyableSpace
from uavcov.common.planning.lloyd import mesh
from uavcov.common.planning.makespan import balance_makespan, solve_cluster_tours
from uavcov.common.planning.progress import PlanProgress, ProgressFn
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
    if mission.energy is not None:
        _check_reach(mission, mission.energy.model, pois_m, dist[0, 1:])

    solver_ready()
    t3 = clock()

    labels, shares = _allocate_and_route(mission, pois_m, dist, space, nodes_m, allocate_fn,
                                         tour_solver(mission.routing, progress.route))
    timings["allocation_and_routing_s"] = clock() - t3
    if mission.energy is not None:
        t4 = clock()
        shares = _split_sorties(mission, mission.energy, pois_m, shares, progress.route)
        timings["sorties_s"] = clock() - t4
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
    if mission.energy is None:
        speeds = np.array([u.speed_mps for u in fleet])
        reserve = mission.allocation.reserve_fraction
        limits = np.array([u.endurance_s for u in fleet]) * (1.0 - reserve)
    else:  # a share longer than one battery is flown in sorties: no limit, mission time
        speeds = _mission_speeds(fleet, mission.energy)
        limits = np.full(k, np.inf)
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


def _mission_speeds(fleet: Sequence[UavSpec], energy: EnergySettings) -> FloatArray:
    """(k,) metres of tour per second of mission (m/s) of each UAV flying in sorties.

    The makespan allocation balances ``tour length / this``: the tour at the UAV's mean
    ground speed in the wind (the harmonic mean over every bearing, what a closed tour
    averages) plus the battery swaps its energy needs, taken as continuous: a tour of
    ``L`` metres needs about ``L P(v) / g`` joules, ``L P(v) / (g E)`` batteries of ``E``
    usable joules, so it takes ``L / g * (1 + P(v) swap_s / E)`` seconds.
    """
    model = energy.model
    usable_j = model.usable_wh * 3600.0
    bearings = np.radians(np.arange(0.0, 360.0, 5.0))
    legs = np.column_stack([np.sin(bearings), np.cos(bearings)])
    out = []
    for uav in fleet:
        ground = ground_speeds_mps(legs, speed_mps=uav.speed_mps, model=model)
        mean_ground = 1.0 / float(np.mean(1.0 / ground))
        swaps = model.power_w(uav.speed_mps) * energy.swap_s / usable_j
        out.append(mean_ground / (1.0 + swaps))
    return np.asarray(out, dtype=float)


def _split_sorties(mission: Mission, energy: EnergySettings, pois_m: FloatArray,
                   shares: tuple[UavShare, ...],
                   progress: ProgressFn | None) -> tuple[UavShare, ...]:
    """Each share with PoIs split into sorties from the base, cut from its GA tour.

    The random stream of UAV ``i`` is ``(seed, 3, i)``, the agent's (``route_rng``).
    Raises InfeasibleMissionError naming ``energy.battery_wh`` and the UAV when the
    splitter cannot reach a PoI and come back.
    """
    from uavcov.common.planning.sorties import solve_sorties

    base = np.asarray(mission.base_m, dtype=float)
    zones = [z.polygon for z in mission.no_fly]
    hold_s = None if mission.camera is None else mission.camera.hold_s
    out = []
    for share in shares:
        if not share.poi_ids:
            out.append(share)
            continue
        ids = list(share.poi_ids)
        try:
            plan = solve_sorties(base, pois_m[ids], ids, zones, mission.routing,
                                 np.random.default_rng([mission.seed, 3, share.uav.id]),
                                 model=energy.model, swap_s=energy.swap_s,
                                 speed_mps=share.uav.speed_mps, alt_m=share.uav.altitude_m,
                                 hold_s=hold_s, progress=progress,
                                 giant_order=share.tour.poi_order)
        except ValueError as exc:
            field = "energy.battery_wh" if "battery_wh" in str(exc) else "no_fly"
            raise InfeasibleMissionError(f"{mission.source}: {field}: UAV {share.uav.id}: "
                                         f"cannot split its share into sorties: {exc}"
                                         ) from None
        verts = [plan.paths_m[0][:1]] + [np.asarray(p)[1:] for p in plan.paths_m]
        tags = [plan.path_pois[0][:1]] + [np.asarray(t)[1:] for t in plan.path_pois]
        tour = UavTour(
            poi_order=tuple(int(i) for o in plan.poi_orders for i in o),
            path_m=np.vstack(verts).astype(float),
            path_poi=np.concatenate(tags).astype(np.intp),
            length_m=float(sum(plan.lengths_m)),
            flight_time_s=float(sum(plan.flight_s)),
            solve_s=share.tour.solve_s + float(plan.solve_s),
            generations=share.tour.generations,
            history_m=share.tour.history_m,
        )
        out.append(dataclasses.replace(share, tour=tour, sorties=plan))
    return tuple(out)


def _check_reach(mission: Mission, model: EnergyModel, pois_m: FloatArray,
                 far_m: FloatArray) -> None:
    """Refuse a PoI no UAV's battery can take it out to and back from, before routing.

    ``far_m`` (n,): each PoI's flyable distance from the base (m). A PoI within every
    bearing's reach (:func:`longest_out_and_back_m`) passes at once; one beyond it is
    flown out and back on its own bearing at that distance (climb, hold and descent
    included). Raises InfeasibleMissionError naming ``energy.battery_wh``, the UAV that
    comes closest, the PoI and the distances.
    """
    hold_s = 0.0 if mission.camera is None else mission.camera.hold_s
    fleet = mission.fleet
    kinds: dict[tuple[float, float], UavSpec] = {}  # the first UAV of each speed and altitude
    for u in fleet:
        kinds.setdefault((u.speed_mps, u.altitude_m), u)
    reach = max(longest_out_and_back_m(speed_mps=u.speed_mps, model=model, hold_s=hold_s,
                                       alt_m=u.altitude_m) for u in kinds.values())
    base = np.asarray(mission.base_m, dtype=float)
    for i in np.flatnonzero(far_m > reach):
        off = pois_m[i] - base
        unit = off / max(float(np.hypot(*off)), 1e-9)

        def need_wh(uav: UavSpec, d_m: float, unit: FloatArray = unit) -> float:
            path = np.vstack([base, base + d_m * unit, base])
            return tour_energy_wh(path, np.array([False, True, False]),
                                  speed_mps=uav.speed_mps, model=model, hold_s=hold_s,
                                  alt_m=uav.altitude_m)

        d = float(far_m[i])
        needs = {u.id: need_wh(u, d) for u in kinds.values()}
        uav = min(kinds.values(), key=lambda u: needs[u.id])
        if needs[uav.id] <= model.usable_wh:
            continue
        others = " (nor any other UAV of the fleet)" if len(fleet) > 1 else ""
        head = (f"{mission.source}: energy.battery_wh: {model.battery_wh:g} (usable "
                f"{model.usable_wh:.1f} Wh) cannot take UAV {uav.id}{others}")
        fix = "take a larger battery, a base closer to the area, or less wind"
        empty_wh = need_wh(uav, 0.0)
        if empty_wh > model.usable_wh:
            raise InfeasibleMissionError(
                f"{head} up to its {uav.altitude_m:g} m and back down: that alone takes "
                f"{empty_wh:.1f} Wh; take a larger battery or fly lower")
        lo, hi = 0.0, d
        while hi - lo > 1.0:
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if need_wh(uav, mid) <= model.usable_wh else (lo, mid)
        raise InfeasibleMissionError(
            f"{head} out to PoI {int(i)}, {d:.0f} m from the base, and back: that takes "
            f"{needs[uav.id]:.1f} Wh; its reach on that bearing is {lo:.0f} m at "
            f"{uav.speed_mps:g} m/s in this wind; {fix}")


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
    and the hover before each shot (``camera.hold_s``) at every PoI already. With an
    energy model the endurance does not bind (a share is flown in sorties): every sortie's
    predicted energy must be within the usable battery instead.
    """
    if mission.energy is not None:
        _check_sorties(mission, mission.energy.model, shares)
        return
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


def _check_sorties(mission: Mission, model: EnergyModel, shares: tuple[UavShare, ...]) -> None:
    """Refuse a plan with a sortie the splitter predicts over the usable battery (Wh)."""
    for share in shares:
        plan = share.sorties
        if plan is None:
            continue
        for k, wh in enumerate(plan.energy_wh):
            if wh > model.usable_wh * (1.0 + 1e-9):
                raise InfeasibleMissionError(
                    f"{mission.source}: energy.battery_wh: UAV {share.uav.id}'s sortie "
                    f"{k + 1} of {plan.count} needs {wh:.1f} Wh, over the usable "
                    f"{model.usable_wh:.1f} Wh ({model.battery_wh:g} Wh minus "
                    f"{model.reserve_fraction:.0%} reserve)")

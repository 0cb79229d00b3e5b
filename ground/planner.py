"""Planning a mission (pure): mesh the region, split the PoIs among the fleet, check it flies.

``plan_mission`` reads no file and opens no socket; its clock is injected (only for the
timings it reports) and its randomness comes from ``mission.seed`` alone, so the same
mission gives the same PoIs and clusters bit for bit.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from uavcov.common.errors import InfeasibleMissionError
from uavcov.common.footprint import union_coverage
from uavcov.common.mission import Mission
from uavcov.common.planning.allocation import AllocateFn, Allocation, allocate
from uavcov.common.planning.coverage import cover_region
from uavcov.common.planning.lloyd import mesh
from uavcov.common.planning.tour_estimate import estimate_tour
from uavcov.common.planning.voronoi import Domain, PriorityZone, clipped_voronoi

from .plan_model import Plan, UavShare

__all__ = ["plan_mission"]

FloatArray = NDArray[np.float64]


def plan_mission(
    mission: Mission,
    *,
    clock: Callable[[], float] = time.perf_counter,
    allocate_fn: AllocateFn = allocate,
) -> Plan:
    """Mesh, cluster and check a mission. Raises InfeasibleMissionError with the numbers.

    ``allocate_fn`` computes the clusters (by default :func:`allocate`, in this process).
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
                                  tolerance_m=settings.tolerance_m, min_pois=len(mission.fleet))
        except ValueError as exc:
            raise InfeasibleMissionError(f"{mission.source}: meshing.pois: auto: {exc};"
                                         " use a larger footprint or split the region") from None
        pois_m, mesh_result = search.pois_m, search.mesh
    else:
        mesh_result = mesh(domain, settings.pois, rng, method=settings.method,
                           max_iterations=settings.max_iterations,
                           tolerance_m=settings.tolerance_m)
        pois_m = mesh_result.pois_m
    moments = clipped_voronoi(pois_m, domain, with_cells=True)
    assert moments.cells is not None
    t1 = clock()
    timings["meshing_s"] = t1 - t0

    covered, overlap = union_coverage(domain.region, mission.footprint.polygons_at(pois_m))
    t2 = clock()
    timings["coverage_s"] = t2 - t1

    labels, shares = _allocate(mission, pois_m, allocate_fn)
    timings["allocation_s"] = clock() - t2
    _check_flyable(mission, shares)

    return Plan(
        mission=mission,
        pois_m=pois_m,
        pois_geo=mission.frame.to_geodetic(pois_m),
        cells=moments.cells,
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


def _allocate(
    mission: Mission, pois_m: FloatArray, allocate_fn: AllocateFn
) -> tuple[NDArray[np.intp], tuple[UavShare, ...]]:
    """Cluster the PoIs, give each cluster to a UAV and estimate each UAV's tour."""
    fleet = mission.fleet
    k = len(fleet)
    autonomy = np.array([u.autonomy_m for u in fleet])
    alloc = allocate_fn(pois_m, autonomy, mission.seed, mission.allocation.mode)
    if mission.allocation.mode == "balanced":
        cluster_of_uav = np.arange(k)
    else:
        cluster_of_uav = _match_clusters(mission, pois_m, alloc, autonomy)
    base = np.asarray(mission.base_m, dtype=float)
    labels = np.empty(pois_m.shape[0], dtype=np.intp)
    shares = []
    for j, uav in enumerate(fleet):
        ids = np.flatnonzero(alloc.labels == cluster_of_uav[j])
        labels[ids] = j
        _, length = estimate_tour(base, pois_m[ids])
        centre = alloc.centres_m[cluster_of_uav[j]]
        shares.append(UavShare(
            uav=uav,
            poi_ids=tuple(int(i) for i in ids),
            centroid_m=(float(centre[0]), float(centre[1])),
            estimated_tour_m=length,
            estimated_flight_s=length / uav.speed_mps,
        ))
    return labels, tuple(shares)


def _match_clusters(
    mission: Mission, pois_m: FloatArray, alloc: Allocation, autonomy: FloatArray
) -> NDArray[np.intp]:
    """Plain K-means: the longest cluster tour goes to the UAV with the most autonomy."""
    k = autonomy.shape[0]
    base = np.asarray(mission.base_m, dtype=float)
    lengths = np.array([estimate_tour(base, pois_m[alloc.labels == c])[1] for c in range(k)])
    clusters_by_length = np.argsort(-lengths, kind="stable")
    uavs_by_autonomy = np.argsort(-autonomy, kind="stable")
    cluster_of_uav = np.empty(k, dtype=np.intp)
    cluster_of_uav[uavs_by_autonomy] = clusters_by_length
    return cluster_of_uav


def _check_flyable(mission: Mission, shares: tuple[UavShare, ...]) -> None:
    """Refuse a plan whose estimated tours exceed any UAV's usable endurance."""
    reserve = mission.allocation.reserve_fraction
    problems = []
    for share in shares:
        usable_s = share.uav.endurance_s * (1.0 - reserve)
        if share.estimated_flight_s > usable_s:
            problems.append(
                f"UAV {share.uav.id}: {len(share.poi_ids)} PoIs,"
                f" tour {share.estimated_tour_m / 1000:.2f} km"
                f" = {share.estimated_flight_s:.0f} s at {share.uav.speed_mps:g} m/s"
                f" > usable endurance {usable_s:.0f} s"
                f" ({share.uav.endurance_s:g} s minus {reserve:.0%} reserve)"
            )
    if problems:
        need = sum(s.estimated_tour_m for s in shares)
        have = sum(s.uav.speed_mps * s.uav.endurance_s * (1.0 - reserve) for s in shares)
        raise InfeasibleMissionError(
            f"{mission.source}: fleet: cannot cover the region within its endurance: "
            + "; ".join(problems)
            + f". Fleet total: tours {need / 1000:.2f} km vs usable range {have / 1000:.2f} km."
            " Add UAVs, raise endurance or speed, lower the reserve"
            + ("" if mission.allocation.mode == "balanced" else
               ", or balance the shares (allocation.mode = \"balanced\", --allocation balanced)")
            + "."
        )

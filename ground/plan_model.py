"""The result of planning a mission: PoIs, their cells, and each UAV's share.

Produced by :func:`uavcov.ground.planner.plan_mission`, written out by
:mod:`uavcov.ground.plan_files` (plan.json, plan.geojson) and
:mod:`uavcov.ground.figures` (plan.png).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from uavcov.common.mission import Mission, UavSpec

if TYPE_CHECKING:  # the splitter is only imported by missions with an energy model
    from uavcov.common.planning.sorties import SortiePlan

__all__ = ["Plan", "UavShare", "UavTour"]


@dataclass(frozen=True)
class UavTour:
    """A UAV's closed tour from the base, as solved by the GA and made flyable.

    poi_order: PoI ids in flight order; path_m: (m, 2) ENU polyline base -> ... -> base
    including the detour points around no-fly zones; path_poi: (m,) the PoI id at each
    path vertex, -1 for a detour point and -2 for the base (first and last); length_m:
    flyable length of the path; flight_time_s: estimated (s; with a camera the stop and
    hold at every PoI included, :func:`~uavcov.common.planning.tour_time.estimated_flight_s`);
    solve_s: GA wall time; generations: GA generations run; history_m: (generations,) best
    tour length after each.

    A share flown in sorties (:attr:`UavShare.sorties`) has as its tour the sorties one
    after the other: path_m runs base -> sortie 1 -> base -> sortie 2 -> ... -> base (-2
    at every visit of the base), poi_order is theirs in flight order, length_m their
    total, flight_time_s their airborne time (the swaps not included); solve_s holds the
    GA and the split, generations and history_m are the GA's on the share's single tour
    before the split.
    """

    poi_order: tuple[int, ...]
    path_m: NDArray[np.float64]
    path_poi: NDArray[np.intp]
    length_m: float
    flight_time_s: float
    solve_s: float
    generations: int
    history_m: NDArray[np.float64]


@dataclass(frozen=True)
class UavShare:
    """One UAV's cluster of PoIs and its tour.

    poi_ids: ascending PoI ids of the cluster; centroid_m: the cluster centre (ENU m);
    tour: the GA tour through them (its length is what the feasibility check used);
    sorties: with an energy model (``Mission.energy``) the share split into flights from
    the base and back, each within one battery (the tour is then their concatenation);
    None without one, or for a UAV with no PoI.
    """

    uav: UavSpec
    poi_ids: tuple[int, ...]
    centroid_m: tuple[float, float]
    tour: UavTour
    sorties: SortiePlan | None = None

    @property
    def estimated_tour_m(self) -> float:
        """Flyable tour length (m); with sorties, all of them."""
        return self.tour.length_m

    @property
    def estimated_flight_s(self) -> float:
        """Estimated mission time of the UAV (s): :attr:`UavTour.flight_time_s`, or with
        sorties their flights and the battery swaps between them
        (:attr:`SortiePlan.mission_s`)."""
        if self.sorties is not None:
            return float(self.sorties.mission_s)
        return self.tour.flight_time_s

    @property
    def sortie_count(self) -> int:
        """Flights the share takes: its sorties, or 1 (0 for a UAV with no PoI)."""
        if self.sorties is not None:
            return int(self.sorties.count)
        return 1 if self.poi_ids else 0


@dataclass(frozen=True)
class Plan:
    """A planned mission.

    pois_m: (n, 2) PoI positions, ENU metres, PoI id = row index; pois_geo: (n, 3)
    lat_deg, lon_deg, alt_m of the PoIs (alt on the frame's tangent plane); cells: (n,)
    shapely polygons, the clipped Voronoi cells; labels: (n,) index into ``shares`` of
    each PoI's UAV; energy_history: (k,) CVT energy per meshing evaluation (m^4).
    coverage_fraction / overlap_fraction: of the region by the footprints at the PoIs
    (see :func:`uavcov.common.footprint.union_coverage`); lower_bound_pois: the hexagonal
    lower bound on the PoI count; timings_s: wall seconds per planning stage.
    """

    mission: Mission
    pois_m: NDArray[np.float64]
    pois_geo: NDArray[np.float64]
    cells: NDArray[np.object_]
    labels: NDArray[np.intp]
    shares: tuple[UavShare, ...]
    mesh_iterations: int
    mesh_converged: bool
    energy_history: NDArray[np.float64]
    coverage_fraction: float
    overlap_fraction: float
    lower_bound_pois: int
    timings_s: dict[str, float] = field(default_factory=dict)

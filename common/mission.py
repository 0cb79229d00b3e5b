"""The mission: what the operator asks for, validated, in the local ENU frame.

Built by :mod:`uavcov.common.mission_file` from a TOML mission file or from command-line
flags plus a GeoJSON file. Every geometry here is a shapely object in ENU metres.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import shapely
from shapely.geometry import Point, Polygon
from shapely.geometry.base import BaseGeometry

from .camera import CameraPlan
from .footprint import Footprint
from .geometry import EnuFrame
from .planning.energy import EnergyModel
from .planning.lloyd import MeshMethod

__all__ = [
    "AllocationMode",
    "AllocationSettings",
    "EnergySettings",
    "MeshSettings",
    "Mission",
    "NoFlyZone",
    "PriorityArea",
    "RoutingSettings",
    "UavSpec",
]

AllocationMode = Literal["kmeans", "balanced", "makespan"]
GaKind = Literal["paper", "enhanced"]


@dataclass(frozen=True)
class UavSpec:
    """One quadcopter of the fleet: id >= 1, cruise speed, endurance and cruise altitude.

    ``altitude_m`` is above the base (relative altitude, as ArduPilot's relative frame).
    """

    id: int
    speed_mps: float
    endurance_s: float
    altitude_m: float

    @property
    def autonomy_m(self) -> float:
        """Distance the UAV can fly on a full battery at cruise speed (m)."""
        return self.speed_mps * self.endurance_s


@dataclass(frozen=True)
class NoFlyZone:
    """A polygon no UAV may enter (ENU metres)."""

    name: str
    polygon: Polygon


@dataclass(frozen=True)
class PriorityArea:
    """A polygon meshed ``weight`` times denser than the rest (the paper's sigma)."""

    polygon: Polygon
    weight: float


@dataclass(frozen=True)
class MeshSettings:
    """Meshing settings. ``pois`` is a count, or None for ``"auto"`` (full coverage)."""

    pois: int | None
    method: MeshMethod = "lbfgs"
    max_iterations: int = 1000
    tolerance_m: float = 0.1


@dataclass(frozen=True)
class AllocationSettings:
    """How PoIs are split among UAVs.

    ``makespan`` (default): K-means, then PoIs move between UAVs until the longest tour
    time is as short as it gets within every UAV's endurance; ``kmeans``: the paper's
    plain K-means; ``balanced``: K-means with cluster sizes proportional to each UAV's
    autonomy. ``reserve_fraction`` of every UAV's endurance is kept unused (battery
    reserve) when checking that tours are flyable.
    """

    mode: AllocationMode = "makespan"
    reserve_fraction: float = 0.2


@dataclass(frozen=True)
class RoutingSettings:
    """How each UAV's tour is solved (paper step 3) and kept clear of no-fly zones.

    ``ga``: ``enhanced`` (memetic GA, default) or ``paper`` (the paper's GA, which runs
    exactly ``generations`` generations of ``population`` tours; Table 1). For
    ``enhanced``, ``population`` is the GA's population and ``generations`` a cap, and
    ``time_budget_s`` (None: until stall) bounds each tour's solve. Legs that would cross
    a no-fly zone detour around it, ``clearance_m`` away from its corners.
    """

    ga: GaKind = "enhanced"
    population: int | None = None
    generations: int | None = None
    time_budget_s: float | None = None
    clearance_m: float = 10.0


@dataclass(frozen=True)
class EnergySettings:
    """The mission file's ``[energy]``: every UAV's battery and power draw and the wind
    (``model``, docs/energy.md), and ``swap_s``, the time a battery swap takes on the pad
    (s, >= 0). With it, a UAV's share longer than one battery is flown in sorties from its
    pad and back (:mod:`uavcov.common.planning.sorties`), each within
    ``model.usable_wh``; without it, one flight within ``UavSpec.endurance_s``."""

    model: EnergyModel
    swap_s: float = 120.0


@dataclass(frozen=True)
class Mission:
    """A validated mission, in the local ENU frame ``frame``.

    ``area`` is the region of interest (Polygon or MultiPolygon, holes allowed); the
    region actually meshed is ``area`` minus the no-fly zones (:attr:`region`).
    ``source`` names the input (a file path or ``"command line"``) for messages.
    ``camera``: the survey camera the footprint was derived from (``footprint`` is then
    its overlap rectangle and every UAV flies at ``camera.altitude_m``), or None when the
    footprint was given directly. ``energy``: the battery model of a mission flown in
    sorties, or None.
    """

    name: str
    source: str
    frame: EnuFrame
    area: BaseGeometry
    no_fly: tuple[NoFlyZone, ...]
    base_m: tuple[float, float]
    footprint: Footprint
    mesh: MeshSettings
    allocation: AllocationSettings
    fleet: tuple[UavSpec, ...]
    seed: int
    priority: tuple[PriorityArea, ...] = ()
    routing: RoutingSettings = RoutingSettings()
    camera: CameraPlan | None = None
    energy: EnergySettings | None = None

    @property
    def region(self) -> BaseGeometry:
        """The area to cover: ``area`` minus every no-fly zone (ENU metres)."""
        if not self.no_fly:
            return self.area
        return shapely.difference(self.area, shapely.union_all([z.polygon for z in self.no_fly]))

    @property
    def base_point(self) -> Point:
        """The base station as a shapely Point (ENU metres)."""
        return Point(self.base_m)

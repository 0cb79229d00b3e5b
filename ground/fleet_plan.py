"""How a fleet sharing one base keeps apart, and the assignments that say so (pure).

:class:`FleetSettings` holds the fleet's rules (altitude separation, staggered take-offs,
own pads, sequential landing, when a UAV out of contact is presumed lost, re-planning);
:func:`make_assignments` turns a :class:`~uavcov.ground.plan_model.Plan` into one
revision-0 :class:`~uavcov.common.schema.Assignment` per UAV with distinct cruise
altitudes (:func:`cruise_altitudes`), pads (:func:`pad_offsets`) and take-off delays, and
with the mission's energy model (:func:`assignment_energy`) when it has one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from shapely.geometry import Point

from uavcov.common.errors import InfeasibleMissionError
from uavcov.common.mission import EnergySettings
from uavcov.common.schema import Assignment, AssignmentCamera, AssignmentEnergy

from .contact import ContactPolicy
from .plan_model import Plan

__all__ = ["FleetSettings", "assignment_energy", "cruise_altitudes", "make_assignments",
           "pad_offsets"]


@dataclass(frozen=True)
class FleetSettings:
    """How UAVs sharing one base keep apart.

    ``altitude_separation_m``: cruise altitudes differ by at least this (m); a UAV whose
    planned altitude is too close to the one below (in id order) is raised.
    ``takeoff_stagger_s``: vehicle seconds between successive take-offs (id order);
    landings are staggered by the same tours' different lengths and altitudes.
    ``pad_spacing_m``: each UAV takes off from and lands on its own pad, on a square grid
    this far apart starting at the base (m). ``sequential_landing``: a UAV back from its
    tour holds over its pad at its cruise altitude until the ground clears it to land,
    one UAV at a time, in arrival order; it lands without clearance after
    ``hold_timeout_s`` vehicle seconds or on a low battery. A UAV whose agent's liveliness
    goes, or whose telemetry stops for ``telemetry_timeout_s`` wall seconds while airborne
    (a frozen agent keeps its liveliness until the lease ends), is out of contact; it is
    presumed ``lost`` after ``lost_after_s`` wall seconds (0: at once), or with None its
    remaining flight plus ``lost_margin_s``, at most ``lost_cap_s``
    (:class:`~uavcov.ground.contact.ContactPolicy`).
    With ``replan`` the unvisited PoIs of a lost or aborting UAV go to the UAVs still
    flying (:mod:`uavcov.ground.replan`). ``resend_s``: wall seconds before an unanswered
    landing clearance is sent again; ``reserve_fraction`` of each UAV's endurance is
    kept unused when re-planning; ``rejoin_grace_s``: after a ground restart, wall seconds
    an agent has to reappear before it is given up.
    """

    altitude_separation_m: float = 5.0
    takeoff_stagger_s: float = 10.0
    pad_spacing_m: float = 5.0
    sequential_landing: bool = True
    hold_timeout_s: float = 900.0
    lost_after_s: float | None = None
    lost_margin_s: float = 60.0
    lost_cap_s: float = 900.0
    telemetry_timeout_s: float = 5.0
    replan: bool = True
    resend_s: float = 2.0
    reserve_fraction: float = 0.2
    rejoin_grace_s: float = 20.0

    @property
    def contact(self) -> ContactPolicy:
        return ContactPolicy(self.lost_after_s, self.lost_margin_s, self.lost_cap_s)


def pad_offsets(n: int, spacing_m: float) -> list[tuple[float, float]]:
    """Offsets (east, north) in m of ``n`` pads on a square grid; the first is (0, 0)."""
    cols = max(1, math.ceil(math.sqrt(n)))
    return [((k % cols) * spacing_m, (k // cols) * spacing_m) for k in range(n)]


def cruise_altitudes(planned_m: list[float], separation_m: float) -> list[float]:
    """Distinct cruise altitudes (m): each at least ``separation_m`` above the previous."""
    out: list[float] = []
    for alt in planned_m:
        out.append(alt if not out else max(alt, out[-1] + separation_m))
    return out


def make_assignments(plan: Plan, mission_id: str, fleet: FleetSettings) -> dict[int, Assignment]:
    """One revision-0 assignment per UAV of ``plan``, keyed by UAV id."""
    mission = plan.mission
    shares = sorted(plan.shares, key=lambda s: s.uav.id)
    altitudes = cruise_altitudes([s.uav.altitude_m for s in shares],
                                 fleet.altitude_separation_m)
    r = mission.routing
    frame = mission.frame
    no_fly = tuple(
        tuple((float(x), float(y)) for x, y in list(z.polygon.exterior.coords)[:-1])
        for z in mission.no_fly)
    bx, by = float(mission.base_m[0]), float(mission.base_m[1])
    pads = [(bx + dx, by + dy) for dx, dy in pad_offsets(len(shares), fleet.pad_spacing_m)]
    for k, pad in enumerate(pads):
        for z in mission.no_fly:
            if z.polygon.distance(Point(pad)) < 1e-9:
                raise InfeasibleMissionError(
                    f"{mission.source}: base: UAV {shares[k].uav.id}'s pad at "
                    f"({pad[0]:.1f}, {pad[1]:.1f}) m lies in no-fly zone {z.name!r}; "
                    f"move the base or lower --pad-spacing ({fleet.pad_spacing_m:g} m)")
    cam = mission.camera
    camera = None if cam is None else AssignmentCamera(
        hold_s=float(cam.hold_s), yaw_deg=float(cam.yaw_deg) % 360.0, trigger="digicam",
        altitude_m=float(cam.altitude_m), gsd_cm=float(cam.gsd_cm))
    energy = None if mission.energy is None else assignment_energy(mission.energy)
    out: dict[int, Assignment] = {}
    for rank, (share, alt) in enumerate(zip(shares, altitudes, strict=True)):
        ids = share.poi_ids
        out[share.uav.id] = Assignment(
            uav=share.uav.id, mission=mission.name, mission_id=mission_id, revision=0,
            origin_lat_deg=frame.origin_lat_deg, origin_lon_deg=frame.origin_lon_deg,
            origin_alt_m=frame.origin_alt_m,
            base_enu_m=(bx, by), pad_enu_m=pads[rank],
            poi_ids=tuple(int(i) for i in ids),
            pois_enu_m=tuple((float(plan.pois_m[i, 0]), float(plan.pois_m[i, 1])) for i in ids),
            no_fly_enu_m=no_fly, altitude_m=float(alt), speed_mps=share.uav.speed_mps,
            endurance_s=share.uav.endurance_s,
            takeoff_delay_s=rank * fleet.takeoff_stagger_s,
            land_on_clearance=fleet.sequential_landing, hold_timeout_s=fleet.hold_timeout_s,
            ga=r.ga, population=r.population, generations=r.generations,
            time_budget_s=r.time_budget_s, clearance_m=r.clearance_m,
            seed=mission.seed, camera=camera, energy=energy,
        )
    return out


def assignment_energy(energy: EnergySettings) -> AssignmentEnergy:
    """The assignment's copy of the mission's ``[energy]`` (the agent splits its share
    into sorties with it)."""
    m = energy.model
    return AssignmentEnergy(
        battery_wh=float(m.battery_wh), reserve_fraction=float(m.reserve_fraction),
        p_hover_w=float(m.p_hover_w), p_cruise_w=float(m.p_cruise_w),
        cruise_mps=float(m.cruise_mps), climb_j_per_m=float(m.climb_j_per_m),
        descent_fraction=float(m.descent_fraction), wind_mps=float(m.wind_mps),
        wind_from_deg=float(m.wind_from_deg), swap_s=float(energy.swap_s))

"""An energy assignment's sorties as the agent flies them (pure): the split, the Tour
that announces it, and each sortie's mission.

With ``Assignment.energy`` the agent splits the PoIs it still has to fly into sorties
with :func:`~uavcov.common.planning.sorties.solve_sorties` (the same function and random
stream as the ground's plan, from the UAV's pad), announces them in one
:class:`~uavcov.common.schema.Tour` (``sorties``: the PoIs of each, flown ones first) and
flies them one after the other (:mod:`uavcov.onboard.agent_node`), each as its own
mission: TAKEOFF, the sortie's waypoints with the ground speed of each leg commanded
(``DO_CHANGE_SPEED``, so the vehicle keeps its cruise airspeed in the wind, as the
energy model assumes), and the way back to the pad. See docs/sorties.md.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from uavcov.common.errors import InputError
from uavcov.common.planning.energy import EnergyModel
from uavcov.common.planning.progress import ProgressFn
from uavcov.common.planning.sorties import SortiePlan, solve_sorties
from uavcov.common.planning.tour_time import estimated_flight_s
from uavcov.common.schema import Assignment, Tour

from .agent import downsample, mission_from_assignment, routing_settings
from .flight import FlightMission

__all__ = ["FlownSortie", "energy_model", "mission_from_sortie", "need_pct",
           "solve_onboard_sorties", "sorties_tour_message"]

FlownSortie = tuple[tuple[int, ...], float]
"""A sortie already flown (or cut): its PoIs reached, in order, and its predicted Wh."""


def energy_model(a: Assignment) -> EnergyModel:
    """The assignment's energy model; ValueError when it has none."""
    e = a.energy
    if e is None:
        raise ValueError(f"assignment revision {a.revision} has no energy model")
    return EnergyModel(battery_wh=e.battery_wh, p_hover_w=e.p_hover_w, p_cruise_w=e.p_cruise_w,
                       cruise_mps=e.cruise_mps, reserve_fraction=e.reserve_fraction,
                       climb_j_per_m=e.climb_j_per_m, descent_fraction=e.descent_fraction,
                       wind_mps=e.wind_mps, wind_from_deg=e.wind_from_deg)


def solve_onboard_sorties(a: Assignment, todo: Sequence[int], rng: np.random.Generator,
                          source: str, progress: ProgressFn | None = None) -> SortiePlan:
    """The sorties through the assignment's PoIs ``todo`` (ids, any order) from its pad.
    InputError (``source`` = the assignment's key, naming ``energy.battery_wh`` or the
    PoIs) when one cannot be flown: out of the battery's reach, in a no-fly zone."""
    assert a.energy is not None
    where = {int(i): p for i, p in zip(a.poi_ids, a.pois_enu_m, strict=True)}
    ids = [int(i) for i in todo]
    pois = np.asarray([where[i] for i in ids], dtype=float).reshape(-1, 2)
    try:
        model = energy_model(a)
        return solve_sorties(a.pad_enu_m, pois, ids, a.no_fly_enu_m, routing_settings(a), rng,
                             model=model, swap_s=a.energy.swap_s, speed_mps=a.speed_mps,
                             alt_m=a.altitude_m,
                             hold_s=None if a.camera is None else a.camera.hold_s,
                             progress=progress)
    except ValueError as exc:
        field = "energy.battery_wh" if "battery_wh" in str(exc) else "pois_enu_m"
        raise InputError(source, field, f"cannot split into sorties: {exc}") from None


def sorties_tour_message(a: Assignment, flown: Sequence[FlownSortie],
                         plan: SortiePlan) -> Tour:
    """The Tour announcing the sorties: those ``flown`` so far (their PoIs reached), then
    ``plan``'s; the path, length and time are ``plan``'s (what is left to fly), the time
    with the battery swaps between its sorties and before its first when some were
    flown."""
    done = [s for s in flown if s[0]]
    order = tuple(p for s in done for p in s[0]) + plan.poi_order
    sorties = tuple(s[0] for s in done) + plan.poi_orders
    energy = tuple(max(0.0, s[1]) for s in done) + tuple(plan.energy_wh)
    path = plan.path_m if plan.count else np.asarray([a.pad_enu_m, a.pad_enu_m], dtype=float)
    flight_s = plan.mission_s + (plan.swap_s if done and plan.count else 0.0)
    if not plan.count:
        flight_s = estimated_flight_s(path, np.zeros(2, dtype=bool), 0.0, a.speed_mps, None)
    return Tour(uav=a.uav, mission_id=a.mission_id, revision=a.revision, poi_order=order,
                path_enu_m=tuple((float(x), float(y)) for x, y in path),
                length_m=float(plan.length_m), flight_time_s=max(0.0, float(flight_s)),
                solve_s=max(0.0, plan.solve_s), generations=plan.generations,
                history_m=downsample(plan.history_m),
                sorties=sorties or None, sortie_energy_wh=energy if sorties else None)


def mission_from_sortie(a: Assignment, plan: SortiePlan, k: int) -> FlightMission:
    """Sortie ``k`` (0-based) of ``plan`` as a mission from the pad back to the pad, each
    leg's ground speed commanded where it differs from the cruise speed (the last leg
    ends at a waypoint over the pad: the hold for the landing clearance, or one before
    the RTL)."""
    mission = mission_from_assignment(a, plan.paths_m[k], plan.path_pois[k])
    from .autopilot.base import ItemKind, MissionItem
    from .mission_items import with_leg_speeds

    items = list(mission.items)
    if items[-1].kind is ItemKind.RETURN_TO_LAUNCH:
        # the way home too at its leg's ground speed: to a waypoint over the pad (an RTL
        # flies at WPNAV_SPEED whatever was commanded), then the RTL lands there
        items.insert(-1, MissionItem(ItemKind.WAYPOINT, mission.home_lat_deg,
                                     mission.home_lon_deg, mission.takeoff_alt_m, None))
    items = with_leg_speeds(items, [float(v) for v in plan.leg_speeds_mps[k]],
                            float(a.speed_mps))
    return dataclasses.replace(mission, items=tuple(items))


def need_pct(a: Assignment, predicted_wh: float) -> float | None:
    """What the battery must read (% of full) to fly a sortie of ``predicted_wh``: its
    energy plus the reserve; None without an energy model."""
    e = a.energy
    if e is None:
        return None
    return min(100.0, 100.0 * (predicted_wh / e.battery_wh + e.reserve_fraction))

"""What the ground shows of a mission (pure): the status block, its rows, report.json.

Read-only views of a :class:`~uavcov.ground.mission_control.MissionControl`, which calls
them from :meth:`~uavcov.ground.mission_control.MissionControl.status_text`,
``status_rows`` and ``report`` (docs/report.md describes report.json).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .mission_control import MissionControl, UavStatus

__all__ = ["report", "shown_state", "sortie_rows", "sortie_text", "status_rows",
           "status_text"]


def shown_state(st: UavStatus, now_s: float | None) -> str:
    """The state as the operator reads it: ``flying, out of contact 12 s``."""
    if st.out_of_contact:
        away = "" if now_s is None else f" {now_s - (st.contact_lost_s or now_s):.0f} s"
        return f"{st.state}, out of contact{away}"
    if st.alive or st.terminal:
        return st.state
    return f"{st.state} (offline)" if st.ever_alive else "not joined"


def status_rows(mc: MissionControl, now_s: float | None = None) -> list[dict[str, Any]]:
    """One row per UAV: state (with how long it has been out of contact, given
    ``now_s``), PoIs visited / assigned, flown km, battery, altitude."""
    rows = []
    for st in mc.uavs.values():
        last = st.last
        rows.append({
            "uav": st.uav, "state": shown_state(st, now_s),
            "visited": len(set(st.visited) & st.assigned_ever),
            "assigned": len(st.assigned_ever), "flown_km": st.flown_m / 1000,
            "battery_pct": None if last is None else last.battery_pct,
            "alt_m": None if last is None else last.alt_m,
            "mode": "" if last is None else last.mode,
            "captures": len(mc.photos.of_uav(st.uav)),
            "sortie": sortie_text(st),
        })
    return rows


def sortie_text(st: UavStatus) -> str:
    """``sortie 2/4`` (flying or last flown / planned), ``""`` without sorties."""
    tour = st.tour
    planned = 0 if tour is None or tour.sorties is None else len(tour.sorties)
    if not st.sorties and not planned:
        return ""
    flying = max(st.sorties, default=0)
    return f"sortie {flying}/{max(planned, flying)}"


def sortie_rows(mc: MissionControl) -> list[dict[str, Any]]:
    """report.json's ``sorties``: every sortie of every UAV, in UAV and sortie order,
    with the energy used against the predicted (``used_over_predicted``)."""
    rows: list[dict[str, Any]] = []
    for st in mc.uavs.values():
        for index, s in sorted(st.sorties.items()):
            used = s.used_wh
            rows.append({
                "uav": st.uav, "index": index, "state": s.state,
                "start_t_s": round(s.start_t_s, 3),
                "end_t_s": None if s.end_t_s is None else round(s.end_t_s, 3),
                "pois": len(s.poi_ids), "poi_ids": list(s.poi_ids),
                "visited": list(s.visited),
                "predicted_wh": round(s.predicted_wh, 3),
                "used_wh": None if used is None else round(used, 3),
                "used_over_predicted": None if used is None or s.predicted_wh <= 0 else
                round(used / s.predicted_wh, 4),
            })
    return rows


def status_text(mc: MissionControl, now_s: float) -> str:
    """The terminal status block: one line per UAV, then the fleet line."""
    lines = []
    for r in status_rows(mc, now_s):
        batt = "  -  " if r["battery_pct"] is None else f"{r['battery_pct']:4.0f}%"
        alt = "   -  " if r["alt_m"] is None else f"{r['alt_m']:5.1f}m"
        photos = f"  photos {r['captures']:>4}" if mc.camera else ""
        sortie = f"  {r['sortie']}" if r["sortie"] else ""
        lines.append(f"  UAV {r['uav']:>3}  {r['state']:<18} {r['mode']:<7} "
                     f"PoIs {r['visited']:>4}/{r['assigned']:<4} "
                     f"{r['flown_km']:6.2f} km  batt {batt}  alt {alt}{photos}{sortie}")
    what = "photographed" if mc.camera else "PoIs"
    lines.append(f"  fleet: coverage {100 * mc.coverage_fraction:5.1f} % "
                 f"({len(mc.covered)}/{len(mc.poi_ids)} {what}), "
                 f"{now_s - mc.started_s:6.1f} s")
    return "\n".join(lines)


def report(mc: MissionControl, now_s: float) -> dict[str, Any]:
    """The mission report (report.json): per UAV and fleet figures."""
    uavs = []
    for st in mc.uavs.values():
        a = st.assignment
        visited = [i for i in dict.fromkeys(st.visited) if i in st.assigned_ever]
        uavs.append({
            "uav": st.uav, "state": st.state, "pois_assigned": len(st.assigned_ever),
            "revision": a.revision,
            "pois_visited": len(visited), "unvisited": mc.unvisited(st.uav),
            "altitude_m": a.altitude_m, "takeoff_delay_s": a.takeoff_delay_s,
            "planned_tour_m": None if st.tour is None else round(st.tour.length_m, 1),
            "flown_distance_m": round(st.flown_m, 1),
            "ga_solve_s": None if st.tour is None else round(st.tour.solve_s, 4),
            "ga_generations": None if st.tour is None else st.tour.generations,
            "battery_end_pct": None if st.last is None else st.last.battery_pct,
            "message": st.message,
            "captures": len(mc.photos.of_uav(st.uav)),
            "pois_captured": len(mc.photos.confirmed_by(st.uav)),
            "sorties": len(st.sorties),
        })
    return {
        "kind": "uavcov.report", "version": 1, "mission": mc.mission,
        "mission_id": mc.mission_id, "pois": len(mc.poi_ids),
        "pois_visited": len(mc.visited),
        "coverage_fraction": round(mc.coverage_fraction, 6),
        "complete": mc.coverage_fraction >= 1.0,
        "duration_s": round(now_s - mc.started_s, 3), "uavs": uavs,
        "replans": mc.replans, "unassigned": sorted(set(mc.unassigned) - mc.visited),
        "pois_flown_twice": len(mc.flown_twice), "flown_twice": mc.flown_twice,
        "camera": mc.camera, "captures": len(mc.photos.photos),
        "pois_captured": len(frozenset(mc.photos.confirmed) & mc.poi_ids),
        "uncaptured": mc.photos.missing(mc.poi_ids) if mc.camera else [],
        "sorties": sortie_rows(mc),
    }

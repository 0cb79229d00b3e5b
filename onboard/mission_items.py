"""One UAV's mission items, built from a plan (pure).

:func:`mission_from_plan` turns the UAV's entry of a ``plan.json`` (format version 1, see
docs/plan-format.md) into autopilot mission items at seq 1..n (seq 0 is home)::

    TAKEOFF -> WAYPOINT per tour vertex (PoIs and detour points, in flight order)
            -> RETURN_TO_LAUNCH

With a camera (``plan["mission"]["camera"]``, :class:`CameraSettings`) the photo at each
PoI is in the mission too::

    TAKEOFF -> MOUNT_PITCH -90 -> for each PoI: WAYPOINT (hold hold_s, yaw yaw_deg)
            -> CAMERA_TRIGGER; for each detour point: WAYPOINT -> RETURN_TO_LAUNCH

(:func:`camera_items`). ArduPilot runs a DO item when the navigation item before it
completes, so the shot is taken after the hold, and reports MISSION_CURRENT /
MISSION_ITEM_REACHED with the navigation items' seq only: the DO items' seqs are
skipped (:meth:`FlightMission.next_nav_seq`). A vehicle without a mount ignores the
MOUNT_PITCH item.

In wind each leg is flown at its own ground speed (the energy model's: the cruise
airspeed held against the wind, :func:`uavcov.common.planning.energy.ground_speeds_mps`):
:func:`with_leg_speeds` puts a CHANGE_SPEED (MAV_CMD_DO_CHANGE_SPEED, ground speed) after
the navigation item that starts each leg whose speed differs from the one in effect.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from uavcov.common.errors import InputError
from uavcov.common.flight_plan import CameraSettings

from .autopilot.base import ItemKind, MissionItem

__all__ = ["SPEED_CHANGE_MIN_MPS", "CameraSettings", "FlightMission", "camera_items",
           "distance_m", "mission_from_plan", "with_camera", "with_leg_speeds"]

_EARTH_RADIUS_M = 6_371_008.8

def distance_m(a: tuple[float, float], b: tuple[float, float]) -> float:
    """Great-circle distance between two (lat_deg, lon_deg) points (haversine)."""
    la1, lo1, la2, lo2 = map(math.radians, (*a, *b))
    h = math.sin((la2 - la1) / 2) ** 2 + \
        math.cos(la1) * math.cos(la2) * math.sin((lo2 - lo1) / 2) ** 2
    return 2 * _EARTH_RADIUS_M * math.asin(min(1.0, math.sqrt(h)))


def camera_items(tour: Iterable[MissionItem], camera: CameraSettings) -> list[MissionItem]:
    """The tour's WAYPOINTs with the camera's items: each PoI waypoint holds and faces
    the camera's yaw and is followed by a CAMERA_TRIGGER; detour points stay as they
    are. Any other item is kept."""
    out: list[MissionItem] = []
    for it in tour:
        if it.kind is ItemKind.WAYPOINT and it.poi_id is not None:
            out.append(MissionItem(ItemKind.WAYPOINT, it.lat_deg, it.lon_deg, it.alt_m,
                                   it.poi_id, hold_s=camera.hold_s, yaw_deg=camera.yaw_deg))
            out.append(MissionItem(ItemKind.CAMERA_TRIGGER))
        else:
            out.append(it)
    return out


@dataclass(frozen=True)
class FlightMission:
    """One UAV's mission: ``items[i]`` is flown as mission seq ``i + 1``; ``fence`` holds
    the no-fly zones as open rings of (lat_deg, lon_deg). With ``hold_for_clearance`` the
    last item is the hold waypoint over home (no RTL item), see
    :class:`~uavcov.onboard.flight.FlightCore`; ``hold_timeout_s`` (vehicle s) bounds the
    wait there. ``camera``: the photo at each PoI (the items then carry it, see the
    module docstring), None without a camera."""

    uav_id: int
    home_lat_deg: float
    home_lon_deg: float
    takeoff_alt_m: float
    cruise_speed_mps: float
    items: tuple[MissionItem, ...]
    fence: tuple[tuple[tuple[float, float], ...], ...] = ()
    hold_for_clearance: bool = False
    hold_timeout_s: float = 120.0
    camera: CameraSettings | None = None

    @property
    def poi_ids(self) -> tuple[int, ...]:
        """The PoIs in tour order."""
        return tuple(it.poi_id for it in self.items if it.poi_id is not None)

    @property
    def hold_s(self) -> float:
        """The hover at each PoI (s): the camera's, 0 without one."""
        return self.camera.hold_s if self.camera is not None else 0.0

    def poi_at(self, seq: int) -> int | None:
        """The PoI measured at mission seq ``seq``, None for any other item."""
        return self.items[seq - 1].poi_id if 1 <= seq <= len(self.items) else None

    def poi_positions(self) -> dict[int, tuple[float, float]]:
        """Each PoI's (lat_deg, lon_deg): its waypoint's."""
        return {it.poi_id: (it.lat_deg, it.lon_deg) for it in self.items
                if it.poi_id is not None}

    def next_nav_seq(self, seq: int) -> int:
        """The first navigation item after seq ``seq`` (DO items skipped), the vehicle's
        MISSION_CURRENT once ``seq`` completes; ``len(items) + 1`` if there is none."""
        n = len(self.items)
        nxt = seq + 1
        while nxt <= n and not self.items[nxt - 1].kind.navigates:
            nxt += 1
        return nxt

    def leg_speed_mps(self, seq: int) -> float:
        """The ground speed (m/s) the leg that ends at mission seq ``seq`` is flown at: the
        last CHANGE_SPEED before it (:func:`with_leg_speeds`), ``cruise_speed_mps``
        without one. As ArduCopter, a RETURN_TO_LAUNCH flies at ``cruise_speed_mps``
        (its RTL_SPEED / WPNAV_SPEED) whatever was commanded."""
        if 1 <= seq <= len(self.items) and \
                self.items[seq - 1].kind is ItemKind.RETURN_TO_LAUNCH:
            return self.cruise_speed_mps
        for it in reversed(self.items[:max(seq - 1, 0)]):
            if it.kind is ItemKind.CHANGE_SPEED:
                return it.speed_mps
        return self.cruise_speed_mps

    def leg_m(self, seq: int) -> float:
        """Horizontal length of the leg that ends at mission seq ``seq`` (m)."""
        prev = (self.home_lat_deg, self.home_lon_deg)
        for it in self.items[:seq - 1]:
            if it.kind is ItemKind.WAYPOINT:
                prev = (it.lat_deg, it.lon_deg)
        item = self.items[seq - 1]
        if item.kind is not ItemKind.WAYPOINT:
            return 0.0
        return distance_m(prev, (item.lat_deg, item.lon_deg))


def _field(obj: Any, key: str, where: str, source: str, kind: type | tuple[type, ...]) -> Any:
    if not isinstance(obj, dict) or key not in obj:
        raise InputError(source, where, f"missing field {key!r}")
    value = obj[key]
    if not isinstance(value, kind) or isinstance(value, bool):
        raise InputError(source, f"{where}.{key}", f"{value!r} has the wrong type")
    return value


def _camera(mission: dict[str, Any], source: str) -> CameraSettings | None:
    """``mission.camera`` (null or absent: no camera); InputError names the field."""
    cam = mission.get("camera")
    if cam is None:
        return None
    if not isinstance(cam, dict):
        raise InputError(source, "mission.camera", f"{cam!r} is not an object or null")
    trigger = cam.get("trigger", "digicam")
    if trigger != "digicam":
        raise InputError(source, "mission.camera.trigger",
                         f"{trigger!r}: only 'digicam' (MAV_CMD_DO_DIGICAM_CONTROL) is flown")
    values = {}
    for key, default in (("hold_s", 2.0), ("yaw_deg", 0.0)):
        value = cam.get(key, default)
        if isinstance(value, bool) or not isinstance(value, int | float) \
                or not math.isfinite(value):
            raise InputError(source, f"mission.camera.{key}", f"{value!r} is not a number")
        values[key] = float(value)
    if values["hold_s"] < 0:
        raise InputError(source, "mission.camera.hold_s", f"{values['hold_s']!r} is negative")
    return CameraSettings(hold_s=values["hold_s"], yaw_deg=values["yaw_deg"] % 360.0)


def with_camera(legs: list[MissionItem], camera: CameraSettings | None) -> list[MissionItem]:
    """The tour's legs as a camera mission flies them (after its TAKEOFF): the mount
    pitched once, then :func:`camera_items`; ``legs`` as they are without a camera."""
    if camera is None:
        return legs
    return [MissionItem(ItemKind.MOUNT_PITCH, pitch_deg=camera.pitch_deg),
            *camera_items(legs, camera)]


#: A leg's ground speed differing from the one in effect by no more than this (m/s) gets
#: no CHANGE_SPEED item (still air: none at all).
SPEED_CHANGE_MIN_MPS = 0.05


def with_leg_speeds(items: list[MissionItem], leg_speeds_mps: Sequence[float],
                    cruise_mps: float) -> list[MissionItem]:
    """``items`` with a CHANGE_SPEED for each leg whose ground speed is not the one in effect.

    ``items``: a mission as :func:`~uavcov.onboard.agent.mission_from_assignment` (or
    :func:`mission_from_plan`) builds it from an (m, 2) tour path base -> vertices -> base:
    an optional TAKEOFF, then one WAYPOINT per path vertex after the first, in path order
    (PoIs and detour points; DO items such as the camera's may follow each), the path's
    last vertex (the base) either flown by a RETURN_TO_LAUNCH at the end or a WAYPOINT
    over the pad (``land_on_clearance``'s hold point, or one put before the
    RETURN_TO_LAUNCH, see below). ``leg_speeds_mps``: the (m - 1,) ground speeds (m/s,
    > 0) of the path's legs, ``leg_speeds_mps[i]`` from path vertex i to i + 1, as
    :func:`uavcov.common.planning.energy.ground_speeds_mps` gives them for
    ``np.diff(path, axis=0)``. Their count says where the last leg ends: as many as the
    WAYPOINTs, at the last WAYPOINT (over the pad; a RETURN_TO_LAUNCH may follow it, to
    land); one more than the WAYPOINTs, at the RETURN_TO_LAUNCH that ends the mission.
    ``cruise_mps``: the ground speed in effect when the mission starts (ArduCopter's
    ``WPNAV_SPEED``, or what was last commanded).

    Leg 0 is started by the TAKEOFF (the vehicle leaves over the base once the climb
    completes), leg i >= 1 by the i-th WAYPOINT (when it completes: after its hold). A
    CHANGE_SPEED to ``leg_speeds_mps[i]`` goes after that navigation item and the DO items
    already after it (all run as it completes, the speed for the leg that starts there)
    when it differs from the speed in effect by more than :data:`SPEED_CHANGE_MIN_MPS`
    (still air: the mission is returned unchanged). A mission without a TAKEOFF (amended
    in flight) has no item before leg 0: that leg is flown at ``cruise_mps`` and the
    first CHANGE_SPEED compares with it. CHANGE_SPEED items already in ``items`` are
    dropped first. ValueError if the leg count fits neither ending or a speed is not > 0.

    ArduCopter flies RTL at ``RTL_SPEED`` (0: ``WPNAV_SPEED``), not at the speed last
    commanded: a way home flown by the RETURN_TO_LAUNCH gets the CHANGE_SPEED before it
    but ignores it (the simulator's drain then misses the energy model's prediction: by
    -32 % and +9 % on a 400 m out-and-back at 6.94 m/s in a 5 m/s wind, docs/energy.md).
    To fly it at its wind speed, end the tour with a WAYPOINT over the pad, then the
    RETURN_TO_LAUNCH (it only lands there), and pass one speed per WAYPOINT.
    """
    if not (math.isfinite(cruise_mps) and cruise_mps > 0):
        raise ValueError(f"cruise_mps must be a finite number > 0, got {cruise_mps!r}")
    speeds = [float(v) for v in leg_speeds_mps]
    bad = [v for v in speeds if not (math.isfinite(v) and v > 0)]
    if bad:
        raise ValueError(f"leg speeds must be finite numbers > 0, got {bad[0]!r}")
    base = [it for it in items if it.kind is not ItemKind.CHANGE_SPEED]
    n_wp = sum(it.kind is ItemKind.WAYPOINT for it in base)
    ends_with_rtl = bool(base) and base[-1].kind is ItemKind.RETURN_TO_LAUNCH
    legs = len(speeds)
    if legs != n_wp and not (ends_with_rtl and legs == n_wp + 1):
        fits = f"{n_wp} or {n_wp + 1}" if ends_with_rtl else f"{n_wp}"
        end = "RETURN_TO_LAUNCH" if ends_with_rtl else "a WAYPOINT"
        raise ValueError(f"{legs} leg speeds for a mission of {n_wp} WAYPOINTs ending with "
                         f"{end}: it has {fits} legs")
    # the leg each navigation item starts, by its index
    starts: dict[int, int] = {}
    k = 0
    for idx, it in enumerate(base):
        if it.kind is ItemKind.TAKEOFF:
            starts[idx] = 0
        elif it.kind is ItemKind.WAYPOINT:
            k += 1
            if k < legs:
                starts[idx] = k
    out: list[MissionItem] = []
    in_effect = float(cruise_mps)
    pending: float | None = None  # the CHANGE_SPEED due before the next navigation item
    for idx, it in enumerate(base):
        if it.kind.navigates and pending is not None:
            out.append(MissionItem(ItemKind.CHANGE_SPEED, speed_mps=pending))
            pending = None
        out.append(it)
        leg = starts.get(idx)
        if leg is not None and abs(speeds[leg] - in_effect) > SPEED_CHANGE_MIN_MPS:
            pending = in_effect = speeds[leg]
    if pending is not None:  # nothing navigates after it (no RTL): harmless, kept
        out.append(MissionItem(ItemKind.CHANGE_SPEED, speed_mps=pending))
    return out


def mission_from_plan(doc: Any, uav_id: int, source: str,
                      sortie: int | None = None) -> FlightMission:
    """The mission of UAV ``uav_id`` in a plan.json document; InputError names the field.

    A UAV whose share is flown in sorties (``uavs[].sorties``, docs/plan-format.md) flies
    one of them: ``sortie`` (1, 2, ...), its legs at their planned ground speeds, back to
    a waypoint over the base before the RTL; without ``sortie`` that is an InputError
    naming the sorties to choose from (flying them all in one go would outrun the
    battery), as is a ``sortie`` for a UAV flown in one flight."""
    num = (int, float)

    def number(obj: Any, key: str, where: str) -> float:
        """A number field; an integer past float range is an InputError too."""
        try:
            return float(_field(obj, key, where, source, num))
        except OverflowError:  # an integer past float range
            raise InputError(source, f"{where}.{key}", "is not a finite number") from None

    if not isinstance(doc, dict) or doc.get("kind") != "uavcov.plan" or doc.get("version") != 1:
        raise InputError(source, "version", "not a version-1 uavcov plan.json")
    mission = _field(doc, "mission", "plan", source, dict)
    base = _field(mission, "base", "mission", source, dict)
    home = (number(base, "lat_deg", "mission.base"), number(base, "lon_deg", "mission.base"))
    camera = _camera(mission, source)
    uavs = _field(doc, "uavs", "plan", source, list)
    index = next((i for i, u in enumerate(uavs) if isinstance(u, dict) and u.get("id") == uav_id),
                 None)
    if index is None:
        ids = [u.get("id") for u in uavs if isinstance(u, dict)]
        raise InputError(source, "uavs", f"no UAV with id {uav_id} (the plan has {ids})")
    where = f"uavs[{index}]"
    uav = uavs[index]
    alt_m = number(uav, "altitude_m", where)
    speed = number(uav, "speed_mps", where)
    sorties = uav.get("sorties") or []
    speeds: list[float] | None = None
    if sortie is not None and not sorties:
        raise InputError("command line", "--sortie", f"UAV {uav_id} is flown in one flight "
                         "in this plan (no sorties): leave --sortie out")
    if sortie is None and sorties:
        raise InputError(source, f"{where}.sorties", f"UAV {uav_id}'s share is flown in "
                         f"{len(sorties)} sorties, one battery each: fly one of them with "
                         f"--sortie=K (1 to {len(sorties)})")
    if sortie is not None:
        if not isinstance(sorties, list) or not 1 <= sortie <= len(sorties):
            raise InputError("command line", "--sortie", f"{sortie} is not one of UAV "
                             f"{uav_id}'s sorties (1 to {len(sorties)})")
        path = f"{where}.sorties[{sortie - 1}]"
        chosen = sorties[sortie - 1]
        if not isinstance(chosen, dict):
            raise InputError(source, path, "is not a sortie")
        waypoints = _field(chosen, "waypoints", path, source, list)
        raw = chosen.get("leg_speeds_mps")
        if isinstance(raw, list) and all(isinstance(v, num) and not isinstance(v, bool)
                                         for v in raw):
            speeds = [float(v) for v in raw]
    else:
        path = f"{where}.tour"
        tour = _field(uav, "tour", where, source, dict)
        waypoints = _field(tour, "waypoints", path, source, list)
    if not waypoints:
        raise InputError(source, f"{path}.waypoints", "the tour has no waypoints to fly")
    legs = []
    for k, wp in enumerate(waypoints):
        w = f"{path}.waypoints[{k}]"
        poi = wp.get("poi_id") if isinstance(wp, dict) else None
        if poi is not None and (not isinstance(poi, int) or isinstance(poi, bool)):
            raise InputError(source, f"{w}.poi_id", f"{poi!r} is not a PoI id")
        lat = number(wp, "lat_deg", w)
        lon = number(wp, "lon_deg", w)
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            raise InputError(source, w, f"({lat}, {lon}) is not a WGS84 position")
        legs.append(MissionItem(ItemKind.WAYPOINT, lat, lon, number(wp, "alt_m", w), poi))
    items = [MissionItem(ItemKind.TAKEOFF, *home, alt_m=alt_m), *with_camera(legs, camera)]
    if speeds is not None:  # the way home at its ground speed too: over the base, then RTL
        items.append(MissionItem(ItemKind.WAYPOINT, *home, alt_m=alt_m))
        if len(speeds) != sum(it.kind is ItemKind.WAYPOINT for it in items):
            raise InputError(source, f"{path}.leg_speeds_mps", f"{len(speeds)} speeds for "
                             f"{len(legs) + 1} legs")
        items = with_leg_speeds(items, speeds, speed)
    items.append(MissionItem(ItemKind.RETURN_TO_LAUNCH))
    fence = []
    zones = mission.get("no_fly") or []
    if not isinstance(zones, list):
        raise InputError(source, "mission.no_fly", "is not a list of zones")
    for k, zone in enumerate(zones):
        ring = _field(zone, "polygon_lonlat", f"mission.no_fly[{k}]", source, list)
        pts = []
        for j, p in enumerate(ring):
            where_p = f"mission.no_fly[{k}].polygon_lonlat[{j}]"
            if not (isinstance(p, list) and len(p) >= 2
                    and all(isinstance(c, num) and not isinstance(c, bool) for c in p[:2])):
                raise InputError(source, where_p, "is not a [lon, lat] point")
            try:
                pts.append((float(p[1]), float(p[0])))
            except OverflowError:  # an integer past float range
                raise InputError(source, where_p, "is not a [lon, lat] point") from None
        if len(pts) > 1 and pts[0] == pts[-1]:
            pts = pts[:-1]
        if len(pts) >= 3:
            fence.append(tuple(pts))
    return FlightMission(uav_id, home[0], home[1], alt_m, speed, tuple(items), tuple(fence),
                         camera=camera)

"""Flight plans out to ground-station software: QGroundControl ``.plan`` and ``.waypoints``.

One :class:`~uavcov.common.flight_plan.FlightPlan` becomes one autopilot mission:

    TAKEOFF (22) -> NAV_WAYPOINT (16) per waypoint, in order -> RETURN_TO_LAUNCH (20)

in ``MAV_FRAME_GLOBAL_RELATIVE_ALT`` (3), altitudes relative to home. With a camera
(:attr:`FlightPlan.camera`) the photo at each PoI is in the mission too, as the agent
uploads it::

    TAKEOFF -> DO_MOUNT_CONTROL (205: param1 pitch -90, param7 mount mode 2)
      -> per PoI: NAV_WAYPOINT (param1 hold s, param4 yaw deg) -> DO_DIGICAM_CONTROL
         (203: param5 1, shoot); per detour point: NAV_WAYPOINT -> RETURN_TO_LAUNCH

the DO items in ``MAV_FRAME_MISSION`` (2). The two files hold the same mission:

* ``uav-<id>.plan``: QGroundControl's JSON plan (file version 1, mission version 2,
  ArduPilot, quadrotor), with the no-fly zones as exclusion polygons in ``geoFence`` and an
  extra top-level ``"uavcov"`` member carrying the UAV id and the PoI id of each waypoint
  (QGroundControl ignores members it does not know). :func:`read_qgc_plan` reads it back.
* ``uav-<id>.waypoints``: the ``QGC WPL 110`` text format that Mission Planner,
  QGroundControl and pymavlink (``mavwp.MAVWPLoader``) load; row 0 is home.

A UAV flying in sorties (a mission with an energy model) has one flight per sortie, each
from its pad and back, and so one pair of files per sortie: ``uav-<id>-sortie-<k>.plan``
and ``uav-<id>-sortie-<k>.waypoints``, k = 1, 2, ... in flight order.

:func:`qgc_plan` and :func:`waypoints_file` are pure; the ``write_*`` functions and
:func:`read_qgc_plan` are the only ones that touch the file system. The formats and how to
open the files are described in ``docs/flight-exports.md``.

Determinism: the same FlightPlan gives byte-identical files. ``.plan`` members are sorted
by key and indented by 4 (as QGroundControl writes them) and numbers are written exactly
(shortest round-trip repr), so :func:`read_qgc_plan` returns an equal FlightPlan.
``.waypoints`` rows are tab-separated, latitudes and longitudes with 8 decimals (about
1 mm), altitudes and parameters with 6.
"""

from __future__ import annotations

import contextlib
import json
import math
import numbers
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from uavcov.common.errors import InputError
from uavcov.common.flight_plan import CameraSettings, FlightPlan, Waypoint

__all__ = [
    "CMD_DO_DIGICAM_CONTROL",
    "CMD_DO_MOUNT_CONTROL",
    "CMD_NAV_TAKEOFF",
    "CMD_NAV_WAYPOINT",
    "CMD_RETURN_TO_LAUNCH",
    "EXTRA_MEMBER",
    "FRAME_GLOBAL",
    "FRAME_GLOBAL_RELATIVE_ALT",
    "PlanFileError",
    "plan_file_name",
    "qgc_plan",
    "qgc_plan_text",
    "read_qgc_plan",
    "waypoints_file",
    "waypoints_file_name",
    "write_flight_exports",
    "write_qgc_plan",
    "write_waypoints",
]

# MAVLink numbers (common.xml), spelled out so this module needs no pymavlink (a test
# checks them against pymavlink's).
CMD_NAV_WAYPOINT = 16
CMD_RETURN_TO_LAUNCH = 20
CMD_NAV_TAKEOFF = 22
CMD_DO_DIGICAM_CONTROL = 203
CMD_DO_MOUNT_CONTROL = 205
FRAME_GLOBAL = 0  # absolute (AMSL) altitude: the home row of a .waypoints file
FRAME_MISSION = 2  # no position: the camera's DO items
FRAME_GLOBAL_RELATIVE_ALT = 3  # altitude relative to home: every navigation item
MOUNT_MODE_MAVLINK_TARGETING = 2  # MAV_MOUNT_MODE: param7 of DO_MOUNT_CONTROL
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_TYPE_QUADROTOR = 2
QGC_ALTITUDE_MODE_RELATIVE = 1  # QGroundControlQmlGlobal::AltitudeModeRelative

#: The extra top-level member of a .plan file that carries what QGroundControl has no place
#: for: ``{"version": 1, "uav_id": int, "poi_ids": [int | null, ...]}``, one PoI id per
#: NAV_WAYPOINT item, null for a detour point.
EXTRA_MEMBER = "uavcov"
EXTRA_VERSION = 1

PLAN_FILE_TYPE = "Plan"
PLAN_FILE_VERSION = 1
MISSION_VERSION = 2
GEOFENCE_VERSION = 2
FENCE_POLYGON_VERSION = 1
RALLY_VERSION = 2
GROUND_STATION = "uavcov"
WPL_HEADER = "QGC WPL 110"


class PlanFileError(InputError, ValueError):
    """A malformed .plan file (or a FlightPlan that cannot be exported).

    ``str(err)`` is ``<file>: <member>: <problem>``, the member a JSON path such as
    ``mission.items[3].params``. A ValueError, and an InputError for the process shells.
    """


def _flight_stem(uav_id: int, sortie: int | None) -> str:
    return f"uav-{uav_id}" if sortie is None else f"uav-{uav_id}-sortie-{sortie}"


def plan_file_name(uav_id: int, sortie: int | None = None) -> str:
    """``uav-<id>.plan``; of one sortie (1, 2, ...) of a UAV flying in sorties,
    ``uav-<id>-sortie-<k>.plan``."""
    return f"{_flight_stem(uav_id, sortie)}.plan"


def waypoints_file_name(uav_id: int, sortie: int | None = None) -> str:
    """``uav-<id>.waypoints``; of one sortie, ``uav-<id>-sortie-<k>.waypoints``."""
    return f"{_flight_stem(uav_id, sortie)}.waypoints"


# ------------------------------------------------------------------------------ items

#: One mission item: (frame, command, params 1..7); params 5..7 are lat, lon, alt for the
#: navigation items.
_Item = tuple[int, int, tuple[float, float, float, float, float, float, float]]


def _mission_items(plan: FlightPlan) -> list[_Item]:
    """The mission after home: TAKEOFF, (the mount), the waypoints (with their shots),
    RETURN_TO_LAUNCH; see the module docstring."""
    cam = plan.camera
    rel = FRAME_GLOBAL_RELATIVE_ALT
    items: list[_Item] = [(rel, CMD_NAV_TAKEOFF, (0.0, 0.0, 0.0, 0.0, plan.home_lat_deg,
                                                  plan.home_lon_deg, plan.takeoff_alt_m))]
    if cam is not None:
        items.append((FRAME_MISSION, CMD_DO_MOUNT_CONTROL,
                      (cam.pitch_deg, 0.0, 0.0, 0.0, 0.0, 0.0,
                       float(MOUNT_MODE_MAVLINK_TARGETING))))
    for w in plan.waypoints:
        shot = cam is not None and w.poi_id is not None
        hold, yaw = (cam.hold_s, cam.yaw_deg) if cam is not None and shot else (0.0, 0.0)
        items.append((rel, CMD_NAV_WAYPOINT, (hold, 0.0, 0.0, yaw, w.lat_deg, w.lon_deg,
                                              w.alt_m)))
        if shot:
            items.append((FRAME_MISSION, CMD_DO_DIGICAM_CONTROL,
                          (0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0)))
    items.append((rel, CMD_RETURN_TO_LAUNCH, (0.0,) * 7))
    return items


# ------------------------------------------------------------------------------ .plan


def qgc_plan(plan: FlightPlan) -> dict[str, Any]:
    """The QGroundControl .plan document of ``plan`` as plain JSON values.

    Raises PlanFileError (a ValueError) naming the field if a number is NaN or infinite, a
    position is out of range or a fence ring has fewer than 3 vertices or is closed.
    """
    _check_plan(plan, "FlightPlan")
    items: list[dict[str, Any]] = []
    for frame, command, params in _mission_items(plan):
        if command in (CMD_NAV_TAKEOFF, CMD_NAV_WAYPOINT):
            items.append(_simple_item(command, params, plan.home_alt_m))
        else:  # no position: RETURN_TO_LAUNCH, the camera's DO items
            items.append({"autoContinue": True, "command": command, "frame": frame,
                          "params": [float(p) for p in params], "type": "SimpleItem"})
    for jump_id, item in enumerate(items, start=1):
        item["doJumpId"] = jump_id
    return {
        "fileType": PLAN_FILE_TYPE,
        "geoFence": {
            "circles": [],
            "polygons": [
                {
                    "inclusion": False,
                    "polygon": [[float(lat), float(lon)] for lat, lon in ring],
                    "version": FENCE_POLYGON_VERSION,
                }
                for ring in plan.fence
            ],
            "version": GEOFENCE_VERSION,
        },
        "groundStation": GROUND_STATION,
        "mission": {
            "cruiseSpeed": float(plan.cruise_speed_mps),
            "firmwareType": MAV_AUTOPILOT_ARDUPILOTMEGA,
            "globalPlanAltitudeMode": QGC_ALTITUDE_MODE_RELATIVE,
            "hoverSpeed": float(plan.cruise_speed_mps),
            "items": items,
            "plannedHomePosition": [
                float(plan.home_lat_deg),
                float(plan.home_lon_deg),
                float(plan.home_alt_m),
            ],
            "vehicleType": MAV_TYPE_QUADROTOR,
            "version": MISSION_VERSION,
        },
        "rallyPoints": {"points": [], "version": RALLY_VERSION},
        EXTRA_MEMBER: {
            "poi_ids": [None if w.poi_id is None else int(w.poi_id) for w in plan.waypoints],
            "uav_id": int(plan.uav_id),
            "version": EXTRA_VERSION,
        },
        "version": PLAN_FILE_VERSION,
    }


def qgc_plan_text(plan: FlightPlan) -> str:
    """The .plan file's text: sorted keys, indent 4, a final newline."""
    return json.dumps(qgc_plan(plan), indent=4, sort_keys=True, allow_nan=False) + "\n"


def write_qgc_plan(plan: FlightPlan, path: Path | str) -> Path:
    """Write ``plan`` as a QGroundControl .plan file (atomically); returns the path."""
    target = Path(path)
    _write_atomic(target, qgc_plan_text(plan))
    return target


def read_qgc_plan(path: Path | str) -> FlightPlan:
    """Read a .plan file written by :func:`write_qgc_plan` back into a FlightPlan.

    Not a general .plan reader: it needs the ``"uavcov"`` member and the item sequence
    TAKEOFF, NAV_WAYPOINT..., RETURN_TO_LAUNCH in frame 3. Raises PlanFileError (a
    ValueError) ``<file>: <member>: <problem>`` for anything else.
    """
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as err:
        raise PlanFileError(source, "(file)", f"cannot read: {err.strerror or err}") from err
    except UnicodeDecodeError as err:
        raise PlanFileError(source, "(file)", f"not UTF-8 text: {err.reason}") from err
    try:
        doc = json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as err:
        raise PlanFileError(
            source, "(file)", f"not JSON: {err.msg} at line {err.lineno} column {err.colno}"
        ) from err
    except ValueError as err:  # NaN / Infinity, from _reject_constant
        raise PlanFileError(source, "(file)", str(err)) from err
    except RecursionError as err:
        raise PlanFileError(source, "(file)", "not JSON: nested too deeply") from err
    return _plan_from_doc(_Reader(source), doc)


# ------------------------------------------------------------------------- .waypoints


def waypoints_file(plan: FlightPlan) -> str:
    """The ``QGC WPL 110`` text of ``plan``: a header line, then one tab-separated row per
    item (INDEX CURRENT FRAME COMMAND P1 P2 P3 P4 LAT LON ALT AUTOCONTINUE).

    Row 0 is home (frame 0, absolute altitude ``home_alt_m``, current 1), row 1 TAKEOFF,
    then one NAV_WAYPOINT per waypoint and RETURN_TO_LAUNCH last, all in frame 3; with a
    camera, its DO items (frame 2) where the module docstring says.
    """
    _check_plan(plan, "FlightPlan")
    home: _Item = (FRAME_GLOBAL, CMD_NAV_WAYPOINT,
                   (0.0, 0.0, 0.0, 0.0, plan.home_lat_deg, plan.home_lon_deg, plan.home_alt_m))
    lines = [WPL_HEADER]
    for index, (frame, command, params) in enumerate([home, *_mission_items(plan)]):
        lat, lon, alt = params[4:]
        if command == CMD_RETURN_TO_LAUNCH:
            lat = lon = alt = 0.0
        fields = [str(index), "1" if index == 0 else "0", str(frame), str(command)]
        fields += [_fixed(p, 6) for p in params[:4]]
        fields += [_fixed(lat, 8), _fixed(lon, 8), _fixed(alt, 6), "1"]
        lines.append("\t".join(fields))
    return "\n".join(lines) + "\n"


def write_waypoints(plan: FlightPlan, path: Path | str) -> Path:
    """Write ``plan`` as a ``QGC WPL 110`` .waypoints file (atomically); returns the path."""
    target = Path(path)
    _write_atomic(target, waypoints_file(plan))
    return target


# ------------------------------------------------------------------------------ fleet


def write_flight_exports(plans: Sequence[FlightPlan], out_dir: Path) -> list[Path]:
    """Write ``uav-<id>.plan`` and ``uav-<id>.waypoints`` for each plan into ``out_dir``
    (created if missing); returns the paths, .plan then .waypoints for each UAV in order.

    Every file is serialised before the first is written, so a bad plan (or two plans for
    the same UAV) raises PlanFileError and writes nothing.
    """
    seen: set[int] = set()
    texts: list[tuple[Path, str]] = []
    for k, plan in enumerate(plans):
        if plan.uav_id in seen:
            raise PlanFileError("FlightPlan", f"plans[{k}].uav_id",
                                f"UAV {plan.uav_id} has more than one plan")
        seen.add(plan.uav_id)
        texts.append((out_dir / plan_file_name(plan.uav_id), qgc_plan_text(plan)))
        texts.append((out_dir / waypoints_file_name(plan.uav_id), waypoints_file(plan)))
    out_dir.mkdir(parents=True, exist_ok=True)
    for path, text in texts:
        _write_atomic(path, text)
    return [path for path, _ in texts]


# --------------------------------------------------------------------------- helpers


def _simple_item(
    command: int, params: tuple[float, float, float, float, float, float, float],
    home_alt_m: float,
) -> dict[str, Any]:
    """A QGroundControl SimpleItem with a position (params 5..7: lat, lon, ``alt_m``
    above home; no doJumpId yet).

    ``AMSLAltAboveTerrain`` only matters in QGC's terrain altitude modes. QGC itself writes
    null (NaN) here; some QGC versions validate the member as a number and others accept
    number or null, so we write a number: the item's AMSL altitude over flat ground at home
    level, ``home_alt_m + alt_m``.
    """
    alt = float(params[6])
    return {
        "AMSLAltAboveTerrain": float(home_alt_m) + alt,
        "Altitude": alt,
        "AltitudeMode": QGC_ALTITUDE_MODE_RELATIVE,
        "autoContinue": True,
        "command": command,
        "frame": FRAME_GLOBAL_RELATIVE_ALT,
        "params": [float(p) for p in params],
        "type": "SimpleItem",
    }


def _fixed(value: float, decimals: int) -> str:
    text = f"{float(value):.{decimals}f}"
    return "0." + "0" * decimals if text == "-0." + "0" * decimals else text


def _check_plan(plan: FlightPlan, source: str) -> None:
    """Refuse what neither file can hold faithfully, naming the field."""

    def finite(field: str, value: float) -> None:
        try:
            ok = not isinstance(value, bool) and math.isfinite(float(value))
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise PlanFileError(source, field, f"{value!r} is not a finite number")

    def position(field: str, lat: float, lon: float) -> None:
        finite(f"{field}.lat_deg", lat)
        finite(f"{field}.lon_deg", lon)
        if not -90.0 <= lat <= 90.0:
            raise PlanFileError(source, f"{field}.lat_deg", f"{lat!r} is outside [-90, 90]")
        if not -180.0 <= lon <= 180.0:
            raise PlanFileError(source, f"{field}.lon_deg", f"{lon!r} is outside [-180, 180]")

    position("home", plan.home_lat_deg, plan.home_lon_deg)
    finite("home_alt_m", plan.home_alt_m)
    finite("takeoff_alt_m", plan.takeoff_alt_m)
    finite("cruise_speed_mps", plan.cruise_speed_mps)
    if plan.cruise_speed_mps <= 0:
        raise PlanFileError(source, "cruise_speed_mps", f"{plan.cruise_speed_mps!r} is not > 0")
    for i, w in enumerate(plan.waypoints):
        position(f"waypoints[{i}]", w.lat_deg, w.lon_deg)
        finite(f"waypoints[{i}].alt_m", w.alt_m)
        if w.poi_id is not None and (
            isinstance(w.poi_id, bool) or not isinstance(w.poi_id, numbers.Integral)
        ):
            raise PlanFileError(source, f"waypoints[{i}].poi_id",
                                f"{w.poi_id!r} is neither an int nor None")
    if plan.camera is not None:
        finite("camera.hold_s", plan.camera.hold_s)
        finite("camera.yaw_deg", plan.camera.yaw_deg)
        finite("camera.pitch_deg", plan.camera.pitch_deg)
    for j, ring in enumerate(plan.fence):
        if len(ring) < 3:
            raise PlanFileError(source, f"fence[{j}]", f"{len(ring)} vertices, at least 3 needed")
        if tuple(ring[0]) == tuple(ring[-1]):
            raise PlanFileError(source, f"fence[{j}]",
                                "ring is closed (first vertex repeated); rings must be open")
        for v, (lat, lon) in enumerate(ring):
            position(f"fence[{j}][{v}]", lat, lon)


def _write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder + os.replace."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not allowed")


class _Reader:
    """Typed access to a parsed .plan document; every failure names the file and member."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, member: str, problem: str) -> PlanFileError:
        return PlanFileError(self.source, member, problem)

    def obj(self, value: Any, member: str) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise self.fail(member, f"expected an object, found {_kind(value)}")
        return value

    def get(self, parent: dict[str, Any], key: str, where: str) -> Any:
        member = f"{where}.{key}" if where else key
        if key not in parent:
            raise self.fail(member, "missing")
        return parent[key]

    def array(self, value: Any, member: str, length: int | None = None) -> list[Any]:
        if not isinstance(value, list):
            raise self.fail(member, f"expected an array, found {_kind(value)}")
        if length is not None and len(value) != length:
            raise self.fail(member, f"expected {length} values, found {len(value)}")
        return value

    def number(self, value: Any, member: str) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(member, f"expected a number, found {_kind(value)}")
        try:
            return float(value)
        except OverflowError:
            raise self.fail(member, "expected a finite number, found an integer too large "
                                    "for a float") from None

    def integer(self, value: Any, member: str) -> int:
        if isinstance(value, float) and value.is_integer():
            return int(value)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(member, f"expected an integer, found {_kind(value)}")
        return value

    def position(self, lat: Any, lon: Any, member: str, offset: int = 0) -> tuple[float, float]:
        """``member[offset]`` a latitude and ``member[offset + 1]`` a longitude, in range."""
        lat_member, lon_member = f"{member}[{offset}]", f"{member}[{offset + 1}]"
        lat_deg, lon_deg = self.number(lat, lat_member), self.number(lon, lon_member)
        if not -90.0 <= lat_deg <= 90.0:
            raise self.fail(lat_member, f"latitude {lat_deg!r} is outside [-90, 90]")
        if not -180.0 <= lon_deg <= 180.0:
            raise self.fail(lon_member, f"longitude {lon_deg!r} is outside [-180, 180]")
        return lat_deg, lon_deg

    def equal(self, value: Any, expected: Any, member: str) -> None:
        if (type(value) is bool) != (type(expected) is bool):
            raise self.fail(member, f"expected {expected!r}, found {value!r}")
        if value != expected:
            raise self.fail(member, f"expected {json.dumps(expected)}, found {json.dumps(value)}")


def _kind(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int | float):
        return f"the number {value!r}"
    if isinstance(value, str):
        return f"the string {value!r}"
    return "an array" if isinstance(value, list) else "an object"


def _plan_from_doc(r: _Reader, doc: Any) -> FlightPlan:
    root = r.obj(doc, "(root)")
    r.equal(r.get(root, "fileType", ""), PLAN_FILE_TYPE, "fileType")
    r.equal(r.get(root, "version", ""), PLAN_FILE_VERSION, "version")

    extra = r.obj(r.get(root, EXTRA_MEMBER, ""), EXTRA_MEMBER)
    r.equal(r.get(extra, "version", EXTRA_MEMBER), EXTRA_VERSION, f"{EXTRA_MEMBER}.version")
    uav_id = r.integer(r.get(extra, "uav_id", EXTRA_MEMBER), f"{EXTRA_MEMBER}.uav_id")
    poi_ids_raw = r.array(r.get(extra, "poi_ids", EXTRA_MEMBER), f"{EXTRA_MEMBER}.poi_ids")
    poi_ids = [
        None if p is None else r.integer(p, f"{EXTRA_MEMBER}.poi_ids[{i}]")
        for i, p in enumerate(poi_ids_raw)
    ]

    mission = r.obj(r.get(root, "mission", ""), "mission")
    r.equal(r.get(mission, "version", "mission"), MISSION_VERSION, "mission.version")
    cruise = r.number(r.get(mission, "cruiseSpeed", "mission"), "mission.cruiseSpeed")
    if cruise <= 0:
        raise r.fail("mission.cruiseSpeed", f"{cruise!r} is not > 0")
    home = r.array(r.get(mission, "plannedHomePosition", "mission"),
                   "mission.plannedHomePosition", 3)
    home_lat, home_lon = r.position(home[0], home[1], "mission.plannedHomePosition")
    home_alt = r.number(home[2], "mission.plannedHomePosition[2]")
    items = r.array(r.get(mission, "items", "mission"), "mission.items")
    if len(items) < 2:
        raise r.fail("mission.items", f"{len(items)} items; expected TAKEOFF ... RETURN_TO_LAUNCH")

    positions: list[tuple[float, float, float]] = []
    holds: list[tuple[float, float]] = []  # (param1, param4) of each NAV_WAYPOINT
    shots: list[int] = []  # the NAV_WAYPOINT (index into the legs) each shot follows
    pitch: float | None = None
    previous = -1
    for i, raw in enumerate(items):
        where = f"mission.items[{i}]"
        item = r.obj(raw, where)
        r.equal(r.get(item, "type", where), "SimpleItem", f"{where}.type")
        command = r.integer(r.get(item, "command", where), f"{where}.command")
        allowed = (
            {CMD_NAV_TAKEOFF} if i == 0
            else {CMD_RETURN_TO_LAUNCH} if i == len(items) - 1
            else {CMD_DO_MOUNT_CONTROL} if i == 1 and command == CMD_DO_MOUNT_CONTROL
            else {CMD_DO_DIGICAM_CONTROL} if command == CMD_DO_DIGICAM_CONTROL
            and previous == CMD_NAV_WAYPOINT
            else {CMD_NAV_WAYPOINT}
        )
        if command not in allowed:
            raise r.fail(f"{where}.command", f"expected {min(allowed)}, found {command}")
        previous = command
        camera_item = command in (CMD_DO_MOUNT_CONTROL, CMD_DO_DIGICAM_CONTROL)
        r.equal(r.get(item, "frame", where),
                FRAME_MISSION if camera_item else FRAME_GLOBAL_RELATIVE_ALT, f"{where}.frame")
        params = r.array(r.get(item, "params", where), f"{where}.params", 7)
        if command == CMD_DO_MOUNT_CONTROL:
            pitch = r.number(params[0], f"{where}.params[0]")
        elif command == CMD_DO_DIGICAM_CONTROL:
            r.equal(params[4], 1, f"{where}.params[4]")
            shots.append(len(positions) - 2)
        elif command != CMD_RETURN_TO_LAUNCH:
            lat, lon = r.position(params[4], params[5], f"{where}.params", offset=4)
            positions.append((lat, lon, r.number(params[6], f"{where}.params[6]")))
            holds.append((r.number(params[0], f"{where}.params[0]"),
                          r.number(params[3], f"{where}.params[3]")))
    takeoff_alt = positions[0][2]
    legs = positions[1:]
    if len(poi_ids) != len(legs):
        raise r.fail(f"{EXTRA_MEMBER}.poi_ids",
                     f"{len(poi_ids)} ids for {len(legs)} NAV_WAYPOINT items")
    camera = None
    if pitch is not None or shots:
        with_poi = [k for k, p in enumerate(poi_ids) if p is not None]
        if pitch is None or shots != with_poi:
            raise r.fail("mission.items", "the camera items are not DO_MOUNT_CONTROL after "
                                          "TAKEOFF and a DO_DIGICAM_CONTROL after each PoI")
        hold, yaw = holds[1 + with_poi[0]] if with_poi else (0.0, 0.0)
        camera = CameraSettings(hold_s=hold, yaw_deg=yaw, pitch_deg=pitch)

    fence: list[tuple[tuple[float, float], ...]] = []
    if "geoFence" in root:
        geo = r.obj(root["geoFence"], "geoFence")
        if r.array(geo.get("circles", []), "geoFence.circles"):
            raise r.fail("geoFence.circles", "circular fences are not supported")
        for j, raw in enumerate(r.array(geo.get("polygons", []), "geoFence.polygons")):
            where = f"geoFence.polygons[{j}]"
            poly = r.obj(raw, where)
            r.equal(r.get(poly, "inclusion", where), False, f"{where}.inclusion")
            vertices = r.array(r.get(poly, "polygon", where), f"{where}.polygon")
            if len(vertices) < 3:
                raise r.fail(f"{where}.polygon", f"{len(vertices)} vertices, at least 3 needed")
            pairs = [r.array(vx, f"{where}.polygon[{v}]", 2) for v, vx in enumerate(vertices)]
            ring = tuple(
                r.position(lat, lon, f"{where}.polygon[{v}]") for v, (lat, lon) in enumerate(pairs)
            )
            if ring[0] == ring[-1]:
                raise r.fail(f"{where}.polygon", "ring is closed (first vertex repeated)")
            fence.append(ring)

    return FlightPlan(
        uav_id=uav_id,
        home_lat_deg=home_lat,
        home_lon_deg=home_lon,
        home_alt_m=home_alt,
        takeoff_alt_m=takeoff_alt,
        cruise_speed_mps=cruise,
        waypoints=tuple(
            Waypoint(lat, lon, alt, poi) for (lat, lon, alt), poi in zip(legs, poi_ids, strict=True)
        ),
        fence=tuple(fence),
        camera=camera,
    )

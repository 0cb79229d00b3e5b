"""The autopilot port: a small interface the agent flies through, and its domain types.

Everything here is MAVLink-free. Positions are WGS84 degrees, altitudes metres relative to
home (MAVLink's ``MAV_FRAME_GLOBAL_RELATIVE_ALT``), times seconds of the vehicle's own
clock (``time_boot_ms`` / 1000 for a MAVLink vehicle).

Mission numbering is the port's own, whatever the autopilot: ``upload_mission(items)``
stores ``items[i]`` at mission sequence number ``i + 1``, and :class:`ItemReached` and
:class:`MissionCurrent` carry those numbers. The adapter translates: ArduPilot keeps a home
item at seq 0 (the adapter fills it in), PX4 has none and counts its items from 0.

Flight modes are named as the autopilot names them (``"AUTO"``, ``"BRAKE"`` on ArduCopter;
``"AUTO.MISSION"``, ``"AUTO.LOITER"`` on PX4): the names are what logs and the dashboard
show. The flight logic reads what a mode does, :func:`flight_mode` (see docs/flight.md,
"ArduPilot and PX4").
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from uavcov.common.errors import UavcovError

__all__ = [
    "FENCE_NOT_ENFORCED",
    "Autopilot",
    "AutopilotError",
    "Capture",
    "FencePolygon",
    "FlightMode",
    "ItemKind",
    "ItemReached",
    "LinkLost",
    "MissionCurrent",
    "MissionItem",
    "StatusText",
    "StoredMission",
    "TelemetrySample",
    "VehicleEvent",
    "VehicleStatus",
    "flight_mode",
]


class AutopilotError(UavcovError):
    """A step of a flight failed. ``step`` names it (``"arm"``, ``"mission upload"``, ...),
    ``answer`` gives the vehicle's own words (COMMAND_ACK / MISSION_ACK result name, last
    STATUSTEXT) or what was missing (``"no MISSION_REQUEST after 5 MISSION_COUNT"``)."""

    def __init__(self, step: str, answer: str) -> None:
        self.step = step
        self.answer = answer
        super().__init__(f"{step}: {answer}")


class FlightMode(enum.Enum):
    """What a flight mode does, whichever autopilot names it."""

    MISSION = "mission"    # flies the uploaded mission (ArduCopter AUTO, PX4 AUTO.MISSION)
    TAKEOFF = "takeoff"    # the agent's take-off (ArduCopter GUIDED, PX4 AUTO.TAKEOFF)
    HOLD = "hold"          # stopped in the air (ArduCopter BRAKE: the pause; PX4 AUTO.LOITER:
    #                        the pause, and where PX4 waits once its mission is finished)
    RETURN = "return"      # flies home and lands (RTL, SMART_RTL; PX4 AUTO.RTL)
    LAND = "land"          # lands where it is (LAND; PX4 AUTO.LAND, AUTO.PRECLAND)
    OTHER = "other"        # anything else: a pilot's or another program's mode


#: The role of each mode name the adapters report (ArduCopter's names, PX4's main.sub).
_FLIGHT_MODES: dict[str, FlightMode] = {
    "AUTO": FlightMode.MISSION, "GUIDED": FlightMode.TAKEOFF, "BRAKE": FlightMode.HOLD,
    "RTL": FlightMode.RETURN, "SMART_RTL": FlightMode.RETURN, "LAND": FlightMode.LAND,
    "AUTO.MISSION": FlightMode.MISSION, "AUTO.TAKEOFF": FlightMode.TAKEOFF,
    "AUTO.READY": FlightMode.TAKEOFF, "AUTO.LOITER": FlightMode.HOLD,
    "AUTO.RTL": FlightMode.RETURN, "AUTO.LAND": FlightMode.LAND,
    "AUTO.PRECLAND": FlightMode.LAND,
}


def flight_mode(name: str) -> FlightMode:
    """The role of the flight mode ``name`` (as an adapter reports it); OTHER if unknown."""
    return _FLIGHT_MODES.get(name, FlightMode.OTHER)


class ItemKind(enum.Enum):
    """What a mission item does: the navigation items (MAV_CMD_NAV_TAKEOFF / _WAYPOINT /
    _RETURN_TO_LAUNCH) and the DO items, which the vehicle runs when the navigation item
    before them completes: the camera's (MAV_CMD_DO_DIGICAM_CONTROL shoot,
    MAV_CMD_DO_MOUNT_CONTROL pitch) and a leg's ground speed (MAV_CMD_DO_CHANGE_SPEED)."""

    TAKEOFF = "takeoff"
    WAYPOINT = "waypoint"
    RETURN_TO_LAUNCH = "return_to_launch"
    CAMERA_TRIGGER = "camera_trigger"
    MOUNT_PITCH = "mount_pitch"
    CHANGE_SPEED = "change_speed"

    @property
    def navigates(self) -> bool:
        """A navigation item (one the vehicle flies to and reports with
        MISSION_CURRENT / MISSION_ITEM_REACHED); False for a DO item."""
        return self in (ItemKind.TAKEOFF, ItemKind.WAYPOINT, ItemKind.RETURN_TO_LAUNCH)


@dataclass(frozen=True)
class MissionItem:
    """One mission item. ``lat_deg``/``lon_deg`` are ignored for TAKEOFF and
    RETURN_TO_LAUNCH; ``alt_m`` is relative to home (ignored for RETURN_TO_LAUNCH).
    ``poi_id`` is the PoI a WAYPOINT measures, None for a detour point. A WAYPOINT holds
    ``hold_s`` there (param1) and, unless ``yaw_deg`` is None, faces ``yaw_deg`` (param4,
    degrees from north); MOUNT_PITCH points the mount ``pitch_deg`` (-90: straight
    down); CHANGE_SPEED sets the horizontal ground speed ``speed_mps`` (m/s) from there on
    (ArduCopter: until the next CHANGE_SPEED, a mode change or an RTL). The DO items have
    no position and no PoI."""

    kind: ItemKind
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_m: float = 0.0
    poi_id: int | None = None
    hold_s: float = 0.0
    yaw_deg: float | None = None
    pitch_deg: float = 0.0
    speed_mps: float = 0.0


#: An exclusion zone: its ring of (lat_deg, lon_deg) vertices, not closed.
FencePolygon = Sequence[tuple[float, float]]


@dataclass(frozen=True)
class TelemetrySample:
    """The vehicle's state at ``time_s`` (vehicle clock, s). ``battery_pct`` is None
    while unknown; ``landed`` is None when the vehicle does not report a landed state."""

    time_s: float
    lat_deg: float
    lon_deg: float
    rel_alt_m: float
    vel_north_mps: float
    vel_east_mps: float
    vel_up_mps: float
    mode: str
    armed: bool
    battery_pct: float | None
    landed: bool | None


@dataclass(frozen=True)
class MissionCurrent:
    """The mission item the vehicle is flying to (seq as in ``upload_mission``)."""

    seq: int


@dataclass(frozen=True)
class ItemReached:
    """The vehicle reached mission item ``seq``."""

    seq: int


@dataclass(frozen=True)
class StatusText:
    """A text message from the vehicle; ``severity`` is MAV_SEVERITY (0 emergency .. 7
    debug)."""

    severity: int
    text: str


@dataclass(frozen=True)
class LinkLost:
    """No heartbeat from the vehicle for ``silence_s`` wall seconds (reported once)."""

    silence_s: float


@dataclass(frozen=True)
class VehicleStatus:
    """What the vehicle last said about itself: ``armed`` and ``mode`` (HEARTBEAT),
    ``landed`` (None while it has not reported a landed state)."""

    armed: bool
    mode: str
    landed: bool | None


@dataclass(frozen=True)
class StoredMission:
    """The mission read back from the vehicle: ``items[i]`` is stored at seq ``i + 1``
    (``poi_id`` is always None: the vehicle knows positions, not PoIs; TAKEOFF and
    RETURN_TO_LAUNCH carry no position); ``current_seq`` is the item it flies to
    (MISSION_CURRENT)."""

    items: tuple[MissionItem, ...]
    current_seq: int


@dataclass(frozen=True)
class Capture:
    """The vehicle's own confirmation of a photo (ArduPilot's CAMERA_FEEDBACK, a MAVLink
    camera's CAMERA_IMAGE_CAPTURED): image ``image_index`` taken at ``lat_deg``/``lon_deg``,
    ``alt_m`` above home, with the vehicle's attitude then (degrees; yaw from north);
    ``time_s`` is the vehicle's stamp of the image (s; UNIX time or time since boot, as
    the vehicle keeps it)."""

    image_index: int
    lat_deg: float
    lon_deg: float
    alt_m: float
    roll_deg: float
    pitch_deg: float
    yaw_deg: float
    time_s: float


#: how an adapter's own warning that the vehicle will not enforce the uploaded fence begins
#: (a WARNING :class:`StatusText` from ``poll``; PX4 with GF_ACTION 0 or 1)
FENCE_NOT_ENFORCED = "fence not enforced"

VehicleEvent = TelemetrySample | MissionCurrent | ItemReached | StatusText | LinkLost | Capture


@runtime_checkable
class Autopilot(Protocol):
    """One vehicle. Every method raises :class:`AutopilotError` naming the failed step and
    the vehicle's answer; timeouts are wall seconds. Use as a context manager (``close``)."""

    def wait_ready(self, timeout_s: float) -> None:
        """Return once the vehicle could arm (3D GPS fix, EKF position, prearm checks)."""

    def upload_mission(self, items: Sequence[MissionItem]) -> None:
        """Replace the mission by ``items`` (at seq 1..n) and verify it was stored."""

    def status(self) -> VehicleStatus:
        """Armed, mode and landed state as last reported (no waiting, no traffic)."""

    def download_mission(self) -> StoredMission:
        """Read the stored mission (seq 1..n) and the current item back from the vehicle
        (an agent restarted mid-flight); raises naming ``mission download``."""

    def upload_fence(self, polygons: Sequence[FencePolygon]) -> None:
        """Replace the geofence by these exclusion polygons; raises if not accepted."""

    def enable_fence(self, enabled: bool) -> None:
        """Switch the uploaded geofence on or off at run time (ArduPilot:
        MAV_CMD_DO_FENCE_ENABLE, param1 1 / 0; raises naming the step and the refusal).
        PX4 has no switch: it reads GF_ACTION and reports a WARNING StatusText when a
        breach would not stop the vehicle."""

    def arm_and_takeoff(self, alt_m: float) -> None:
        """Arm and take off; returns once the take-off is accepted. ArduPilot: GUIDED, arm,
        MAV_CMD_NAV_TAKEOFF to ``alt_m``. PX4: arm, MAV_CMD_MISSION_START (it climbs to the
        mission's TAKEOFF item's altitude; ``alt_m`` unused)."""

    def start_mission(self) -> None:
        """Fly the uploaded mission (AUTO; PX4 AUTO.MISSION). In the air after
        :meth:`pause` it resumes at the current item (ArduCopter with its default
        ``MIS_RESTART`` 0)."""

    def pause(self) -> None:
        """Stop and hold position and altitude in the air (ArduCopter's BRAKE, PX4's
        AUTO.LOITER: what QGroundControl's Pause selects on each), confirmed by HEARTBEAT;
        :meth:`start_mission` flies on."""

    def set_current(self, seq: int) -> None:
        """Fly mission item ``seq`` next (MISSION_SET_CURRENT, confirmed by the vehicle's
        MISSION_CURRENT); used after a mission is replaced in flight."""

    def return_to_launch(self) -> None:
        """Fly home and land (RTL, LAND if RTL is refused; PX4 AUTO.RTL, AUTO.LAND)."""

    def poll(self, timeout_s: float) -> list[VehicleEvent]:
        """What the vehicle reported in the next ``timeout_s`` at most (returns early once
        something arrived)."""

    def close(self) -> None:
        """Release the link."""

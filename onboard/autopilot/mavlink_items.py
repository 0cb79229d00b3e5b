"""Translation between the domain's mission items and captures and MAVLink's fields.

Used by the MAVLink adapter (:mod:`.mavlink`); pure apart from pymavlink's constants.

Mission items go out as MISSION_ITEM_INT fields (:class:`WireItem`):

* TAKEOFF: ``MAV_CMD_NAV_TAKEOFF``, z = altitude; RETURN_TO_LAUNCH:
  ``MAV_CMD_NAV_RETURN_TO_LAUNCH``; both with no position (the vehicle's own);
* WAYPOINT: ``MAV_CMD_NAV_WAYPOINT``, param1 = hold (s), param4 = yaw (deg from north;
  0 when the item has none, as before cameras), x/y = lat/lon x 1e7, z = altitude;
* CAMERA_TRIGGER: ``MAV_CMD_DO_DIGICAM_CONTROL`` with param5 (x) = 1, *shoot*: in a
  MISSION_ITEM_INT a command without a position carries param5/param6 in x/y unscaled;
* MOUNT_PITCH: ``MAV_CMD_DO_MOUNT_CONTROL`` param1 = pitch (deg), param2 roll 0,
  param3 yaw 0, param7 (z) = ``MAV_MOUNT_MODE_MAVLINK_TARGETING``. ArduPilot runs it in
  missions (AP_Mission's mount_control: pitch, roll, yaw from param1..3); we chose it
  over ``MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW`` (newer; not in every ArduPilot and Mission
  Planner release) since QGroundControl's and Mission Planner's survey items use it too.

The photo confirmations come back as :class:`~.base.Capture` (:func:`capture`):
``CAMERA_FEEDBACK`` (ardupilotmega dialect; ArduPilot's own camera library: lat/lng x 1e7,
alt_rel, roll/pitch/yaw in degrees, ``img_idx`` counting from 1) and
``CAMERA_IMAGE_CAPTURED`` (a MAVLink camera: the attitude as a quaternion, a zero-based
``image_index``, reported here + 1 so that both count from 1; only ``capture_result`` 1).
"""

from __future__ import annotations

import math
import os
from typing import Any, NamedTuple

from .base import AutopilotError, Capture, ItemKind, MissionItem

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

__all__ = ["SPEED_TYPE_GROUND", "WireItem", "capture", "domain_item", "home_item",
           "wire_item"]

_ml: Any = mavutil.mavlink

#: MAV_CMD_DO_CHANGE_SPEED param1: the speed is a ground speed (0 airspeed, 2 climb,
#: 3 descent)
SPEED_TYPE_GROUND = 1

#: CAMERA_FEEDBACK flags that are a photo (not a video frame, not a bad exposure).
_PHOTO_FLAGS = frozenset({_ml.CAMERA_FEEDBACK_PHOTO, _ml.CAMERA_FEEDBACK_CLOSEDLOOP,
                          _ml.CAMERA_FEEDBACK_OPENLOOP})


class WireItem(NamedTuple):
    """The MISSION_ITEM_INT fields of one item (x/y as sent: lat/lon x 1e7, or unscaled
    param5/param6 for a command without a position)."""

    frame: int
    command: int
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0

    @property
    def positioned(self) -> bool:
        """A position the vehicle keeps as sent (TAKEOFF / RTL positions are its own)."""
        return self.command not in (_ml.MAV_CMD_NAV_TAKEOFF, _ml.MAV_CMD_NAV_RETURN_TO_LAUNCH,
                                    _ml.MAV_CMD_DO_DIGICAM_CONTROL,
                                    _ml.MAV_CMD_DO_MOUNT_CONTROL,
                                    _ml.MAV_CMD_DO_CHANGE_SPEED) and (self.x != 0 or self.y != 0)


def home_item(lat_deg: float, lon_deg: float) -> WireItem:
    """The seq-0 home placeholder (ArduPilot replaces it by its own home)."""
    return WireItem(_ml.MAV_FRAME_GLOBAL, _ml.MAV_CMD_NAV_WAYPOINT,
                    x=round(lat_deg * 1e7), y=round(lon_deg * 1e7))


def wire_item(item: MissionItem) -> WireItem:
    """The MISSION_ITEM_INT fields of ``item`` (see the module docstring)."""
    rel = _ml.MAV_FRAME_GLOBAL_RELATIVE_ALT
    kind = item.kind
    if kind is ItemKind.TAKEOFF:
        return WireItem(rel, _ml.MAV_CMD_NAV_TAKEOFF, z=item.alt_m)
    if kind is ItemKind.RETURN_TO_LAUNCH:
        return WireItem(rel, _ml.MAV_CMD_NAV_RETURN_TO_LAUNCH)
    if kind is ItemKind.CAMERA_TRIGGER:
        return WireItem(_ml.MAV_FRAME_MISSION, _ml.MAV_CMD_DO_DIGICAM_CONTROL, x=1)
    if kind is ItemKind.MOUNT_PITCH:
        return WireItem(_ml.MAV_FRAME_MISSION, _ml.MAV_CMD_DO_MOUNT_CONTROL,
                        param1=item.pitch_deg,
                        z=float(_ml.MAV_MOUNT_MODE_MAVLINK_TARGETING))
    if kind is ItemKind.CHANGE_SPEED:
        return WireItem(_ml.MAV_FRAME_MISSION, _ml.MAV_CMD_DO_CHANGE_SPEED,
                        param1=float(SPEED_TYPE_GROUND), param2=item.speed_mps, param3=-1.0)
    return WireItem(rel, _ml.MAV_CMD_NAV_WAYPOINT, param1=item.hold_s,
                    param4=0.0 if item.yaw_deg is None else item.yaw_deg,
                    x=round(item.lat_deg * 1e7), y=round(item.lon_deg * 1e7), z=item.alt_m)


def domain_item(step: str, msg: Any) -> MissionItem:
    """A downloaded MISSION_ITEM_INT as a mission item (altitudes as stored); raises
    naming ``step`` for a command this agent does not fly."""
    command = msg.command
    if command == _ml.MAV_CMD_NAV_WAYPOINT:
        return MissionItem(ItemKind.WAYPOINT, msg.x / 1e7, msg.y / 1e7, float(msg.z),
                           hold_s=float(msg.param1),
                           yaw_deg=float(msg.param4) if math.isfinite(msg.param4) else None)
    if command == _ml.MAV_CMD_NAV_TAKEOFF:
        return MissionItem(ItemKind.TAKEOFF, alt_m=float(msg.z))
    if command == _ml.MAV_CMD_NAV_RETURN_TO_LAUNCH:
        return MissionItem(ItemKind.RETURN_TO_LAUNCH)
    if command == _ml.MAV_CMD_DO_DIGICAM_CONTROL and msg.x == 1:
        return MissionItem(ItemKind.CAMERA_TRIGGER)
    if command == _ml.MAV_CMD_DO_MOUNT_CONTROL:
        return MissionItem(ItemKind.MOUNT_PITCH, pitch_deg=float(msg.param1))
    if command == _ml.MAV_CMD_DO_CHANGE_SPEED and round(msg.param1) in (0, SPEED_TYPE_GROUND):
        return MissionItem(ItemKind.CHANGE_SPEED, speed_mps=float(msg.param2))
    name = _ml.enums["MAV_CMD"].get(command)
    raise AutopilotError(step, f"item {msg.seq} is "
                               f"{name.name if name is not None else f'MAV_CMD {command}'}, "
                               "not a TAKEOFF, WAYPOINT, RETURN_TO_LAUNCH, camera or "
                               "horizontal CHANGE_SPEED item this agent flies")


def _euler_deg(q: Any) -> tuple[float, float, float]:
    """Roll, pitch, yaw (deg; yaw 0..360 from north) of the quaternion (w, x, y, z)."""
    w, x, y, z = (float(v) for v in q)
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return math.degrees(roll), math.degrees(pitch), math.degrees(yaw) % 360.0


def capture(msg: Any) -> Capture | None:
    """The photo a CAMERA_FEEDBACK or CAMERA_IMAGE_CAPTURED confirms; None for any other
    message, a video frame, a bad exposure or a failed capture."""
    kind = msg.get_type()
    if kind == "CAMERA_FEEDBACK":
        if msg.flags not in _PHOTO_FLAGS:
            return None
        return Capture(image_index=int(msg.img_idx), lat_deg=msg.lat / 1e7,
                       lon_deg=msg.lng / 1e7, alt_m=float(msg.alt_rel),
                       roll_deg=float(msg.roll), pitch_deg=float(msg.pitch),
                       yaw_deg=float(msg.yaw) % 360.0, time_s=msg.time_usec / 1e6)
    if kind == "CAMERA_IMAGE_CAPTURED":
        if msg.capture_result != 1:
            return None
        roll, pitch, yaw = _euler_deg(msg.q)
        return Capture(image_index=int(msg.image_index) + 1, lat_deg=msg.lat / 1e7,
                       lon_deg=msg.lon / 1e7, alt_m=msg.relative_alt / 1000.0,
                       roll_deg=roll, pitch_deg=pitch, yaw_deg=yaw,
                       time_s=msg.time_boot_ms / 1000.0)
    return None

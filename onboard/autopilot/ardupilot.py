"""ArduCopter's dialect of MAVLink (a :class:`~.dialect.Dialect`): chosen for a vehicle whose
HEARTBEAT says ``MAV_AUTOPILOT_ARDUPILOTMEGA`` (3), and for any autopilot that is not PX4.

* **Modes**: ``custom_mode`` is ArduCopter's mode number (:data:`ARDUCOPTER_MODES`, from
  ArduCopter's ``mode.h``), set with ``MAV_CMD_DO_SET_MODE`` (param1
  ``MAV_MODE_FLAG_CUSTOM_MODE_ENABLED``, param2 the number); a vehicle that answers
  ``MAV_RESULT_UNSUPPORTED`` gets the SET_MODE message instead. Confirmed by HEARTBEAT.
* **Mission**: seq 0 is home; the adapter sends a placeholder there (the constructor's
  home: ArduPilot replaces it by its own) and the port's items from seq 1, so the port's
  numbering is the wire's. MISSION_ITEM_REACHED / MISSION_CURRENT count from 1.
* **Start**: GUIDED, arm (``MAV_CMD_COMPONENT_ARM_DISARM``), then ``MAV_CMD_NAV_TAKEOFF``
  straight after the ACK (armed on the ground without a takeoff ArduCopter disarms after
  10 s); the mission (AUTO) is started apart. A pause is BRAKE (17), as QGroundControl's
  Pause on ArduCopter; AUTO resumes at the current item (``MIS_RESTART`` 0). The return is
  RTL, LAND if RTL is refused.
* **Fence**: ``MAV_CMD_DO_FENCE_ENABLE`` param1 1 / 0.
* **Streams**: position at 10 Hz, the status messages at 2 Hz, ``EKF_STATUS_REPORT``
  included (readiness waits for its flags).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from typing import Any

from .base import AutopilotError, MissionItem
from .dialect import Link
from .mavlink_items import WireItem, home_item, wire_item

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

__all__ = ["ARDUCOPTER_MODES", "ArduPilot"]

_ml: Any = mavutil.mavlink

#: ArduCopter custom_mode numbers by name.
ARDUCOPTER_MODES: dict[str, int] = {
    "STABILIZE": 0, "ACRO": 1, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5,
    "RTL": 6, "CIRCLE": 7, "LAND": 9, "DRIFT": 11, "SPORT": 13, "FLIP": 14,
    "AUTOTUNE": 15, "POSHOLD": 16, "BRAKE": 17, "THROW": 18, "AVOID_ADSB": 19,
    "GUIDED_NOGPS": 20, "SMART_RTL": 21,
}
_MODE_NAMES = {v: k for k, v in ARDUCOPTER_MODES.items()}

#: message id -> rate requested with MAV_CMD_SET_MESSAGE_INTERVAL: only what the agent
#: reads, each as often as it needs it. Position at 10 Hz (the published telemetry, one
#: record per GLOBAL_POSITION_INT); the status messages at 2 Hz are plenty for a battery
#: level, the landed state and readiness, and MISSION_ITEM_REACHED (sent on the event)
#: carries the progress, MISSION_CURRENT only backing it up. Other streams are left at
#: the vehicle's own rates (not switched off: on ArduPilot the rates belong to the link,
#: which another ground station may share through a router).
STREAMS_HZ: dict[int, float] = {
    _ml.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    _ml.MAVLINK_MSG_ID_SYS_STATUS: 2.0,
    _ml.MAVLINK_MSG_ID_MISSION_CURRENT: 2.0,
    _ml.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 2.0,
    _ml.MAVLINK_MSG_ID_GPS_RAW_INT: 2.0,
    _ml.MAVLINK_MSG_ID_EKF_STATUS_REPORT: 2.0,
}


class ArduPilot:
    """ArduCopter (see the module docstring)."""

    name = "ArduPilot"
    home_items = 1
    mission_mode = "AUTO"
    hold_mode = "BRAKE"
    return_modes = ("RTL", "LAND")
    streams_hz: Mapping[int, float] = STREAMS_HZ
    gcs_heartbeat_s = 1.0

    def __init__(self, home: tuple[float, float]) -> None:
        self.home = home  # the seq-0 placeholder

    def mode_name(self, custom_mode: int) -> str:
        return _MODE_NAMES.get(custom_mode, f"MODE_{custom_mode}")

    def mission_wire(self, items: Sequence[MissionItem],
                     position: tuple[float, float]) -> list[WireItem]:
        return [home_item(*self.home), *(wire_item(it) for it in items)]

    def set_mode(self, link: Link, mode: str) -> None:
        step = f"set mode {mode}"
        number = ARDUCOPTER_MODES[mode]
        if link.status().mode == mode:
            return
        try:
            link.command(step, _ml.MAV_CMD_DO_SET_MODE,
                         _ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number)
        except AutopilotError as exc:
            if "MAV_RESULT_UNSUPPORTED" not in exc.answer:
                raise
            link.send_set_mode(number)
        link.confirm(step, lambda: link.status().mode == mode,
                     f"accepted, but the vehicle stays in {link.status().mode}")

    def send_mode_blind(self, link: Link, mode: str) -> None:
        link.send_command(_ml.MAV_CMD_DO_SET_MODE, _ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                          ARDUCOPTER_MODES[mode])

    def arm_and_takeoff(self, link: Link, alt_m: float) -> None:
        self.set_mode(link, "GUIDED")
        link.command("arm", _ml.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        # straight after the ACK: ArduCopter disarms after 10 s on the ground
        link.command("takeoff", _ml.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, alt_m)
        link.confirm("arm", lambda: link.status().armed, "vehicle reports disarmed after ACK")

    def enable_fence(self, link: Link, enabled: bool) -> None:
        link.command("fence enable" if enabled else "fence disable",
                     _ml.MAV_CMD_DO_FENCE_ENABLE, 1.0 if enabled else 0.0)

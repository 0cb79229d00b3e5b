"""PX4's dialect of MAVLink (a :class:`~.dialect.Dialect`): chosen for a vehicle whose
HEARTBEAT says ``MAV_AUTOPILOT_PX4`` (12).

What PX4 does its own way, and where each fact comes from ("measured": PX4 release/1.18
SITL, SIH quadcopter, in shared/autopilot-facts.md):

* **Modes** (PX4 ``src/modules/commander/px4_custom_mode.h``; mavros ``px4_custom_mode.h``):
  ``custom_mode`` packs ``main_mode`` in bits 16-23 and ``sub_mode`` in bits 24-31 (the
  low 16 bits reserved). Main modes: MANUAL 1, ALTCTL 2, POSCTL 3, AUTO 4, ACRO 5,
  OFFBOARD 6, STABILIZED 7, RATTITUDE 8; AUTO's sub modes: READY 1, TAKEOFF 2, LOITER 3,
  MISSION 4, RTL 5, LAND 6, RTGS 7, FOLLOW_TARGET 8, PRECLAND 9, VTOL_TAKEOFF 10; POSCTL's:
  POSCTL 0, ORBIT 1. Reported as ``"AUTO.MISSION"``, ``"AUTO.LOITER"``, ``"POSCTL"`` (the
  names QGroundControl and mavros use); an unknown one as ``"MODE_<main>.<sub>"``.
* **Setting a mode**: ``MAV_CMD_DO_SET_MODE`` with param1
  ``MAV_MODE_FLAG_CUSTOM_MODE_ENABLED``, param2 the main mode, param3 the sub mode
  (mavlink/mavlink#470 documents param3 for PX4). If that goes unanswered or is
  ``MAV_RESULT_UNSUPPORTED``, ``MAV_CMD_DO_SET_STANDARD_MODE`` (262; the MAVLink standard
  modes, PX4 from v1.15: mavlink/mavlink#2161, PX4-Autopilot#19197) with the
  ``MAV_STANDARD_MODE`` of the mode: MISSION 6, SAFE_RECOVERY 5 for AUTO.RTL, LAND 7,
  TAKEOFF 8, POSITION_HOLD 1 for AUTO.LOITER (pymavlink's common.xml numbers; an older
  development.xml draft numbered them otherwise). PX4 may map POSITION_HOLD to POSCTL: the
  HEARTBEAT confirmation then fails naming the mode it went to. A refusal names the mode
  by PX4's name (``set mode AUTO.LOITER``).
* **Mission** (measured): no home item; PX4 asks with MISSION_REQUEST_INT from seq 0, so
  the port's seq k is wire seq k - 1 (MISSION_CURRENT, MISSION_ITEM_REACHED and
  MISSION_SET_CURRENT translated by the adapter). ``MAV_CMD_NAV_TAKEOFF`` with latitude /
  longitude 0 is refused ``MAV_MISSION_INVALID_PARAM5_X``: it carries the vehicle's position
  (the latest GLOBAL_POSITION_INT, else the constructor's home). ``MAV_CMD_NAV_RETURN_TO_LAUNCH``
  in a global frame is refused (x = y = 0: ``INVALID_PARAM5_X``; z != 0:
  ``INVALID_PARAM7``): it goes in ``MAV_FRAME_MISSION`` with x = y = z = 0.
* **Start** (measured): ``MAV_CMD_COMPONENT_ARM_DISARM``, then ``MAV_CMD_MISSION_START``
  (300, param1 first item 0): PX4 takes off from the mission's NAV_TAKEOFF item (its
  altitude, not ``alt_m``) and flies the mission in AUTO.MISSION; confirmed armed by
  HEARTBEAT. The mission is AUTO.MISSION (a no-op when already in it; from AUTO.LOITER it
  resumes at the current item); the pause AUTO.LOITER (PX4's Hold); the return AUTO.RTL,
  AUTO.LAND if it is refused. After the last item PX4 says ``Mission finished, loitering``
  and holds in AUTO.LOITER.
* **Link**: the agent's GCS HEARTBEAT goes out every 0.5 s (PX4's data-link-loss failsafe,
  ``COM_DL_LOSS_T``, counts the ground station's heartbeats).
* **Readiness** (measured; :mod:`.readiness`): the prearm bit only in
  ``SYS_STATUS.onboard_control_sensors_health``; no EKF_STATUS_REPORT. PX4's own prearm
  checks include its estimator's, so the agent does not wait for an EKF report on PX4 (nor
  read ESTIMATOR_STATUS) and does not ask for EKF_STATUS_REPORT. Arming denials come as
  STATUSTEXT ``Arming denied: ...`` / ``Preflight Fail: ...`` (CRITICAL), quoted by the arm
  step's error as ArduPilot's ``PreArm: ...`` are.
* **Fence**: the fence mission type and exclusion polygons as on ArduPilot, but no
  ``MAV_CMD_DO_FENCE_ENABLE`` switch: what PX4 does on a breach is the parameter
  ``GF_ACTION`` (PX4 parameter reference, ``geofence_params.c``; uORB ``GeofenceResult``:
  0 none, 1 warning, 2 hold mode, 3 return mode, 4 terminate, 5 land mode). Enabling the
  fence reads it (PARAM_REQUEST_READ -> PARAM_VALUE); 0 or 1 means the fence is *not
  enforced*: reported as a WARNING :class:`~.base.StatusText` from the next ``poll`` (and
  logged), not an error: the fence is uploaded and the flight may go on, the operator is
  told. No PARAM_VALUE: logged, the flight goes on. Disabling it does nothing on PX4
  (changing GF_ACTION would change the vehicle's configuration); logged.
* **Camera**: the same DO_DIGICAM_CONTROL items; PX4 confirms a photo with CAMERA_TRIGGER
  (112) and CAMERA_IMAGE_CAPTURED: only the latter is a :class:`~.base.Capture`.
"""

from __future__ import annotations

import logging
import math
import os
import struct
from collections.abc import Mapping, Sequence
from typing import Any

from .ardupilot import STREAMS_HZ as ARDUPILOT_STREAMS_HZ
from .base import FENCE_NOT_ENFORCED, AutopilotError, ItemKind, MissionItem, StatusText
from .dialect import Link
from .mavlink_items import WireItem, wire_item

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

__all__ = ["GF_ACTIONS", "PX4", "fence_warning", "mode_name", "mode_numbers", "pack_mode",
           "param_int", "px4_wire_item", "unpack_mode"]

_ml: Any = mavutil.mavlink

log = logging.getLogger("uavcov.onboard.autopilot")

MAIN_AUTO = 4
MAIN_POSCTL = 3
#: PX4_CUSTOM_MAIN_MODE by number
MAIN_MODES: dict[int, str] = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO",
                              6: "OFFBOARD", 7: "STABILIZED", 8: "RATTITUDE"}
#: PX4_CUSTOM_SUB_MODE_AUTO by number
AUTO_SUB_MODES: dict[int, str] = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION",
                                  5: "RTL", 6: "LAND", 7: "RTGS", 8: "FOLLOW_TARGET",
                                  9: "PRECLAND", 10: "VTOL_TAKEOFF"}
#: PX4_CUSTOM_SUB_MODE_POSCTL (0: plain POSCTL)
POSCTL_SUB_MODES: dict[int, str] = {1: "ORBIT"}

#: the MAV_STANDARD_MODE tried when a mode's DO_SET_MODE is unanswered or unsupported
STANDARD_MODES: dict[str, int] = {
    "AUTO.MISSION": _ml.MAV_STANDARD_MODE_MISSION,
    "AUTO.RTL": _ml.MAV_STANDARD_MODE_SAFE_RECOVERY,
    "AUTO.LAND": _ml.MAV_STANDARD_MODE_LAND,
    "AUTO.TAKEOFF": _ml.MAV_STANDARD_MODE_TAKEOFF,
    "AUTO.LOITER": _ml.MAV_STANDARD_MODE_POSITION_HOLD,
}
MAV_CMD_DO_SET_STANDARD_MODE = 262

#: PX4's GF_ACTION values (what a geofence breach does)
GF_ACTIONS: dict[int, str] = {0: "none", 1: "warning", 2: "hold mode", 3: "return mode",
                              4: "terminate", 5: "land mode"}

#: PX4's streams: ArduPilot's but EKF_STATUS_REPORT, which PX4 does not send
STREAMS_HZ: dict[int, float] = {
    msg_id: hz for msg_id, hz in ARDUPILOT_STREAMS_HZ.items()
    if msg_id != _ml.MAVLINK_MSG_ID_EKF_STATUS_REPORT}


def unpack_mode(custom_mode: int) -> tuple[int, int]:
    """(main_mode, sub_mode) of a HEARTBEAT.custom_mode (bits 16-23, 24-31)."""
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


def pack_mode(main: int, sub: int) -> int:
    """The custom_mode of PX4's (main_mode, sub_mode)."""
    return (main & 0xFF) << 16 | (sub & 0xFF) << 24


def mode_name(custom_mode: int) -> str:
    """PX4's name of a custom_mode: ``"AUTO.MISSION"``, ``"POSCTL"``, ``"MODE_9.0"``."""
    main, sub = unpack_mode(custom_mode)
    name = MAIN_MODES.get(main)
    subs = AUTO_SUB_MODES if main == MAIN_AUTO else \
        POSCTL_SUB_MODES if main == MAIN_POSCTL else {}
    if name is None or (sub and sub not in subs) or (main == MAIN_AUTO and not sub):
        return f"MODE_{main}.{sub}"
    return f"{name}.{subs[sub]}" if sub else name


def mode_numbers(name: str) -> tuple[int, int]:
    """(main_mode, sub_mode) of PX4's mode ``name``; KeyError for a name PX4 has not."""
    main_name, _, sub_name = name.partition(".")
    main = next((k for k, v in MAIN_MODES.items() if v == main_name), None)
    subs = AUTO_SUB_MODES if main == MAIN_AUTO else \
        POSCTL_SUB_MODES if main == MAIN_POSCTL else {}
    sub = next((k for k, v in subs.items() if v == sub_name), None) if sub_name else 0
    if main is None or sub is None or (main == MAIN_AUTO and not sub):
        raise KeyError(f"PX4 has no mode {name!r}")
    return main, sub


def param_int(value: float) -> int:
    """An integer parameter from PARAM_VALUE.param_value: PX4 sends an INT32's bytes as the
    float's (MAVLink's bytewise encoding: 1 reads as 1.4e-45), other senders cast it (1.0);
    both read right for the small integers of an enum parameter."""
    if math.isfinite(value) and value == round(value) and abs(value) < 2 ** 24:
        return int(value)
    return int(struct.unpack("<i", struct.pack("<f", value))[0])


def fence_warning(gf_action: int) -> str | None:
    """The operator's warning when GF_ACTION leaves the fence unenforced (0 none,
    1 warning only); None when a breach makes PX4 act."""
    if gf_action not in (0, 1):
        return None
    return (f"{FENCE_NOT_ENFORCED}: PX4's GF_ACTION is {gf_action} ({GF_ACTIONS[gf_action]}), "
            "a breach would not stop the vehicle (set GF_ACTION to 2 hold, 3 return or "
            "5 land)")


def px4_wire_item(item: MissionItem, position: tuple[float, float]) -> WireItem:
    """``item``'s MISSION_ITEM_INT fields for PX4 (see the module docstring): TAKEOFF at
    ``position`` (lat_deg, lon_deg), RETURN_TO_LAUNCH in MAV_FRAME_MISSION, the rest as
    for ArduPilot."""
    if item.kind is ItemKind.TAKEOFF:
        lat, lon = position
        return WireItem(_ml.MAV_FRAME_GLOBAL_RELATIVE_ALT, _ml.MAV_CMD_NAV_TAKEOFF,
                        x=round(lat * 1e7), y=round(lon * 1e7), z=item.alt_m)
    if item.kind is ItemKind.RETURN_TO_LAUNCH:
        return WireItem(_ml.MAV_FRAME_MISSION, _ml.MAV_CMD_NAV_RETURN_TO_LAUNCH)
    return wire_item(item)


class PX4:
    """PX4 (see the module docstring)."""

    name = "PX4"
    home_items = 0
    mission_mode = "AUTO.MISSION"
    hold_mode = "AUTO.LOITER"
    return_modes = ("AUTO.RTL", "AUTO.LAND")
    streams_hz: Mapping[int, float] = STREAMS_HZ
    gcs_heartbeat_s = 0.5

    def mode_name(self, custom_mode: int) -> str:
        return mode_name(custom_mode)

    def mission_wire(self, items: Sequence[MissionItem],
                     position: tuple[float, float]) -> list[WireItem]:
        return [px4_wire_item(it, position) for it in items]

    def set_mode(self, link: Link, mode: str) -> None:
        step = f"set mode {mode}"
        if link.status().mode == mode:
            return
        main, sub = mode_numbers(mode)
        try:
            link.command(step, _ml.MAV_CMD_DO_SET_MODE,
                         _ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)
        except AutopilotError as first:
            standard = STANDARD_MODES.get(mode)
            if standard is None or not first.answer.startswith(
                    ("MAV_RESULT_UNSUPPORTED", "no COMMAND_ACK")):
                raise
            try:
                link.command(step, MAV_CMD_DO_SET_STANDARD_MODE, standard)
            except AutopilotError as second:
                raise AutopilotError(step, f"{first.answer}; MAV_CMD_DO_SET_STANDARD_MODE: "
                                           f"{second.answer}") from None
        link.confirm(step, lambda: link.status().mode == mode,
                     f"accepted, but the vehicle stays in {link.status().mode}")

    def send_mode_blind(self, link: Link, mode: str) -> None:
        main, sub = mode_numbers(mode)
        link.send_command(_ml.MAV_CMD_DO_SET_MODE, _ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                          main, sub)

    def arm_and_takeoff(self, link: Link, alt_m: float) -> None:
        if link.status().mode in self.return_modes:  # landed by an RTL: not armable
            self.set_mode(link, self.hold_mode)  # ("Arming denied: not in an armable mode")
        link.command("arm", _ml.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        # PX4 takes off from the mission's NAV_TAKEOFF (its altitude), flying the mission
        link.command("takeoff", _ml.MAV_CMD_MISSION_START, 0, 0)
        link.confirm("arm", lambda: link.status().armed, "vehicle reports disarmed after ACK")

    def enable_fence(self, link: Link, enabled: bool) -> None:
        if not enabled:
            log.info("PX4 has no fence switch: the fence stays as GF_ACTION says")
            return
        raw = link.read_param("fence enable", "GF_ACTION")
        if raw is None:
            log.warning("PX4 did not answer the read of GF_ACTION: whether it enforces the "
                        "fence is unknown", extra={"param": "GF_ACTION"})
            return
        action = param_int(raw)
        text = fence_warning(action)
        if text is not None:
            log.warning(text, extra={"param": "GF_ACTION", "value": action})
            link.report(StatusText(_ml.MAV_SEVERITY_WARNING, text))

"""What differs on the wire between the autopilots the simulator can pretend to be.

The model (:mod:`~uavcov.onboard.sim.model`) flies one state machine, written in
ArduCopter's terms (its modes, its texts, a home item at mission seq 0). A *personality*
sits between it and the I/O shell (:mod:`~uavcov.onboard.sim.mavlink_server`) and says how
that state looks to a ground station: the HEARTBEAT's autopilot and ``custom_mode``, the
mission numbering, the item checks of an upload, the commands that differ, the STATUSTEXT
wording and the photo feedback.

* :class:`ArduPilot` (``uav-sim --autopilot=ardupilot``, the default): what the simulator
  always did, byte for byte.
* :class:`Px4` (``--autopilot=px4``): PX4 v1.15+ as measured on its SIH SITL
  (/work/shared/autopilot-facts.md, "PX4") and described in PX4's docs and source
  (``src/modules/commander/px4_custom_mode.h``, ``Commander.cpp``,
  ``src/modules/mavlink/mavlink_mission.cpp``).

Pure like the model: no clock, no socket, no logging; the few messages a personality sends
itself go through the pymavlink encoder it is handed.
"""

from __future__ import annotations

import math
import re
import struct
from dataclasses import dataclass, replace
from typing import Any, Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uavcov.onboard.sim.model import (
    CMD_NAV_RETURN_TO_LAUNCH,
    CMD_NAV_TAKEOFF,
    FRAMES_ABSOLUTE,
    FRAMES_RELATIVE,
    MissionItem,
    Mode,
    Refusal,
    Severity,
    Shot,
    SimConfig,
    Vehicle,
)

__all__ = ["AUTOPILOTS", "ArduPilot", "Personality", "Px4", "Px4Mode", "make_personality"]

_ACCEPTED: int = mavlink.MAV_RESULT_ACCEPTED
_TEMPORARILY_REJECTED: int = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
_DENIED: int = mavlink.MAV_RESULT_DENIED
_UNSUPPORTED: int = mavlink.MAV_RESULT_UNSUPPORTED


class Personality(Protocol):
    """The autopilot-specific part of the wire, as the server asks for it."""

    #: ``--autopilot`` name
    name: str
    #: HEARTBEAT.autopilot (MAV_AUTOPILOT)
    autopilot: int
    #: wire mission seq = the model's seq - ``mission_offset`` (1: no home item on the wire)
    mission_offset: int
    #: answer MISSION_COUNT with MISSION_REQUEST_INT whatever ``--request-int`` says
    request_int: bool
    #: nothing is sent before this simulated time (s): the autopilot is still starting
    quiet_until_s: float
    #: AUTOPILOT_VERSION.flight_sw_version
    flight_sw_version: int
    #: the INT32 parameters PARAM_REQUEST_READ is answered for, by name
    params: dict[str, int]

    def adapt(self, config: SimConfig) -> SimConfig:
        """The model's parameters for this autopilot (modes, disarm delay, fault seqs)."""
        ...

    def custom_mode(self, vehicle: Vehicle) -> int:
        """HEARTBEAT.custom_mode for the vehicle's state now."""
        ...

    def sensors_present(self, sensors: int) -> int:
        """SYS_STATUS onboard_control_sensors_present / _enabled from all the bits."""
        ...

    def streams(self, defaults_s: dict[int, float]) -> dict[int, float]:
        """The default stream intervals (s) by message id that this autopilot sends."""
        ...

    def mission_capacity(self, vehicle: Vehicle) -> int:
        """How many items a MISSION_COUNT may announce now."""
        ...

    def reword(self, text: str, severity: int) -> tuple[str, int] | None:
        """A model's STATUSTEXT as this autopilot says it (None: it says nothing)."""
        ...

    def check_item(self, item: MissionItem) -> int | None:
        """A MAV_MISSION_RESULT refusing an uploaded item (wire seq), before the common
        checks; None: no objection."""
        ...

    def item_refused_text(self) -> tuple[str, int] | None:
        """The STATUSTEXT (text, severity) sent before the NACK of a refused item."""
        ...

    def command(self, vehicle: Vehicle, command: int, p: list[float]) -> int | None:
        """A command this autopilot handles its own way: its MAV_RESULT (None: the
        common handling)."""
        ...

    def set_mode_message(self, vehicle: Vehicle, custom_mode: int) -> tuple[int, int]:
        """SET_MODE (msg 11): (the COMMAND_ACK's command field, MAV_RESULT)."""
        ...

    def capture(self, mav: Any, shot: Shot, gcs: tuple[int, int]) -> None:
        """Send the feedback of one photo with the pymavlink encoder ``mav``."""
        ...

    def param_value(self, value: int) -> float:
        """PARAM_VALUE.param_value of an INT32 parameter."""
        ...


def _result(refusal: Refusal | None) -> int:
    return _ACCEPTED if refusal is None else refusal.result


def _mode_result(refusal: Refusal | None) -> int:
    """A mode change the model refused: PX4's commander answers TEMPORARILY_REJECTED."""
    return _ACCEPTED if refusal is None else _TEMPORARILY_REJECTED


# ---- ArduPilot --------------------------------------------------------------------------------


class ArduPilot:
    """ArduCopter V4.x, as the simulator always was (see the model's docstring)."""

    name = "ardupilot"
    autopilot: int = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    mission_offset = 0
    request_int = False
    quiet_until_s = 0.0
    flight_sw_version = 0x04070000

    def __init__(self, mode_reject: Mode | None = None) -> None:
        self.mode_reject = mode_reject
        self.params: dict[str, int] = {}  # the simulator never answered parameter reads

    @staticmethod
    def parse_mode(value: Any) -> Mode:
        """``--fault-mode-reject``: an ArduCopter mode name or number."""
        try:
            return Mode(int(value)) if str(value).isdigit() else Mode[str(value).upper()]
        except (KeyError, ValueError):
            raise ValueError(f"{value!r} is not one of {[m.name for m in Mode]}") from None

    def adapt(self, config: SimConfig) -> SimConfig:
        return replace(config, faults=replace(config.faults, mode_reject=self.mode_reject))

    def custom_mode(self, vehicle: Vehicle) -> int:
        return int(vehicle.mode)

    def sensors_present(self, sensors: int) -> int:
        return sensors

    def streams(self, defaults_s: dict[int, float]) -> dict[int, float]:
        return dict(defaults_s)

    def mission_capacity(self, vehicle: Vehicle) -> int:
        return vehicle.mission_capacity

    def reword(self, text: str, severity: int) -> tuple[str, int] | None:
        return text, severity

    def check_item(self, item: MissionItem) -> int | None:
        return None

    def item_refused_text(self) -> tuple[str, int] | None:
        return None

    def command(self, vehicle: Vehicle, command: int, p: list[float]) -> int | None:
        return None

    def set_mode_message(self, vehicle: Vehicle, custom_mode: int) -> tuple[int, int]:
        # ArduPilot acks SET_MODE with command = the message id (11)
        return mavlink.MAVLINK_MSG_ID_SET_MODE, _result(vehicle.set_mode(custom_mode))

    def capture(self, mav: Any, shot: Shot, gcs: tuple[int, int]) -> None:
        """ArduPilot's CAMERA_FEEDBACK (flags 0: a photo; focal length unknown: 0)."""
        mav.camera_feedback_send(
            round(shot.time_s * 1e6), gcs[0], 0, shot.img_idx,
            round(shot.lat_deg * 1e7), round(shot.lon_deg * 1e7), shot.alt_msl_m,
            shot.alt_rel_m, shot.roll_deg, shot.pitch_deg, shot.yaw_deg, 0.0,
            mavlink.CAMERA_FEEDBACK_PHOTO, shot.img_idx)

    def param_value(self, value: int) -> float:
        return float(value)  # ArduPilot casts


# ---- PX4 ------------------------------------------------------------------------------------


#: PX4's main modes and AUTO sub-modes (``px4_custom_mode.h``)
MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD, MAIN_STABILIZED = \
    1, 2, 3, 4, 5, 6, 7
SUB_READY, SUB_TAKEOFF, SUB_LOITER, SUB_MISSION, SUB_RTL, SUB_LAND, SUB_PRECLAND = \
    1, 2, 3, 4, 5, 6, 9
_MAIN_NAMES = {MAIN_MANUAL: "MANUAL", MAIN_ALTCTL: "ALTCTL", MAIN_POSCTL: "POSCTL",
               MAIN_AUTO: "AUTO", MAIN_ACRO: "ACRO", MAIN_OFFBOARD: "OFFBOARD",
               MAIN_STABILIZED: "STABILIZED"}
_SUB_NAMES = {SUB_READY: "READY", SUB_TAKEOFF: "TAKEOFF", SUB_LOITER: "LOITER",
              SUB_MISSION: "MISSION", SUB_RTL: "RTL", SUB_LAND: "LAND",
              SUB_PRECLAND: "PRECLAND"}
#: the manual-piloted main modes: without sticks they hold where they are (the model's
#: STABILIZE with a hold target)
_MANUAL_MAINS = frozenset({MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_ACRO, MAIN_STABILIZED})
#: MAV_STANDARD_MODE -> PX4 mode (MAVLink's standard modes; PX4 v1.15 maps these)
_STANDARD_MODES = {1: (MAIN_POSCTL, 0), 4: (MAIN_ALTCTL, 0), 5: (MAIN_AUTO, SUB_RTL),
                   6: (MAIN_AUTO, SUB_MISSION), 7: (MAIN_AUTO, SUB_LAND),
                   8: (MAIN_AUTO, SUB_TAKEOFF)}
CMD_DO_SET_STANDARD_MODE = 262
#: PX4's ARM_DISARM param2 that skips the checks (``Commander.cpp``)
_PX4_FORCE_MAGIC = 21196
#: MIS_TAKEOFF_ALT, the take-off altitude when a NAV_TAKEOFF command gives none (m)
MIS_TAKEOFF_ALT_M = 2.5
#: COM_DISARM_LAND as measured on SITL: disarmed about 10 s after touchdown (facts, "PX4")
COM_DISARM_LAND_S = 10.0
#: PX4 v1.15.4, FIRMWARE_VERSION_TYPE_OFFICIAL (major << 24 | minor << 16 | patch << 8 | type)
PX4_VERSION = (1 << 24) | (15 << 16) | (4 << 8) | 0xFF
#: GF_ACTION (geofence_params.c: 0 none, 1 warning, 2 hold, 3 return, 4 terminate, 5 land):
#: 3, what the model does on a breach (PX4's default is 2, hold)
GF_ACTION_RETURN = 3


@dataclass(frozen=True)
class Px4Mode:
    """A PX4 mode: ``main`` mode and, in AUTO, ``sub`` mode; ``custom_mode`` packs them
    as PX4 does (main in bits 16-23, sub in bits 24-31)."""

    main: int
    sub: int = 0

    @property
    def custom_mode(self) -> int:
        return (self.main << 16) | (self.sub << 24)

    @classmethod
    def from_custom_mode(cls, custom_mode: int) -> Px4Mode:
        return cls((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)

    @property
    def name(self) -> str:
        main = _MAIN_NAMES.get(self.main, str(self.main))
        if self.main != MAIN_AUTO:
            return main
        return f"{main}.{_SUB_NAMES.get(self.sub, str(self.sub))}"

    @classmethod
    def parse(cls, text: str) -> Px4Mode:
        """``AUTO.MISSION``, ``MISSION`` (an AUTO sub-mode alone), ``AUTO`` (the mission)
        or ``POSCTL``."""
        words = text.upper().removeprefix("AUTO.")
        if words == "AUTO":
            return cls(MAIN_AUTO, SUB_MISSION)  # PX4: AUTO without a sub-mode
        for sub, name in _SUB_NAMES.items():
            if words == name:
                return cls(MAIN_AUTO, sub)
        for main, name in _MAIN_NAMES.items():
            if words == name and main != MAIN_AUTO:
                return cls(main)
        raise ValueError(f"{text!r} is not one of {list(Px4.MODE_NAMES)}")


LOITER = Px4Mode(MAIN_AUTO, SUB_LOITER)
MISSION = Px4Mode(MAIN_AUTO, SUB_MISSION)

#: The model's ArduCopter texts as PX4 says them (``re.fullmatch`` pattern -> template;
#: None: PX4 says nothing there). Unlisted texts pass unchanged. Wording from PX4's
#: commander and navigator (``Commander.cpp``, ``mission.cpp``) where it has one.
_PX4_TEXTS: tuple[tuple[re.Pattern[str], str | None], ...] = tuple(
    (re.compile(p), t) for p, t in (
        (r"Initialising ArduPilot|ArduPilot Ready|EKF3 IMU0 is using GPS", None),
        (r"GPS 1: detected u-blox, 3D fix", "Ready for takeoff!"),
        (r"Mode .*", None),
        (r"Reached command #\d+", None),
        (r"(Flight plan|Fence) received .*", None),
        (r"Only \d+ items are supported", None),
        (r"Unsupported command \d+", None),
        (r"Arming motors", "Armed by external command"),
        (r"Disarming motors: auto-disarm \(no takeoff\)", "Disarmed by auto preflight disarming"),
        (r"Disarming motors: landed", "Disarmed by landing"),
        (r"Disarming motors", "Disarmed by external command"),
        (r"PreArm: Battery below arming voltage \(injected\)",
         "Preflight Fail: Battery unhealthy (injected)"),
        (r"PreArm: GPS not ready: need 3D fix", "Preflight Fail: GPS fix too low"),
        (r"Arm: Mode not armable \(.*\)", "Arming denied: not in an armable mode"),
        (r"Disarm: vehicle is flying", "Disarming denied: not landed"),
        (r"Land complete", "Landing detected"),
        (r"Mission complete", "Mission finished, loitering"),
        (r"Battery 1 is low .*", "Low battery level! Return advised"),
        (r"Fence Breached: exclusion polygon (\d+)",
         r"Geofence exclusion polygon \1 violated, returning"),
        (r"Takeoff: (.*)", r"Takeoff denied: \1"),
        (r"Mode change to AUTO failed: no mission|Auto: Missing Takeoff Cmd",
         "Mission start denied! No valid mission"),
        (r"Flight mode change failed: BRAKE needs a position estimate",
         "Switching to Hold is currently not possible"),
    ))


class Px4:
    """PX4 v1.15+ on a quadcopter (SIH SITL as measured; /work/shared/autopilot-facts.md).

    * HEARTBEAT autopilot MAV_AUTOPILOT_PX4 (12), nothing on the link for the first
      :attr:`quiet_until_s` (1 s: PX4 boots fast; facts); ``custom_mode`` packs the main
      mode in bits 16-23 and the AUTO sub-mode in bits 24-31 (:class:`Px4Mode`).
    * It idles on the ground in **AUTO.LOITER** (the model's GUIDED, landed), and the
      modes map onto the model's: AUTO.LOITER / AUTO.READY = hold (BRAKE in the air: it
      stops and hovers), AUTO.MISSION = AUTO, AUTO.RTL = RTL, AUTO.LAND / PRECLAND = LAND,
      AUTO.TAKEOFF = GUIDED climbing (AUTO.LOITER once there), the manual main modes
      (POSCTL, ALTCTL, ...) = STABILIZE holding where it is; OFFBOARD is refused (no
      setpoints). A mission that ran past its last item is AUTO.LOITER ("Mission
      finished, loitering"). A mission's RTL item is flown inside AUTO.MISSION.
    * No home item: wire mission seq = the model's seq - 1; uploads are answered with
      MISSION_REQUEST_INT; NAV_TAKEOFF at lat = lon = 0 and NAV_RETURN_TO_LAUNCH in a
      global frame with lat = lon = 0 or alt != 0 are refused ("IGN MISSION_ITEM: Invalid
      item", facts; ``mavlink_mission.cpp`` / ``mavlink_command_params.hpp``).
    * MAV_CMD_MISSION_START switches to AUTO.MISSION and arms (``Commander.cpp``): DENIED
      "Mission start denied! No valid mission" without one; arming in AUTO.MISSION starts
      the mission too. It disarms :data:`COM_DISARM_LAND_S` after a touchdown.
    * MAV_CMD_NAV_TAKEOFF climbs to param7 **above home** (the issue's choice; real PX4
      reads param7 as AMSL), NaN: :data:`MIS_TAKEOFF_ALT_M`.
    * Photos: CAMERA_TRIGGER and CAMERA_IMAGE_CAPTURED (both counting from 0), as PX4's
      camera_trigger and camera_capture feedback; SYS_STATUS has the prearm bit only in
      _health; no EKF_STATUS_REPORT (ArduPilot-only).
    """

    MODE_NAMES = ("MANUAL", "ALTCTL", "POSCTL", "AUTO.READY", "AUTO.TAKEOFF", "AUTO.LOITER",
                  "AUTO.MISSION", "AUTO.RTL", "AUTO.LAND", "AUTO.PRECLAND", "ACRO",
                  "OFFBOARD", "STABILIZED")
    name = "px4"
    autopilot: int = mavlink.MAV_AUTOPILOT_PX4
    mission_offset = 1
    request_int = True
    quiet_until_s = 1.0
    flight_sw_version = PX4_VERSION

    def __init__(self, mode_reject: Px4Mode | None = None) -> None:
        self.mode_reject = mode_reject
        self.params = {"GF_ACTION": GF_ACTION_RETURN}
        #: the manual main mode the model's STABILIZE shows (the last one asked for)
        self._manual_main = MAIN_POSCTL
        #: when AUTO.MISSION was last asked for (simulated s): after the mission's end it
        #: shows AUTO.MISSION (holding there) rather than AUTO.LOITER
        self._mission_asked_s = -math.inf

    @staticmethod
    def parse_mode(value: Any) -> Px4Mode:
        """``--fault-mode-reject``: a PX4 mode name (AUTO.MISSION, POSCTL, ...)."""
        return Px4Mode.parse(str(value))

    def adapt(self, config: SimConfig) -> SimConfig:
        """Idle in AUTO.LOITER; armable in the hold, manual and mission modes; disarm
        10 s after touchdown; the fence enforced from power-on (PX4 has no switch: its
        GF_ACTION decides); the faults' mission seqs given on the wire (from 0)."""
        f = config.faults
        faults = replace(
            f, mode_reject=None,
            stuck_waypoint_seq=None if f.stuck_waypoint_seq is None
            else f.stuck_waypoint_seq + self.mission_offset,
            drop_shots_at=frozenset(s + self.mission_offset for s in f.drop_shots_at))
        return replace(config, initial_mode=Mode.GUIDED,
                       armable_modes=frozenset({Mode.STABILIZE, Mode.GUIDED, Mode.BRAKE,
                                                Mode.AUTO}),
                       land_disarm_s=COM_DISARM_LAND_S, fence_enabled=True, faults=faults)

    def mode(self, vehicle: Vehicle) -> Px4Mode:
        """The PX4 mode the vehicle's state shows."""
        m = vehicle.mode
        if m == Mode.AUTO:
            finished = vehicle.mission_finished and \
                self._mission_asked_s <= vehicle.finished_at_s
            return LOITER if finished else MISSION
        if m == Mode.RTL:
            return Px4Mode(MAIN_AUTO, SUB_RTL)
        if m == Mode.LAND:
            return Px4Mode(MAIN_AUTO, SUB_LAND)
        if m == Mode.GUIDED and vehicle.taking_off:
            return Px4Mode(MAIN_AUTO, SUB_TAKEOFF)
        if m == Mode.STABILIZE:
            return Px4Mode(self._manual_main)
        return LOITER  # BRAKE, GUIDED holding

    def custom_mode(self, vehicle: Vehicle) -> int:
        return self.mode(vehicle).custom_mode

    def sensors_present(self, sensors: int) -> int:
        # the prearm bit only in _health, never in _present (facts, "PX4")
        return sensors & ~int(mavlink.MAV_SYS_STATUS_PREARM_CHECK)

    def streams(self, defaults_s: dict[int, float]) -> dict[int, float]:
        return {mid: s for mid, s in defaults_s.items()
                if mid != mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT}

    def mission_capacity(self, vehicle: Vehicle) -> int:
        return vehicle.config.max_mission_items  # no ArduPilot storage phase at boot

    def reword(self, text: str, severity: int) -> tuple[str, int] | None:
        for pattern, template in _PX4_TEXTS:
            match = pattern.fullmatch(text)
            if match is not None:
                return None if template is None else (match.expand(template), severity)
        return text, severity

    def check_item(self, item: MissionItem) -> int | None:
        """PX4's refusals (facts, "PX4"; ``mavlink_command_params.hpp``: RTL has no
        params, so a global-frame RTL's x/y/z count as supplied ones)."""
        if item.mission_type != mavlink.MAV_MISSION_TYPE_MISSION:
            return None
        at_zero = item.x_lat_deg == 0 and item.y_lon_deg == 0
        if item.command == CMD_NAV_TAKEOFF and at_zero:
            return int(mavlink.MAV_MISSION_INVALID_PARAM5_X)
        if item.command == CMD_NAV_RETURN_TO_LAUNCH and \
                item.frame in FRAMES_RELATIVE | FRAMES_ABSOLUTE:
            if at_zero:
                return int(mavlink.MAV_MISSION_INVALID_PARAM5_X)
            if item.z_m != 0:
                return int(mavlink.MAV_MISSION_INVALID_PARAM7)
        return None

    def item_refused_text(self) -> tuple[str, int] | None:
        # PX4 sends it as a critical STATUSTEXT and logs the event as an error
        # (mavlink_mission.cpp); the issue asks for warning or error: error
        return "IGN MISSION_ITEM: Invalid item", int(mavlink.MAV_SEVERITY_ERROR)

    # ---- commands ---------------------------------------------------------------------------

    def command(self, vehicle: Vehicle, command: int, p: list[float]) -> int | None:
        v = vehicle
        if command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            return self._arm(v, p) if p[0] >= 0.5 else \
                _result(v.disarm(force=int(p[1]) == _PX4_FORCE_MAGIC))
        if command == mavlink.MAV_CMD_DO_SET_MODE:
            if not int(p[0]) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return _UNSUPPORTED
            return self.set_mode(v, Px4Mode(int(p[1]), int(p[2])))
        if command == CMD_DO_SET_STANDARD_MODE:
            standard = _STANDARD_MODES.get(int(p[0]))
            return _UNSUPPORTED if standard is None else self.set_mode(v, Px4Mode(*standard))
        if command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return self.set_mode(v, Px4Mode(MAIN_AUTO, SUB_RTL))
        if command == mavlink.MAV_CMD_NAV_LAND:
            return self.set_mode(v, Px4Mode(MAIN_AUTO, SUB_LAND))
        if command == mavlink.MAV_CMD_NAV_TAKEOFF:
            return self._takeoff(v, p[6])
        if command == mavlink.MAV_CMD_MISSION_START:
            return self._mission_start(v, p[0])
        return None

    def set_mode_message(self, vehicle: Vehicle, custom_mode: int) -> tuple[int, int]:
        # PX4 turns SET_MODE into a DO_SET_MODE command and acks that one
        return (mavlink.MAV_CMD_DO_SET_MODE,
                self.set_mode(vehicle, Px4Mode.from_custom_mode(custom_mode)))

    def _rejected(self, v: Vehicle, mode: Px4Mode) -> int | None:
        if mode == self.mode_reject:
            v.say(f"Switching to {mode.name} is currently not possible (injected)",
                  Severity.CRITICAL)
            return _TEMPORARILY_REJECTED
        return None

    def set_mode(self, v: Vehicle, mode: Px4Mode) -> int:
        """DO_SET_MODE / SET_MODE / DO_SET_STANDARD_MODE to ``mode``; the MAV_RESULT (a
        mode the vehicle cannot enter now: TEMPORARILY_REJECTED, as PX4's commander)."""
        if mode.main == MAIN_AUTO and mode.sub == 0:
            mode = MISSION  # PX4: AUTO without a sub-mode is the mission
        rejected = self._rejected(v, mode)
        if rejected is not None:
            return rejected
        if mode.main in _MANUAL_MAINS:
            self._manual_main = mode.main
            return _mode_result(v.set_mode(Mode.STABILIZE))
        if mode.main != MAIN_AUTO or mode.sub not in _SUB_NAMES:
            v.say(f"Switching to {mode.name} is currently not possible", Severity.CRITICAL)
            return _TEMPORARILY_REJECTED if mode.main == MAIN_OFFBOARD else _UNSUPPORTED
        if mode.sub == SUB_MISSION:
            if not self._valid_mission(v):
                v.say("Switching to Mission is currently not possible", Severity.CRITICAL)
                return _TEMPORARILY_REJECTED
            if v.mode == Mode.AUTO:
                self._mission_asked_s = v.time_s  # after its end: holds there, in MISSION
                return _ACCEPTED
            refusal = v.set_mode(Mode.AUTO)
            if refusal is None and v.armed:
                v.say("Executing Mission")
            return _mode_result(refusal)
        if mode.sub == SUB_TAKEOFF:
            return self._takeoff(v, math.nan)
        internal = {SUB_RTL: Mode.RTL, SUB_LAND: Mode.LAND, SUB_PRECLAND: Mode.LAND}.get(
            mode.sub, Mode.GUIDED if v.landed else Mode.BRAKE)  # READY, LOITER: hold
        if internal == Mode.BRAKE and v.mode == Mode.BRAKE:
            return _ACCEPTED
        return _mode_result(v.set_mode(internal))

    @staticmethod
    def _valid_mission(v: Vehicle) -> bool:
        """A stored mission the model can fly from where the vehicle is (from the ground:
        one that starts with its NAV_TAKEOFF)."""
        return len(v.mission) > 1 and (not v.landed or v.mission[1].command == CMD_NAV_TAKEOFF)

    def _arm(self, v: Vehicle, p: list[float]) -> int:
        """Arm (denied while not ready: TEMPORARILY_REJECTED, else DENIED); armed in
        AUTO.MISSION it flies the mission (PX4 behaviour)."""
        if v.armed:
            return _ACCEPTED
        refusal = v.arm(force=int(p[1]) == _PX4_FORCE_MAGIC)
        if refusal is not None:
            injected = v.config.faults.arm_refuse
            return _TEMPORARILY_REJECTED if not v.ready and not injected else _DENIED
        if v.mode == Mode.AUTO and v.start_mission() is None:
            v.say("Executing Mission")
        return _ACCEPTED

    def _mission_start(self, v: Vehicle, first: float) -> int:
        """MAV_CMD_MISSION_START (param1 first item, wire seq; -1: the current one):
        AUTO.MISSION and arm, as PX4's commander (``Commander.cpp``). From the ground it
        starts at the NAV_TAKEOFF (seq 0) whatever param1; in the air at item param1."""
        if not self._valid_mission(v):
            v.say("Mission start denied! No valid mission", Severity.CRITICAL)
            return _DENIED
        total = len(v.mission) - self.mission_offset
        if not (math.isfinite(first) and -1 <= first < total):
            return _DENIED
        if self._rejected(v, MISSION) is not None:
            return _TEMPORARILY_REJECTED
        on_ground = v.landed
        refusal = v.set_mode(Mode.AUTO)  # armed, that starts it
        if refusal is None and not v.armed:
            refusal = v.arm()
        if refusal is None and v.landed:  # not started yet: from its take-off item
            refusal = v.start_mission()
        if refusal is not None:
            v.say("Mission start denied", Severity.CRITICAL)
            return _TEMPORARILY_REJECTED
        if not on_ground and first >= 0:  # in the air: from item ``first`` (-1: on)
            v.set_current(int(first) + self.mission_offset)
        v.say("Executing Mission")
        return _ACCEPTED

    def _takeoff(self, v: Vehicle, alt_m: float) -> int:
        """AUTO.TAKEOFF to ``alt_m`` above home (NaN: MIS_TAKEOFF_ALT), armed on the
        ground; AUTO.LOITER once there."""
        rejected = self._rejected(v, Px4Mode(MAIN_AUTO, SUB_TAKEOFF))
        if rejected is not None:
            return rejected
        if not v.armed or not v.landed:
            v.say("Takeoff denied: " + ("not armed" if not v.armed else "already flying"),
                  Severity.WARNING)
            return _TEMPORARILY_REJECTED
        refusal = v.set_mode(Mode.GUIDED)
        if refusal is None:
            refusal = v.takeoff(MIS_TAKEOFF_ALT_M if math.isnan(alt_m) else alt_m)
        return _mode_result(refusal)

    # ---- photos -----------------------------------------------------------------------------

    def capture(self, mav: Any, shot: Shot, gcs: tuple[int, int]) -> None:
        """CAMERA_TRIGGER (time_usec, seq from 0) and CAMERA_IMAGE_CAPTURED (lat/lon x 1e7,
        alt / relative_alt in mm, attitude quaternion, image_index from 0, result 1)."""
        index = shot.img_idx - 1
        mav.camera_trigger_send(round(shot.time_s * 1e6), index)
        mav.camera_image_captured_send(
            round(shot.time_s * 1000) & 0xFFFFFFFF, 0, 1, round(shot.lat_deg * 1e7),
            round(shot.lon_deg * 1e7), round(shot.alt_msl_m * 1000),
            round(shot.alt_rel_m * 1000),
            _quaternion(shot.roll_deg, shot.pitch_deg, shot.yaw_deg), index, 1, b"")

    def param_value(self, value: int) -> float:
        """PX4 sends an INT32's bytes in the float (MAVLink's bytewise encoding)."""
        return float(struct.unpack("<f", struct.pack("<i", value))[0])


def _quaternion(roll_deg: float, pitch_deg: float, yaw_deg: float) -> list[float]:
    """The attitude (degrees; yaw from north) as a quaternion w, x, y, z (NED body)."""
    r, p, y = (math.radians(a) / 2.0 for a in (roll_deg, pitch_deg, yaw_deg))
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), \
        math.cos(y), math.sin(y)
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]


#: ``--autopilot`` values
AUTOPILOTS = ("ardupilot", "px4")


def make_personality(autopilot: Any, mode_reject: Any = None) -> ArduPilot | Px4:
    """The personality named ``autopilot``, refusing changes to ``mode_reject`` (a mode
    of that autopilot, None: none). ``ValueError(field, problem)`` names the bad option."""
    name = str(autopilot).lower()
    if name not in AUTOPILOTS:
        raise ValueError("autopilot", f"{autopilot!r} is not one of {list(AUTOPILOTS)}")
    try:
        if name == "px4":
            return Px4(None if mode_reject is None else Px4.parse_mode(mode_reject))
        return ArduPilot(None if mode_reject is None else ArduPilot.parse_mode(mode_reject))
    except ValueError as exc:
        raise ValueError("fault_mode_reject", str(exc)) from None

"""Is the vehicle up, and ready to fly? What ArduPilot and PX4 publish while they boot (pure).

:class:`Readiness` keeps what the vehicle last said about its boot, fed by the MAVLink
adapter from the decoded messages, and answers two questions:

* :meth:`Readiness.missing_for_upload`: may a mission be uploaded? Not while the HEARTBEAT's
  ``system_status`` is ``MAV_STATE_UNINIT``, ``_BOOT`` or ``_CALIBRATING``, nor after the
  vehicle answered a ``MISSION_COUNT`` with ``MAV_MISSION_NO_SPACE`` and ``Only 0 items are
  supported`` (ArduCopter just after boot: its mission storage is not initialised yet),
  until an upload is accepted.
* :meth:`Readiness.missing_to_arm`: could it arm? A GPS 3D fix (``GPS_RAW_INT.fix_type`` >=
  3); on ArduPilot an ``EKF_STATUS_REPORT`` with attitude, horizontal velocity and absolute
  horizontal position, not in constant-position mode; the prearm checks healthy
  (``MAV_SYS_STATUS_PREARM_CHECK``, bit 28 of ``SYS_STATUS``: ArduPilot sets it in
  ``onboard_control_sensors_present`` and ``_health``, PX4 only in ``_health``); and the
  vehicle up, as above.

  PX4 sends no ``EKF_STATUS_REPORT`` (measured on PX4 1.18 SITL): on PX4 the EKF is not
  waited for, and ``ESTIMATOR_STATUS`` is not read either, since PX4's own prearm checks,
  whose verdict is the prearm bit, include its estimator's. Its arming denials come as
  STATUSTEXT ``Arming denied: ...`` / ``Preflight Fail: ...`` (CRITICAL: kept as the last
  warning like ArduPilot's ``PreArm: ...``); it has no ``Only 0 items are supported`` phase.

Each answer is the list of what is still missing, worded for a one-line failure
(:meth:`Readiness.not_ready`): ``vehicle not ready after 60 s: waiting for GPS 3D fix
(fix_type 1), EKF (flags 0x0000); last STATUSTEXT 'PreArm: ...'``.

:func:`no_space_verdict` tells the two ``MAV_MISSION_NO_SPACE`` apart from the vehicle's
``Only N items are supported``: N = 0 is "not ready yet", a mission larger than N a real
error giving both numbers.

No clock, no I/O, no pymavlink: the MAVLink numbers used are below (checked against
pymavlink's in the unit tests).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

__all__ = ["READY_TIMEOUT_S", "Readiness", "capacity_from_text", "no_space_verdict"]

#: wall seconds the agent waits for a booting vehicle by default (``--ready-timeout``): to
#: take a mission, then to be ready to arm (ArduCopter SITL needs about 40 s for its GPS
#: fix, a real vehicle outdoors 30 s or more)
READY_TIMEOUT_S = 120.0

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
MAV_SYS_STATUS_PREARM_CHECK = 0x1000_0000  # bit 28
GPS_FIX_TYPE_3D_FIX = 3
EKF_ATTITUDE = 0x0001
EKF_VELOCITY_HORIZ = 0x0002
EKF_POS_HORIZ_ABS = 0x0010
EKF_CONST_POS_MODE = 0x0080
#: the EKF_STATUS_REPORT flags a flight needs (ArduPilot's own GPS-arming requirement)
EKF_NEEDED = EKF_ATTITUDE | EKF_VELOCITY_HORIZ | EKF_POS_HORIZ_ABS
#: MAV_STATE values of a vehicle still starting up
BOOTING_STATES = {0: "MAV_STATE_UNINIT", 1: "MAV_STATE_BOOT", 2: "MAV_STATE_CALIBRATING"}
_SEVERITY_WARNING = 4

_CAPACITY = re.compile(r"Only (\d+) items are supported")


def capacity_from_text(text: str) -> int | None:
    """N of ArduPilot's ``Only N items are supported`` (its answer to a MISSION_COUNT
    larger than its mission storage), None for any other text."""
    match = _CAPACITY.search(text)
    return int(match.group(1)) if match else None


def no_space_verdict(count: int, capacity: int | None) -> str | None:
    """A ``MAV_MISSION_NO_SPACE`` answer to a ``MISSION_COUNT`` of ``count`` items (home
    included), the vehicle having said it holds ``capacity`` (None: it did not say): None
    when the vehicle is not ready yet (it holds 0: storage not initialised, retry), else the
    error to report at once."""
    if capacity == 0:
        return None
    if capacity is None:
        return f"the mission has {count} items, more than the vehicle holds"
    return f"the mission has {count} items, the vehicle holds {capacity}"


@dataclass
class Readiness:
    """What the vehicle has shown of its boot; None = not reported (yet)."""

    autopilot: int | None = None      # HEARTBEAT.autopilot (MAV_AUTOPILOT)
    system_status: int | None = None  # HEARTBEAT.system_status (MAV_STATE)
    gps_fix: int | None = None        # GPS_RAW_INT.fix_type
    ekf_flags: int | None = None      # EKF_STATUS_REPORT.flags (ArduPilot)
    prearm_ok: bool | None = None     # SYS_STATUS prearm bit healthy
    storage_empty: bool = False       # "Only 0 items are supported" since the last accept
    last_text: str | None = None      # the latest STATUSTEXT of a warning or worse

    # ---- inputs (one per message kind) ----------------------------------------------------

    def heartbeat(self, autopilot: int, system_status: int) -> None:
        self.autopilot, self.system_status = autopilot, system_status

    def sys_status(self, present: int, health: int) -> None:
        """``onboard_control_sensors_present`` / ``_health``. The prearm bit counts when
        present (ArduPilot), healthy (PX4 never sets it in ``_present``) or from PX4;
        ArduPilot with ``ARMING_CHECK`` 0 sets it nowhere: no prearm report."""
        bit = MAV_SYS_STATUS_PREARM_CHECK
        reported = present & bit or health & bit or self.autopilot == MAV_AUTOPILOT_PX4
        self.prearm_ok = bool(health & bit) if reported else None

    def gps(self, fix_type: int) -> None:
        self.gps_fix = fix_type

    def ekf(self, flags: int) -> None:
        self.ekf_flags = flags

    def text(self, severity: int, text: str) -> None:
        """A STATUSTEXT: kept if it is a warning or worse (ArduPilot's ``PreArm: ...`` are
        CRITICAL; its boot chatter is INFO)."""
        if severity <= _SEVERITY_WARNING:
            self.last_text = text

    def mission_storage(self, empty: bool) -> None:
        """An upload answered ``Only 0 items are supported`` (True) or accepted (False)."""
        self.storage_empty = empty

    # ---- answers --------------------------------------------------------------------------

    def booting(self) -> list[str]:
        """What says the vehicle is still starting up (empty: it is up)."""
        state = BOOTING_STATES.get(self.system_status if self.system_status is not None else -1)
        return [] if state is None else [f"the vehicle to boot (HEARTBEAT {state})"]

    def missing_for_upload(self) -> list[str]:
        """What keeps a mission upload waiting (empty: upload now)."""
        storage = ["mission storage (the vehicle said 'Only 0 items are supported')"]
        return self.booting() + (storage if self.storage_empty else [])

    def missing_to_arm(self) -> list[str]:
        """What the vehicle still lacks to arm (empty: ready)."""
        missing = self.booting()
        if self.gps_fix is None:
            missing.append("GPS 3D fix (no GPS_RAW_INT)")
        elif self.gps_fix < GPS_FIX_TYPE_3D_FIX:
            missing.append(f"GPS 3D fix (fix_type {self.gps_fix})")
        flags = self.ekf_flags
        if flags is None:  # ArduPilot always reports its EKF; PX4 does not
            if self.autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
                missing.append("EKF (no EKF_STATUS_REPORT)")
        elif (flags & EKF_NEEDED) != EKF_NEEDED or flags & EKF_CONST_POS_MODE:
            missing.append(f"EKF (flags 0x{flags:04x})")
        if self.prearm_ok is False:
            missing.append("prearm checks (SYS_STATUS prearm bit not healthy)")
        elif self.prearm_ok is None and flags is None \
                and self.autopilot != MAV_AUTOPILOT_ARDUPILOTMEGA:
            missing.append("prearm checks (no SYS_STATUS prearm report)")
        return missing

    def not_ready(self, waited_s: float, missing: list[str]) -> str:
        """The one-line failure after ``waited_s`` with ``missing`` still missing."""
        waiting = ", ".join(missing)
        text = self.last_text
        said = f"; last STATUSTEXT {text!r}" if text and text not in waiting else ""
        return f"vehicle not ready after {waited_s:.0f} s: waiting for {waiting}{said}"

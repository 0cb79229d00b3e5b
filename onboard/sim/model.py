"""The simulated quadcopter: a kinematic model and ArduCopter's vehicle state machine.

Pure: no clock, no socket, no logging. Time enters only through :meth:`Vehicle.step`
(``dt_s`` of simulated time), randomness only through the injected
``numpy.random.Generator`` (GPS noise). Positions are kept in the local ENU frame of the
home point (``east_m``, ``north_m``, ``up_m`` above home); WGS84 appears only where mission
items come in and telemetry goes out, through :class:`uavcov.common.geometry.EnuFrame`.

What the vehicle does mirrors ArduCopter (V4.x) where a ground station can see it:

* custom modes STABILIZE 0, AUTO 3, GUIDED 4, RTL 6, LAND 9, BRAKE 17; GUIDED is accepted
  at boot; BRAKE (what QGroundControl's Pause selects on ArduCopter) once the position is
  good: it stops at the acceleration limit and holds position and altitude, and AUTO then
  continues the current mission item (ArduCopter's default ``MIS_RESTART`` 0);
* a boot phase of ``boot_s`` (ArduCopter just after power-on): the mission storage is not
  initialised (:attr:`Vehicle.mission_capacity` 0: a MISSION_COUNT is answered
  ``MAV_MISSION_NO_SPACE``, ``Only 0 items are supported``) and :attr:`Vehicle.booting`
  is True (the heartbeat says so); it says ``Initialising ArduPilot`` at boot and
  ``ArduPilot Ready`` after; then it holds ``max_mission_items``;
* arming is refused until the vehicle is *ready* (GPS 3D fix and EKF good), which happens
  ``ready_after_s`` after boot, and never during the boot phase; armed on the ground
  without a takeoff it disarms itself after ``auto_disarm_s``; it disarms itself after
  landing in LAND, RTL or AUTO;
* mission item 0 is home; MISSION_ITEM_REACHED / MISSION_CURRENT count from 1; AUTO is
  refused while landed unless the first item after home is a NAV_TAKEOFF;
* RTL climbs to ``rtl_alt_m`` (or keeps a higher altitude), flies home, lands, disarms;
* a NAV_WAYPOINT with a hold (param1 s) stops there and hovers that long, turning to face
  param4 (degrees from north; at :data:`YAW_RATE_DPS`) while it hovers; it is *reached*
  (MISSION_ITEM_REACHED, "Reached command #N") once it completes, after the hold, as
  ArduCopter's ``verify_command_callback`` says it; DO items run then and are never current;
* ``MAV_CMD_DO_CHANGE_SPEED`` (speed type 0 or 1, param2 m/s > 0; in a mission it runs
  as the navigation item before it completes, as a command at once) sets the horizontal
  speed AUTO flies from then on, as ArduCopter's waypoint speed: it applies to the leg
  that starts there, caps the speed at which the waypoints after it are passed, and lasts
  until the next change or mode change (entering AUTO, BRAKE, RTL or GUIDED flies at
  ``speed_mps``, WPNAV_SPEED, again; so does RTL, at ArduCopter's ``RTL_SPEED`` 0);
* the battery: with ``SimConfig.energy`` it drains by the energy model (see
  :meth:`Vehicle._drain_energy` and docs/energy.md, "The simulator's battery"), else
  flat, a full battery lasting ``battery_s`` of flight (a tenth of that rate armed on the
  ground); with ``swap_after_s`` the battery is swapped for a full one that long after
  the vehicle landed and disarmed (``Battery swapped (simulated)``);
* a servo camera, like ArduCopter with ``CAM1_TYPE`` 1: ``MAV_CMD_DO_DIGICAM_CONTROL``
  with param5 1 (in a mission or as a command) takes a photo there and then, confirmed by
  a :class:`Shot` (the shell's CAMERA_FEEDBACK, ``img_idx`` counting photos from 1);
  ``MAV_CMD_IMAGE_START_CAPTURE`` for one image does the same (ArduCopter with a servo
  camera answers that one FAILED: a convenience of the simulator); ``Faults.drop_shots``
  names triggers (counted from 1) that take no photo; ``MAV_CMD_DO_MOUNT_CONTROL`` sets
  :attr:`Vehicle.mount_pitch_deg` (param1);
* the geofence (exclusion polygons uploaded as fence items) is off at boot and switched
  by MAV_CMD_DO_FENCE_ENABLE (:meth:`Vehicle.enable_fence`); enabled, an armed and airborne
  vehicle whose horizontal position enters an exclusion polygon says ``Fence Breached:
  exclusion polygon K`` (CRITICAL) and switches to RTL, like ArduCopter with FENCE_TYPE
  polygon (4) and FENCE_ACTION RTL (1).

Everything the ground station should hear about is queued as a :class:`Event`
(``drain_events``); the I/O shell turns them into STATUSTEXT / MISSION_ITEM_REACHED.

The model always speaks ArduCopter (its modes, its texts, home at mission seq 0). The PX4
personality (:mod:`~uavcov.onboard.sim.personality`) rewords it at the edge and sets the
few parameters that differ: ``SimConfig.initial_mode``, ``armable_modes``,
``land_disarm_s`` (disarm that long after a touchdown) and ``fence_enabled``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import IntEnum

import numpy as np

from uavcov.common.geometry import EnuFrame
from uavcov.common.planning.energy import EnergyModel

__all__ = [
    "CMD_DO_CHANGE_SPEED",
    "CMD_DO_DIGICAM_CONTROL",
    "CMD_DO_MOUNT_CONTROL",
    "CMD_IMAGE_START_CAPTURE",
    "CMD_NAV_FENCE_CIRCLE_EXCLUSION",
    "CMD_NAV_FENCE_CIRCLE_INCLUSION",
    "CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION",
    "CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION",
    "CMD_NAV_FENCE_RETURN_POINT",
    "CMD_NAV_LAND",
    "CMD_NAV_RETURN_TO_LAUNCH",
    "CMD_NAV_TAKEOFF",
    "CMD_NAV_WAYPOINT",
    "Event",
    "Faults",
    "LandedState",
    "MissionItem",
    "Mode",
    "Refusal",
    "Severity",
    "Shot",
    "SimConfig",
    "Telemetry",
    "Vehicle",
]

CMD_NAV_WAYPOINT = 16
CMD_NAV_RETURN_TO_LAUNCH = 20
CMD_NAV_LAND = 21
CMD_NAV_TAKEOFF = 22
CMD_DO_CHANGE_SPEED = 178
CMD_DO_DIGICAM_CONTROL = 203
CMD_DO_MOUNT_CONTROL = 205
CMD_IMAGE_START_CAPTURE = 2000
CMD_NAV_FENCE_RETURN_POINT = 5000
CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION = 5001
CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION = 5002
CMD_NAV_FENCE_CIRCLE_INCLUSION = 5003
CMD_NAV_FENCE_CIRCLE_EXCLUSION = 5004

#: MAV_FRAME values whose altitude is above home, and those whose altitude is AMSL.
FRAMES_RELATIVE = frozenset({3, 6})  # GLOBAL_RELATIVE_ALT, GLOBAL_RELATIVE_ALT_INT
FRAMES_ABSOLUTE = frozenset({0, 5})  # GLOBAL, GLOBAL_INT

#: How fast the vehicle turns to a waypoint's yaw while it holds there (deg/s).
YAW_RATE_DPS = 90.0
_NAV_COMMANDS = frozenset({CMD_NAV_WAYPOINT, CMD_NAV_TAKEOFF, CMD_NAV_LAND,
                           CMD_NAV_RETURN_TO_LAUNCH})
_LANDED_ALT_M = 0.05
_TAKEOFF_TOLERANCE_M = 0.5
#: ArduCopter's lowest waypoint speed (WPNAV_WP_SPEED_MIN, 20 cm/s)
_MIN_WP_SPEED_MPS = 0.2
#: Armed on the ground the motors idle (ArduCopter's MOT_SPIN_ARM): this part of the
#: hover power, with the energy model (the flat battery drains at the same tenth)
IDLE_POWER_FRACTION = 0.1
_J_PER_WH = 3600.0


class Mode(IntEnum):
    """ArduCopter ``custom_mode`` numbers (the ones this simulator flies)."""

    STABILIZE = 0
    AUTO = 3
    GUIDED = 4
    RTL = 6
    LAND = 9
    BRAKE = 17


class LandedState(IntEnum):
    """MAV_LANDED_STATE."""

    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class Severity(IntEnum):
    """MAV_SEVERITY (the ones used)."""

    CRITICAL = 2
    WARNING = 4
    NOTICE = 5
    INFO = 6


@dataclass(frozen=True)
class Faults:
    """Injected faults. Times are simulated seconds since boot; ``None`` = off."""

    heartbeat_stop_at_s: float | None = None
    upload_timeout: bool = False
    arm_refuse: bool = False
    mode_reject: Mode | None = None
    stuck_waypoint_seq: int | None = None
    low_battery_at_s: float | None = None
    fence_enable_refuse: bool = False
    drop_shots: frozenset[int] = frozenset()  # camera triggers (1, 2, ...) that take no photo
    drop_shots_at: frozenset[int] = frozenset()  # mission seqs whose every shot is lost


@dataclass(frozen=True)
class SimConfig:
    """The simulated vehicle's parameters (speeds in m/s, times in simulated seconds)."""

    home_lat_deg: float = 47.397742
    home_lon_deg: float = 8.545594
    home_alt_m: float = 488.0
    speed_mps: float = 10.0
    accel_mps2: float = 2.5
    climb_mps: float = 2.5
    descent_mps: float = 1.5
    land_speed_mps: float = 0.5
    land_final_alt_m: float = 10.0
    gps_noise_m: float = 0.5
    wind_en_mps: tuple[float, float] = (0.0, 0.0)
    battery_s: float = 1500.0
    boot_s: float = 0.0
    ready_after_s: float = 5.0
    max_mission_items: int = 700  # ArduCopter's on SITL (home included)
    auto_disarm_s: float = 10.0
    rtl_alt_m: float = 15.0
    acceptance_radius_m: float = 2.0
    low_battery_pct: float = 20.0
    #: the battery and power draw (None: the flat ``battery_s`` drain); its wind fields
    #: are not used (the wind is ``wind_en_mps``), nor its reserve (the autopilot's
    #: failsafe is ``low_battery_pct``)
    energy: EnergyModel | None = None
    #: a battery swap this long (simulated s) after landing and disarming (None: never)
    swap_after_s: float | None = None
    faults: Faults = field(default_factory=Faults)
    #: the mode at power-on, the modes arming accepts, and how long (simulated s) after a
    #: touchdown it disarms itself (0: at once): ArduCopter's; a personality
    #: (:mod:`~uavcov.onboard.sim.personality`) may set others
    initial_mode: Mode = Mode.STABILIZE
    armable_modes: frozenset[Mode] = frozenset({Mode.STABILIZE, Mode.GUIDED})
    land_disarm_s: float = 0.0
    #: the geofence enforced from power-on (ArduCopter: off until MAV_CMD_DO_FENCE_ENABLE)
    fence_enabled: bool = False


@dataclass(frozen=True)
class MissionItem:
    """One mission item as stored (``x_lat_deg``/``y_lon_deg`` in degrees, ``z_m`` per frame)."""

    seq: int
    frame: int
    command: int
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x_lat_deg: float = 0.0
    y_lon_deg: float = 0.0
    z_m: float = 0.0
    autocontinue: int = 1
    mission_type: int = 0


@dataclass(frozen=True)
class Refusal:
    """Why a command was refused: the MAV_RESULT code and the STATUSTEXT the vehicle says."""

    result: int
    text: str


MAV_RESULT_ACCEPTED = 0
MAV_RESULT_TEMPORARILY_REJECTED = 1
MAV_RESULT_DENIED = 2
MAV_RESULT_UNSUPPORTED = 3
MAV_RESULT_FAILED = 4


@dataclass(frozen=True)
class Shot:
    """A photo taken: image ``img_idx`` (from 1) at simulated ``time_s``, where the
    vehicle was (WGS84, ``alt_msl_m`` / ``alt_rel_m`` above sea level / home) and its
    attitude then (degrees; yaw from north)."""

    img_idx: int
    time_s: float
    lat_deg: float
    lon_deg: float
    alt_msl_m: float
    alt_rel_m: float
    roll_deg: float
    pitch_deg: float
    yaw_deg: float


@dataclass(frozen=True)
class Event:
    """Something the vehicle tells the ground station.

    ``kind`` is ``"text"`` (``severity``, ``text``), ``"reached"`` (``seq``) or
    ``"shot"`` (``shot``).
    """

    kind: str
    text: str = ""
    severity: Severity = Severity.INFO
    seq: int = 0
    shot: Shot | None = None


@dataclass(frozen=True)
class Telemetry:
    """A snapshot for the wire: position as the GPS/EKF reports it (noisy)."""

    time_s: float
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    relative_alt_m: float
    east_m: float
    north_m: float
    up_m: float
    vel_en_mps: tuple[float, float]
    climb_mps: float
    heading_deg: float
    roll_rad: float
    pitch_rad: float


def _in_polygon(x: float, y: float, ring: list[tuple[float, float]]) -> bool:
    """Whether (x, y) lies inside the open ring ``ring`` (even-odd ray casting, metres)."""
    inside = False
    x0, y0 = ring[-1]
    for x1, y1 in ring:
        if (y1 > y) != (y0 > y) and x < x0 + (y - y0) * (x1 - x0) / (y1 - y0):
            inside = not inside
        x0, y0 = x1, y1
    return inside


class Vehicle:
    """One simulated ArduCopter. Drive it with :meth:`step`; command it with the methods."""

    def __init__(self, config: SimConfig, rng: np.random.Generator) -> None:
        self.config = config
        self.rng = rng
        self.frame = EnuFrame(config.home_lat_deg, config.home_lon_deg, config.home_alt_m)
        self.time_s = 0.0
        self.mode = config.initial_mode
        self.armed = False
        self.landed = True
        self.landed_state = LandedState.ON_GROUND
        self.pos_m = np.zeros(3)  # east, north, up (above home)
        self.vel_h_mps = np.zeros(2)  # ground velocity east, north
        self.climb_rate_mps = 0.0
        self.heading_deg = 0.0
        self.battery_frac = 1.0
        self.energy_used_j = 0.0  # since the last full battery (the energy model's)
        self.power_w = 0.0  # drawn over the last step (the energy model's; 0 without)
        self.swaps = 0  # batteries swapped
        self._down_since_s: float | None = 0.0  # landed and disarmed since (None: armed)
        self._wp_speed_mps: float | None = None  # DO_CHANGE_SPEED's, None: speed_mps
        self.mission: list[MissionItem] = [self._home_item()]
        self.fence: list[MissionItem] = []
        self.fence_enabled = config.fence_enabled
        self._exclusions: list[tuple[tuple[float, float, float, float],
                                     list[tuple[float, float]]]] = []  # (bbox, ENU ring)
        self._inside_fence: set[int] = set()  # exclusion polygons the vehicle is inside
        self.mission_current = 0
        self.finished_at_s = -math.inf  # when AUTO last ran past the mission's last item
        self._events: list[Event] = []
        self._armed_at_s = 0.0
        self._took_off = False
        self._target: np.ndarray | None = None  # where it flies to (e, n, up)
        self._goal = np.zeros(3)  # the current waypoint (differs from _target if stuck)
        self._corner_mps = 0.0  # the speed at which the current waypoint is passed
        self._climb_first = False
        self._phase = ""  # RTL: climb / return / land; AUTO nav: takeoff / goto / land
        self._hold_until_s: float | None = None
        self._touchdown_at_s: float | None = None  # landed, armed, disarming later
        self.mount_pitch_deg = 0.0
        self.triggers = 0  # camera triggers run
        self.images = 0    # photos taken
        self._low_battery_warned = False
        self._low_battery_fault_done = False
        self._was_ready = False
        self._was_booting = self.booting
        if self.booting:
            self._say("Initialising ArduPilot")

    # ---- status ---------------------------------------------------------------------------

    @property
    def booting(self) -> bool:
        """In the boot phase (``boot_s``): no mission storage, not ready."""
        return self.time_s < self.config.boot_s

    @property
    def ready(self) -> bool:
        """GPS 3D fix and EKF healthy (the prearm checks pass); never while booting."""
        return self.time_s >= max(self.config.ready_after_s, self.config.boot_s)

    @property
    def mission_capacity(self) -> int:
        """How many mission (or fence) items the storage holds now: 0 while booting."""
        return 0 if self.booting else self.config.max_mission_items

    @property
    def mission_finished(self) -> bool:
        """In AUTO past the mission's last item, hovering where it ended."""
        return self.mode == Mode.AUTO and self._phase == "done"

    @property
    def taking_off(self) -> bool:
        """Climbing to a take-off altitude (GUIDED take-off or a NAV_TAKEOFF item)."""
        return self._phase == "takeoff"

    @property
    def battery_pct(self) -> float:
        return 100.0 * self.battery_frac

    @property
    def wp_speed_mps(self) -> float:
        """The horizontal speed AUTO flies now (m/s): the last DO_CHANGE_SPEED's since
        the last mode change, else ``speed_mps``."""
        return self.config.speed_mps if self._wp_speed_mps is None else self._wp_speed_mps

    @property
    def battery_voltage_v(self) -> float:
        """A 4S LiPo: 16.8 V full, 14.0 V empty."""
        return 14.0 + 2.8 * self.battery_frac

    def drain_events(self) -> list[Event]:
        """The events since the last call, oldest first."""
        events, self._events = self._events, []
        return events

    def telemetry(self) -> Telemetry:
        """Where the vehicle reports itself, with GPS noise drawn from the injected rng."""
        sigma = self.config.gps_noise_m if self.ready else 5.0 * self.config.gps_noise_m
        noise = self.rng.normal(0.0, sigma, 3) if sigma > 0 else np.zeros(3)
        noise[2] *= 0.5
        e, n, u = (self.pos_m + noise).tolist()
        lat, lon, _ = self.frame.point_to_geodetic(e, n)
        speed = float(np.hypot(*self.vel_h_mps))
        pitch = -math.atan2(speed, 9.81 * 3.0) if speed > 0.1 else 0.0
        return Telemetry(
            time_s=self.time_s, lat_deg=lat, lon_deg=lon,
            alt_amsl_m=self.config.home_alt_m + u, relative_alt_m=u,
            east_m=e, north_m=n, up_m=u,
            vel_en_mps=(float(self.vel_h_mps[0]), float(self.vel_h_mps[1])),
            climb_mps=self.climb_rate_mps, heading_deg=self.heading_deg,
            roll_rad=0.0, pitch_rad=pitch,
        )

    def position_enu_m(self) -> tuple[float, float, float]:
        """The true position (no noise): east, north, up above home."""
        e, n, u = self.pos_m.tolist()
        return (e, n, u)

    # ---- mission storage ------------------------------------------------------------------

    def _home_item(self) -> MissionItem:
        c = self.config
        return MissionItem(seq=0, frame=0, command=CMD_NAV_WAYPOINT, x_lat_deg=c.home_lat_deg,
                           y_lon_deg=c.home_lon_deg, z_m=c.home_alt_m)

    def set_mission(self, items: list[MissionItem]) -> None:
        """Store an uploaded mission; item 0 is overwritten with home (as ArduPilot does)."""
        rest = [replace(it, seq=i) for i, it in enumerate(items)][1:]
        self.mission = [self._home_item(), *rest]
        self.mission_current = 0
        if self.mode == Mode.AUTO and not self.landed:
            self._start_mission_item(1)

    def set_fence(self, items: list[MissionItem]) -> None:
        """Store an uploaded fence; its exclusion polygons are kept in the ENU frame."""
        self.fence = list(items)
        self._exclusions = []
        self._inside_fence = set()
        k = 0
        while k < len(items):
            item = items[k]
            count = int(item.param1)
            if item.command != CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION or count < 3:
                k += 1
                continue
            ring_items = items[k:k + count]
            enu = self.frame.to_enu([it.x_lat_deg for it in ring_items],
                                    [it.y_lon_deg for it in ring_items],
                                    self.config.home_alt_m)
            ring = [(float(e), float(n)) for e, n, _ in enu.tolist()]
            es, ns = [p[0] for p in ring], [p[1] for p in ring]
            self._exclusions.append(((min(es), min(ns), max(es), max(ns)), ring))
            k += count

    def enable_fence(self, enabled: bool) -> Refusal | None:
        """MAV_CMD_DO_FENCE_ENABLE (param1 1 = on, 0 = off)."""
        if self.config.faults.fence_enable_refuse:
            return self._refuse(MAV_RESULT_FAILED, "Fence: enable refused (injected)")
        self.fence_enabled = enabled
        self._inside_fence = set()
        self._say("Fence enabled" if enabled else "Fence disabled")
        return None

    def clear_mission(self) -> None:
        self.set_mission([])

    def set_current(self, seq: int) -> bool:
        """MISSION_SET_CURRENT: jump to item ``seq`` (1..n-1)."""
        if not 0 < seq < len(self.mission):
            return False
        if self.mode == Mode.AUTO and not self.landed:
            self._start_mission_item(seq)
        else:
            self.mission_current = seq
        return True

    def trigger_camera(self, seq: int | None = None) -> None:
        """Shoot (DO_DIGICAM_CONTROL param5 1, IMAGE_START_CAPTURE of one image): a photo
        where the vehicle is now, unless this trigger is one of ``drop_shots`` or the
        mission item ``seq`` that shoots is one of ``drop_shots_at``."""
        self.triggers += 1
        faults = self.config.faults
        if self.triggers in faults.drop_shots or (seq is not None
                                                   and seq in faults.drop_shots_at):
            return
        self.images += 1
        e, n, u = self.pos_m.tolist()
        lat, lon, _ = self.frame.point_to_geodetic(e, n)
        speed = float(np.hypot(*self.vel_h_mps))
        pitch = -math.degrees(math.atan2(speed, 9.81 * 3.0)) if speed > 0.1 else 0.0
        self._events.append(Event(kind="shot", shot=Shot(
            img_idx=self.images, time_s=self.time_s, lat_deg=lat, lon_deg=lon,
            alt_msl_m=self.config.home_alt_m + u, alt_rel_m=u, roll_deg=0.0,
            pitch_deg=pitch, yaw_deg=self.heading_deg)))

    def _run_do_item(self, item: MissionItem) -> None:
        """A DO item of the mission, as its navigation item completes."""
        shoot = (item.command == CMD_DO_DIGICAM_CONTROL and round(item.x_lat_deg) == 1) or \
            (item.command == CMD_IMAGE_START_CAPTURE and round(item.param3) == 1)
        if shoot:  # param5 (x, unscaled) 1 = shoot; param3 = one image
            self.trigger_camera(item.seq)
        elif item.command == CMD_DO_MOUNT_CONTROL:
            self.mount_pitch_deg = item.param1
        elif item.command == CMD_DO_CHANGE_SPEED:
            self.change_speed(item.param1, item.param2)

    def change_speed(self, speed_type: float, speed_mps: float) -> Refusal | None:
        """MAV_CMD_DO_CHANGE_SPEED: horizontal ``speed_mps`` (speed type 0 airspeed or 1
        ground speed, alike on a copter, as ArduCopter) from now on; a climb or descent
        speed (2, 3) is not simulated and a speed not > 0 leaves the speed as it is
        (ArduCopter ignores them in a mission too)."""
        if round(speed_type) not in (0, 1):
            return Refusal(MAV_RESULT_UNSUPPORTED, f"Change speed: speed type {speed_type:g} "
                                                   "not simulated")
        if not (math.isfinite(speed_mps) and speed_mps > 0):
            return Refusal(MAV_RESULT_DENIED, f"Change speed: bad speed {speed_mps:g}")
        self._wp_speed_mps = max(float(speed_mps), _MIN_WP_SPEED_MPS)
        return None

    def _speed_after(self, seq: int) -> float:
        """The speed in effect once the DO items after mission item ``seq`` have run."""
        speed = self.wp_speed_mps
        for item in self.mission[seq + 1:]:
            if item.command in _NAV_COMMANDS:
                break
            if item.command == CMD_DO_CHANGE_SPEED and round(item.param1) in (0, 1) and \
                    math.isfinite(item.param2) and item.param2 > 0:
                speed = max(item.param2, _MIN_WP_SPEED_MPS)
        return speed

    def _starts_with_takeoff(self) -> bool:
        return len(self.mission) > 1 and self.mission[1].command == CMD_NAV_TAKEOFF

    # ---- commands -------------------------------------------------------------------------

    def _say(self, text: str, severity: Severity = Severity.INFO) -> None:
        self._events.append(Event(kind="text", text=text, severity=severity))

    def say(self, text: str, severity: Severity = Severity.INFO) -> None:
        """Queue a STATUSTEXT after the events so far (for a personality's own words)."""
        self._say(text, severity)

    def _refuse(self, result: int, text: str, severity: Severity = Severity.CRITICAL) -> Refusal:
        self._say(text, severity)
        return Refusal(result, text)

    def arm(self, force: bool = False) -> Refusal | None:
        """MAV_CMD_COMPONENT_ARM_DISARM param1=1. ``None`` = armed (or already armed)."""
        if self.armed:
            return None
        if self.config.faults.arm_refuse and not force:
            return self._refuse(MAV_RESULT_FAILED,
                                "PreArm: Battery below arming voltage (injected)")
        if not self.ready and not force:
            return self._refuse(MAV_RESULT_FAILED, "PreArm: GPS not ready: need 3D fix")
        if self.mode not in self.config.armable_modes and not force:
            return self._refuse(MAV_RESULT_FAILED, f"Arm: Mode not armable ({self.mode.name})")
        self.armed = True
        self._down_since_s = None
        self._armed_at_s = self.time_s
        self._touchdown_at_s = None
        self._took_off = not self.landed
        self._say("Arming motors")
        return None

    def disarm(self, force: bool = False) -> Refusal | None:
        """param1=0. Refused in the air unless forced (param2 = 21196)."""
        if not self.armed:
            return None
        if not self.landed and not force:
            return self._refuse(MAV_RESULT_FAILED, "Disarm: vehicle is flying")
        self._disarm("Disarming motors")
        return None

    def _disarm(self, text: str) -> None:
        self.armed = False
        self._touchdown_at_s = None
        self._down_since_s = self.time_s
        self._say(text)
        if not self.landed:  # forced disarm in the air: it falls; keep it simple and land it
            self.pos_m[2] = 0.0
            self.landed = True
        self.landed_state = LandedState.ON_GROUND
        self.vel_h_mps[:] = 0.0
        self.climb_rate_mps = 0.0
        self._target = None
        self._phase = ""

    def set_mode(self, mode: int) -> Refusal | None:
        """SET_MODE / MAV_CMD_DO_SET_MODE with a custom mode number."""
        try:
            new = Mode(mode)
        except ValueError:
            return self._refuse(MAV_RESULT_UNSUPPORTED, f"Unknown flight mode {mode}",
                                Severity.WARNING)
        if self.config.faults.mode_reject == new:
            return self._refuse(MAV_RESULT_FAILED,
                                f"Flight mode change to {new.name} failed (injected)")
        if new == Mode.BRAKE and not self.ready:
            return self._refuse(MAV_RESULT_FAILED, "Flight mode change failed: BRAKE needs "
                                                   "a position estimate")
        if new == Mode.AUTO:
            if len(self.mission) <= 1:
                return self._refuse(MAV_RESULT_FAILED, "Mode change to AUTO failed: no mission")
            if self.landed and not self._starts_with_takeoff():
                return self._refuse(MAV_RESULT_FAILED, "Auto: Missing Takeoff Cmd")
        if new == self.mode:
            return None
        self.mode = new
        self._enter_mode()
        return None

    def takeoff(self, alt_m: float) -> Refusal | None:
        """MAV_CMD_NAV_TAKEOFF as a command: GUIDED, armed, landed."""
        if self.mode != Mode.GUIDED:
            return self._refuse(MAV_RESULT_FAILED, "Takeoff: mode must be GUIDED",
                                Severity.WARNING)
        if not self.armed:
            return self._refuse(MAV_RESULT_FAILED, "Takeoff: not armed", Severity.WARNING)
        if not self.landed:
            return self._refuse(MAV_RESULT_FAILED, "Takeoff: already flying", Severity.WARNING)
        if not alt_m > 0:
            return self._refuse(MAV_RESULT_DENIED, f"Takeoff: bad altitude {alt_m}",
                                Severity.WARNING)
        self._begin_takeoff(alt_m)
        return None

    def start_mission(self) -> Refusal | None:
        """MAV_CMD_MISSION_START: switch to AUTO and run from item 1."""
        if len(self.mission) <= 1:
            return self._refuse(MAV_RESULT_FAILED, "Mission start failed: no mission")
        if not self.armed:
            return self._refuse(MAV_RESULT_FAILED, "Mission start failed: not armed")
        refusal = self.set_mode(Mode.AUTO)
        if refusal is not None:
            return refusal
        self._wp_speed_mps = None
        self._start_mission_item(1)
        return None

    # ---- mode logic -----------------------------------------------------------------------

    def _enter_mode(self) -> None:
        self._say(f"Mode {self.mode.name}")
        self._wp_speed_mps = None  # every mode starts at WPNAV_SPEED (ArduCopter)
        self._phase = ""
        self._hold_until_s = None
        here = self.pos_m.copy()
        if self.mode in (Mode.GUIDED, Mode.STABILIZE):
            self._target = here if not self.landed else None
        elif self.mode == Mode.LAND:
            self._phase = "land"
            self._target = np.array([here[0], here[1], 0.0])
        elif self.mode == Mode.RTL:
            self._phase = "climb"
            self._target = None
        elif self.mode == Mode.BRAKE:
            self._phase = "brake"
            self._target = None  # set where it comes to a stop
        elif self.mode == Mode.AUTO and self.armed:
            self._start_mission_item(max(1, self.mission_current) if not self.landed else 1)

    def _begin_takeoff(self, alt_m: float) -> None:
        self._touchdown_at_s = None
        self.landed = False
        self._took_off = True
        self.landed_state = LandedState.TAKEOFF
        self._phase = "takeoff"
        self._target = np.array([self.pos_m[0], self.pos_m[1], alt_m])

    def _start_mission_item(self, seq: int) -> None:
        """Begin executing mission item ``seq`` (skipping items that are not navigation)."""
        while seq < len(self.mission):
            item = self.mission[seq]
            if item.command in _NAV_COMMANDS:
                break
            self._run_do_item(item)
            seq += 1
        self.mission_current = min(seq, len(self.mission) - 1)
        self._hold_until_s = None
        if seq >= len(self.mission):
            self._phase = "done"
            self.finished_at_s = self.time_s
            self._target = self.pos_m.copy()
            self._say("Mission complete")
            return
        item = self.mission[seq]
        if item.command == CMD_NAV_TAKEOFF:
            alt = self._item_alt_m(item)
            if self.landed:
                self._begin_takeoff(alt)
            else:
                self._phase = "takeoff"
                self._target = np.array([self.pos_m[0], self.pos_m[1],
                                         max(alt, float(self.pos_m[2]))])
        elif item.command == CMD_NAV_WAYPOINT:
            self._phase = "goto"
            self._goal = self._item_target(item)
            self._target = self._stuck_short(item, self._goal.copy())
            self._corner_mps = self._corner_speed(seq, self._goal)
        elif item.command == CMD_NAV_LAND:
            self._phase = "land_goto"
            if item.x_lat_deg == 0 and item.y_lon_deg == 0:
                self._target = self.pos_m.copy()
            else:
                self._target = self._item_target(item)
            self._target[2] = self.pos_m[2]
        else:  # RETURN_TO_LAUNCH inside AUTO
            self._phase = "climb"
            self._target = None

    def _corner_speed(self, seq: int, goal: np.ndarray) -> float:
        """The speed (m/s) at which waypoint ``seq`` at ``goal`` may be passed.

        Like ArduCopter's S-curve navigation, the vehicle does not stop at a waypoint that
        has no hold time and is followed by another waypoint: it passes it as fast as its
        acceleration limit ``a`` can still bend it onto the next leg within half the
        waypoint's acceptance radius ``r`` of the corner, ``sqrt(a r / 2 / (1 - cos
        theta))`` for a turn of theta (full speed for a gentle turn, 1.6 m/s at a right
        angle), so a turn swings out at most about a metre more than stopping does and the
        planner's no-fly clearance holds. Otherwise (a hold, the last waypoint, a stuck-waypoint
        fault) it stops there, as before. DO items between the two waypoints do not stop
        it (ArduCopter looks for the next navigation command past them); nor is the
        corner passed faster than the speed in effect before it or after its
        DO_CHANGE_SPEED."""
        item = self.mission[seq]
        if item.param1 > 0 or self.config.faults.stuck_waypoint_seq == seq:
            return 0.0
        nxt = next((it for it in self.mission[seq + 1:] if it.command in _NAV_COMMANDS), None)
        if nxt is None or nxt.command != CMD_NAV_WAYPOINT:
            return 0.0
        leg_in = goal[:2] - self.pos_m[:2]
        leg_out = self._item_target(nxt)[:2] - goal[:2]
        n_in, n_out = float(np.hypot(*leg_in)), float(np.hypot(*leg_out))
        if n_in < 1e-6 or n_out < 1e-6:
            return 0.0
        cos_turn = float(np.dot(leg_in, leg_out)) / (n_in * n_out)
        c = self.config
        # no faster than the legs on either side (a DO_CHANGE_SPEED after it sets the next)
        cap = min(self.wp_speed_mps, self._speed_after(seq))
        if cos_turn >= 1.0 - 1e-9:
            return cap
        return min(cap, math.sqrt(c.accel_mps2 * self._radius(item) / 2.0 / (1.0 - cos_turn)))

    def _item_alt_m(self, item: MissionItem) -> float:
        if item.frame in FRAMES_ABSOLUTE:
            return item.z_m - self.config.home_alt_m
        return item.z_m

    def _item_target(self, item: MissionItem) -> np.ndarray:
        e, n, _ = self.frame.to_enu(item.x_lat_deg, item.y_lon_deg,
                                    self.config.home_alt_m)[0].tolist()
        return np.array([e, n, self._item_alt_m(item)])

    def _stuck_short(self, item: MissionItem, target: np.ndarray) -> np.ndarray:
        """The fault ``stuck_waypoint_seq``: where the vehicle flies instead of ``target``."""
        stuck = self.config.faults.stuck_waypoint_seq
        if stuck is not None and item.seq == stuck:
            # Stop short of it, forever: hover 3 acceptance radii + 10 m before the point.
            leg = target[:2] - self.pos_m[:2]
            dist = float(np.hypot(*leg))
            short = 3.0 * self._radius(item) + 10.0
            target[:2] = self.pos_m[:2] if dist <= short else target[:2] - leg / dist * short
        return target

    def _radius(self, item: MissionItem) -> float:
        if item.command == CMD_NAV_WAYPOINT and item.param2 > 0:
            return item.param2
        return self.config.acceptance_radius_m

    # ---- simulation -----------------------------------------------------------------------

    def step(self, dt_s: float) -> None:
        """Advance the simulation by ``dt_s`` simulated seconds (sub-stepped at 0.05 s)."""
        self.step_to(self.time_s + dt_s)

    def step_to(self, t_s: float) -> None:
        """Advance the simulation to simulated time ``t_s`` (sub-stepped at 0.05 s; ends
        with ``time_s == t_s`` exactly, so stamps on a schedule's grid stay on it). A time
        not after ``time_s`` leaves the vehicle as it is."""
        if not t_s > self.time_s:
            return
        while t_s - self.time_s > 1e-9:
            self._step(min(t_s - self.time_s, 0.05))
        self.time_s = t_s

    def _step(self, dt: float) -> None:
        self.time_s += dt
        c = self.config
        if self._was_booting and not self.booting:
            self._was_booting = False
            self._say("ArduPilot Ready")
        if self.ready and not self._was_ready:
            self._was_ready = True
            self._say("EKF3 IMU0 is using GPS")
            self._say("GPS 1: detected u-blox, 3D fix")
        self._battery(dt)
        if c.energy is None:
            self._act(dt)
            return
        before_up_m, was_armed = float(self.pos_m[2]), self.armed
        self._act(dt)
        self._drain_energy(c.energy, dt, before_up_m, was_armed)
        self._check_low_battery()

    def _act(self, dt: float) -> None:
        """What the vehicle does in one sub-step once the clock and the battery moved on."""
        c = self.config
        if not self.armed:
            return
        if self.landed and self._touchdown_at_s is not None:  # land_disarm_s after touchdown
            if self.time_s - self._touchdown_at_s >= c.land_disarm_s - 1e-9:
                self._disarm("Disarming motors: landed")
            return
        if self.landed and not self._took_off:
            if self.time_s - self._armed_at_s >= c.auto_disarm_s:
                self._disarm("Disarming motors: auto-disarm (no takeoff)")
            return
        if self.landed:
            if self.mode in (Mode.RTL, Mode.LAND):  # nothing to land: disarm at once
                self._disarm("Disarming motors: landed")
            return
        self._fly(dt)
        self._check_fence()

    def _check_fence(self) -> None:
        """FENCE_ACTION RTL: entering an exclusion polygon in the air switches to RTL."""
        if not self.fence_enabled or not self._exclusions or not self.armed or self.landed:
            return
        e, n = float(self.pos_m[0]), float(self.pos_m[1])
        for k, ((e0, n0, e1, n1), ring) in enumerate(self._exclusions):
            inside = e0 <= e <= e1 and n0 <= n <= n1 and _in_polygon(e, n, ring)
            if not inside:
                self._inside_fence.discard(k)
                continue
            if k in self._inside_fence:
                continue  # still the same breach
            self._inside_fence.add(k)
            self._say(f"Fence Breached: exclusion polygon {k + 1}", Severity.CRITICAL)
            if self.mode not in (Mode.RTL, Mode.LAND):
                self.mode = Mode.RTL
                self._enter_mode()

    def _battery(self, dt: float) -> None:
        c = self.config
        self._maybe_swap()
        if self.armed and c.energy is None:
            rate = 1.0 / c.battery_s if not self.landed else IDLE_POWER_FRACTION / c.battery_s
            self.battery_frac = max(0.0, self.battery_frac - rate * dt)
        at = c.faults.low_battery_at_s
        if at is not None and self.time_s >= at and not self._low_battery_fault_done:
            self._low_battery_fault_done = True
            self.battery_frac = min(self.battery_frac, 0.10)
            if c.energy is not None:
                self.energy_used_j = max(self.energy_used_j, 0.9 * self._capacity_j(c.energy))
            self._low_battery_warned = False
        self._check_low_battery()

    @staticmethod
    def _capacity_j(energy: EnergyModel) -> float:
        return energy.battery_wh * _J_PER_WH

    def _maybe_swap(self) -> None:
        """``swap_after_s`` after landing and disarming: a full battery (once per landing)."""
        after = self.config.swap_after_s
        since = self._down_since_s
        if after is None or since is None or self.armed or self.time_s - since < after - 1e-9:
            return
        if self.battery_frac >= 1.0 and self.energy_used_j <= 0.0:
            return  # nothing used since the last full battery: nothing to swap
        self._down_since_s = None
        self.battery_frac = 1.0
        self.energy_used_j = 0.0
        self.swaps += 1
        self._low_battery_warned = False
        self._say("Battery swapped (simulated)")

    def _drain_energy(self, energy: EnergyModel, dt: float, before_up_m: float,
                      was_armed: bool) -> None:
        """One sub-step's drain by the energy model (docs/energy.md, "The simulator's
        battery"): a climb costs ``climb_j_per_m`` per metre climbed and a descent
        ``descent_fraction`` of that per metre (the hover meanwhile included, whatever the
        horizontal motion), as :func:`~uavcov.common.planning.energy.tour_energy_j`
        counts them; level flight and hover draw ``power_w`` of the airspeed, the ground
        velocity less the wind; armed on the ground the idling motors draw
        :data:`IDLE_POWER_FRACTION` of the hover power; disarmed, nothing."""
        dz = float(self.pos_m[2]) - before_up_m if was_armed else 0.0
        if dz > 1e-9:
            joules = energy.climb_j_per_m * dz
        elif dz < -1e-9:
            joules = energy.descent_fraction * energy.climb_j_per_m * -dz
        elif not (was_armed and self.armed):
            joules = 0.0
        elif self.landed:
            joules = IDLE_POWER_FRACTION * energy.p_hover_w * dt
        else:
            air = self.vel_h_mps - np.asarray(self.config.wind_en_mps, dtype=float)
            joules = energy.power_w(float(np.hypot(*air))) * dt
        self.power_w = joules / dt
        self.energy_used_j += joules
        self.battery_frac = max(0.0, 1.0 - self.energy_used_j / self._capacity_j(energy))

    def _check_low_battery(self) -> None:
        c = self.config
        if self.battery_pct < c.low_battery_pct and not self._low_battery_warned:
            self._low_battery_warned = True
            self._say(f"Battery 1 is low {self.battery_voltage_v:.2f}V "
                      f"({self.battery_pct:.0f}% remaining)", Severity.CRITICAL)

    def _fly(self, dt: float) -> None:
        if self.mode == Mode.RTL or (self.mode == Mode.AUTO and self._phase in
                                     ("climb", "return", "land")):
            self._rtl(dt)
        elif self.mode == Mode.LAND:
            self._descend(dt)
        elif self.mode == Mode.BRAKE:
            self._brake_and_hold(dt)
        elif self.mode == Mode.AUTO:
            self._auto(dt)
        else:  # GUIDED / STABILIZE: go to the target (takeoff altitude or hold)
            if self._target is None:
                self._target = self.pos_m.copy()
            self._move_towards(self._target, dt, speed_mps=self.wp_speed_mps)
            if self._phase == "takeoff" and self._target[2] - self.pos_m[2] < _TAKEOFF_TOLERANCE_M:
                self._phase = ""
                self.landed_state = LandedState.IN_AIR

    def _auto(self, dt: float) -> None:
        seq = self.mission_current
        speed = self.wp_speed_mps
        if self._phase == "done" or self._target is None or seq >= len(self.mission):
            self._move_towards(self.pos_m.copy() if self._target is None else self._target, dt,
                               speed_mps=speed)
            return
        item = self.mission[seq]
        if self._phase == "land_goto":
            self._move_towards(self._target, dt, speed_mps=speed)
            if float(np.hypot(*(self._target[:2] - self.pos_m[:2]))) < self._radius(item):
                self._phase = "land_descend"
            return
        if self._phase == "land_descend":
            if self._descend(dt):
                self._reached(seq)
            return
        self._move_towards(self._target, dt,
                           self._corner_mps if self._phase == "goto" else 0.0, speed)
        if self._phase == "takeoff":
            if self._target[2] - self.pos_m[2] < _TAKEOFF_TOLERANCE_M:
                self.landed_state = LandedState.IN_AIR
                self._reached(seq)
                self._start_mission_item(seq + 1)
            return
        dist = float(np.linalg.norm(self._goal - self.pos_m))
        if self._hold_until_s is None and dist < self._radius(item):
            self._hold_until_s = self.time_s + max(0.0, item.param1)
        if self._hold_until_s is not None and item.param1 > 0 and math.isfinite(item.param4):
            self._turn_to(item.param4, dt)
        if self._hold_until_s is not None and self.time_s >= self._hold_until_s:
            # like ArduCopter, "reached" once the item completes: after its hold
            self._reached(seq)
            self._start_mission_item(seq + 1)

    def _turn_to(self, yaw_deg: float, dt: float) -> None:
        """Turn towards ``yaw_deg`` (from north) at :data:`YAW_RATE_DPS`."""
        error = (yaw_deg - self.heading_deg + 180.0) % 360.0 - 180.0
        step = max(-YAW_RATE_DPS * dt, min(YAW_RATE_DPS * dt, error))
        self.heading_deg = (self.heading_deg + step) % 360.0

    def _reached(self, seq: int) -> None:
        self._events.append(Event(kind="reached", seq=seq))
        if seq < len(self.mission) and self.mission[seq].command != CMD_NAV_TAKEOFF:
            self._say(f"Reached command #{seq}")

    def _rtl(self, dt: float) -> None:
        c = self.config
        if self._phase in ("", "climb"):
            self._phase = "climb"
            alt = max(c.rtl_alt_m, float(self.pos_m[2]))
            self._target = np.array([self.pos_m[0], self.pos_m[1], alt])
            self._move_towards(self._target, dt)
            if alt - self.pos_m[2] < _TAKEOFF_TOLERANCE_M:
                self._phase = "return"
                self._target = np.array([0.0, 0.0, alt])
            return
        if self._phase == "return":
            assert self._target is not None
            self._move_towards(self._target, dt)
            if float(np.hypot(*self.pos_m[:2])) < c.acceptance_radius_m and \
                    float(np.hypot(*self.vel_h_mps)) < 0.5:
                self._phase = "land"
            return
        if self._descend(dt) and self.mode == Mode.AUTO:
            self._reached(self.mission_current)

    def _descend(self, dt: float) -> bool:
        """Land where the vehicle is; True on touchdown (then it disarms)."""
        c = self.config
        self.landed_state = LandedState.LANDING
        self._brake(dt)
        rate = c.descent_mps if self.pos_m[2] > c.land_final_alt_m else c.land_speed_mps
        self.climb_rate_mps = -rate
        self.pos_m[2] = max(0.0, self.pos_m[2] - rate * dt)
        if self.pos_m[2] > _LANDED_ALT_M:
            return False
        self.pos_m[2] = 0.0
        self.landed = True
        self._took_off = False
        self.landed_state = LandedState.ON_GROUND
        self._say("Land complete")
        if c.land_disarm_s > 0:
            self._touchdown_at_s = self.time_s
        else:
            self._disarm("Disarming motors: landed")
        return True

    def _brake_and_hold(self, dt: float) -> None:
        """BRAKE: decelerate at the acceleration limit, keeping the altitude, then hold the
        point where the vehicle came to a stop (against any wind)."""
        if self._target is None:
            if float(np.hypot(*self.vel_h_mps)) > 0.05:
                self._brake(dt)
                self.climb_rate_mps = 0.0
                return
            self.vel_h_mps[:] = 0.0
            self._target = self.pos_m.copy()
        self._move_towards(self._target, dt)

    def _brake(self, dt: float) -> None:
        speed = float(np.hypot(*self.vel_h_mps))
        if speed > 0:
            new = max(0.0, speed - self.config.accel_mps2 * dt)
            self.vel_h_mps *= new / speed
            self.pos_m[:2] += self.vel_h_mps * dt

    def _move_towards(self, target: np.ndarray, dt: float, pass_mps: float = 0.0,
                      speed_mps: float | None = None) -> None:
        """Limited-acceleration horizontal approach and limited-rate climb towards ``target``,
        at ``speed_mps`` at most (None: ``speed_mps`` of the config, WPNAV_SPEED), arriving
        there at ``pass_mps`` (0: stopping at it)."""
        c = self.config
        speed = c.speed_mps if speed_mps is None else speed_mps
        delta = target[:2] - self.pos_m[:2]
        dist = float(np.hypot(*delta))
        wind = np.asarray(c.wind_en_mps, dtype=float)
        if dist < 1e-6:
            desired = np.zeros(2)
        else:
            # Fast as allowed, slowing down to pass_mps at the target.
            v_max = min(speed, math.sqrt(pass_mps ** 2 + 2.0 * c.accel_mps2 * dist))
            if pass_mps == 0.0:
                v_max = min(v_max, dist / dt)
            desired = delta / dist * v_max
        dv = desired - self.vel_h_mps
        dv_norm = float(np.hypot(*dv))
        if dv_norm > c.accel_mps2 * dt:
            dv *= c.accel_mps2 * dt / dv_norm
        ground = self.vel_h_mps + dv
        # The airframe holds the ground velocity against the wind while it has the airspeed.
        air = ground - wind
        air_norm = float(np.hypot(*air))
        limit = max(c.speed_mps, speed) * 1.2
        if air_norm > limit:
            ground = air * (limit / air_norm) + wind
        step = ground * dt
        step_norm = float(np.hypot(*step))
        if step_norm > dist > 0:  # never overshoot the target in one step
            step *= dist / step_norm
            ground = step / dt
        self.vel_h_mps = ground
        self.pos_m[:2] += step
        if float(np.hypot(*self.vel_h_mps)) > 0.3:
            self.heading_deg = math.degrees(math.atan2(self.vel_h_mps[0],
                                                       self.vel_h_mps[1])) % 360.0
        dz = float(target[2] - self.pos_m[2])
        rate = c.climb_mps if dz > 0 else c.descent_mps
        dz = max(-rate * dt, min(rate * dt, dz))
        self.climb_rate_mps = dz / dt
        self.pos_m[2] += dz

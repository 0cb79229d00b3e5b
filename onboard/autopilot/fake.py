"""An in-memory vehicle behind the :class:`~uavcov.onboard.autopilot.base.Autopilot` port.

It follows ArduCopter's rules that matter to the agent (seq 0 is home, AUTO refused on
the ground unless the mission starts with a TAKEOFF, RTL lands and disarms, BRAKE holds
where it is and AUTO then goes on at the current item) but jumps from
item to item: every :meth:`FakeAutopilot.poll` advances the vehicle clock by ``step_s``
and completes at most one navigation item, then runs the DO items after it at once (a
CAMERA_TRIGGER confirms its photo with a :class:`~.base.Capture` there, as ArduPilot's
CAMERA_FEEDBACK does; MOUNT_PITCH points :attr:`FakeAutopilot.mount_pitch_deg`;
CHANGE_SPEED sets :attr:`FakeAutopilot.speed_mps` and is logged in
:attr:`FakeAutopilot.speeds_mps`; the fake has no speeds to fly).
Faults are constructor arguments, named like the simulator's ``--fault-*`` flags. No
clock, thread or socket is involved.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from .base import (
    AutopilotError,
    Capture,
    FencePolygon,
    ItemKind,
    ItemReached,
    LinkLost,
    MissionCurrent,
    MissionItem,
    StatusText,
    StoredMission,
    TelemetrySample,
    VehicleEvent,
    VehicleStatus,
)
from .readiness import MAV_AUTOPILOT_ARDUPILOTMEGA, Readiness

__all__ = ["FakeAutopilot", "FakeFaults"]


@dataclass(frozen=True)
class FakeFaults:
    """Faults to inject; each None/empty means "behave"."""

    upload_timeout: bool = False          # the vehicle never asks for mission items
    arm_refuse: str | None = None         # STATUSTEXT the arm refusal carries
    mode_reject: frozenset[str] = field(default_factory=frozenset)  # modes refused
    stuck_waypoint_seq: int | None = None  # this mission seq is never reached
    low_battery_at_s: float | None = None  # battery failsafe (RTL) at this vehicle time
    heartbeat_stop_at_s: float | None = None  # the link dies at this vehicle time
    fence_unsupported: bool = False
    fence_enable_refuse: bool = False     # MAV_CMD_DO_FENCE_ENABLE is refused
    never_ready: bool = False             # no GPS fix, ever: wait_ready gives up
    drop_shots: frozenset[int] = field(default_factory=frozenset)  # these triggers (1..)
    #                                       take no photo (the simulator's --fault-drop-shots)


class FakeAutopilot:
    """A deterministic vehicle at ``home``; see the module docstring."""

    def __init__(self, home_lat_deg: float, home_lon_deg: float, *,
                 faults: FakeFaults | None = None, step_s: float = 5.0) -> None:
        self.home = (home_lat_deg, home_lon_deg)
        self.faults = faults or FakeFaults()
        self.step_s = step_s
        self.time_s = 0.0
        self.mode = "STABILIZE"
        self.armed = False
        self.lat_deg, self.lon_deg = self.home
        self.alt_m = 0.0
        self.target_alt_m = 0.0
        self.battery_pct = 100.0
        self.mission: list[MissionItem] = []
        self.fence: list[list[tuple[float, float]]] = []
        self.fence_enabled = False
        self.current_seq = 0
        self.mount_pitch_deg = 0.0
        self.speed_mps: float | None = None  # the last CHANGE_SPEED's (None: none ran)
        self.speeds_mps: list[float] = []    # every CHANGE_SPEED run, in order
        self.heading_deg = 0.0
        self.triggers = 0  # camera triggers run
        self.images = 0    # photos taken (confirmed)
        self.closed = False
        self._link_dead = False
        self._queue: list[VehicleEvent] = []

    # ----------------------------------------------------------------- the port

    def wait_ready(self, timeout_s: float) -> None:
        self._check_link("wait ready")
        if self.faults.never_ready:
            seen = Readiness(autopilot=MAV_AUTOPILOT_ARDUPILOTMEGA, system_status=3, gps_fix=1,
                             ekf_flags=0, prearm_ok=False)
            raise AutopilotError("wait ready", seen.not_ready(timeout_s, seen.missing_to_arm()))

    def upload_mission(self, items: Sequence[MissionItem]) -> None:
        self._check_link("mission upload")
        if self.faults.upload_timeout:
            raise AutopilotError("mission upload",
                                 "no MISSION_REQUEST for seq 0 after 5 MISSION_COUNT")
        if self.armed and self.mode == "AUTO":
            raise AutopilotError("mission upload", "MAV_MISSION_DENIED")
        self.mission = list(items)
        self.current_seq = 1 if items else 0

    def status(self) -> VehicleStatus:
        return VehicleStatus(armed=self.armed, mode=self.mode, landed=self.alt_m <= 0.0)

    def download_mission(self) -> StoredMission:
        self._check_link("mission download")
        stored = []
        for it in self.mission:  # what a vehicle stores: positions, no PoI ids
            positioned = it.kind is ItemKind.WAYPOINT
            stored.append(MissionItem(it.kind, it.lat_deg if positioned else 0.0,
                                      it.lon_deg if positioned else 0.0,
                                      it.alt_m if it.kind in (ItemKind.TAKEOFF,
                                                              ItemKind.WAYPOINT) else 0.0,
                                      hold_s=it.hold_s, yaw_deg=it.yaw_deg,
                                      pitch_deg=it.pitch_deg, speed_mps=it.speed_mps))
        return StoredMission(tuple(stored), self.current_seq)

    def upload_fence(self, polygons: Sequence[FencePolygon]) -> None:
        self._check_link("fence upload")
        if self.faults.fence_unsupported:
            raise AutopilotError("fence upload", "MAV_MISSION_UNSUPPORTED")
        self.fence = [list(p) for p in polygons]

    def enable_fence(self, enabled: bool) -> None:
        step = "fence enable" if enabled else "fence disable"
        self._check_link(step)
        if self.faults.fence_enable_refuse:
            self._say(4, "Fence: enable refused (injected)")
            raise AutopilotError(step, "MAV_RESULT_FAILED; vehicle said: "
                                       "'Fence: enable refused (injected)'")
        self.fence_enabled = enabled

    def arm_and_takeoff(self, alt_m: float) -> None:
        self._set_mode("GUIDED")
        if self.faults.arm_refuse is not None:
            self._say(3, self.faults.arm_refuse)
            raise AutopilotError("arm", f"MAV_RESULT_FAILED; vehicle said: "
                                        f"'{self.faults.arm_refuse}'")
        self.armed = True
        self.target_alt_m = alt_m

    def start_mission(self) -> None:
        if not self.mission:
            raise AutopilotError("set mode AUTO", "MAV_RESULT_FAILED; vehicle said: "
                                                  "'Mode change to AUTO failed: no mission'")
        if self.alt_m <= 0.0 and self.mission[0].kind is not ItemKind.TAKEOFF:
            raise AutopilotError("set mode AUTO", "MAV_RESULT_FAILED; vehicle said: "
                                                  "'Auto: Missing Takeoff Cmd'")
        self._set_mode("AUTO")

    def pause(self) -> None:
        self._set_mode("BRAKE")

    def set_current(self, seq: int) -> None:
        self._check_link("set current item")
        if not 1 <= seq <= len(self.mission):
            raise AutopilotError("set current item", f"no mission item {seq}")
        self.current_seq = seq
        self._queue.append(MissionCurrent(seq))

    def return_to_launch(self) -> None:
        try:
            self._set_mode("RTL")
        except AutopilotError as first:
            try:
                self._set_mode("LAND")
            except AutopilotError as second:
                raise AutopilotError("return to launch", f"{first}; {second}") from None

    def poll(self, timeout_s: float) -> list[VehicleEvent]:
        if self._link_dead:
            return []
        self.time_s += self.step_s
        hb_stop = self.faults.heartbeat_stop_at_s
        if hb_stop is not None and self.time_s >= hb_stop:
            self._link_dead = True
            return [*self._drain(), LinkLost(silence_s=3.0)]
        self._fly()
        self.battery_pct = max(0.0, self.battery_pct - 0.1)
        low = self.faults.low_battery_at_s
        if low is not None and self.time_s >= low and self.battery_pct > 10.0:
            self.battery_pct = 10.0
            if self.armed and self.mode not in ("RTL", "LAND"):
                self._say(2, "Battery 1 is low 10.50V used 4500 mAh")
                self.mode = "RTL"
        self._queue.append(self._sample())
        return self._drain()

    def close(self) -> None:
        self.closed = True

    def __enter__(self) -> FakeAutopilot:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ----------------------------------------------------------------- the vehicle

    def _fly(self) -> None:
        if not self.armed:
            return
        if self.mode == "GUIDED":
            self.alt_m = self.target_alt_m
        elif self.mode == "AUTO":
            self._fly_auto()
        elif self.mode in ("RTL", "LAND"):
            if self.mode == "RTL":
                self.lat_deg, self.lon_deg = self.home
            self._land()

    def _fly_auto(self) -> None:
        seq = self.current_seq
        if not 1 <= seq <= len(self.mission):
            return
        item = self.mission[seq - 1]
        if item.kind is ItemKind.RETURN_TO_LAUNCH:
            self.lat_deg, self.lon_deg = self.home
            self._land()
            return
        if seq == self.faults.stuck_waypoint_seq:
            return
        if item.kind is ItemKind.TAKEOFF:
            self.alt_m = item.alt_m
        elif item.kind is ItemKind.WAYPOINT:
            self.lat_deg, self.lon_deg, self.alt_m = item.lat_deg, item.lon_deg, item.alt_m
            if item.hold_s > 0 and item.yaw_deg is not None:
                self.heading_deg = item.yaw_deg
        self._queue.append(ItemReached(seq))
        seq += 1
        while seq <= len(self.mission) and not self.mission[seq - 1].kind.navigates:
            self._run_do_item(self.mission[seq - 1])
            seq += 1
        self.current_seq = seq
        self._queue.append(MissionCurrent(self.current_seq))

    def _run_do_item(self, item: MissionItem) -> None:
        if item.kind is ItemKind.MOUNT_PITCH:
            self.mount_pitch_deg = item.pitch_deg
        elif item.kind is ItemKind.CHANGE_SPEED:
            self.speed_mps = item.speed_mps
            self.speeds_mps.append(item.speed_mps)
        elif item.kind is ItemKind.CAMERA_TRIGGER:
            self.triggers += 1
            if self.triggers in self.faults.drop_shots:
                return
            self.images += 1
            self._queue.append(Capture(
                image_index=self.images, lat_deg=self.lat_deg, lon_deg=self.lon_deg,
                alt_m=self.alt_m, roll_deg=0.0, pitch_deg=0.0, yaw_deg=self.heading_deg,
                time_s=self.time_s))

    def _land(self) -> None:
        self.alt_m = 0.0
        self.armed = False
        self._say(6, "Disarming motors")

    def _set_mode(self, mode: str) -> None:
        self._check_link(f"set mode {mode}")
        if mode in self.faults.mode_reject:
            raise AutopilotError(f"set mode {mode}", "MAV_RESULT_DENIED")
        self.mode = mode

    def _check_link(self, step: str) -> None:
        if self._link_dead:
            raise AutopilotError(step, "no HEARTBEAT for 3.0 s")

    def _say(self, severity: int, text: str) -> None:
        self._queue.append(StatusText(severity, text))

    def _sample(self) -> TelemetrySample:
        return TelemetrySample(
            time_s=self.time_s, lat_deg=self.lat_deg, lon_deg=self.lon_deg,
            rel_alt_m=self.alt_m, vel_north_mps=0.0, vel_east_mps=0.0, vel_up_mps=0.0,
            mode=self.mode, armed=self.armed, battery_pct=self.battery_pct,
            landed=self.alt_m <= 0.0)

    def _drain(self) -> list[VehicleEvent]:
        events, self._queue = self._queue, []
        return events

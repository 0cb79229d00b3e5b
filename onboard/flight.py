"""Flying one UAV's tour: the decisions (pure).

The mission comes from :mod:`.mission_items` (:func:`mission_from_plan`, re-exported here):
TAKEOFF, the tour's waypoints (PoIs and detour points) in flight order, RETURN_TO_LAUNCH,
at seq 1..n (seq 0 is home); with a camera, a DO item (the shot) after each PoI waypoint
and the mount's pitch after TAKEOFF. The vehicle reports navigation items only, so a DO
item counts as reached with the navigation item before it.

With a camera the core also takes the vehicle's photo confirmations (:class:`Capture`):
each is logged (``photo 3 at PoI 12 (1.2 m from it)``) and a PoI counts as captured when
a confirmed photo lies within :attr:`FlightLimits.capture_tolerance_m` of it
(:attr:`FlightCore.captured_poi_ids`). A shot not confirmed within
:attr:`FlightLimits.shot_wait_s` of vehicle time after its waypoint completes is retaken
before the UAV flies on (:data:`Action.RETAKE_PHOTO`: back to that waypoint, which holds
and shoots again, and on through the mission from there), at most
:attr:`FlightLimits.max_retakes` times; on landing the PoIs still without one are named.

:class:`FlightCore` decides what to do next from what the autopilot reported::

    upload mission -> upload fence (if any; refused = warning)
      -> enable fence (after an accepted upload; refused = warning) -> wait ready
      -> arm and take off -> climb -> AUTO -> fly (PoIs visited in order)
      -> RTL (the mission's last item) -> landed and disarmed: done

A failure on the ground ends the flight; a failure in the air (climb or waypoint timeout,
low battery, mode rejected or changed, a vehicle that never lands) sends the vehicle home
(RTL) first and ends once it is landed and disarmed; a vehicle that leaves AUTO for RTL
or LAND by itself (a battery or fence failsafe) is left to fly home, and the failure
quotes what it said (``fence: ...`` after a fence breach). A lost link ends it at once. Time is
the caller's ``now_s`` (vehicle seconds: wall seconds x the simulator's speedup); the core
reads no clock and does no I/O. A timed wait (climb, leg, stall, way home) runs out only
once both ``now_s`` and the vehicle's own telemetry stamps (``TelemetrySample.time_s``)
say so: a vehicle (or simulator) that gets no CPU for a while sends stale samples, and
those are no sign that it is stuck.

An agent restarted mid-flight starts its core in the air instead, with
:meth:`FlightCore.resume_in_flight` (the vehicle's own mission, already at item k).

The ground's and the operator's commands go through :meth:`FlightCore.command` (``land``,
``rtl``, ``pause``, ``resume``), which answers each at once (:class:`CommandAnswer`, the
agent's ack) and turns it into actions: a pause in the air is BRAKE (:data:`Action.PAUSE`)
and stops the leg and stall clocks, a resume AUTO again (:data:`Action.RESUME_MISSION`),
an ``rtl`` RTL (or, before take-off, the end of the flight): the flight then ends
*recalled* (:attr:`Outcome.recalled`) once landed and disarmed.
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass

from .autopilot.base import (
    FENCE_NOT_ENFORCED,
    AutopilotError,
    Capture,
    FlightMode,
    ItemKind,
    ItemReached,
    LinkLost,
    MissionCurrent,
    StatusText,
    TelemetrySample,
    VehicleEvent,
    flight_mode,
)
from .captures import CaptureMatch, PhotoBook
from .mission_items import CameraSettings, FlightMission, mission_from_plan
from .mission_items import distance_m as _distance_m

__all__ = ["Action", "CameraSettings", "CommandAnswer", "FlightCore", "FlightLimits",
           "FlightMission", "Outcome", "mission_from_plan"]


def _is_fence_breach(text: str) -> bool:
    """A vehicle's STATUSTEXT reporting a geofence breach (ArduCopter "Fence Breached",
    PX4 "Geofence ... violated", "Geofence breached")."""
    low = text.lower()
    return "fence breach" in low or ("geofence" in low and "violat" in low)


class Action(enum.Enum):
    """What the shell should do next."""

    UPLOAD_MISSION = "upload mission"
    UPLOAD_FENCE = "upload fence"
    ENABLE_FENCE = "enable fence"
    WAIT_READY = "wait ready"
    ARM_AND_TAKEOFF = "arm and take off"
    START_MISSION = "start mission"
    PAUSE = "pause"                    # BRAKE in the air (an operator's pause)
    RETAKE_PHOTO = "retake photo"      # fly PoI waypoint FlightCore.retake_seq again
    SKIP_AHEAD = "skip ahead"          # retaken: on from where it was (FlightCore.skip_seq)
    RESUME_MISSION = "resume mission"  # AUTO again after a pause: the current item on
    POLL = "poll"
    RETURN_TO_LAUNCH = "return to launch"
    FINISH = "finish"


class _Phase(enum.Enum):
    UPLOAD = enum.auto()
    FENCE = enum.auto()
    FENCE_ENABLE = enum.auto()
    READY = enum.auto()
    ARM = enum.auto()
    CLIMB = enum.auto()
    START = enum.auto()
    FLY = enum.auto()
    HOLD = enum.auto()        # over home at cruise altitude, waiting for landing clearance
    HOMING = enum.auto()      # mission complete, its RTL item brings the vehicle home
    SEND_RTL = enum.auto()    # a fault: command RTL
    RETURNING = enum.auto()   # after a fault: wait for landed and disarmed
    DONE = enum.auto()


@dataclass(frozen=True)
class FlightLimits:
    """Vehicle-time limits (s) and thresholds of the in-flight checks.

    The vehicle must get ``stall_progress_m`` closer to its next waypoint at least every
    ``stall_s``; a leg to waypoint k may take ``leg_margin_s + leg_factor * leg_m /
    leg_speed`` in all (the ground speed commanded on it, the cruise speed by default); the
    climb ``climb_margin_s + takeoff_alt_m / climb_rate_mps``; the way home after the last
    PoI ``home_margin_s + leg_factor * distance / cruise_speed``.
    """

    stall_s: float = 30.0
    stall_progress_m: float = 2.0
    leg_margin_s: float = 60.0
    leg_factor: float = 3.0
    climb_margin_s: float = 30.0
    climb_rate_mps: float = 0.5
    home_margin_s: float = 180.0
    low_battery_pct: float = 20.0
    took_off_fraction: float = 0.9
    hold_reached_m: float = 5.0  # resumed at the hold point: within this of it = reached
    capture_tolerance_m: float = 5.0  # a photo this close to a PoI (horizontally) is its
    shot_wait_s: float = 2.0  # vehicle s after a PoI's shot before it counts as missed
    max_retakes: int = 2      # retakes of a missed shot before the PoI is given up


@dataclass(frozen=True)
class Outcome:
    """How the flight ended. ``ok`` only if every PoI was reached and the vehicle is landed
    and disarmed; otherwise ``message`` names the step and the vehicle's answer, or, with
    ``recalled``, says that the operator's ``rtl`` ended it (landed and disarmed, or never
    flown): not a failure, but not every PoI visited. ``landed``: it ended back home,
    landed and disarmed (also after a fault or the operator's rtl: a sortie then cut
    short)."""

    ok: bool
    message: str
    visited_poi_ids: tuple[int, ...]
    recalled: bool = False
    landed: bool = False


@dataclass(frozen=True)
class CommandAnswer:
    """The answer to one command (the agent's ack): ``accepted`` or not and ``message``
    (what the UAV does, or why not); ``lines``: progress lines to show now."""

    accepted: bool
    message: str
    lines: tuple[str, ...] = ()


_ON_GROUND = ("UPLOAD", "FENCE", "FENCE_ENABLE", "READY", "ARM")
#: the roles of the modes that take the vehicle down (home, or where it is)
_GOING_HOME = (FlightMode.RETURN, FlightMode.LAND)


def _going_home(mode: str) -> bool:
    """The mode ``mode`` (as the autopilot names it) lands the vehicle."""
    return flight_mode(mode) in _GOING_HOME


@dataclass
class _ModeNames:
    """What the vehicle calls its mission and hold modes (ArduCopter's until it says)."""

    mission: str = "AUTO"
    hold: str = "BRAKE"

    def saw(self, mode: str) -> None:
        """Learn from a mode the vehicle reported (PX4 names are MAIN.SUB)."""
        if "." in mode or mode in ("POSCTL", "ALTCTL", "MANUAL", "OFFBOARD", "STABILIZED"):
            self.mission, self.hold = "AUTO.MISSION", "AUTO.LOITER"


class FlightCore:
    """The flight's state machine; see the module docstring. Each method returns the
    progress lines to show (one short sentence each)."""

    def __init__(self, mission: FlightMission, limits: FlightLimits | None = None) -> None:
        self.mission = mission
        self.limits = limits or FlightLimits()
        self._phase = _Phase.UPLOAD
        self._reached: set[int] = set()
        self._visited: list[int] = []
        self._last_current = 0
        self._since_s: float | None = None   # start of the current timed wait
        self._since_v: float | None = None   # ... on the vehicle's clock (telemetry stamp)
        self._vnow: float | None = None      # the newest telemetry stamp (vehicle s)
        self._failure: str | None = None
        self._last: TelemetrySample | None = None
        self._last_text: str | None = None
        self._seen_armed = False  # samples queued before a step completed are stale
        self._seen_auto = False
        # (seq, closest m, at now_s, at the vehicle's stamp)
        self._stall: tuple[int, float, float, float] | None = None
        self._cleared = False  # landing clearance received (hold_for_clearance)
        self._resumed = False  # started in the air by resume_in_flight
        self._paused = False   # the operator's pause (on the ground, climbing, or in BRAKE)
        self._pending: Action | None = None  # PAUSE / RESUME_MISSION / SKIP_AHEAD (in FLY)
        # a retake of a PoI the vehicle had flown past: (its seq, the seq it was flying to)
        self._skip: tuple[int, int] | None = None
        self._brake_seen = False  # a sample in BRAKE since the pause was sent
        self._recalled = False  # the operator's rtl: the flight ends recalled
        self._names = _ModeNames()  # the vehicle's own names of its mission and hold modes
        self._home_limit_s = 0.0  # the way home's time limit (vehicle s), from its farthest
        lim = self.limits
        self.photos = PhotoBook(mission.poi_positions(), lim.capture_tolerance_m,
                                lim.shot_wait_s, lim.max_retakes)
        self.outcome: Outcome | None = None

    # ----------------------------------------------------------------- queries

    @property
    def visited_poi_ids(self) -> tuple[int, ...]:
        return tuple(self._visited)

    @property
    def captures(self) -> tuple[Capture, ...]:
        """Every photo the vehicle confirmed, in order."""
        return tuple(m.capture for m in self.photos.matches)

    @property
    def capture_matches(self) -> tuple[CaptureMatch, ...]:
        """Every photo the vehicle confirmed, in order, with the PoI it shows."""
        return tuple(self.photos.matches)

    @property
    def captured_poi_ids(self) -> tuple[int, ...]:
        """The PoIs (in tour order) with a confirmed photo within
        :attr:`FlightLimits.capture_tolerance_m` of them."""
        return tuple(p for p in self.mission.poi_ids if p in self.photos.captured)

    @property
    def uncaptured_poi_ids(self) -> tuple[int, ...]:
        """With a camera, the PoIs (in tour order) without a confirmed photo yet; () without."""
        if self.mission.camera is None:
            return ()
        return tuple(p for p in self.mission.poi_ids if p not in self.photos.captured)

    @property
    def retake_seq(self) -> int:
        """The PoI waypoint to fly again for :data:`Action.RETAKE_PHOTO` (mission seq)."""
        if not self.photos.retakes:
            raise ValueError("no retake is due")
        return self.photos.retakes[0][1]

    @property
    def skip_seq(self) -> int:
        """Where the vehicle was flying to before a retake took it back to a PoI it had
        passed (mission seq): :data:`Action.SKIP_AHEAD` sends it there once the retaken
        PoI's waypoint is done, rather than flying the PoIs after it again."""
        if self._skip is None:
            raise ValueError("no skip is due")
        return self._skip[1]

    @property
    def holding(self) -> bool:
        """Over home, waiting for :meth:`grant_landing`."""
        return self._phase is _Phase.HOLD

    @property
    def amendable(self) -> bool:
        """In the air on its mission (flying it or holding, not paused): a new mission may
        replace it. A re-plan received while paused waits for the resume."""
        return self._phase in (_Phase.FLY, _Phase.HOLD) and self._failure is None \
            and not self._paused and self._pending is None and not self.photos.retakes

    @property
    def paused(self) -> bool:
        """The operator paused the flight and has not resumed it yet."""
        return self._paused

    def replace_mission(self, mission: FlightMission, now_s: float) -> list[str]:
        """The vehicle now flies ``mission`` (uploaded in flight, current item 1, no
        TAKEOFF): PoIs visited so far stay visited, the flight goes on from its first item
        (a re-plan). Only while :attr:`amendable`."""
        if not self.amendable:
            raise ValueError(f"cannot amend the mission in phase {self._phase.name}")
        self.mission = mission
        self.photos.new_mission(mission.poi_positions())
        self._reached = set()
        self._last_current = 0
        self._stall = None
        self._cleared = False
        self._enter(_Phase.FLY, now_s)
        left = [p for p in mission.poi_ids if p not in self._visited]
        return [f"mission amended in flight: {len(left)} PoIs to go "
                f"({len(mission.items)} items)"]

    def amend_failed(self, error: AutopilotError, now_s: float) -> list[str]:
        """Replacing the mission in flight failed: the vehicle's mission is unknown now
        (uploads are not atomic), so it goes home."""
        return self._fault(f"re-plan: {error}", now_s)

    def resume_in_flight(self, current_seq: int, mode: str, now_s: float) -> list[str]:
        """Start in the air instead of on the ground: the vehicle already flies this
        mission (an agent restarted mid-flight read it back) and is at item
        ``current_seq`` (MISSION_CURRENT) in flight mode ``mode``. Items below it count as
        reached and their PoIs as visited (in tour order); nothing is uploaded, armed or
        taken off. AUTO: the flight goes on from there (every PoI visited: to the hold
        point, or homing on the mission's RTL); GUIDED: still climbing, AUTO next;
        RTL/LAND/SMART_RTL: wait for the landing (a failure if PoIs are left); any other
        mode fails (the vehicle is someone else's now). Only before the first action."""
        if self._phase is not _Phase.UPLOAD or self.outcome is not None:
            raise ValueError(f"cannot resume in phase {self._phase.name}")
        m = self.mission
        k = max(1, min(current_seq, len(m.items)))
        self._reached = set(range(1, k))
        self._visited = [p for p in (m.poi_at(q) for q in range(1, k)) if p is not None]
        self._last_current = k
        self._seen_armed = True
        self._resumed = True
        total = len(m.poi_ids)
        lines = [f"resumed in flight at mission item {k} of {len(m.items)} ({mode}): "
                 f"{len(self._visited)}/{total} PoIs already visited; mission not "
                 "re-uploaded"]
        role = flight_mode(mode)
        self._names.saw(mode)
        if role is FlightMode.MISSION:
            self._seen_auto = True
            self._enter(_Phase.FLY, now_s)
            if self._all_visited():
                if m.hold_for_clearance:
                    lines.append("every PoI visited; to the hold point over the base")
                else:
                    self._enter(_Phase.HOMING, now_s)
                    lines.append("every PoI visited; RTL")
        elif role is FlightMode.TAKEOFF:
            self._enter(_Phase.CLIMB, now_s)
        elif role is FlightMode.HOLD:  # paused by the operator when the agent stopped
            self._enter(_Phase.FLY, now_s)
            self._paused = self._brake_seen = True
            lines.append(f"paused: the vehicle is in {mode}; holding position until resumed")
        elif role in _GOING_HOME:
            if self._all_visited():
                self._cleared = True
                self._enter(_Phase.HOMING, now_s)
                lines.append(f"the vehicle is already landing ({mode})")
            else:
                lines += self._fault(f"resume: the vehicle was already going home in {mode} "
                                     f"with {total - len(self._visited)} PoIs unvisited",
                                     now_s, command_rtl=False)
        else:
            n = self._names
            lines += self._fail(f"resume: the vehicle is armed in mode {mode}, neither "
                                f"{n.mission} nor taking off nor {n.hold} nor going home: "
                                f"take it over, or switch it to {n.mission} and restart the "
                                "agent")
        return lines

    def grant_landing(self, now_s: float, why: str = "landing clearance received") \
            -> list[str]:
        """The ground's landing clearance: while holding, RTL now; earlier, remembered
        (the vehicle then lands as soon as it reaches the hold point)."""
        self._cleared = True
        if self._phase is not _Phase.HOLD:
            return []
        self._enter(_Phase.SEND_RTL, now_s)
        return [f"{why}; RTL"]

    # ----------------------------------------------------------------- commands

    def command(self, name: str, now_s: float) -> CommandAnswer:
        """The ground's ``land`` or the operator's ``rtl``, ``pause`` or ``resume``, at
        ``now_s`` (``battery_swapped`` is refused: a flight waits for no swap): answered at
        once; what it takes (BRAKE, AUTO, RTL) comes as the next
        actions. ValueError for any other name."""
        if name == "land":
            return self._land_command(now_s)
        if name == "pause":
            return self._pause()
        if name == "resume":
            return self._resume()
        if name == "rtl":
            return self._recall()
        if name == "battery_swapped":
            doing = self._homebound() or ("on the ground, starting" if self._on_ground()
                                          else "flying")
            return CommandAnswer(False, f"not waiting for a battery swap: {doing}")
        raise ValueError(f"unknown command {name!r}")

    def _homebound(self) -> str | None:
        """What the UAV already does on its way home (for an answer), or None."""
        phase = self._phase
        if phase is _Phase.DONE:
            return "recalled" if self._recalled else "done"
        if phase is _Phase.HOLD:
            return "holding over its pad"
        if phase is _Phase.HOMING:
            return "landing" if self._cleared else "returning"
        if phase in (_Phase.SEND_RTL, _Phase.RETURNING):
            return "returning"
        if phase is _Phase.FLY and self._all_visited():
            return "returning to the hold point over its pad"
        return None

    def _on_ground(self) -> bool:
        return self._phase.name in _ON_GROUND

    def _pause(self) -> CommandAnswer:
        home = self._homebound()
        if home is not None:
            return CommandAnswer(False, f"already {home}: nothing to pause")
        if self._paused:
            if self._pending is Action.RESUME_MISSION:
                self._pending = None  # the resume was not sent yet: stay in BRAKE
            return CommandAnswer(True, "already paused")
        self._paused = True
        if self._phase is _Phase.FLY:
            self._pending = Action.PAUSE
            return CommandAnswer(True, f"pausing: {self._names.hold}, holding position until "
                                       "resumed")
        line = ("paused on the ground: no take-off until resumed" if self._on_ground() else
                "paused: holding at the take-off altitude (GUIDED) until resumed")
        return CommandAnswer(True, line, (line,))

    def _resume(self) -> CommandAnswer:
        if not self._paused:
            return CommandAnswer(True, "not paused")
        if self._phase is _Phase.FLY and self._pending is not Action.PAUSE:
            self._pending = Action.RESUME_MISSION
            return CommandAnswer(True, f"resuming: {self._names.mission} from the current "
                                       "mission item")
        self._paused, self._pending = False, None
        if self._phase is _Phase.FLY:  # BRAKE was not sent yet
            line = "resumed: the pause was not sent yet; flying on"
        elif self._on_ground():
            line = "resumed: the start goes on"
        else:
            line = f"resumed: {self._names.mission} once at the take-off altitude"
        return CommandAnswer(True, line, (line,))

    def _recall(self) -> CommandAnswer:
        home = self._homebound()
        if home is not None:
            already = "home" if home in ("holding over its pad", "done", "recalled") else home
            return CommandAnswer(True, f"already {already}: no change")
        self._recalled = True
        self._paused, self._pending = False, None
        self.photos.retakes.clear()
        if self._on_ground():
            self._phase = _Phase.DONE
            message = f"recalled before take-off: {self._visited_count()}; not flying"
            self.outcome = Outcome(False, message, self.visited_poi_ids, recalled=True)
            return CommandAnswer(True, message, (message,))
        self._phase = _Phase.SEND_RTL
        return CommandAnswer(True, "returning to launch", ("recalled by the operator; RTL",))

    def _land_command(self, now_s: float) -> CommandAnswer:
        home = self._homebound()
        if home is not None and not home.startswith(("holding", "returning to the hold")):
            return CommandAnswer(True, f"already {home}: no change")
        lines = self.grant_landing(now_s)
        if lines:
            return CommandAnswer(True, "landing: RTL onto its pad", tuple(lines))
        return CommandAnswer(True, "clearance kept: it lands on reaching the hold point")

    def _visited_count(self) -> str:
        return f"{len(self._visited)}/{len(self.mission.poi_ids)} PoIs visited"

    def next_action(self) -> Action:
        if self._pending is not None and self._phase is _Phase.FLY:
            return self._pending
        if self.photos.retakes and not self._paused and self._failure is None and \
                self._phase in (_Phase.FLY, _Phase.HOMING, _Phase.HOLD):
            return Action.RETAKE_PHOTO
        if self._paused and self._phase in (_Phase.ARM, _Phase.START):
            return Action.POLL  # no take-off, no AUTO while paused
        return {
            _Phase.UPLOAD: Action.UPLOAD_MISSION, _Phase.FENCE: Action.UPLOAD_FENCE,
            _Phase.FENCE_ENABLE: Action.ENABLE_FENCE,
            _Phase.READY: Action.WAIT_READY, _Phase.ARM: Action.ARM_AND_TAKEOFF,
            _Phase.START: Action.START_MISSION, _Phase.SEND_RTL: Action.RETURN_TO_LAUNCH,
            _Phase.DONE: Action.FINISH,
        }.get(self._phase, Action.POLL)

    # ----------------------------------------------------------------- inputs

    def succeeded(self, action: Action, now_s: float) -> list[str]:
        """``action`` (not POLL) completed (nothing, once the flight has ended: a recall
        during the take-off stagger)."""
        m = self.mission
        if self.outcome is not None:
            return []
        if action is Action.UPLOAD_MISSION:
            self._phase = _Phase.FENCE if m.fence else _Phase.READY
            return [f"uploaded mission: {len(m.items)} items, {len(m.poi_ids)} PoIs "
                    f"(verified by read-back)"]
        if action is Action.UPLOAD_FENCE:
            self._phase = _Phase.FENCE_ENABLE
            return [f"uploaded fence: {len(m.fence)} exclusion zones"]
        if action is Action.ENABLE_FENCE:
            self._phase = _Phase.READY
            return ["fence enabled"]
        if action is Action.WAIT_READY:
            self._phase = _Phase.ARM
            return ["vehicle ready to arm"]
        if action is Action.ARM_AND_TAKEOFF:
            self._enter(_Phase.CLIMB, now_s)
            return [f"armed, taking off to {m.takeoff_alt_m:g} m"]
        if action is Action.START_MISSION:
            self._enter(_Phase.FLY, now_s)
            return [f"mission started ({self._names.mission})"]
        if action is Action.PAUSE:
            self._pending, self._brake_seen = None, False
            return [f"paused: {self._names.hold}, holding position until resumed"]
        if action is Action.RETAKE_PHOTO:
            poi, seq = self.photos.retakes.pop(0)
            ahead = self._next_seq()  # where it was flying to
            if self._skip is None and ahead > m.next_nav_seq(seq) and ahead <= len(m.items):
                self._skip = (seq, ahead)  # PoIs passed since: not to be flown again
            # the vehicle flies on from there again: the items after it are to come
            self._reached -= set(range(seq, len(m.items) + 1))
            self._stall = None
            self._enter(_Phase.FLY, now_s)
            return [f"retaking the photo at PoI {poi}: back to mission item {seq}"]
        if action is Action.SKIP_AHEAD:
            assert self._skip is not None
            seq, ahead = self._skip
            self._skip, self._pending, self._stall = None, None, None
            self._reached |= set(range(seq, ahead))  # flown before the retake
            self._enter(_Phase.FLY, now_s)
            return [f"retake done: on from mission item {ahead}, where it was",
                    *self._after_last_poi(now_s)]
        if action is Action.RESUME_MISSION:
            self._pending, self._paused = None, False
            self._seen_auto, self._stall = False, None  # samples queued still say BRAKE
            self._enter(_Phase.FLY, now_s)  # the leg clock starts again now
            return [f"resumed: {self._names.mission} from mission item {self._next_seq()}",
                    *self._after_last_poi(now_s)]
        if action is Action.RETURN_TO_LAUNCH:
            if self._recalled and self._failure is None:
                self._enter(_Phase.RETURNING, now_s)
                return ["RTL: returning to launch (operator's command)"]
            if self._cleared and self._failure is None:
                self._enter(_Phase.HOMING, now_s)
                return ["RTL: landing"]
            self._enter(_Phase.RETURNING, now_s)
            return ["RTL: returning to launch"]
        return []

    def failed(self, action: Action, error: AutopilotError, now_s: float) -> list[str]:
        """``action`` raised ``error``."""
        if self.outcome is not None:
            return []
        if action is Action.PAUSE:  # still in AUTO: the mission goes on
            self._pending, self._paused = None, False
            return [f"warning: pause refused ({error}); flying on"]
        if action is Action.RETAKE_PHOTO:  # the mission goes on without that photo
            poi = self.photos.refused()
            return [f"warning: retake at PoI {poi} refused ({error}); flying on"]
        if action is Action.SKIP_AHEAD:  # it flies the PoIs after the retaken one again
            self._skip, self._pending = None, None
            return [f"warning: skipping ahead after the retake refused ({error}); flying "
                    "on from the retaken PoI"]
        if action is Action.UPLOAD_FENCE:  # the vehicle may not do fences: fly without
            self._phase = _Phase.READY
            return [f"warning: fence not accepted ({error}); flying without it"]
        if action is Action.ENABLE_FENCE:  # uploaded but not enforced: fly without
            self._phase = _Phase.READY
            return [f"warning: fence not enabled ({error}); flying without it"]
        if action is Action.ARM_AND_TAKEOFF and error.step != "takeoff":
            return self._fail(str(error))
        if action is Action.RETURN_TO_LAUNCH:
            return self._fail(f"{self._failure}; {error}" if self._failure else str(error))
        if action in (Action.UPLOAD_MISSION, Action.WAIT_READY):
            return self._fail(str(error))
        return self._fault(str(error), now_s)

    def observe(self, events: Sequence[VehicleEvent], now_s: float, *,
                check_timeouts: bool = True) -> list[str]:
        """What a POLL brought (possibly nothing), at ``now_s``. A caller feeding a POLL's
        events one at a time passes ``check_timeouts=False`` and ends with
        ``observe([], now_s)``, which is the same as observing them all at once."""
        lines: list[str] = []
        for ev in events:
            if self._phase is _Phase.DONE:
                break
            if isinstance(ev, LinkLost):
                lost = self._said(
                    f"heartbeat: no HEARTBEAT from the vehicle for {ev.silence_s:.1f} s")
                if self._phase in (_Phase.CLIMB, _Phase.START, _Phase.FLY):
                    lines += self._fault(lost, now_s)  # try RTL: the uplink may work
                else:
                    lines += self._fail(f"{self._failure}; {lost}" if self._failure else lost)
            elif isinstance(ev, StatusText):
                # ArduCopter says "Fence Breached" at NOTICE: keep it as if a warning
                if ev.severity <= 4 or _is_fence_breach(ev.text):
                    self._last_text = ev.text
                if ev.text.startswith(FENCE_NOT_ENFORCED):  # the adapter's (PX4's GF_ACTION)
                    lines.append(f"warning: {ev.text}")
            elif isinstance(ev, ItemReached):
                lines += self._reach(ev.seq, now_s)
            elif isinstance(ev, MissionCurrent):
                # on to the next navigation item (DO items between are never current)
                if self._phase is _Phase.FLY and \
                        ev.seq == self.mission.next_nav_seq(self._last_current):
                    lines += self._reach(self._last_current, now_s)
                self._last_current = ev.seq
            elif isinstance(ev, Capture):
                lines += self.photos.photo(ev)
            else:
                lines += self._telemetry(ev, now_s)
                lines += self._check_shots(ev)
        if check_timeouts and self._phase is not _Phase.DONE:
            lines += self._check_timeouts(now_s)
        return lines

    # ----------------------------------------------------------------- internals

    def _enter(self, phase: _Phase, now_s: float) -> None:
        self._phase = phase
        self._since_s, self._since_v = now_s, self._vnow
        self._home_limit_s = 0.0

    def _said(self, message: str) -> str:
        return f"{message}; vehicle said: '{self._last_text}'" if self._last_text else message

    def _fail(self, message: str) -> list[str]:
        self._phase = _Phase.DONE
        self._paused, self._pending = False, None
        self.outcome = Outcome(False, message, self.visited_poi_ids)
        return [f"flight failed: {message}"]

    def _fault(self, message: str, now_s: float, command_rtl: bool = True) -> list[str]:
        """A problem in the air: go home, then fail."""
        self._failure = message
        self._paused, self._pending = False, None
        self.photos.retakes.clear()
        if command_rtl:
            self._phase = _Phase.SEND_RTL
        else:
            self._enter(_Phase.RETURNING, now_s)
        return [f"fault: {message}; sending the vehicle home" if command_rtl
                else f"fault: {message}; the vehicle is going home by itself"]

    def _reach(self, seq: int, now_s: float) -> list[str]:
        m = self.mission
        if seq in self._reached or not 1 <= seq <= len(m.items):
            return []
        self._reached.add(seq)
        # the DO items after it run as it completes: reached with it
        self._reached.update(range(seq + 1, m.next_nav_seq(seq)))
        if self._phase is _Phase.FLY:
            self._since_s, self._since_v = now_s, self._vnow  # progress: the next leg starts
        poi = m.poi_at(seq)
        if poi is None:
            if m.hold_for_clearance and seq == len(m.items) and self._phase is _Phase.FLY \
                    and self._all_visited():
                self._enter(_Phase.HOLD, now_s)
                line = f"holding over the base at {m.takeoff_alt_m:g} m for landing clearance"
                return [line, *self.grant_landing(now_s)] if self._cleared else [line]
            return []
        if m.camera is not None:  # its shot runs now: watched from the newest stamp on
            self.photos.shot_taken(poi, seq, self._last.time_s if self._last else 0.0)
        if poi in self._visited:  # flown again for a retake: home after the last one
            if self._skip is not None and self._skip[0] == seq and not self._paused:
                self._pending = Action.SKIP_AHEAD  # back to where it was before the retake
                return []
            return self._after_last_poi(now_s)
        self._visited.append(poi)
        total = m.poi_ids
        lines = [f"PoI {len(self._visited)}/{len(total)} visited: id {poi} (mission item {seq})"]
        return lines + self._after_last_poi(now_s)

    def _check_shots(self, t: TelemetrySample) -> list[str]:
        """The shots not confirmed by telemetry stamp ``t.time_s``: each retaken while the
        vehicle flies the mission in AUTO, else given up (:meth:`PhotoBook.check`)."""
        flying = self._phase in (_Phase.FLY, _Phase.HOMING, _Phase.HOLD) and \
            self._failure is None and flight_mode(t.mode) is FlightMode.MISSION
        return self.photos.check(t.time_s, flying)

    def _photo_summary(self) -> list[str]:
        """With a camera: how many PoIs have a confirmed photo, and which have none."""
        if self.mission.camera is None:
            return []
        return self.photos.summary(self.mission.poi_ids)

    def _after_last_poi(self, now_s: float) -> list[str]:
        """Every PoI visited while flying the mission (not paused: a PoI passed while
        braking counts, the way home starts on the resume): on to the hold point, or home
        on the mission's RTL item."""
        if not (self._all_visited() and self._phase is _Phase.FLY and not self._paused):
            return []
        if self.mission.hold_for_clearance:
            return ["every PoI visited; to the hold point over the base"]
        self._enter(_Phase.HOMING, now_s)
        return ["every PoI visited; RTL"]

    def _all_visited(self) -> bool:
        return set(self.mission.poi_ids) <= set(self._visited)

    def _finished_to_hold(self) -> bool:
        """Every PoI visited on a mission that ends at the hold point (where PX4 switches to
        AUTO.LOITER: "Mission finished, loitering")."""
        return self.mission.hold_for_clearance and self._all_visited()

    def _landed(self, t: TelemetrySample) -> bool:
        return not t.armed and (t.landed if t.landed is not None else t.rel_alt_m < 1.0)

    def _waited(self, now_s: float, since_s: float, since_v: float | None) -> float:
        """Seconds since (``since_s`` on ``now_s``'s clock, ``since_v`` on the vehicle's):
        the shorter of the two; the caller's alone before any telemetry or if the
        vehicle's clock went back (a reboot)."""
        waited = now_s - since_s
        if since_v is None or self._vnow is None or self._vnow < since_v:
            return waited
        return min(waited, self._vnow - since_v)

    def _telemetry(self, t: TelemetrySample, now_s: float) -> list[str]:
        self._last = t
        self._vnow = t.time_s
        self._names.saw(t.mode)
        lim = self.limits
        phase = self._phase
        if phase in (_Phase.CLIMB, _Phase.START, _Phase.FLY):
            self._seen_armed = self._seen_armed or t.armed
        if phase is _Phase.FLY:
            self._seen_auto = self._seen_auto or flight_mode(t.mode) is FlightMode.MISSION
        if phase is _Phase.CLIMB and t.rel_alt_m >= lim.took_off_fraction * \
                self.mission.takeoff_alt_m:
            self._phase = _Phase.START
            return [f"took off: {t.rel_alt_m:.1f} m"]
        if phase in (_Phase.HOMING, _Phase.RETURNING) and self._landed(t):
            self._phase = _Phase.DONE
            if self._recalled and self._failure is None:
                self.outcome = Outcome(False, "returned on the operator's command: "
                                       f"{self._visited_count()}", self.visited_poi_ids,
                                       recalled=True, landed=True)
                return ["landed and disarmed", *self._photo_summary()]
            if self._failure is None and phase is _Phase.HOMING:
                self.outcome = Outcome(True, "every PoI visited; landed and disarmed",
                                       self.visited_poi_ids, landed=True)
                return ["landed and disarmed", *self._photo_summary()]
            self.outcome = Outcome(False, self._failure or "returned early",
                                   self.visited_poi_ids, landed=True)
            return ["landed and disarmed", *self._photo_summary(),
                    f"flight failed: {self.outcome.message}"]
        if phase is _Phase.HOLD:
            return self._hold_checks(t, now_s)
        if phase in (_Phase.CLIMB, _Phase.FLY) and self._seen_armed and not t.armed:
            return self._fail(self._said(f"{'takeoff' if phase is _Phase.CLIMB else 'mission'}"
                                         f": the vehicle disarmed in mode {t.mode}"))
        if phase is _Phase.FLY or (phase is _Phase.START and self._paused):
            if t.battery_pct is not None and t.battery_pct <= lim.low_battery_pct:
                going_home = _going_home(t.mode)
                return self._fault(self._said(f"battery: {t.battery_pct:.0f}% remaining"),
                                   now_s, command_rtl=not going_home)
            if phase is _Phase.START:
                return []
            if self._paused:
                return self._paused_checks(t, now_s)
            if self._resumed and self._at_hold_point(t):  # reached while no agent ran
                return self._reach(len(self.mission.items), now_s)
            role = flight_mode(t.mode)
            if self._seen_auto and role is FlightMode.HOLD and self._finished_to_hold():
                return []  # PX4 holds once its mission is done: the hold point's report follows
            if self._seen_auto and role is not FlightMode.MISSION:
                going_home = role in _GOING_HOME
                if self._last_text is not None and _is_fence_breach(self._last_text):
                    why = (f"fence: the vehicle breached the geofence and left "
                           f"{self._names.mission} for {t.mode}")
                else:
                    why = f"mode: the vehicle left {self._names.mission} for {t.mode}"
                return self._fault(self._said(why), now_s, command_rtl=not going_home)
            return self._check_stall(t, now_s)
        return []

    def _paused_checks(self, t: TelemetrySample, now_s: float) -> list[str]:
        """Paused in BRAKE (no leg or stall clock): the vehicle switched back to AUTO by
        someone else is a resume; RTL/LAND/SMART_RTL (a failsafe, the pilot) goes home
        and fails; any other mode is a fault."""
        if self._pending is Action.PAUSE:
            return []  # BRAKE not sent yet
        role = flight_mode(t.mode)
        self._brake_seen = self._brake_seen or role is FlightMode.HOLD
        if not self._brake_seen or role is FlightMode.HOLD:
            return []
        if role is FlightMode.MISSION:
            self._paused, self._pending = False, None
            self._seen_auto, self._stall = True, None
            self._enter(_Phase.FLY, now_s)
            return [f"resumed: the vehicle is back in {t.mode}", *self._after_last_poi(now_s)]
        return self._fault(self._said(f"mode: the vehicle left {self._names.hold} for "
                                      f"{t.mode} while paused"), now_s,
                           command_rtl=not _going_home(t.mode))

    def _hold_checks(self, t: TelemetrySample, now_s: float) -> list[str]:
        """Holding: a low battery lands at once; leaving AUTO for RTL/LAND (the operator)
        lands too; any other mode change is a fault."""
        if t.battery_pct is not None and t.battery_pct <= self.limits.low_battery_pct:
            return self.grant_landing(now_s, f"battery {t.battery_pct:.0f}% while holding: "
                                             "landing without clearance")
        role = flight_mode(t.mode)
        if role in _GOING_HOME:
            self._cleared = True
            self._enter(_Phase.HOMING, now_s)
            return [f"the vehicle left the hold for {t.mode}: landing"]
        if role not in (FlightMode.MISSION, FlightMode.HOLD):  # PX4 holds in AUTO.LOITER
            return self._fault(self._said(f"mode: the vehicle left {self._names.mission} for "
                                          f"{t.mode} while holding"), now_s)
        return []

    def _at_hold_point(self, t: TelemetrySample) -> bool:
        """Every PoI visited and ``t`` within ``hold_reached_m`` of the hold waypoint (its
        MISSION_ITEM_REACHED may have gone out while no agent listened)."""
        m = self.mission
        last = m.items[-1]
        if not (m.hold_for_clearance and last.kind is ItemKind.WAYPOINT
                and self._next_seq() == len(m.items) and self._all_visited()):
            return False
        return _distance_m((t.lat_deg, t.lon_deg), (last.lat_deg, last.lon_deg)) \
            <= self.limits.hold_reached_m

    def _next_seq(self) -> int:
        n = len(self.mission.items)
        return next((s for s in range(1, n + 1) if s not in self._reached), n)

    def _check_stall(self, t: TelemetrySample, now_s: float) -> list[str]:
        """A vehicle that stops getting closer to its next waypoint is stuck."""
        seq = self._next_seq()
        item = self.mission.items[seq - 1]
        if item.kind is not ItemKind.WAYPOINT:
            self._stall = None
            return []
        d = _distance_m((t.lat_deg, t.lon_deg), (item.lat_deg, item.lon_deg))
        if self._stall is None or self._stall[0] != seq or \
                d < self._stall[1] - self.limits.stall_progress_m:
            self._stall = (seq, d, now_s, t.time_s)
            return []
        stalled = self._waited(now_s, self._stall[2], self._stall[3])
        if stalled > self.limits.stall_s + self.mission.hold_s:
            poi = self.mission.poi_at(seq)
            what = f"PoI {poi}" if poi is not None else "a detour point"
            return self._fault(self._said(
                f"waypoint: mission item {seq} ({what}) not reached: no progress for "
                f"{stalled:.0f} s, {d:.0f} m short"), now_s)
        return []

    def _check_timeouts(self, now_s: float) -> list[str]:
        if self._since_s is None:
            return []
        m, lim = self.mission, self.limits
        waited = self._waited(now_s, self._since_s, self._since_v)
        if self._phase is _Phase.CLIMB:
            limit = lim.climb_margin_s + m.takeoff_alt_m / lim.climb_rate_mps
            if waited > limit:
                alt = self._last.rel_alt_m if self._last else 0.0
                return self._fault(self._said(
                    f"takeoff: at {alt:.1f} of {m.takeoff_alt_m:g} m after {waited:.0f} s"),
                    now_s)
        elif self._phase is _Phase.FLY and not self._paused:
            nxt = self._next_seq()
            limit = lim.leg_margin_s + lim.leg_factor * m.leg_m(nxt) / m.leg_speed_mps(nxt) \
                + m.hold_s
            if waited > limit:
                poi = m.poi_at(nxt)
                what = f"PoI {poi}" if poi is not None else "a detour point"
                return self._fault(self._said(
                    f"waypoint: mission item {nxt} ({what}) not reached after {waited:.0f} s"),
                    now_s)
        elif self._phase is _Phase.HOLD:
            if waited > m.hold_timeout_s:
                return self.grant_landing(now_s, f"no landing clearance after {waited:.0f} s: "
                                                 "landing anyway")
        elif self._phase in (_Phase.HOMING, _Phase.RETURNING):
            here = (self._last.lat_deg, self._last.lon_deg) if self._last else \
                (m.home_lat_deg, m.home_lon_deg)
            home = _distance_m(here, (m.home_lat_deg, m.home_lon_deg))
            # from the farthest it was since the way home began: the limit must not shrink
            # as the vehicle nears home (it did: a long RTL then failed over the pad)
            self._home_limit_s = max(self._home_limit_s, lim.home_margin_s +
                                     lim.leg_factor * home / m.cruise_speed_mps)
            limit = self._home_limit_s
            if waited > limit:
                if self._phase is _Phase.HOMING:
                    return self._fault(self._said(
                        f"landing: not landed and disarmed {waited:.0f} s after the last PoI"),
                        now_s)
                return self._fail(f"{self._failure}; landing: not landed and disarmed "
                                  f"{waited:.0f} s after RTL" if self._failure else
                                  f"landing: not landed {waited:.0f} s after RTL")
        return []

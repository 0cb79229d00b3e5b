"""The networked agent's decisions (pure): assignment -> tour -> mission, and its progress.

The shell (:mod:`uavcov.onboard.agent_node`) receives one
:class:`~uavcov.common.schema.Assignment`, and this module turns it into everything the
agent sends and flies:

* :func:`decode_assignment` checks a payload (schema, and that it is for this UAV);
* :func:`solve_assignment` solves the closed tour onboard with
  :func:`~uavcov.common.planning.routing.solve_route` (flyable distances, the GA of the
  assignment's routing settings, its seed: ``default_rng([seed, 3, uav])``);
* :func:`tour_message` is the :class:`~uavcov.common.schema.Tour` to publish (history
  downsampled to at most :data:`MAX_HISTORY_POINTS`);
* :func:`mission_from_assignment` is the :class:`~uavcov.onboard.flight.FlightMission`
  to fly: TAKEOFF at ``altitude_m``, one WAYPOINT per path vertex (``poi_id`` set for
  PoIs, None for detour points), RETURN_TO_LAUNCH; fence = the no-fly zones; home = base;
* :class:`FlightReporter` numbers the :class:`~uavcov.common.schema.Progress` messages
  and derives the agent's state from the flight, fed by :class:`ReportingAutopilot` (a
  proxy around the real autopilot, which also holds the take-off for the assignment's
  ``takeoff_delay_s``) and by the telemetry records.

Agent states, in order (``AGENT_STATES``): ``waiting`` (assignment received) ->
``solving`` -> ``uploading`` (mission upload starts) -> ``ready`` (the vehicle can arm;
the take-off stagger runs now) -> ``flying`` (armed, take-off accepted) -> ``returning``
(every PoI visited, or RTL after a fault) -> ``holding`` (over its pad, waiting for the
ground's landing clearance, only with ``land_on_clearance``) -> ``landing`` (cleared,
RTL) -> ``landed`` (landed and disarmed after returning) -> ``done`` (every PoI visited,
landed, disarmed); ``failed`` ends any other run. The operator's commands add ``paused``
(from ``flying``, or before take-off; ``resume`` goes back to the state it left) and
``recalled`` (the end of a run cut short by ``rtl``: landed and disarmed, or never
flown). Nothing here reads a clock (they are injected) or does I/O.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import NDArray

from uavcov.common.errors import InputError
from uavcov.common.geometry import EnuFrame
from uavcov.common.mission import RoutingSettings
from uavcov.common.planning.progress import ProgressFn
from uavcov.common.planning.routing import BASE_VERTEX, DETOUR_VERTEX, RouteResult, solve_route
from uavcov.common.planning.tour_time import estimated_flight_s
from uavcov.common.schema import Assignment, Progress, SchemaError, Telemetry, Tour, decode_as

from .autopilot.base import (
    Autopilot,
    FencePolygon,
    ItemKind,
    LinkLost,
    MissionItem,
    StoredMission,
    TelemetrySample,
    VehicleEvent,
    VehicleStatus,
)
from .flight import FlightMission, Outcome
from .mission_items import CameraSettings, with_camera

if TYPE_CHECKING:  # the module loads the filter (filterpy, scipy)
    from .telemetry import TelemetryRecord

__all__ = [
    "MAX_HISTORY_POINTS",
    "RESUME_TOLERANCE_M",
    "FlightReporter",
    "ProgressLog",
    "ReportingAutopilot",
    "decode_assignment",
    "downsample",
    "mission_from_assignment",
    "mission_from_vehicle",
    "resumed_tour_message",
    "route_rng",
    "routing_settings",
    "solve_assignment",
    "telemetry_message",
    "tour_message",
]

#: The Tour message's convergence curve is cut down to at most this many points.
MAX_HISTORY_POINTS = 200
_MAX_MESSAGE_CHARS = 500  # Progress.message limit of the schema

State = Literal["waiting", "solving", "uploading", "ready", "flying", "paused", "returning",
                "holding", "landing", "landed", "swapping", "done", "recalled", "failed"]
_TERMINAL = ("done", "recalled", "failed")
#: States a pause may come from (and a resume go back to).
_PAUSABLE = ("waiting", "solving", "uploading", "ready", "flying")

#: ``ReportingAutopilot``'s take-off stagger gate: ``go`` on, ``hold`` (paused: the stagger
#: clock stops), ``stop`` (recalled: the wait ends at once).
Gate = Literal["go", "hold", "stop"]


# ---- the assignment ---------------------------------------------------------------------------


def decode_assignment(payload: bytes, key: str, uav_id: int) -> Assignment:
    """The assignment in ``payload`` (received on ``key``); SchemaError naming the key and
    the field when it is not a valid assignment, or not one for ``uav_id``."""
    a = decode_as(payload, Assignment, key)
    if a.uav != uav_id:
        raise SchemaError(key, "uav", f"{a.uav} is not this agent's UAV id ({uav_id})")
    return a


def routing_settings(a: Assignment) -> RoutingSettings:
    """The mission's ``[routing]`` settings carried by the assignment."""
    ga: Literal["paper", "enhanced"] = "paper" if a.ga == "paper" else "enhanced"
    return RoutingSettings(ga=ga, population=a.population, generations=a.generations,
                           time_budget_s=a.time_budget_s, clearance_m=a.clearance_m)


def route_rng(a: Assignment) -> np.random.Generator:
    """The onboard routing stream: the mission seed, stream 3 (routing), the UAV id."""
    return np.random.default_rng([a.seed, 3, a.uav])


def solve_assignment(a: Assignment, rng: np.random.Generator, source: str,
                     progress: ProgressFn | None = None) -> RouteResult:
    """The closed flyable tour through the assignment's PoIs; InputError (``source`` = the
    assignment's key) when the base or a PoI lies in a no-fly zone or cannot be reached.
    ``progress`` follows the GA (:mod:`uavcov.common.planning.progress`)."""
    try:
        return solve_route(a.pad_enu_m, np.asarray(a.pois_enu_m, dtype=float).reshape(-1, 2),
                           a.poi_ids, a.no_fly_enu_m, routing_settings(a), rng,
                           progress=progress)
    except ValueError as exc:
        raise InputError(source, "pois_enu_m", f"cannot route: {exc}") from None


def downsample(history: NDArray[np.float64] | Sequence[float],
               max_points: int = MAX_HISTORY_POINTS) -> tuple[float, ...]:
    """At most ``max_points`` values of ``history``, evenly spaced, first and last kept."""
    values = np.asarray(history, dtype=float).reshape(-1)
    if values.size > max_points:
        idx = np.unique(np.round(np.linspace(0, values.size - 1, max_points)).astype(np.intp))
        values = values[idx]
    return tuple(float(v) for v in values)


def tour_message(a: Assignment, route: RouteResult) -> Tour:
    """The Tour an agent publishes for its assignment."""
    return Tour(
        uav=a.uav, mission_id=a.mission_id, revision=a.revision,
        poi_order=route.poi_order,
        path_enu_m=tuple((float(x), float(y)) for x, y in route.path_m),
        length_m=route.length_m,
        flight_time_s=estimated_flight_s(route.path_m, np.asarray(route.path_poi) >= 0,
                                         route.length_m, a.speed_mps, _hold_s(a)),
        solve_s=max(0.0, route.solve_s), generations=route.generations,
        history_m=downsample(route.history_m))


def _fence(a: Assignment, frame: EnuFrame) -> tuple[tuple[tuple[float, float], ...], ...]:
    """The assignment's no-fly zones as (lat_deg, lon_deg) rings."""
    fence: list[tuple[tuple[float, float], ...]] = []
    for ring in a.no_fly_enu_m:
        pts = frame.to_geodetic(np.asarray(ring, dtype=float))
        fence.append(tuple((float(lat), float(lon)) for lat, lon in pts[:, :2].tolist()))
    return tuple(fence)


def camera_settings(a: Assignment) -> CameraSettings | None:
    """The photo at each PoI the assignment asks for (None without a camera)."""
    c = a.camera
    return None if c is None else CameraSettings(hold_s=c.hold_s, yaw_deg=c.yaw_deg % 360.0)


def mission_from_assignment(a: Assignment, path_enu_m: NDArray[np.float64],
                            path_poi: NDArray[np.intp], *, takeoff: bool = True) -> FlightMission:
    """The mission flying the tour ``path_enu_m`` (m, 2) with tags ``path_poi`` (m,) (as in
    :class:`~uavcov.common.planning.routing.RouteResult`), in the assignment's frame.

    Home is the UAV's pad at the base; TAKEOFF there to ``altitude_m``, a WAYPOINT per
    path vertex other than the base (``poi_id`` for PoIs, None for detour points) at
    ``altitude_m``, then RETURN_TO_LAUNCH, or with ``land_on_clearance`` a last WAYPOINT
    over the pad to hold at (the landing is the ground's clearance); the fence holds the
    no-fly zones as (lat, lon) rings. A mission amended in flight (``takeoff`` False)
    has no TAKEOFF: it starts at the first waypoint. With the assignment's camera the
    PoI waypoints carry the photo (:func:`~uavcov.onboard.mission_items.with_camera`).
    """
    frame = EnuFrame(a.origin_lat_deg, a.origin_lon_deg, a.origin_alt_m)
    path = np.asarray(path_enu_m, dtype=float).reshape(-1, 2)
    tags = np.asarray(path_poi, dtype=np.intp).reshape(-1)
    if tags.shape[0] != path.shape[0]:
        raise ValueError(f"{tags.shape[0]} path tags for {path.shape[0]} path vertices")
    inner = tags != BASE_VERTEX
    geo = frame.to_geodetic(np.vstack([np.asarray(a.pad_enu_m, dtype=float)[None, :],
                                       path[inner]]))
    home_lat, home_lon = float(geo[0, 0]), float(geo[0, 1])
    alt = float(a.altitude_m)
    items = [MissionItem(ItemKind.TAKEOFF, home_lat, home_lon, alt)] if takeoff else []
    camera = camera_settings(a)
    items += with_camera([MissionItem(ItemKind.WAYPOINT, float(lat), float(lon), alt,
                                      None if tag == DETOUR_VERTEX else int(tag))
                          for (lat, lon), tag in zip(geo[1:, :2].tolist(),
                                                     tags[inner].tolist(), strict=True)],
                         camera)
    if a.land_on_clearance:
        items.append(MissionItem(ItemKind.WAYPOINT, home_lat, home_lon, alt, None))
    else:
        items.append(MissionItem(ItemKind.RETURN_TO_LAUNCH))
    return FlightMission(a.uav, home_lat, home_lon, alt, float(a.speed_mps), tuple(items),
                         _fence(a, frame), hold_for_clearance=a.land_on_clearance,
                         hold_timeout_s=a.hold_timeout_s, camera=camera)


#: A downloaded waypoint within this of a PoI (m, horizontal) is that PoI.
RESUME_TOLERANCE_M = 1.0


def mission_from_vehicle(a: Assignment, stored: StoredMission,
                         tolerance_m: float = RESUME_TOLERANCE_M, *,
                         sortie: bool = False) -> FlightMission:
    """The mission the vehicle already flies (read back by an agent restarted mid-flight)
    as this assignment's :class:`~uavcov.onboard.flight.FlightMission`: each WAYPOINT
    within ``tolerance_m`` of one of the assignment's PoIs measures that PoI, any other is
    a detour point (or the hold point over the pad). ValueError saying what differs when
    it is not this assignment's mission: a PoI twice, a mission with a TAKEOFF (the tour
    as first uploaded) that misses some of the PoIs, an amended one (no TAKEOFF) with
    none of them, or an end that is not the assignment's (RETURN_TO_LAUNCH, or with
    ``land_on_clearance`` the hold waypoint over the pad). A ``sortie`` (an energy
    assignment's flight) holds some of the PoIs only: none missing is asked of it."""
    frame = EnuFrame(a.origin_lat_deg, a.origin_lon_deg, a.origin_alt_m)
    pois = np.asarray(a.pois_enu_m, dtype=float).reshape(-1, 2)
    pad = np.asarray(a.pad_enu_m, dtype=float)
    home = frame.to_geodetic(pad[None, :])
    items = list(stored.items)
    if not items:
        raise ValueError("the vehicle holds no mission")
    wps = [i for i, it in enumerate(items) if it.kind is ItemKind.WAYPOINT]
    enu = (frame.to_enu([items[i].lat_deg for i in wps], [items[i].lon_deg for i in wps],
                        a.origin_alt_m)[:, :2] if wps else np.zeros((0, 2)))
    matched: dict[int, int] = {}  # PoI id -> mission seq
    for i, xy in zip(wps, enu, strict=True):
        if pois.shape[0] == 0:
            break
        d = np.hypot(*(pois - xy).T)
        j = int(np.argmin(d))
        if d[j] > tolerance_m:
            continue
        poi = int(a.poi_ids[j])
        if poi in matched:
            raise ValueError(f"items {matched[poi]} and {i + 1} both measure PoI {poi}")
        matched[poi] = i + 1
        items[i] = MissionItem(ItemKind.WAYPOINT, items[i].lat_deg, items[i].lon_deg,
                               items[i].alt_m, poi)
    missing = sorted(set(a.poi_ids) - set(matched))
    if items[0].kind is ItemKind.TAKEOFF and missing and not sortie:
        raise ValueError(f"{len(missing)} of the assignment's {len(a.poi_ids)} PoIs are not "
                         f"on it (e.g. PoI {missing[0]})")
    if not matched:
        raise ValueError(f"none of its {len(wps)} waypoints is one of the assignment's "
                         f"{len(a.poi_ids)} PoIs")
    last = items[-1]
    if a.land_on_clearance:
        if last.kind is not ItemKind.WAYPOINT or last.poi_id is not None or \
                float(np.hypot(*(enu[-1] - pad))) > tolerance_m:
            raise ValueError("it does not end at the hold point over the UAV's pad")
    elif last.kind is not ItemKind.RETURN_TO_LAUNCH:
        raise ValueError("it does not end with RETURN_TO_LAUNCH")
    return FlightMission(a.uav, float(home[0, 0]), float(home[0, 1]), float(a.altitude_m),
                         float(a.speed_mps), tuple(items), _fence(a, frame),
                         hold_for_clearance=a.land_on_clearance,
                         hold_timeout_s=a.hold_timeout_s, camera=camera_settings(a))


def resumed_tour_message(a: Assignment, mission: FlightMission) -> Tour:
    """The Tour of a mission read back from the vehicle (no GA run: ``solve_s`` 0, no
    generations): its PoIs in the vehicle's order, the path pad -> waypoints -> pad."""
    frame = EnuFrame(a.origin_lat_deg, a.origin_lon_deg, a.origin_alt_m)
    wps = [it for it in mission.items if it.kind is ItemKind.WAYPOINT]
    pad = (float(a.pad_enu_m[0]), float(a.pad_enu_m[1]))
    inner = [(float(e), float(n)) for e, n, _ in frame.to_enu(
        [w.lat_deg for w in wps], [w.lon_deg for w in wps], a.origin_alt_m).tolist()] \
        if wps else []
    path = (pad, *inner, pad)
    length = sum(math.hypot(q[0] - p[0], q[1] - p[1]) for p, q in itertools.pairwise(path))
    stops = np.array([False, *(w.poi_id is not None for w in wps), False])
    return Tour(uav=a.uav, mission_id=a.mission_id, revision=a.revision,
                poi_order=mission.poi_ids, path_enu_m=path, length_m=length,
                flight_time_s=estimated_flight_s(np.asarray(path), stops, length,
                                                 a.speed_mps, _hold_s(a)),
                solve_s=0.0, generations=0, history_m=())


def _hold_s(a: Assignment) -> float | None:
    """The hover at each PoI of a camera assignment (s); None without a camera."""
    return None if a.camera is None else a.camera.hold_s


def telemetry_message(record: TelemetryRecord, mission_id: str, sent_unix_s: float) -> Telemetry:
    """The Telemetry message of one filtered record."""
    return Telemetry(
        uav=record.uav, mission=record.mission, mission_id=mission_id, t_s=record.t_s,
        lat_deg=record.lat_deg, lon_deg=record.lon_deg, alt_m=record.alt_m,
        vel_enu_mps=record.vel_enu_mps, pos_std_m=record.pos_std_m,
        vel_std_mps=record.vel_std_mps, mode=record.mode, armed=record.armed,
        battery_pct=record.battery_pct, current_seq=record.current_seq,
        visited=record.visited, sent_unix_s=sent_unix_s)


# ---- progress ---------------------------------------------------------------------------------


class ProgressLog:
    """Numbers the Progress messages of one UAV's mission: ``seq`` 1, 2, 3, ..., going on
    from ``seq`` (the last number used, 0: none yet; a restarted agent's outbox keeps it,
    :meth:`~uavcov.onboard.outbox.Outbox.last_seq`). InputError for a negative ``seq``."""

    def __init__(self, uav: int, mission_id: str, revision: int, seq: int = 0) -> None:
        if seq < 0:
            raise InputError("outbox", "seq", f"{seq} is not a Progress number (>= 0)")
        self.uav, self.mission_id, self.revision = uav, mission_id, revision
        self.seq = seq

    def make(self, event: str, state: str, *, t_s: float, sent_unix_s: float,
             visited: Sequence[int] = (), poi_id: int | None = None,
             message: str = "") -> Progress:
        self.seq += 1
        if len(message) > _MAX_MESSAGE_CHARS:
            message = message[:_MAX_MESSAGE_CHARS - 3] + "..."
        return Progress(uav=self.uav, mission_id=self.mission_id, revision=self.revision,
                        seq=self.seq, event=event, state=state, poi_id=poi_id,
                        visited=tuple(visited), message=message,
                        t_s=max(0.0, t_s) if math.isfinite(t_s) else 0.0,
                        sent_unix_s=max(0.0, sent_unix_s))


class FlightReporter:
    """The agent's state and the Progress messages announcing it, sent through ``send``.

    ``poi_ids``: the tour's PoIs in flight order; ``clock``: the vehicle time (s) of the
    messages' ``t_s``; ``wall``: the wall clock (Unix s) of their ``sent_unix_s``. Once the
    state is ``done`` or ``failed`` nothing more is sent.
    """

    def __init__(self, log: ProgressLog, poi_ids: Sequence[int],
                 send: Callable[[Progress], None], clock: Callable[[], float],
                 wall: Callable[[], float]) -> None:
        self.log = log
        self.poi_ids = tuple(poi_ids)
        self._send, self._clock, self._wall = send, clock, wall
        self.state: State = "waiting"
        self.visited: list[int] = []
        self._announced = False  # a first message was sent (the initial ``waiting``)
        self._seen_armed = False
        self._resume_to: State = "flying"  # the state a pause left

    @property
    def finished(self) -> bool:
        return self.state in _TERMINAL

    def _put(self, event: str, *, poi_id: int | None = None, message: str = "") -> None:
        self._announced = True
        self._send(self.log.make(event, self.state, t_s=self._clock(),
                                 sent_unix_s=self._wall(), visited=self.visited,
                                 poi_id=poi_id, message=message))

    def set_state(self, state: State, message: str = "") -> None:
        """Enter ``state`` (one ``"state"`` message; none if already there, except the
        very first message, which announces the initial ``waiting``)."""
        if self.finished or (state == self.state and self._announced):
            return
        if self.state == "paused" and state in ("uploading", "ready"):
            self._resume_to = state  # the preparations go on quietly while paused
            return
        if state == "failed":
            self.fail(message)
            return
        self.state = state
        self._put("state", message=message)

    def warning(self, message: str) -> None:
        if not self.finished:
            self._put("warning", message=message)

    def fail(self, message: str) -> None:
        """The run failed: one ``"failed"`` event in state ``failed``, with the message."""
        if not self.finished:
            self.state = "failed"
            self._put("failed", message=message)

    def merge_visited(self, ids: Sequence[int]) -> None:
        """PoIs reached so far (in order): one ``"visited"`` event per new one; once every
        PoI of the tour is visited while flying, the state becomes ``returning``."""
        for poi in ids:
            if self.finished or poi in self.visited:
                continue
            self.visited.append(int(poi))
            self._put("visited", poi_id=int(poi),
                      message=f"PoI {len(self.visited)}/{len(self.poi_ids)} visited")
        if self.state == "flying" and self.poi_ids and \
                set(self.poi_ids) <= set(self.visited):
            self.set_state("returning", "every PoI visited; RTL")

    # ---- inputs from the flight ---------------------------------------------------------------

    def on_line(self, line: str) -> None:
        """A progress line of :func:`~uavcov.onboard.fly.fly`: ``warning: ...`` becomes a
        warning; ``fault: ...`` a warning and the state ``returning`` (the vehicle is sent,
        or goes, home); ``paused...`` the state ``paused`` and ``resumed: ...`` the state
        the pause left; ``recalled by the operator...`` ``returning``."""
        if line.startswith("paused"):
            if self.state in _PAUSABLE:
                self._resume_to = self.state
                self.set_state("paused", line)
        elif line.startswith("resumed: "):
            if self.state == "paused":
                self.set_state(self._resume_to, line)
        elif line.startswith("recalled by the operator"):
            if self.state in ("ready", "flying", "paused"):
                self.set_state("returning", line)
        elif line.startswith("holding over the base"):
            self.set_state("holding", line)
        elif (self.state == "holding" and line.endswith("; RTL")) or \
                line.startswith("the vehicle left the hold"):
            self.set_state("landing", line)
        elif line.startswith("warning: "):
            self.warning(line[len("warning: "):])
        elif line.startswith("fault: "):
            self.warning(line)
            if self.state in ("flying", "ready", "holding", "paused"):
                self.set_state("returning", line)

    def on_record(self, record: TelemetryRecord) -> None:
        """A filtered telemetry record: its ``visited`` list."""
        self.merge_visited(record.visited)

    def on_sample(self, sample: TelemetrySample) -> None:
        """A raw vehicle sample: landed and disarmed while returning -> ``landed``."""
        if self.state in ("flying", "paused", "returning", "holding", "landing") and \
                sample.armed:
            self._seen_armed = True
        if self.state in ("returning", "landing") and self._seen_armed and \
                not sample.armed and \
                (sample.landed if sample.landed is not None else sample.rel_alt_m < 1.0):
            self.set_state("landed", "landed and disarmed")

    def sortie_landed(self, outcome: Outcome, next_index: int, pois_left: int) -> None:
        """A sortie ended, landed and disarmed, with ``pois_left`` PoIs still to fly:
        ``landed``, then ``swapping`` (waiting for the battery of sortie ``next_index``)."""
        self.merge_visited(outcome.visited_poi_ids)
        self.set_state("landed", "landed and disarmed" if outcome.ok else outcome.message)
        self.set_state("swapping", f"waiting for a battery swap: sortie {next_index} next, "
                                   f"{pois_left} PoIs left")
        self._seen_armed = False

    def finish(self, outcome: Outcome) -> None:
        """The flight's outcome: ``landed`` then ``done``, ``recalled`` (the operator's rtl:
        its message says how many PoIs were visited), or ``failed`` with its message."""
        self.merge_visited(outcome.visited_poi_ids)
        if outcome.recalled:
            self.set_state("recalled", outcome.message)
        elif outcome.ok:
            self.set_state("landed", "landed and disarmed")
            self.set_state("done", f"{len(self.visited)}/{len(self.poi_ids)} PoIs visited, "
                                   "landed and disarmed")
        else:
            self.fail(outcome.message)


class ReportingAutopilot:
    """An :class:`~uavcov.onboard.autopilot.base.Autopilot` proxy that tells ``reporter``
    what the flight does, and holds the take-off for ``takeoff_delay_s`` vehicle seconds.

    ``upload_mission`` -> ``uploading``; ``wait_ready`` -> ``ready`` once the vehicle is
    ready, then keeps polling it (the events are handed out by the next :meth:`poll`) until
    ``takeoff_delay_s`` have passed on ``clock`` (vehicle seconds), ``deadline()`` is True
    or the link is lost; ``arm_and_takeoff`` accepted -> ``flying``; ``return_to_launch``
    -> ``returning``; every sample polled goes to ``reporter.on_sample``. ``speedup``
    (vehicle s per wall s) converts the remaining delay into a wall poll timeout.
    ``gate()`` is asked before each poll of the stagger (the agent answers its commands
    there): ``hold`` stops the stagger clock (paused), ``stop`` ends the wait at once
    (recalled before take-off).
    """

    def __init__(self, inner: Autopilot, reporter: FlightReporter, clock: Callable[[], float],
                 *, takeoff_delay_s: float = 0.0, speedup: float = 1.0, poll_s: float = 0.2,
                 deadline: Callable[[], bool] = lambda: False,
                 gate: Callable[[], Gate] = lambda: "go") -> None:
        self.inner = inner
        self._gate = gate
        self.reporter = reporter
        self._clock = clock
        self.takeoff_delay_s = takeoff_delay_s
        self._speedup = speedup
        self._poll_s = poll_s
        self._deadline = deadline
        self._pending: list[VehicleEvent] = []

    def wait_ready(self, timeout_s: float) -> None:
        self.inner.wait_ready(timeout_s)
        delay = self.takeoff_delay_s
        self.reporter.set_state("ready", f"ready; take-off in {delay:g} s" if delay > 0
                                else "ready")
        waited, last, running = 0.0, self._clock(), True  # vehicle s of stagger run
        while not self._deadline():
            gate = self._gate()
            now = self._clock()
            if running:  # the time since the last look counts unless it was paused
                waited += now - last
            last, running = now, gate == "go"
            if gate == "stop":
                break
            left = delay - waited
            if left <= 0:
                break
            events = self.inner.poll(max(0.0, min(self._poll_s, left / self._speedup)))
            self._pending += events
            if any(isinstance(ev, LinkLost) for ev in events):
                break

    def upload_mission(self, items: Sequence[MissionItem]) -> None:
        if self.reporter.state in ("waiting", "solving", "swapping"):  # not a re-plan
            self.reporter.set_state("uploading")
        self.inner.upload_mission(items)

    def status(self) -> VehicleStatus:
        return self.inner.status()

    def download_mission(self) -> StoredMission:
        return self.inner.download_mission()

    def upload_fence(self, polygons: Sequence[FencePolygon]) -> None:
        self.inner.upload_fence(polygons)

    def enable_fence(self, enabled: bool) -> None:
        self.inner.enable_fence(enabled)

    def arm_and_takeoff(self, alt_m: float) -> None:
        self.inner.arm_and_takeoff(alt_m)
        self.reporter.set_state("flying", f"armed, taking off to {alt_m:g} m")

    def start_mission(self) -> None:
        self.inner.start_mission()

    def pause(self) -> None:
        self.inner.pause()

    def set_current(self, seq: int) -> None:
        self.inner.set_current(seq)

    def return_to_launch(self) -> None:
        if self.reporter.state in ("ready", "flying", "paused"):
            self.reporter.set_state("returning", "RTL commanded")
        self.inner.return_to_launch()

    def poll(self, timeout_s: float) -> list[VehicleEvent]:
        if self._pending:
            events, self._pending = self._pending, []
        else:
            events = self.inner.poll(timeout_s)
        for ev in events:
            if isinstance(ev, TelemetrySample):
                self.reporter.on_sample(ev)
        return events

    def close(self) -> None:
        self.inner.close()

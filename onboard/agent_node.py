"""``uav-agent --id N``: the networked agent (the I/O shell and composition root).

:func:`main_agent` opens the Zenoh bus (client mode, ``--connect`` endpoints, retrying
until the ground's router answers), then :func:`run_agent` does the work over any
:class:`~uavcov.common.bus.Bus`:

1. subscribes to ``<ns>/uav/N/assignment``, then declares the liveliness token
   ``<ns>/alive/uav/N`` (so an assignment put once the token is seen is received);
2. queries the assignment key as well (a late joiner gets it from the ground's
   queryable; the query is repeated every ``requery_s`` while nothing valid came). An
   invalid payload is logged (key, field, problem) and dropped. It waits with no limit
   but ``--timeout``;
3. publishes Progress ``waiting`` (assignment received) and ``solving``, solves the tour
   onboard (:func:`~uavcov.onboard.agent.solve_assignment`) and publishes the Tour;
4. connects to the vehicle; an armed one (this agent restarted mid-flight) is resumed:
   its mission is read back, mapped to the assignment's PoIs
   (:func:`~uavcov.onboard.agent.mission_from_vehicle`) and flown on from its current
   item, without an upload (docs/flight.md, "Agent restart"; a second Tour gives the
   vehicle's order if it differs); a disarmed one gets the solved tour. It flies with
   :func:`~uavcov.onboard.fly.fly` on the built-in simulator (home at the
   base) or ``--mavlink URL``, through :class:`~uavcov.onboard.agent.ReportingAutopilot`
   (states, take-off stagger); every telemetry record goes out as a Telemetry message,
   every state change, visited PoI and warning as a Progress message, every photo the
   vehicle confirmed as a Capture message on ``<ns>/uav/N/capture`` (with the PoI it
   shows, as the flight's core matched it: :mod:`~uavcov.onboard.captures`). Every
   Progress and Capture goes through the on-disk outbox (:mod:`~uavcov.onboard.outbox`,
   ``--store-dir``) before the bus: while the ground's liveliness is gone nothing is put
   (telemetry neither) and a decimated track is kept; when it is back, everything kept
   of the mission is put again in order, then the track as Track messages on
   ``<ns>/uav/N/track``, then live telemetry resumes. A restarted agent numbers its
   Progress on from the outbox and delivers what it kept before its first message;
5. from the assignment on, it subscribes to ``<ns>/uav/N/command`` and answers every
   command for this UAV and mission with one CommandAck on ``<ns>/uav/N/ack`` (again,
   with the same answer, for a resend of the same ``seq`` and command; applied once):
   ``land`` (the landing clearance), the operator's ``rtl``, ``pause`` and ``resume``
   (:class:`~uavcov.onboard.command_desk.CommandDesk`,
   :meth:`~uavcov.onboard.flight.FlightCore.command`). Before the flight's core exists
   they are answered at once as a UAV on the ground would be, and replayed into the core
   when it starts; an ``rtl`` then means no flight at all;
5b. with an energy model (``Assignment.energy``) the PoIs are split into sorties
   (:mod:`~uavcov.onboard.sortie_run`) and flown one after the other on the same
   vehicle link: each sortie is announced on ``<ns>/uav/N/sortie`` when it starts and
   when it ends (with the energy the battery gave), and between two the UAV is
   ``swapping`` on its pad until the battery is swapped (the operator's
   ``battery_swapped``, or a fresh battery seen: :class:`~uavcov.onboard.sortie_book.SwapWait`);
   an earlier run's visited PoIs and sorties, read back from the outbox, are not flown
   again;
6. after the last Progress (``done``, ``recalled`` or ``failed``) it queries the ground's assignment
   queryable once more before returning, and :func:`main_agent` then closes the session.
   What that relies on: the query leaves on the same client -> router link and at the
   same priority (Zenoh's default, DATA) as the puts before it, and a link delivers in
   order, so a reply means the router has the last Progress; without a ground, the query
   ends at once (no queryable) or after ``flush_timeout_s``. If the ground's token is
   gone then, it first waits up to ``final_wait_s`` for it and delivers what was kept.
   Closing the session then drops the liveliness token.

Exit status: 0 when the flight succeeded (every PoI visited, landed, disarmed), when the
operator recalled it (``rtl``: landed and disarmed, or never flown; state ``recalled``),
when the assignment had no PoI, or on Ctrl-C / SIGTERM before an assignment arrived; 1 on a flight
failure, an interrupt after the assignment, or ``--timeout``; 2 on bad input
(:class:`~uavcov.common.errors.InputError`: options, an assignment that cannot be routed).
"""

from __future__ import annotations

import contextlib
import dataclasses
import gc
import logging
import queue
import signal
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING

import numpy as np
import shapely

from uavcov.common.bus import Bus
from uavcov.common.errors import InputError, UavcovError
from uavcov.common.geometry import FloatArray
from uavcov.common.keys import DEFAULT_NAMESPACE, KeySpace
from uavcov.common.planning.progress import ProgressFn
from uavcov.common.planning.routing import solve_open_route
from uavcov.common.planning.sorties import SortiePlan
from uavcov.common.schema import (
    Assignment,
    Progress,
    SchemaError,
    Sortie,
    Tour,
    decode_as,
    encode,
)

from .agent import (
    FlightReporter,
    Gate,
    ProgressLog,
    ReportingAutopilot,
    decode_assignment,
    mission_from_assignment,
    mission_from_vehicle,
    resumed_tour_message,
    route_rng,
    routing_settings,
    solve_assignment,
    telemetry_message,
    tour_message,
)
from .autopilot.base import Autopilot, AutopilotError, ItemKind
from .autopilot.readiness import READY_TIMEOUT_S
from .captures import CapturePublisher
from .command_desk import CommandDesk
from .flight import Action, FlightCore, FlightLimits, FlightMission, Outcome
from .outbox import DEFAULT_MAX_RECORDS, Courier, Outbox, store_path
from .sortie_book import SortieBook, SwapWait, restored
from .sortie_run import SortieRun

if TYPE_CHECKING:
    from .fly import DeferredTracker
    from .telemetry import TelemetryRecord

__all__ = ["DEFAULT_CONNECT", "AgentOptions", "AutopilotFactory", "check_options", "main_agent",
           "run_agent"]

log = logging.getLogger("uavcov.onboard.agent")

#: the deceleration (m/s^2) an in-flight re-plan assumes of the vehicle: ArduCopter's
#: WPNAV_ACCEL default (250 cm/s/s), the built-in simulator's ``accel_mps2``
BRAKE_MPS2 = 2.5

#: Where the ground station's Zenoh router listens by default.
DEFAULT_CONNECT = "tcp/127.0.0.1:7447"

AutopilotFactory = Callable[[FlightMission], contextlib.AbstractContextManager[Autopilot]]
"""``factory(mission)``: a context manager yielding the connected vehicle (and stopping
whatever it started); AutopilotError when it cannot."""


@dataclass(frozen=True)
class AgentOptions:
    """``connect``: Zenoh endpoints of the ground's router; ``zenoh_config``: a Zenoh JSON5
    file (TLS, credentials...); ``mavlink``: autopilot URL, None = the built-in simulator
    (``sim_args`` extra flags); ``speedup``: vehicle seconds per wall second;
    ``timeout_s``: wall limit of the whole run (waiting included), None = none;
    ``ready_timeout_s``: wall seconds to wait for a booting vehicle (as ``fly``'s);
    ``store_dir``: the folder of the on-disk outbox (``uav-<id>.db``; None = kept in
    memory only, nothing survives a restart), ``store_max_records`` its bound."""

    uav_id: int
    connect: tuple[str, ...] = (DEFAULT_CONNECT,)
    zenoh_config: Path | None = None
    namespace: str = DEFAULT_NAMESPACE
    mavlink: str | None = None
    speedup: float = 1.0
    sim_args: tuple[str, ...] = ()
    timeout_s: float | None = None
    ready_timeout_s: float = READY_TIMEOUT_S
    store_dir: Path | None = None
    store_max_records: int = DEFAULT_MAX_RECORDS


def check_options(opts: AgentOptions) -> KeySpace:
    """The key space of ``opts``; InputError naming the flag for a bad option."""
    if opts.uav_id < 1:
        raise InputError("command line", "--id", f"{opts.uav_id} is not a UAV id (>= 1)")
    if not opts.speedup > 0:
        raise InputError("command line", "--speedup", f"{opts.speedup} must be positive")
    if opts.timeout_s is not None and not opts.timeout_s > 0:
        raise InputError("command line", "--timeout", f"{opts.timeout_s} must be positive")
    if not opts.ready_timeout_s > 0:
        raise InputError("command line", "--ready-timeout",
                         f"{opts.ready_timeout_s} must be positive")
    try:
        keys = KeySpace(opts.namespace)
    except ValueError as exc:
        raise InputError("command line", "--namespace", str(exc)) from None
    if opts.zenoh_config is not None and not opts.zenoh_config.is_file():
        raise InputError(str(opts.zenoh_config), "--zenoh-config", "no such file")
    if opts.store_max_records < 1:
        raise InputError("command line", "--store-max-records",
                         f"{opts.store_max_records} must be at least 1")
    if opts.store_dir is not None:
        if opts.store_dir.exists() and not opts.store_dir.is_dir():
            raise InputError(str(opts.store_dir), "--store-dir", "is not a folder")
        db = store_path(opts.store_dir, opts.uav_id)
        if db.exists() and not db.is_file():
            raise InputError(str(db), "--store-dir", "is not a file")
    if opts.mavlink is not None:
        from .autopilot.mavlink import pymavlink_device

        pymavlink_device(opts.mavlink)  # a bad URL is bad input (exit 2)
    return keys


# ---- the agent over any bus -------------------------------------------------------------------


class _Inbox:
    """Valid assignments from the bus threads to the main thread; invalid ones are logged
    and dropped."""

    def __init__(self, uav_id: int) -> None:
        self.uav_id = uav_id
        self.queue: queue.Queue[Assignment] = queue.Queue()
        self.taken: Assignment | None = None
        self._lock = threading.Lock()
        self._newer: Assignment | None = None  # the latest re-plan not yet flown

    def take_newer(self) -> Assignment | None:
        """The newest revision of the current mission received since the last call."""
        with self._lock:
            newer, self._newer = self._newer, None
        return newer

    def offer(self, key: str, payload: bytes) -> None:
        try:
            a = decode_assignment(payload, key, self.uav_id)
        except SchemaError as exc:
            log.warning("invalid assignment dropped: %s", exc, extra={
                "uav": self.uav_id, "key": exc.source, "field": exc.field,
                "problem": exc.problem})
            return
        taken = self.taken
        if taken is not None:
            with self._lock:
                latest = self._newer or taken
                if a.mission_id == taken.mission_id and a.revision > latest.revision:
                    self._newer = a
                    log.info("re-plan received", extra={
                        "uav": self.uav_id, "revision": a.revision, "pois": len(a.poi_ids)})
                    return
            log.info("assignment ignored: not newer than the one flown", extra={
                "uav": self.uav_id, "key": key, "mission_id": a.mission_id,
                "revision": a.revision, "current_revision": latest.revision})
            return
        self.queue.put(a)


def _wait_assignment(bus: Bus, keys: KeySpace, inbox: _Inbox, expired: Callable[[], bool],
                     monotonic: Callable[[], float], query_timeout_s: float,
                     requery_s: float) -> Assignment | None:
    """The first valid assignment, or the newest of those received together (None once
    ``expired()``); queries now and then."""
    key = keys.assignment(inbox.uav_id)
    next_query = monotonic()
    logged = False
    while not expired():
        if monotonic() >= next_query:
            for reply_key, payload in bus.query(key, query_timeout_s):
                inbox.offer(reply_key, payload)
            next_query = monotonic() + requery_s
        try:
            first = inbox.queue.get(timeout=0.2)
        except queue.Empty:
            if not logged:
                log.info("waiting for an assignment", extra={"uav": inbox.uav_id, "key": key})
                logged = True
            continue
        return _newest(first, inbox.queue)
    return None


def _newest(first: Assignment, more: queue.Queue[Assignment]) -> Assignment:
    """The assignment to fly among ``first`` and those queued behind it: the highest
    revision of the latest mission received (a ground station may put a UAV's old
    revision and its re-plan back to back, e.g. when a lost UAV's agent returns)."""
    best = first
    while True:
        try:
            a = more.get_nowait()
        except queue.Empty:
            return best
        if a.mission_id != best.mission_id or a.revision >= best.revision:
            best = a


def run_agent(bus: Bus, opts: AgentOptions, connect_autopilot: AutopilotFactory, *,
              clock: Callable[[], float] | None = None, wall: Callable[[], float] = time.time,
              monotonic: Callable[[], float] = time.monotonic,
              limits: FlightLimits | None = None, query_timeout_s: float = 2.0,
              requery_s: float = 1.0, flush_timeout_s: float = 2.0,
              final_wait_s: float = 30.0,
              on_flight_start: Callable[[], None] = lambda: None) -> int:
    """The agent's whole run on ``bus`` (see the module docstring); the exit status.

    ``connect_autopilot(mission)`` gives the vehicle; ``clock`` the vehicle time (s),
    default wall seconds since the start x ``opts.speedup``; ``wall`` the Unix time of the
    messages' ``sent_unix_s``; ``on_flight_start`` runs once the vehicle is connected.
    Raises InputError for bad options (an outbox that cannot be opened included); the
    caller closes ``bus``.
    """
    keys = check_options(opts)
    path = None if opts.store_dir is None else store_path(opts.store_dir, opts.uav_id)
    outbox = Outbox(path, max_records=opts.store_max_records, wall=wall, uav=opts.uav_id)
    try:
        return _run(bus, opts, keys, outbox, connect_autopilot, clock=clock, wall=wall,
                    monotonic=monotonic, limits=limits, query_timeout_s=query_timeout_s,
                    requery_s=requery_s, flush_timeout_s=flush_timeout_s,
                    final_wait_s=final_wait_s, on_flight_start=on_flight_start)
    finally:
        outbox.close()


def _run(bus: Bus, opts: AgentOptions, keys: KeySpace, outbox: Outbox,
         connect_autopilot: AutopilotFactory, *, clock: Callable[[], float] | None,
         wall: Callable[[], float], monotonic: Callable[[], float],
         limits: FlightLimits | None, query_timeout_s: float, requery_s: float,
         flush_timeout_s: float, final_wait_s: float,
         on_flight_start: Callable[[], None]) -> int:
    """:func:`run_agent` with its outbox open."""
    uav = opts.uav_id
    started = monotonic()
    vehicle_clock = clock or (lambda: (monotonic() - started) * opts.speedup)

    def expired() -> bool:
        return opts.timeout_s is not None and monotonic() - started > opts.timeout_s

    inbox = _Inbox(uav)
    sub = bus.subscribe(keys.assignment(uav), inbox.offer)
    bus.declare_alive(keys.alive_uav(uav))  # after subscribing: a put seen alive arrives
    try:
        a = _wait_assignment(bus, keys, inbox, expired, monotonic, query_timeout_s, requery_s)
    except KeyboardInterrupt:
        log.info("interrupted while waiting for an assignment", extra={"uav": uav})
        sub.undeclare()
        return 0
    if a is None:
        log.error("timeout: no assignment within %g s", opts.timeout_s, extra={"uav": uav})
        sub.undeclare()
        return 1
    inbox.taken = a
    log.info("assignment received", extra={
        "uav": uav, "mission": a.mission, "mission_id": a.mission_id, "revision": a.revision,
        "pois": len(a.poi_ids), "takeoff_delay_s": a.takeoff_delay_s, "seed": a.seed})

    desk = CommandDesk(a, lambda ack: bus.put(keys.ack(uav), encode(ack)), wall)
    ground = _GroundWatch(on_back=desk.forget)
    courier = Courier(outbox, uav, a.mission_id, keys, bus.put, ground_gone=ground.gone,
                      ground_back=ground.take_back, wall=wall)
    kept = outbox.count(a.mission_id)
    if kept:  # an earlier run of this agent flew this mission: what it kept goes first
        courier.back(f"{kept} records kept by an earlier run of this agent")
        courier.drain()

    def send(p: Progress) -> None:
        courier.send(p)
        log.info("progress %d: %s %s", p.seq, p.event, p.state, extra={
            "uav": uav, "seq": p.seq, "event": p.event, "state": p.state, "poi_id": p.poi_id,
            "text": p.message})

    first = outbox.last_seq("progress", a.mission_id)
    if first:
        log.info("progress numbered on from the outbox", extra={
            "uav": uav, "mission_id": a.mission_id, "last_seq": first})
    reporter = FlightReporter(ProgressLog(uav, a.mission_id, a.revision, first), (), send,
                              vehicle_clock, wall)
    commands = bus.subscribe(keys.command(uav), desk.offer)
    watch = bus.watch_alive(keys.alive_ground(), ground.on_alive)
    try:
        status = _work(bus, keys, opts, a, reporter, connect_autopilot, vehicle_clock,
                       expired, wall, limits, courier, inbox, desk, on_flight_start)
    except KeyboardInterrupt:
        reporter.fail("interrupted")
        status = 1
    except InputError as exc:
        reporter.fail(str(exc))
        raise
    finally:
        sub.undeclare()
        commands.undeclare()
        if ground.gone():
            log.info("waiting for the ground station to come back before exiting",
                     extra={"uav": uav, "timeout_s": final_wait_s})
            ground.alive.wait(final_wait_s)
        courier.finish()
        watch.undeclare()
        _flush(bus, keys, uav, flush_timeout_s)
    return status


class _GroundWatch:
    """The ground station's liveliness: ``alive`` while its token exists; ``back`` set
    when it reappears after having gone (a link back, or a restarted ground station,
    whose command numbering starts again: ``on_back`` runs then). Set by the bus thread,
    read by the main thread (:meth:`gone`, :meth:`take_back`)."""

    def __init__(self, on_back: Callable[[], None] = lambda: None) -> None:
        self.alive = threading.Event()
        self.back = threading.Event()
        self.seen = False
        self._gone = False
        self._on_back = on_back

    def on_alive(self, key: str, alive: bool) -> None:
        if alive:
            self.seen = True
            if self._gone:
                self._gone = False
                self.back.set()  # before alive: whoever sees it alive again sees it back
                self._on_back()
            self.alive.set()
        else:
            self.alive.clear()
            self._gone = True

    def gone(self) -> bool:
        """Its token was seen and is gone now."""
        return self.seen and not self.alive.is_set()

    def take_back(self) -> bool:
        """Whether it came back since the last call (True once per return)."""
        if not self.back.is_set():
            return False
        self.back.clear()
        return True


def _work(bus: Bus, keys: KeySpace, opts: AgentOptions, a: Assignment, reporter: FlightReporter,
          connect_autopilot: AutopilotFactory, clock: Callable[[], float],
          expired: Callable[[], bool], wall: Callable[[], float],
          limits: FlightLimits | None, courier: Courier, inbox: _Inbox,
          desk: CommandDesk, on_flight_start: Callable[[], None]) -> int:
    """Solve, publish the tour, fly (amending the mission in flight on a re-plan, taking
    the commands ``desk`` collects, reporting through ``courier``); with an energy model,
    sortie after sortie with a battery swap on the pad between two; the exit status: 0
    also when recalled."""
    uav = opts.uav_id
    reporter.set_state("waiting", f"assignment revision {a.revision} received: "
                                  f"{len(a.poi_ids)} PoIs")
    reporter.set_state("solving")
    if a.ga == "enhanced":
        from uavcov.common.solver_warmup import load_kernels_saying

        load_kernels_saying(log)  # the first solve after install compiles them: said so
        from uavcov.common.planning.tsp_kernels import warm_up

        warm_up()  # runs them once, so solve_s measures the solve only
    from uavcov.common.progress_view import ProgressView

    run: SortieRun | None = None
    book: SortieBook | None = None
    # a long solve shows a bar on a terminal, else a log line every 2 s
    with ProgressView(f"route UAV {uav}", "generation", unit="gen", logger=log) as progress:
        if a.energy is None:
            route = solve_assignment(a, route_rng(a), keys.assignment(uav), progress)
            tour = tour_message(a, route)
            order = route.poi_order
        else:
            run, book = _sorties_from(a, courier.outbox, reporter, keys.assignment(uav),
                                      progress)
            tour = run.tour()
            order = run.plan.poi_order
    log.info("tour solved", extra={"uav": uav, "pois": len(tour.poi_order),
                                   "length_m": round(tour.length_m, 1),
                                   "solve_s": round(tour.solve_s, 4),
                                   "generations": tour.generations,
                                   "sorties": None if run is None else run.plan.count})
    reporter.poi_ids = tuple(reporter.visited) + order
    bus.put(keys.tour(uav), encode(tour))  # at once: the ground waits for every tour
    if not order:
        reporter.set_state("done", "no PoI assigned: nothing to fly" if run is None else
                           "every PoI visited by an earlier run: nothing to fly")
        return 0
    if desk.early.outcome is not None:  # the operator's rtl came first: no flight at all
        reporter.finish(desk.early.outcome)
        desk.close(clock())
        return 0
    mission = mission_from_assignment(a, route.path_m, route.path_poi) if run is None \
        else run.mission()

    from uavcov.common.geometry import EnuFrame

    from .fly import DeferredTracker, fly, telemetry_filter
    from .telemetry import TelemetryTracker

    tracker = DeferredTracker(lambda: TelemetryTracker(
        EnuFrame(mission.home_lat_deg, mission.home_lon_deg), telemetry_filter(), uav=uav,
        mission=a.mission))
    # built before the link comes up: a fleet's agents importing the filter (scipy) while
    # their links start would starve them into missing their vehicles' heartbeats
    tracker.wait()
    frame = EnuFrame(a.origin_lat_deg, a.origin_lon_deg, a.origin_alt_m)
    last_fix: list[TelemetryRecord] = []
    # the flight's core (one per sortie), once it exists, with what sends its photos
    cores: list[tuple[FlightCore, CapturePublisher]] = []

    def publish(record: TelemetryRecord) -> None:
        # kept for the track when due; put only while the ground is reachable (a catch-up
        # after an outage goes first: a batch of what was kept per record)
        if courier.telemetry(record.t_s, record.lat_deg, record.lon_deg, record.alt_m,
                             len(record.visited)):
            bus.put(keys.telemetry(uav),
                    encode(telemetry_message(record, a.mission_id, wall())))
        for c, photos in cores:
            photos.send_new(c.capture_matches)
        last_fix[:] = [record]
        if book is not None:
            book.note_battery(record.battery_pct)
        reporter.on_record(record)

    def emit(line: str) -> None:
        # reported before it is logged (a log reader sees it made), a visit as soon as the
        # flight knows it, not with the next telemetry record
        if cores:
            reporter.merge_visited(cores[-1][0].visited_poi_ids)
        reporter.on_line(line)
        log.info(line, extra={"uav": uav})

    def take_commands() -> list[str]:
        return desk.handle(clock())

    amending: list[Assignment] = []  # the re-plan being flown in (for recheck)

    def here_enu(newer: Assignment) -> tuple[FloatArray, FloatArray]:
        """Where the vehicle is (ENU m) and where it would stop, braking now on its way (a
        re-plan starts there: a vehicle at speed cannot turn on the spot); its pad twice
        before any telemetry."""
        if not last_fix:
            pad = np.asarray(newer.pad_enu_m, dtype=float)
            return pad, pad
        fix = last_fix[0]
        here = frame.to_enu(fix.lat_deg, fix.lon_deg)[0, :2]
        vel = np.asarray(fix.vel_enu_mps[:2], dtype=float)
        return here, here + vel * float(np.hypot(*vel)) / (2.0 * BRAKE_MPS2)

    def solve_from(newer: Assignment, here: FloatArray) -> FlightMission | None:
        """The mission from ``here`` through ``newer``'s PoIs not yet visited to the pad
        (its Tour published), or None (a warning) if it cannot be flown."""
        todo = [(i, p) for i, p in zip(newer.poi_ids, newer.pois_enu_m, strict=True)
                if i not in reporter.visited]
        try:
            route = solve_open_route(here, newer.pad_enu_m, [p for _, p in todo],
                                     [i for i, _ in todo], newer.no_fly_enu_m,
                                     routing_settings(newer), route_rng(newer))
        except ValueError as exc:
            reporter.warning(f"re-plan revision {newer.revision} not flown: {exc}")
            return None
        bus.put(keys.tour(uav), encode(tour_message(newer, route)))
        reporter.log.revision = newer.revision
        reporter.poi_ids = tuple(reporter.visited) + route.poi_order
        reporter.set_state("flying", f"re-plan revision {newer.revision}: "
                                     f"{len(route.poi_order)} PoIs to go")
        log.info("re-plan solved", extra={"uav": uav, "revision": newer.revision,
                                          "pois": len(route.poi_order),
                                          "length_m": round(route.length_m, 1)})
        return mission_from_assignment(newer, route.path_m, route.path_poi, takeoff=False)

    def amend() -> FlightMission | None:
        """A re-plan received: the mission from here (:func:`solve_from`), or None; a
        sortie flies on as it is (the re-plan is taken on the pad)."""
        newer = inbox.take_newer()
        if newer is None:
            return None
        if run is not None:
            run.newer = newer
            emit(f"re-plan revision {newer.revision} received: taken after this sortie")
            return None
        amending[:] = [newer]
        return solve_from(newer, here_enu(newer)[1])

    def recheck(uploaded: FlightMission) -> FlightMission | None:
        """The re-plan solved again from where the vehicle would stop now if its turn onto
        the uploaded mission's first waypoint (the triangle of where it is, where it would
        stop and that waypoint) crosses a no-fly zone: it flew on while the route was
        solved and uploaded. None when the turn is clear."""
        if not amending or not last_fix:
            return None
        newer = amending[0]
        first = next((it for it in uploaded.items if it.kind is ItemKind.WAYPOINT), None)
        if first is None:
            return None
        here, stop = here_enu(newer)
        turn = shapely.MultiPoint([here, stop, frame.to_enu(first.lat_deg, first.lon_deg)[0, :2]])
        if not any(turn.convex_hull.intersects(shapely.Polygon(ring))
                   for ring in newer.no_fly_enu_m):
            return None
        log.info("re-plan solved again from where the vehicle is now: its turn onto the "
                 "first leg would cross a no-fly zone",
                 extra={"uav": uav, "revision": newer.revision})
        return solve_from(newer, stop)

    def battery() -> float | None:
        return last_fix[0].battery_pct if last_fix else None

    emit(f"flying {len(mission.poi_ids)} PoIs ({len(mission.items)} mission items) from "
         f"{mission.home_lat_deg:.6f}, {mission.home_lon_deg:.6f}, take-off delay "
         f"{a.takeoff_delay_s:g} s" + ("" if run is None else
                                       f", sortie {book.last_index + 1 if book else 1} "
                                       f"({run.plan.count} planned)"))
    flown = mission
    outcome = Outcome(False, "no flight", ())
    try:
        with connect_autopilot(mission) as vehicle:
            on_flight_start()
            first, over = True, False
            if run is not None and book is not None and book.last_index \
                    and not vehicle.status().armed:
                # an earlier run of this agent flew sorties and the vehicle is on its pad:
                # its battery may be the one that came back
                ends = _swap_first(vehicle, run, book, reporter, desk, inbox, tracker,
                                   publish, take_commands, emit, expired, bus, keys, clock)
                if ends is not None:
                    outcome, over = ends, True
                else:
                    mission = run.mission()
            while not over:
                if first:
                    core = _start_or_resume(vehicle, a, mission, limits, clock(), emit,
                                            sortie=run is not None)
                else:
                    core = FlightCore(mission, limits)
                cores.append((core, CapturePublisher(uav, a.mission_id, courier.send)))
                flown = core.mission
                resumed = core.outcome is None and \
                    core.next_action() is not Action.UPLOAD_MISSION
                if resumed:
                    if run is None and flown.poi_ids != tour.poi_order:  # the vehicle's order
                        bus.put(keys.tour(uav), encode(resumed_tour_message(a, flown)))
                    reporter.poi_ids = tuple(reporter.visited) + tuple(
                        p for p in flown.poi_ids if p not in reporter.visited)
                    reporter.set_state("flying", "resumed in flight: "
                                       f"{len(core.visited_poi_ids)}/{len(flown.poi_ids)} "
                                       "PoIs already visited")
                    reporter.merge_visited(core.visited_poi_ids)
                if run is not None and book is not None:
                    _sortie_starts(book, run, core, resumed, reporter, courier, clock, wall,
                                   battery())
                for line in desk.attach(core, clock()):  # what came before the flight
                    emit(line)
                def gate(flying: FlightCore = core) -> Gate:
                    """Between the polls of the take-off stagger: the commands answered."""
                    for line in take_commands():
                        emit(line)
                    return "stop" if flying.outcome is not None else \
                        "hold" if flying.paused else "go"

                proxy = ReportingAutopilot(vehicle, reporter, clock,
                                           takeoff_delay_s=a.takeoff_delay_s if first else 0.0,
                                           speedup=opts.speedup, deadline=expired, gate=gate)
                outcome = fly(core, proxy, clock, emit,
                              ready_timeout_s=opts.ready_timeout_s, deadline=expired,
                              tracker=tracker, publish=publish, amend=amend,
                              recheck=recheck,
                              commands=take_commands)
                first = False
                if run is None or book is None:
                    break
                cores[-1][1].send_new(core.capture_matches)
                reporter.merge_visited(outcome.visited_poi_ids)
                ended = book.end(visited=reporter.visited, t_s=clock(),
                                 battery_pct=battery(), sent_unix_s=wall())
                if ended is not None:
                    courier.send(ended)
                    emit(f"sortie {ended.index} {ended.state}: {len(ended.visited)}/"
                         f"{len(ended.poi_ids)} PoIs, "
                         + ("energy not measured" if ended.used_wh is None else
                            f"{ended.used_wh:.1f} Wh used of {ended.predicted_wh:.1f} "
                            "predicted"))
                if not outcome.landed:
                    break  # a failure on the ground or in the air: the run ends
                new_tour = run.ended(outcome, () if ended is None else ended.visited,
                                     0.0 if ended is None else ended.predicted_wh,
                                     set(reporter.visited))
                if not run.left:
                    outcome = Outcome(True, "every PoI visited; landed and disarmed",
                                      tuple(reporter.visited), landed=True)
                    break
                if new_tour is not None:
                    _publish_split(bus, keys, run, new_tour, reporter, emit)
                reporter.sortie_landed(outcome, book.last_index + 1,
                                       len(run.todo(set(reporter.visited))))
                wait = SwapWait(next_index=book.last_index + 1,
                                pois_left=len(run.todo(set(reporter.visited))),
                                need_pct=run.need_pct, landed_pct=battery())
                for line in desk.attach(wait, clock()):
                    emit(line)
                ends = _wait_for_swap(vehicle, wait, run, inbox, tracker, publish,
                                      take_commands, emit, expired, reporter, bus, keys)
                if ends is not None:
                    outcome = ends
                    break
                mission = run.mission()
                reporter.poi_ids = tuple(reporter.visited) + run.pois
                emit(f"sortie {book.last_index + 1}: {len(run.pois)} PoIs "
                     f"({len(mission.items)} mission items), "
                     f"{run.predicted_wh:.1f} Wh predicted")
    except AutopilotError as exc:
        emit(f"flight failed: {exc}")
        outcome = Outcome(False, str(exc), ())
    for c, photos in cores:  # the photos after the last telemetry
        photos.send_new(c.capture_matches)
    for line in desk.close(clock()):
        emit(line)
    reporter.finish(outcome)
    if outcome.recalled:
        log.info("recalled: %s", outcome.message, extra={"uav": uav})
        return 0
    if outcome.ok:
        total = len(reporter.poi_ids) if run is not None else len(flown.poi_ids)
        emit(f"done: {len(reporter.visited) if run else len(outcome.visited_poi_ids)}/"
             f"{total} PoIs visited, landed and disarmed")
        return 0
    log.error("flight failed: %s", outcome.message, extra={"uav": uav})
    return 1


def _sorties_from(a: Assignment, outbox: Outbox, reporter: FlightReporter, source: str,
                  progress: ProgressFn) -> tuple[SortieRun, SortieBook]:
    """The sorties of energy assignment ``a``: what an earlier run of this agent flew
    (its outbox: PoIs visited, sorties ended, one left open) and the split of the rest."""
    from .sortie_missions import solve_onboard_sorties

    kept = outbox.records(a.mission_id, ("progress", "sortie"))
    prior = restored([decode_as(r.payload, Progress, "outbox") for r in kept
                      if r.kind == "progress"],
                     [decode_as(r.payload, Sortie, "outbox") for r in kept
                      if r.kind == "sortie"])
    mine = set(a.poi_ids)
    reporter.visited = [p for p in prior.visited if p in mine]
    book = SortieBook(a.uav, a.mission_id, None if a.energy is None else a.energy.battery_wh,
                      last_index=prior.last_index, open_sortie=prior.open_sortie)

    def split(asg: Assignment, todo: Sequence[int]) -> SortiePlan:
        return solve_onboard_sorties(asg, todo, route_rng(asg), source, progress)

    run = SortieRun(a, split(a, [p for p in a.poi_ids if p not in set(reporter.visited)]),
                    split, prior.flown)
    if prior.last_index:
        log.info("sorties go on from an earlier run of this agent", extra={
            "uav": a.uav, "last_sortie": prior.last_index, "visited": len(reporter.visited),
            "open": prior.open_sortie is not None})
    return run, book


def _sortie_starts(book: SortieBook, run: SortieRun, core: FlightCore, resumed: bool,
                   reporter: FlightReporter, courier: Courier, clock: Callable[[], float],
                   wall: Callable[[], float], battery_pct: float | None) -> None:
    """A sortie's flight begins: its ``flying`` record (none for a sortie an earlier run
    started and this one resumes in the air); a sortie an earlier run left open while
    the vehicle is back on the ground is ended first."""
    if resumed and book.open is not None:
        return
    if book.open is not None:  # the earlier run's sortie ended while no agent ran
        ended = book.end(visited=reporter.visited, t_s=clock(), battery_pct=None,
                         sent_unix_s=wall())
        if ended is not None:
            courier.send(ended)
            run.flown.append((ended.visited, ended.predicted_wh))
    pois = core.mission.poi_ids if resumed else run.pois
    predicted = run.predicted_wh if not resumed else 0.0
    courier.send(book.start(revision=run.a.revision, poi_ids=pois, predicted_wh=predicted,
                            t_s=clock(), battery_pct=battery_pct, sent_unix_s=wall()))


def _swap_first(vehicle: Autopilot, run: SortieRun, book: SortieBook,
                reporter: FlightReporter, desk: CommandDesk, inbox: _Inbox,
                tracker: DeferredTracker, publish: Callable[[TelemetryRecord], None],
                take_commands: Callable[[], list[str]], emit: Callable[[str], None],
                expired: Callable[[], bool], bus: Bus, keys: KeySpace,
                clock: Callable[[], float]) -> Outcome | None:
    """An agent restarted between two sorties: on the pad until the battery is swapped
    (a fresh one at once), as after a landing; the Outcome that ends the run, or None."""
    left = len(run.todo(set(reporter.visited)))
    reporter.set_state("swapping", f"waiting for a battery swap: sortie "
                                   f"{book.last_index + 1} next, {left} PoIs left "
                                   "(restarted between two sorties)")
    wait = SwapWait(next_index=book.last_index + 1, pois_left=left, need_pct=run.need_pct,
                    landed_pct=None)
    for line in desk.attach(wait, clock()):
        emit(line)
    return _wait_for_swap(vehicle, wait, run, inbox, tracker, publish, take_commands, emit,
                          expired, reporter, bus, keys)


def _publish_split(bus: Bus, keys: KeySpace, run: SortieRun, tour: Tour,
                   reporter: FlightReporter, emit: Callable[[str], None]) -> None:
    """The rest split again: its Tour published, the reports on its revision."""
    reporter.log.revision = run.a.revision
    bus.put(keys.tour(run.a.uav), encode(tour))
    emit(f"the PoIs left split again: {len(run.plan.poi_order)} PoIs in "
         f"{run.plan.count} sorties (revision {run.a.revision})")


def _wait_for_swap(vehicle: Autopilot, wait: SwapWait, run: SortieRun, inbox: _Inbox,
                   tracker: DeferredTracker, publish: Callable[[TelemetryRecord], None],
                   take_commands: Callable[[], list[str]], emit: Callable[[str], None],
                   expired: Callable[[], bool], reporter: FlightReporter, bus: Bus,
                   keys: KeySpace) -> Outcome | None:
    """On the pad until the battery is swapped (None: fly the next sortie), the operator
    recalls the UAV or the run's time is up (the Outcome that ends the run). Telemetry
    goes on; a re-plan is taken at once."""
    from .autopilot.base import TelemetrySample

    emit(f"swapping: waiting for a battery swap before sortie {wait.next_index}"
         + ("" if wait.need_pct is None else f" (it needs {wait.need_pct:.0f} %)"))
    while not wait.over:
        if expired():
            return Outcome(False, "timeout: waiting for a battery swap", tuple(reporter.visited))
        for line in take_commands():
            emit(line)
        newer = inbox.take_newer()
        if newer is not None:
            run.newer = newer
            tour = run.resplit(set(reporter.visited))
            if tour is None:
                return Outcome(True, "every PoI of re-plan revision "
                                     f"{run.a.revision} visited", tuple(reporter.visited),
                               landed=True)
            _publish_split(bus, keys, run, tour, reporter, emit)
            wait.need_pct, wait.pois_left = run.need_pct, len(run.todo(set(reporter.visited)))
        for ev in vehicle.poll(0.2):
            for record in tracker.observe(ev, tuple(reporter.visited)):
                publish(record)
            if isinstance(ev, TelemetrySample):
                for line in wait.observe(armed=ev.armed, battery_pct=ev.battery_pct):
                    emit(line)
    if wait.recalled:
        return Outcome(False, f"recalled while swapping: {wait.pois_left} PoIs left unflown",
                       tuple(reporter.visited), recalled=True, landed=True)
    return None


def _start_or_resume(vehicle: Autopilot, a: Assignment, mission: FlightMission,
                     limits: FlightLimits | None, now_s: float,
                     emit: Callable[[str], None], *, sortie: bool = False) -> FlightCore:
    """The flight's core: a normal start (upload, arm, take off) for a disarmed vehicle;
    for an armed one (this agent restarted mid-flight), the mission read back from the
    vehicle, resumed at its current item without re-uploading. AutopilotError
    (``resume: ...``) when the vehicle flies another mission: it is left alone."""
    status = vehicle.status()
    if not status.armed:
        return FlightCore(mission, limits)
    emit(f"the vehicle is already armed ({status.mode}): reading its mission back")
    stored = vehicle.download_mission()
    try:
        onboard = mission_from_vehicle(a, stored, sortie=sortie)
    except ValueError as exc:
        raise AutopilotError("resume", f"the vehicle (armed, {status.mode}) flies a mission "
                                       f"that is not this assignment's: {exc}; not touching "
                                       "it") from None
    core = FlightCore(onboard, limits)
    for line in core.resume_in_flight(stored.current_seq, status.mode, now_s):
        emit(line)
    return core


def _flush(bus: Bus, keys: KeySpace, uav: int, timeout_s: float) -> None:
    """Wait until the ground has what was put so far (see the module docstring)."""
    with contextlib.suppress(RuntimeError, ValueError, UavcovError):
        bus.query(keys.assignment(uav), timeout_s)


# ---- the process ------------------------------------------------------------------------------


def vehicle_factory(opts: AgentOptions) -> AutopilotFactory:
    """The built-in simulator at the mission's home (or ``opts.mavlink``), through the
    MAVLink adapter, as :func:`~uavcov.onboard.fly.fly`'s ``run_fly`` flies it."""

    @contextlib.contextmanager
    def connect(mission: FlightMission) -> Iterator[Autopilot]:
        from .fly import simulator

        def prepare() -> None:
            from .autopilot import mavlink  # noqa: F401 - loads pymavlink while it boots

        with contextlib.ExitStack() as stack:
            url = opts.mavlink
            if url is None:
                url = stack.enter_context(simulator(mission, opts.speedup, opts.sim_args,
                                                    while_booting=prepare))
                log.info("simulator ready at %s (speedup %g)", url, opts.speedup,
                         extra={"uav": opts.uav_id})
            from .autopilot.mavlink import MavlinkAutopilot, MavlinkTimeouts

            vehicle = stack.enter_context(MavlinkAutopilot(
                url, mission.home_lat_deg, mission.home_lon_deg,
                timeouts=MavlinkTimeouts(ready_s=opts.ready_timeout_s)))
            log.info("connected to %s: %s", url, vehicle.dialect.name,
                     extra={"uav": opts.uav_id, "autopilot": vehicle.dialect.name})
            yield vehicle

    return connect


def _open_bus(opts: AgentOptions, expired: Callable[[], bool]) -> Bus | None:
    """The client session to the ground's router, retried until it answers (None once
    ``expired()``). InputError for bad Zenoh settings."""
    from uavcov.common.zenoh_bus import ZenohSettings, open_bus

    settings = ZenohSettings(mode="client", connect=opts.connect, config_file=opts.zenoh_config)
    logged = 0.0
    while not expired():
        try:
            return open_bus(settings, timeout_s=2.0)
        except InputError:
            raise
        except UavcovError as exc:
            if time.monotonic() - logged >= 10.0:
                log.info("waiting for the ground station", extra={
                    "uav": opts.uav_id, "connect": list(opts.connect), "error": str(exc)})
                logged = time.monotonic()
    return None


def _raise_interrupt(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt


def freeze_heap() -> None:
    """Exempt every object alive now (the libraries, the plan, the tour) from the cyclic
    garbage collector. Identical agents started together collect at the same moments; on
    a shared machine, 50 full collections over all their imports at once starve the
    ground station. Frozen, a collection walks only what the flight adds."""
    gc.collect()
    gc.freeze()


def main_agent(opts: AgentOptions) -> int:
    """The process: bus, vehicle, :func:`run_agent`; closes the session in ``finally`` (an
    open Zenoh session would hang the interpreter at exit). SIGTERM is handled as Ctrl-C."""
    check_options(opts)
    started = time.monotonic()

    def expired() -> bool:
        return opts.timeout_s is not None and time.monotonic() - started > opts.timeout_s

    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    bus: Bus | None = None
    try:
        try:
            bus = _open_bus(opts, expired)
        except KeyboardInterrupt:
            log.info("interrupted while waiting for the ground station",
                     extra={"uav": opts.uav_id})
            return 0
        if bus is None:
            log.error("timeout: no ground station within %g s", opts.timeout_s,
                      extra={"uav": opts.uav_id})
            return 1
        remaining = None if opts.timeout_s is None else \
            max(1e-3, opts.timeout_s - (time.monotonic() - started))
        try:
            return run_agent(bus, dataclasses.replace(opts, timeout_s=remaining),
                             vehicle_factory(opts), on_flight_start=freeze_heap)
        except KeyboardInterrupt:  # a second one, while finishing
            return 1
    finally:
        try:
            if bus is not None:
                bus.close()
        finally:
            if previous is not None:
                signal.signal(signal.SIGTERM, previous)


"""``ground-station start``: run a planned mission over Zenoh (the I/O shell).

The composition root of the flying ground station. Given a :class:`Plan`, it opens the
bus (a Zenoh router by default), declares the ground's liveliness token, answers the
assignment and mission queryables, publishes every UAV's assignment (at start and again
whenever its agent joins), feeds every tour, telemetry and progress message and every
liveliness change to :class:`~uavcov.ground.mission_control.MissionControl`, prints the
fleet status, records the mission under the state folder, and ends when every UAV is done
(or failed, or lost), writing the report, the flown tracks and the figure.

Bus callbacks only decode-free enqueue ``(key, payload)``; everything else happens on the
main thread. A message that does not decode is logged and dropped.
"""

from __future__ import annotations

import contextlib
import json
import logging
import queue
import sys
import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, TextIO

import numpy as np

from uavcov.common.bus import Bus
from uavcov.common.errors import InputError
from uavcov.common.keys import KeySpace, UavTopic
from uavcov.common.schema import (
    Capture,
    Command,
    CommandAck,
    MissionSummary,
    Progress,
    SchemaError,
    Sortie,
    Telemetry,
    Tour,
    Track,
    decode,
    encode,
)

from .dashboard.feed import DASHBOARD_RECORD, FrameRecorder, LiveFeed
from .dashboard.frames import FrameBuilder, static_map
from .fleet_commands import CommandRequest, CommandResult, CommandTracker, Finished, UavAnswer
from .fleet_plan import FleetSettings, make_assignments
from .mission_control import Event, MissionControl
from .plan_model import Plan
from .store import DB_NAME, MissionStore, StoredMission

if TYPE_CHECKING:
    from .dashboard.server import HttpOptions

__all__ = ["StationOptions", "run_station"]

log = logging.getLogger("uavcov.ground.station")

REPORT_NAME = "report.json"
#: The mission state is written at most this often (s); the agents' telemetry repeats
#: every PoI visited, so a crash loses nothing that matters. (With 50 UAVs a snapshot is
#: ~1 ms to build and as much to serialise: every 0.5 s it was a third of persistence.)
SNAPSHOT_EVERY_S = 2.0
#: The dashboard's frames are built this often (wall s): a few Hz, whatever the telemetry;
#: with no web server, only as often as they are recorded (RECORD_EVERY_S).
FRAME_EVERY_S = 0.25
RECORD_EVERY_S = 1.0
#: While agents have not all joined and reported their tours, a status line this often (s).
WAITING_EVERY_S = 2.0
TRACKS_NAME = "tracks.geojson"
FLIGHT_FIGURE_NAME = "flight.png"

#: Event kinds also printed on stdout (the rest go to the log and events.jsonl only).
_PRINTED = frozenset({"agent_joined", "agent_lost", "agent_left", "tour_received", "state",
                      "landing_cleared", "replan", "rejoined", "recalled",
                      "command", "command_ack", "command_result",
                      "warning", "failed", "uav_lost", "unknown_agent", "bad_tour",
                      "out_of_contact", "back_in_contact", "reconciled",
                      "duplicates_cancelled", "command_expired"})
#: Event kinds whose text stdout shows already: the printed ones and the mission's start
#: (the ``mission ...: N PoIs, K UAVs; recording in DIR`` line).
_SHOWN = _PRINTED | {"mission_started", "mission_resumed"}


@dataclass(frozen=True)
class StationOptions:
    """``state_dir``: where the mission is recorded; ``report``: the report file (default
    ``state_dir/report.json``); ``timeout_s``: give up after this many wall seconds
    (None: never); ``status_interval_s``: wall seconds between status blocks on stdout;
    ``figure``: write flight.png and plan.png at the end; ``http``: serve the live
    dashboard there (None: no web server; the frames are recorded either way);
    ``log_printed_events``: also log the events printed as fleet lines (False when stdout
    and the log are the same terminal: each event is shown once; events.jsonl has all)."""

    state_dir: Path
    namespace: str = "uavcov"
    report: Path | None = None
    fleet: FleetSettings = field(default_factory=FleetSettings)
    timeout_s: float | None = None
    status_interval_s: float = 5.0
    figure: bool = True
    http: HttpOptions | None = None
    log_printed_events: bool = True


class _Recorder:
    """JSON Lines files of the mission under the state folder (one per message stream)."""

    def __init__(self, state_dir: Path) -> None:
        state_dir.mkdir(parents=True, exist_ok=True)
        self._files: dict[str, IO[str]] = {}
        self._dir = state_dir

    def write(self, stream: str, doc: dict[str, Any]) -> None:
        f = self._files.get(stream)
        if f is None:
            f = self._files[stream] = (self._dir / f"{stream}.jsonl").open(
                "a", encoding="utf-8")
        f.write(json.dumps(doc, default=_plain) + "\n")

    def flush(self) -> None:
        for f in self._files.values():
            f.flush()

    def close(self) -> None:
        for f in self._files.values():
            f.close()


def _plain(value: Any) -> Any:
    if isinstance(value, tuple):
        return list(value)
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"cannot record {type(value).__name__}")


class _Station:
    """The running ground station: bus entities, the core and the recorder."""

    def __init__(self, plan: Plan, bus: Bus, opts: StationOptions, out: TextIO,
                 clock: Callable[[], float], store: MissionStore,
                 resume: StoredMission | None) -> None:
        self.plan = plan
        self.bus = bus
        self.opts = opts
        self.out = out
        self.clock = clock
        self.keys = KeySpace(opts.namespace)
        self.store = store
        self.resumed = resume is not None and resume.snapshot is not None
        if resume is not None and resume.snapshot is not None:
            self.mission_id = resume.meta["mission_id"]
            self.started_unix_s = float(resume.meta["started_unix_s"])
            self.core = MissionControl.restore(resume.snapshot, fleet=opts.fleet,
                                               tracks=resume.tracks, now_s=clock())
            self.assignments = {uid: st.assignment for uid, st in self.core.uavs.items()}
        else:
            self.mission_id = f"{plan.mission.name}-{uuid.uuid4().hex[:8]}"
            self.assignments = make_assignments(plan, self.mission_id, opts.fleet)
            self.started_unix_s = time.time()
            self.core = MissionControl(self.assignments, started_s=clock(), fleet=opts.fleet)
            store.set_meta(mission_id=self.mission_id, mission=plan.mission.name,
                           started_unix_s=repr(self.started_unix_s),
                           pois=str(plan.pois_m.shape[0]))
            for a in self.assignments.values():
                store.add_assignment(a.uav, a.revision, a.to_map())
            store.set_static(self.core.static())
        store.set_meta(state="flying")
        store.set_snapshot(self.core.snapshot(whole=False))
        store.flush(force=True)
        self.encoded = {uid: encode(a) for uid, a in self.assignments.items()}
        # (key, payload or liveliness, Unix time the bus delivered it); an operator's
        # command request comes with the key ""
        self.inbox: queue.SimpleQueue[tuple[str, bytes | bool | CommandRequest, float]] = \
            queue.SimpleQueue()
        self.recorder = _Recorder(opts.state_dir)
        self.mission_state = "assigning"
        self._next_status_s = 0.0
        self._next_waiting_s = 0.0
        self.commands = CommandTracker(self.mission_id, first_seq=int(time.time() * 1000))
        self._next_snapshot_s = 0.0
        self._dirty = False
        pads = {uid: a.pad_enu_m for uid, a in self.assignments.items()}
        self.feed = LiveFeed(static_map(plan, self.mission_id, pads), submit=self.submit)
        self.frames = FrameBuilder(self.core)
        self.frame_recorder = FrameRecorder(opts.state_dir / DASHBOARD_RECORD, self.feed,
                                            every_s=RECORD_EVERY_S)
        self._frame_events: list[dict[str, Any]] = []
        self._next_frame_s = 0.0

    # ---- bus side (callbacks on bus threads: enqueue only) ----------------------------

    def declare(self, stack: contextlib.ExitStack) -> None:
        k = self.keys
        topics: tuple[UavTopic, ...] = ("tour", "telemetry", "progress", "capture", "track",
                                        "sortie", "ack")
        for topic in topics:
            ent = self.bus.subscribe(k.every_uav(topic),
                                     lambda key, payload: self.inbox.put(
                                         (key, payload, time.time())))
            stack.callback(ent.undeclare)
        watch = self.bus.watch_alive(k.every_alive_uav(),
                                     lambda key, alive: self.inbox.put((key, alive, time.time())))
        stack.callback(watch.undeclare)
        serve = self.bus.serve(k.every_uav("assignment"), self._answer_assignment)
        stack.callback(serve.undeclare)
        summary = self.bus.serve(k.mission(), self._answer_mission)
        stack.callback(summary.undeclare)
        token = self.bus.declare_alive(k.alive_ground())
        stack.callback(token.undeclare)

    def _answer_assignment(self, query_key: str) -> list[tuple[str, bytes]]:
        from uavcov.common.bus import key_matches

        return [(self.keys.assignment(uid), data) for uid, data in self.encoded.items()
                if key_matches(query_key, self.keys.assignment(uid))
                or query_key == self.keys.every_uav("assignment")]

    def _answer_mission(self, _query_key: str) -> list[tuple[str, bytes]]:
        return [(self.keys.mission(), encode(self._summary()))]

    def _summary(self) -> MissionSummary:
        return MissionSummary(mission=self.plan.mission.name, mission_id=self.mission_id,
                              uav_ids=tuple(self.assignments),
                              poi_count=int(self.plan.pois_m.shape[0]),
                              state=self.mission_state, started_unix_s=self.started_unix_s)

    def publish_assignment(self, uav: int) -> None:
        self.bus.put(self.keys.assignment(uav), self.encoded[uav])

    def _publish_new_assignments(self) -> set[int]:
        """Re-plans: the queryable answers the new revision from now on, and it is put;
        the UAVs whose assignment was published."""
        published = set()
        for a in self.core.take_outbox():
            published.add(a.uav)
            self.encoded[a.uav] = encode(a)
            self.recorder.write("assignments", a.to_map())
            self.store.add_assignment(a.uav, a.revision, a.to_map())
            self.publish_assignment(a.uav)
        return published

    def _command(self, uav: int, command: str) -> None:
        """The ground's own command (a landing clearance), unacknowledged: re-sent by
        MissionControl's rules."""
        self.bus.put(self.keys.command(uav), encode(Command(
            uav=uav, mission_id=self.mission_id, seq=self.commands.next_seq(),
            command=command, sent_unix_s=time.time())))

    def submit(self, request: CommandRequest) -> None:
        """An operator's command request (any thread): handled on the main thread, its
        ``done`` called there with the result."""
        self.inbox.put(("", request, time.time()))

    def _start_request(self, request: CommandRequest, now: float) -> list[Event]:
        who = "every UAV" if request.uavs is None else \
            ", ".join(f"UAV {u}" for u in request.uavs)
        events = [Event(now, "command", 0, f"operator ({request.source}): "
                                           f"{request.command} to {who}",
                        {"command": request.command, "uavs": request.uavs})]
        if request.uavs is None and request.command in ("pause", "resume"):
            self.core.paused = request.command == "pause"
        sends, finished = self.commands.start(request, self.core.reachable(), now,
                                              self.core.out_of_contact_ids())
        for cmd in sends:
            self.bus.put(self.keys.command(cmd.uav), encode(cmd))
        return events + self._finish_requests(finished, now)

    def _finish_requests(self, finished: list[Finished], now: float) -> list[Event]:
        events = []
        for request, result in finished:
            events.append(Event(now, "command_result", 0, _result_text(result),
                                result.to_dict()))
            request.done(result)
        return events

    def _on_ack(self, ack: CommandAck, now: float) -> list[Event]:
        answer, finished = self.commands.on_ack(ack)
        if answer is None:
            return []
        events = [Event(now, "command_ack", ack.uav,
                        f"UAV {ack.uav} {'accepted' if ack.accepted else 'refused'} "
                        f"{ack.command}: {ack.message}",
                        {"command": ack.command, "accepted": ack.accepted, "seq": ack.seq})]
        if ack.command == "rtl" and ack.accepted:
            events += self.core.recall(ack.uav, now)
        return events + self._finish_requests(finished, now)

    def _push_frame(self, now: float, *, force: bool = False) -> None:
        """A dashboard frame every FRAME_EVERY_S (RECORD_EVERY_S without a web server),
        recorded once a second."""
        if not force and now < self._next_frame_s:
            return
        self._next_frame_s = now + (FRAME_EVERY_S if self.opts.http is not None
                                    else RECORD_EVERY_S)
        events, self._frame_events = self._frame_events, []
        cpu0 = time.thread_time()
        frame = self.frames.frame(now, events, self.mission_state)
        self.feed.push(frame, time.thread_time() - cpu0)
        self.frame_recorder.maybe_write(now, force=force)

    def _waiting_text(self) -> str | None:
        """While the fleet assembles: agents joined and tours in, else None."""
        uavs = self.core.uavs.values()
        joined = sum(st.ever_alive for st in uavs)
        tours = sum(st.tour is not None or st.terminal for st in uavs)
        if tours == len(self.core.uavs):
            return None
        return (f"waiting for the fleet: {joined}/{len(self.core.uavs)} agents joined, "
                f"{tours}/{len(self.core.uavs)} tours received")

    # ---- main thread ------------------------------------------------------------------

    def run(self, deadline: Callable[[], bool]) -> None:
        kind = "mission_resumed" if self.resumed else "mission_started"
        self._emit([Event(self.clock(), kind, 0,
                          f"mission {self.mission_id} {kind.split('_')[1]}",
                          {"uavs": list(self.assignments)})])
        for uid in self.assignments:
            self.recorder.write("assignments", self.assignments[uid].to_map())
            self.publish_assignment(uid)
        self.mission_state = "flying"
        while not self.core.finished:
            if deadline():
                self._emit([Event(self.clock(), "timeout", 0,
                                  "mission timeout: giving up on the UAVs still flying")])
                break
            try:
                item = self.inbox.get(timeout=0.1)
            except queue.Empty:
                item = None
            events: list[Event] = []
            while item is not None:
                key, payload, rx = item
                events += (self._start_request(payload, self.clock())
                           if isinstance(payload, CommandRequest) else
                           self._handle(key, payload, rx))
                if len(events) > 1000:
                    break
                try:
                    item = self.inbox.get_nowait()
                except queue.Empty:
                    item = None
            now = self.clock()
            events += self.core.tick(now)
            resend, finished = self.commands.tick(now)
            queued, expired = self.commands.tick_queued(now)
            for cmd in resend + queued:
                self.bus.put(self.keys.command(cmd.uav), encode(cmd))
            events += self._finish_requests(finished, now)
            events += [Event(now, "command_expired", q.uav,
                             f"UAV {q.uav}: queued {q.command} not delivered: no answer "
                             f"within {q.deadline_s - q.queued_s:.0f} s",
                             {"command": q.command, "seq": q.seq}) for q in expired]
            landing = self.core.landing_clearances(now)
            for ev in landing:
                self._command(ev.uav, "land")
            self._publish_new_assignments()
            self._emit(events + landing)
            self._dirty = self._dirty or bool(events or landing)
            if self._dirty and now >= self._next_snapshot_s:
                self._next_snapshot_s = now + SNAPSHOT_EVERY_S
                self._dirty = False
                self.store.set_snapshot(self.core.snapshot(whole=False))
            self.store.flush()
            self._push_frame(now)
            if now >= self._next_waiting_s:
                self._next_waiting_s = now + WAITING_EVERY_S
                waiting = self._waiting_text()
                if waiting is not None:
                    print(f"{now - self.core.started_s:7.1f} s  {waiting}", file=self.out,
                          flush=True)
            if now >= self._next_status_s:
                self._next_status_s = now + self.opts.status_interval_s
                print(self.core.status_text(now), file=self.out, flush=True)
                self.recorder.flush()
        self.mission_state = "complete" if self.core.coverage_fraction >= 1.0 else "failed"

    def _handle(self, key: str, payload: bytes | bool, rx_unix_s: float) -> list[Event]:
        """A bus message or liveliness change, at its delivery time ``rx_unix_s``."""
        now = self.clock()
        parsed = self.keys.parse_uav(key)
        if parsed is None:
            return []
        uav, topic = parsed
        if isinstance(payload, bool):
            events = self.core.on_alive(uav, payload, now)
            # a re-plan on its return (a lost UAV back as a fresh one) goes out first, so
            # the (re)joining agent gets its current revision, never a stale one
            published = self._publish_new_assignments()
            if payload and uav in self.encoded and uav not in published:
                self.publish_assignment(uav)  # a (re)joining agent gets its work again
            return events
        try:
            msg = decode(payload, key)
        except SchemaError as exc:
            log.warning("message dropped", extra={"key": key, "error": str(exc)})
            return [Event(now, "dropped", uav, f"message on {key} dropped: {exc}")]
        if isinstance(msg, Telemetry) and topic == "telemetry" and msg.uav == uav:
            self.recorder.write("telemetry", {"rx_unix_s": rx_unix_s, **msg.to_map()})
            st = self.core.uavs.get(msg.uav)
            before = len(st.track) if st is not None else 0
            events = self.core.on_telemetry(msg, now)
            if st is not None and len(st.track) > before:
                self.store.add_track(msg.uav, st.track[-1])
            return events
        if isinstance(msg, Tour) and topic == "tour" and msg.uav == uav:
            self.recorder.write("tours", {"rx_unix_s": rx_unix_s, **msg.to_map()})
            events = self.core.on_tour(msg, now)
            st = self.core.uavs.get(msg.uav)
            if st is not None and st.tour is msg:
                self.store.add_tour(msg.uav, msg.revision, msg.to_map())
            return events
        if isinstance(msg, Progress) and topic == "progress" and msg.uav == uav:
            self.recorder.write("progress", {"rx_unix_s": rx_unix_s, **msg.to_map()})
            return self.core.on_progress(msg, now)
        if isinstance(msg, Capture) and topic == "capture" and msg.uav == uav:
            self.recorder.write("captures", {"rx_unix_s": rx_unix_s, **msg.to_map()})
            return self.core.on_capture(msg, now)
        if isinstance(msg, Sortie) and topic == "sortie" and msg.uav == uav:
            self.recorder.write("sorties", {"rx_unix_s": rx_unix_s, **msg.to_map()})
            return self.core.on_sortie(msg, now)
        if isinstance(msg, Track) and topic == "track" and msg.uav == uav:
            # the points taken into the flown track (not those it had) go where telemetry
            # goes: the store's track and telemetry.jsonl, each a "track" row marked backfill
            st = self.core.uavs.get(msg.uav)
            had = {row[0] for row in st.track} if st is not None else set()
            events = self.core.on_track(msg, now)
            for row in [] if st is None else [r for r in st.track if r[0] not in had]:
                self.store.add_track(msg.uav, row)
                self.recorder.write("telemetry", {
                    "rx_unix_s": rx_unix_s, "kind": msg.KIND, "uav": msg.uav,
                    "mission_id": msg.mission_id, "t_s": row[0], "lat_deg": row[4],
                    "lon_deg": row[5], "alt_m": row[6], "backfill": True})
            return events
        if isinstance(msg, CommandAck) and topic == "ack" and msg.uav == uav:
            self.recorder.write("acks", {"rx_unix_s": rx_unix_s, **msg.to_map()})
            return self._on_ack(msg, now)
        log.warning("message dropped", extra={"key": key, "kind": msg.KIND,
                                              "error": "wrong kind or UAV for this key"})
        return [Event(now, "dropped", uav,
                      f"message on {key} dropped: a {msg.KIND} message for UAV "
                      f"{getattr(msg, 'uav', '?')} does not belong on this key")]

    def _emit(self, events: list[Event]) -> None:
        for ev in events:
            doc = ev.to_dict()
            self.recorder.write("events", doc)
            self._frame_events.append(doc)
            if ev.kind != "poi_visited":
                self.store.add_event(ev.to_dict())
            level = logging.WARNING if ev.kind in ("dropped", "agent_lost", "uav_lost",
                                                  "warning", "failed", "timeout") \
                else logging.DEBUG if ev.kind == "poi_visited" else logging.INFO
            if ev.kind not in _SHOWN or self.opts.log_printed_events:
                log.log(level, ev.text, extra={"event": ev.kind, "uav": ev.uav})
            if ev.kind in _PRINTED:
                print(f"{ev.t_s - self.core.started_s:7.1f} s  {ev.text}", file=self.out,
                      flush=True)

    # ---- the end ----------------------------------------------------------------------

    def finish(self, *, interrupted: bool = False) -> dict[str, Any]:
        now = self.clock()
        report = self.core.report(now)
        report["mission_state"] = "interrupted" if interrupted else self.mission_state
        report["state_dir"] = str(self.opts.state_dir)
        self._emit([Event(now, "mission_interrupted" if interrupted else "mission_ended", 0,
                          "mission interrupted: resumable with the same --state-dir"
                          if interrupted else f"mission ended: {self.mission_state}")])
        self.store.set_snapshot(self.core.snapshot())
        self.store.set_meta(state=report["mission_state"])
        self.store.close()
        self.recorder.close()
        self._push_frame(now, force=True)
        self.frame_recorder.close()
        path = self.opts.report or self.opts.state_dir / REPORT_NAME
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
        self._write_flight_outputs()
        return report

    def _write_flight_outputs(self) -> None:
        from .flight_outputs import FlownUav, flight_figure, tracks_geojson

        mission = self.plan.mission
        tracks = self.core.tracks()
        flown = []
        for uid, st in self.core.uavs.items():
            tr = tracks[uid]
            planned = (np.asarray(st.tour.path_enu_m, dtype=float).reshape(-1, 2)
                       if st.tour is not None else np.zeros((0, 2)))
            flown.append(FlownUav(uav=uid, planned_path_m=planned, track_m=tr[:, 1:4],
                                  track_t_s=tr[:, 0], track_geo=tr[:, 4:7],
                                  poi_ids=st.assignment.poi_ids,
                                  visited=tuple(dict.fromkeys(st.visited))))
        geo = tracks_geojson(flown, mission.name, to_geodetic=mission.frame.to_geodetic)
        (self.opts.state_dir / TRACKS_NAME).write_text(json.dumps(geo) + "\n",
                                                        encoding="utf-8")
        if self.core.camera:
            self._write_photo_outputs()
        if self.opts.figure:
            flight_figure(self.opts.state_dir / FLIGHT_FIGURE_NAME, region=mission.region,
                          no_fly=[z.polygon for z in mission.no_fly], base_m=mission.base_m,
                          pois_m=self.plan.pois_m,
                          poi_ids=tuple(range(self.plan.pois_m.shape[0])), uavs=flown,
                          title=f"{mission.name}: planned vs flown")


    def _write_photo_outputs(self) -> None:
        """photos.geojson and geo.txt: every photo received, in arrival order."""
        from .photo_outputs import GEO_TXT_NAME, PHOTOS_NAME, geo_txt, photos_geojson

        photos = self.core.photos.photos
        alt = self.plan.mission.frame.origin_alt_m
        (self.opts.state_dir / PHOTOS_NAME).write_text(
            json.dumps(photos_geojson(photos, self.plan.mission.name, base_alt_m=alt)) + "\n",
            encoding="utf-8")
        (self.opts.state_dir / GEO_TXT_NAME).write_text(geo_txt(photos, base_alt_m=alt),
                                                         encoding="utf-8")


def _result_text(result: CommandResult) -> str:
    answers = "; ".join(f"UAV {a.uav} {_verdict(a)} ({a.message})"
                        for a in result.answers) or "no UAV"
    return f"{result.command}: {answers}"


def _verdict(a: UavAnswer) -> str:
    return "ok" if a.accepted else "queued" if a.queued else "NOT done"


@contextlib.contextmanager
def _entities(station: _Station) -> Iterator[None]:
    with contextlib.ExitStack() as stack:
        station.declare(stack)
        yield


def open_store(state_dir: Path) -> tuple[MissionStore, StoredMission | None]:
    """The state folder's mission database and, if it holds a mission that has not ended,
    that mission (to resume)."""
    store = MissionStore(state_dir / DB_NAME)
    stored = store.load()
    return store, (stored if stored.snapshot is not None and not stored.ended else None)


def run_station(plan: Plan, bus: Bus, opts: StationOptions, *,
                on_ready: Callable[[], None] = lambda: None, out: TextIO = sys.stdout,
                clock: Callable[[], float] = time.time,
                store: tuple[MissionStore, StoredMission | None] | None = None) -> int:
    """Fly ``plan`` with the agents on ``bus``; 0 on full coverage, 1 otherwise.

    ``on_ready`` runs once the ground's entities are declared and before the assignments
    go out (the local fleet starts its agents there). ``store``: the mission database
    and the mission to resume (default: :func:`open_store` of the state folder). Ctrl-C
    or SIGTERM writes the report and leaves the mission resumable.
    """
    db, resume = store if store is not None else open_store(opts.state_dir)
    station = _Station(plan, bus, opts, out, clock, db, resume)
    started = clock()

    def deadline() -> bool:
        return opts.timeout_s is not None and clock() - started > opts.timeout_s

    verb = "resuming" if station.resumed else "recording"
    print(f"mission {station.mission_id}: {plan.pois_m.shape[0]} PoIs, "
          f"{len(station.assignments)} UAVs; {verb} in {opts.state_dir}", file=out,
          flush=True)
    interrupted = False
    server = None
    try:
        if opts.http is not None:
            from .dashboard.server import DashboardServer

            server = DashboardServer(station.feed, opts.http)
            try:
                url = server.start()
            except OSError as exc:
                station.finish(interrupted=True)
                raise InputError("command line", "--http",
                                 f"cannot serve on {opts.http.host}:{opts.http.port}: "
                                 f"{exc.strerror or exc}") from None
            print(f"dashboard: {url}", file=out, flush=True)
        with _entities(station):
            on_ready()
            station.run(deadline)
    except KeyboardInterrupt:
        interrupted = True
        print("interrupted: writing the report; the mission can be resumed", file=out,
              flush=True)
    report = station.finish(interrupted=interrupted)
    if server is not None:
        server.stop()
    print(station.core.status_text(clock()), file=out, flush=True)
    total = report["pois"]
    covered = report["pois_captured"] if report["camera"] else report["pois_visited"]
    missing = report["uncaptured"]
    photos = (f" ({len(missing)} without a photo: PoI {', '.join(map(str, missing[:10]))}"
              f"{', ...' if len(missing) > 10 else ''})" if missing else "")
    print(f"mission {'complete' if report['complete'] else 'INCOMPLETE'}: "
          f"{covered} of {total} PoIs covered{photos} in {report['duration_s']:.1f} s; "
          f"report {opts.report or opts.state_dir / REPORT_NAME}", file=out, flush=True)
    print(f"watch it again: ground-station replay {opts.state_dir}", file=out, flush=True)
    return 0 if report["complete"] else 1

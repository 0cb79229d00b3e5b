"""The ground station's view of a flying mission (pure): assignments out, tours, telemetry
and progress in, per-UAV status, fleet coverage, and the final report.

The assignments come from :func:`~uavcov.ground.fleet_plan.make_assignments` (re-exported
here with :class:`~uavcov.ground.fleet_plan.FleetSettings`). :class:`MissionControl` takes
the decoded messages and liveliness changes in arrival order, each with the ground's wall time
``now_s``, and returns the :class:`Event` s worth logging; it reads no clock and does no
I/O (the shell is :mod:`uavcov.ground.station`).

Coverage: a PoI is covered once visited; on a camera mission (the assignments carry a
camera) only once a photo of it is confirmed within 5 m (:mod:`uavcov.ground.captures`),
a visit without one does not count.

Contact: a UAV whose liveliness goes, or whose telemetry stops while airborne, is *out of
contact*: it keeps its PoIs until it is presumed lost after the grace period of
:mod:`uavcov.ground.contact` (then its unvisited PoIs are re-planned onto the others).
Back after that, it is the same UAV: once it reports what it did while away, its
unvisited PoIs are re-split with the UAVs that took them, and any PoI one UAV visited is
cancelled from every other's assignment (a new revision), so no PoI is flown again.

Sorties (an energy mission, ``Assignment.energy``): a UAV flies its share in sorties and
is ``swapping`` on its pad between two; each sortie's start and end (a ``sortie``
message, kept once per index and state) are in its status and the report. The
operator's rtl in the air cuts a sortie short (the UAV keeps its PoIs and flies them
after a battery swap); only an rtl while it is swapping recalls it for good (its agent
then says ``recalled``) and sends its unvisited PoIs to the others.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from uavcov.common.geometry import EnuFrame
from uavcov.common.schema import (
    Assignment,
    Capture,
    Progress,
    Sortie,
    Telemetry,
    Tour,
    Track,
)

from . import mission_views
from .captures import CaptureBook
from .contact import grace_s, remaining_flight_s
from .fleet_plan import FleetSettings, make_assignments
from .replan import Recipient, reallocate

__all__ = ["Event", "FleetSettings", "MissionControl", "UavStatus", "make_assignments"]

#: Agent states after which a UAV flies no more (``lost``: liveliness gone for too long;
#: ``recalled``: home on the operator's RTL).
TERMINAL_STATES = frozenset({"done", "recalled", "failed", "lost"})

#: States in which a UAV can take over PoIs of a lost one.
_CAN_TAKE_WORK = frozenset({"waiting", "solving", "uploading", "ready", "flying", "paused",
                            "returning", "holding", "swapping"})

#: States in which a UAV is in the air and must be sending telemetry.
_AIRBORNE = frozenset({"flying", "paused", "returning", "holding", "landing"})


#: Telemetry this many vehicle seconds older than the last accepted is a new vehicle clock
#: (a new simulator or a rebooted autopilot), not a late message.
VEHICLE_CLOCK_RESET_S = 5.0
#: A UAV back after it was presumed lost has this long (ground wall s) to say what it did
#: while away before its PoIs are re-split anyway.
RECONCILE_WAIT_S = 5.0
#: A UAV's vehicle-clock rate is measured over this many ground wall seconds.
CLOCK_RATE_WINDOW_S = 2.0
#: The flown track keeps a position every this many vehicle seconds per UAV (5 m at
#: 10 m/s: enough for the figures and GeoJSON; telemetry.jsonl keeps every message, and
#: 50 UAVs x 10 Hz kept whole were the ground's memory growth and a fifth of its CPU).
TRACK_PERIOD_S = 0.5

@dataclass(frozen=True)
class Event:
    """Something that happened: ground wall time ``t_s``, ``kind``, the UAV (0 = fleet)
    and a one-line ``text``; ``data`` holds the details for the record."""

    t_s: float
    kind: str
    uav: int
    text: str
    data: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"t_s": round(self.t_s, 3), "kind": self.kind, "uav": self.uav,
                "text": self.text, **self.data}


@dataclass
class UavStatus:
    """What the ground knows of one UAV (positions ENU m of the mission frame)."""

    assignment: Assignment
    alive: bool = False
    ever_alive: bool = False
    lost_since_s: float | None = None
    state: str = "waiting"
    tour: Tour | None = None
    tour_received_s: float | None = None
    visited: list[int] = field(default_factory=list)
    last: Telemetry | None = None
    flown_m: float = 0.0
    last_enu_m: tuple[float, float] | None = None
    track: list[tuple[float, float, float, float, float, float, float]] = field(
        default_factory=list)  # t_s, e, n, u, lat, lon, alt
    message: str = ""
    last_rx_s: float | None = None  # ground wall time of the last telemetry
    rejoin_by_s: float | None = None  # after a ground restart: give up if not back by then
    assigned_ever: set[int] = field(default_factory=set)
    progress_seqs: set[int] = field(default_factory=set)  # the Progress seqs handled
    progress_sent_s: float = 0.0  # the latest sent_unix_s among them
    recalled: bool = False  # the operator's RTL was accepted: its PoIs went to the others
    contact_lost_s: float | None = None  # ground wall time it was last heard, out of contact
    grace_s: float = 0.0        # how long out of contact before it is presumed lost
    lost_state: str | None = None  # its state when it was presumed lost
    reconcile: bool = False     # back after presumed lost: re-split once it reports
    reconcile_by_s: float = 0.0
    failing: bool = False       # its last report was a fault
    clock_ref: tuple[float, float] | None = None  # (wall s, vehicle s): the clock rate
    clock_rate: float | None = None  # vehicle s per wall s, measured from its telemetry
    sorties: dict[int, Sortie] = field(default_factory=dict)  # index -> its latest message

    @property
    def uav(self) -> int:
        return self.assignment.uav

    @property
    def terminal(self) -> bool:
        return self.state in TERMINAL_STATES

    @property
    def out_of_contact(self) -> bool:
        return self.contact_lost_s is not None and not self.terminal


class MissionControl:
    """The mission's state, fed with messages; see the module docstring."""

    def __init__(self, assignments: dict[int, Assignment], *, started_s: float,
                 fleet: FleetSettings | None = None) -> None:
        fleet = fleet or FleetSettings()
        if not assignments:
            raise ValueError("a mission needs at least one UAV")
        first = next(iter(assignments.values()))
        self.mission = first.mission
        self.mission_id = first.mission_id
        self.fleet = fleet
        self.started_s = started_s
        self.frame = EnuFrame(first.origin_lat_deg, first.origin_lon_deg, first.origin_alt_m)
        self.uavs = {uid: UavStatus(a, assigned_ever=set(a.poi_ids))
                     for uid, a in sorted(assignments.items())}
        self.poi_ids = frozenset(i for a in assignments.values() for i in a.poi_ids)
        self.pois_m = {i: p for a in assignments.values()
                       for i, p in zip(a.poi_ids, a.pois_enu_m, strict=True)}
        self.replans: list[dict[str, Any]] = []
        self.unassigned: list[int] = []   # orphan PoIs no UAV could take
        self.outbox: list[Assignment] = []  # new assignments for the shell to publish
        self.ended_s: float | None = None
        self.landing_queue: list[int] = []      # holding UAVs, in arrival order
        self.landing_uav: int | None = None     # the one cleared to land now
        self._cleared_at_s = 0.0
        self.paused = False  # the operator paused the whole fleet
        self.camera = any(a.camera is not None for a in assignments.values())
        self.photos = CaptureBook()

    # ---- inputs -----------------------------------------------------------------------

    def on_alive(self, uav: int, alive: bool, now_s: float) -> list[Event]:
        """An agent's liveliness token appeared (``alive``) or went away."""
        st = self.uavs.get(uav)
        if st is None:
            return [Event(now_s, "unknown_agent", uav,
                          f"agent {uav} is not in this mission's fleet; ignored")]
        if alive == st.alive:
            return []
        st.alive = alive
        if alive:
            gone_since, st.lost_since_s = st.lost_since_s, None
            st.ever_alive = True
            st.rejoin_by_s = None
            events = [Event(now_s, "agent_joined", uav, f"UAV {uav} agent joined")]
            if st.state == "lost":
                events += self._rejoin(st, now_s)
            elif gone_since is not None and not st.terminal:
                # back before it was presumed lost (a restarted agent, a radio link back):
                # same UAV, same assignment; its telemetry clock starts again
                st.last_rx_s = now_s
                st.contact_lost_s = None
                events.append(Event(now_s, "rejoined", uav,
                                    f"UAV {uav} agent is back after {now_s - gone_since:.1f} s "
                                    f"({st.state}): it resumes its assignment",
                                    {"gone_s": round(now_s - gone_since, 3)}))
            return events
        st.lost_since_s = now_s
        if st.terminal:
            return [Event(now_s, "agent_left", uav, f"UAV {uav} agent left ({st.state})")]
        events = [Event(now_s, "agent_lost", uav, f"UAV {uav} agent lost while {st.state}")]
        return events + self._lose_contact(st, "liveliness gone", now_s, now_s)

    def _lose_contact(self, st: UavStatus, why: str, since_s: float,
                      now_s: float) -> list[Event]:
        """``st`` is out of contact since ``since_s`` (``why``): it keeps its PoIs for its
        grace period (:func:`~uavcov.ground.contact.grace_s`), then is presumed lost in
        :meth:`tick`; at once if the grace is 0."""
        if st.contact_lost_s is None:
            st.contact_lost_s = since_s
        a = st.assignment
        left = self.unvisited(st.uav)
        here = st.last_enu_m if st.last_enu_m is not None else a.pad_enu_m
        hold = a.camera.hold_s if a.camera is not None else 0.0
        remaining = remaining_flight_s(here, [self.pois_m[i] for i in left], a.pad_enu_m,
                                       a.speed_mps, hold)
        st.grace_s = grace_s(self.fleet.contact, remaining, st.clock_rate or 1.0, st.failing)
        heard = now_s - st.contact_lost_s
        events = [Event(now_s, "out_of_contact", st.uav,
                        f"UAV {st.uav} out of contact while {st.state} ({why}): last heard "
                        f"{heard:.1f} s ago at ({here[0]:.0f}, {here[1]:.0f}) m, {len(left)} "
                        f"PoIs to go; presumed lost after {st.grace_s:.0f} s",
                        {"reason": why, "last_heard_s": round(heard, 3),
                         "position_m": [round(here[0], 1), round(here[1], 1)],
                         "unvisited": left, "grace_s": round(st.grace_s, 1)})]
        if st.grace_s <= 0:
            events += self._lose(st, f"out of contact ({why})", now_s)
        return events

    def _regain_contact(self, st: UavStatus, now_s: float) -> list[Event]:
        """Telemetry again from a UAV out of contact whose agent stayed alive."""
        away = now_s - (st.contact_lost_s or now_s)
        st.contact_lost_s = None
        return [Event(now_s, "back_in_contact", st.uav,
                      f"UAV {st.uav} back in contact after {away:.1f} s ({st.state})",
                      {"away_s": round(away, 3)})]

    def on_tour(self, tour: Tour, now_s: float) -> list[Event]:
        st = self._mine(tour.uav, tour.mission_id)
        if st is None:
            return self._stale("tour", tour.uav, tour.mission_id, now_s)
        if tour.revision != st.assignment.revision:
            return [Event(now_s, "dropped", tour.uav,
                          f"tour from UAV {tour.uav} dropped: revision {tour.revision}, the "
                          f"current assignment is revision {st.assignment.revision}")]
        expected = set(st.assignment.poi_ids)
        order = set(tour.poi_order)
        # a re-planned UAV leaves out what it visited since the ground last heard from it
        wrong = (order != expected if tour.revision == 0 else not order <= expected)
        if wrong or len(tour.poi_order) != len(order):
            return [Event(now_s, "bad_tour", tour.uav,
                          f"UAV {tour.uav} tour does not visit exactly its "
                          f"{len(expected)} assigned PoIs; ignored")]
        st.tour = tour
        st.tour_received_s = now_s
        return [Event(now_s, "tour_received", tour.uav,
                      f"UAV {tour.uav} tour: {len(tour.poi_order)} PoIs, "
                      f"{tour.length_m / 1000:.2f} km, solved in {tour.solve_s * 1000:.0f} ms",
                      {"length_m": round(tour.length_m, 1), "solve_s": round(tour.solve_s, 4),
                       "generations": tour.generations})]

    def on_telemetry(self, t: Telemetry, now_s: float) -> list[Event]:
        st = self._mine(t.uav, t.mission_id)
        if st is None:
            return []  # stale telemetry is frequent: dropped without an event
        if st.last is not None and t.t_s <= st.last.t_s:
            if st.last.t_s - t.t_s <= VEHICLE_CLOCK_RESET_S:
                return []  # duplicate or out of order
            # far back: a new vehicle clock (an agent restarted with a new simulator, a
            # rebooted autopilot): a new life of this UAV, not stale messages
            st.last_enu_m = None
        st.last = t
        st.last_rx_s = now_s
        self._clock_rate(st, t.t_s, now_s)
        events = self._regain_contact(st, now_s) if st.out_of_contact and st.alive else []
        e, n, _ = self.frame.point_to_enu(t.lat_deg, t.lon_deg)
        if st.last_enu_m is not None:
            st.flown_m += math.hypot(e - st.last_enu_m[0], n - st.last_enu_m[1])
        st.last_enu_m = (e, n)
        if not st.track or t.t_s - st.track[-1][0] >= TRACK_PERIOD_S or t.t_s < st.track[-1][0]:
            st.track.append((t.t_s, e, n, t.alt_m, t.lat_deg, t.lon_deg, t.alt_m))
        return events + self._merge_visited(st, t.visited, now_s)

    @staticmethod
    def _clock_rate(st: UavStatus, vehicle_s: float, now_s: float) -> None:
        """Measure ``st``'s vehicle clock rate (vehicle s per wall s) over ~2 wall s."""
        ref = st.clock_ref
        if ref is None or vehicle_s < ref[1]:
            st.clock_ref = (now_s, vehicle_s)
        elif now_s - ref[0] >= CLOCK_RATE_WINDOW_S:
            st.clock_rate = (vehicle_s - ref[1]) / (now_s - ref[0])
            st.clock_ref = (now_s, vehicle_s)

    def on_progress(self, p: Progress, now_s: float) -> list[Event]:
        # (uav, mission_id, seq) names one message: a copy delivered again (an agent back
        # in reach re-sends what its outbox kept) is dropped here. A seen seq sent later
        # than every Progress of this UAV is a new message of an agent that lost its
        # outbox and numbers from 1 again: handled.
        seen = self._mine(p.uav, p.mission_id)
        if seen is not None:
            if p.seq in seen.progress_seqs and p.sent_unix_s <= seen.progress_sent_s:
                return []
            seen.progress_seqs.add(p.seq)
            seen.progress_sent_s = max(seen.progress_sent_s, p.sent_unix_s)
        st = self._mine(p.uav, p.mission_id)
        if st is None:
            return self._stale("progress", p.uav, p.mission_id, now_s)
        events = self._merge_visited(st, p.visited, now_s)
        if p.poi_id is not None:
            events += self._merge_visited(st, (p.poi_id,), now_s)
        if p.event in ("warning", "failed"):
            st.message = p.message
            events.append(Event(now_s, p.event, p.uav, f"UAV {p.uav}: {p.message}"))
        # a UAV that reported a fault and goes silent is presumed lost at once
        if p.event == "failed" or (p.event == "warning" and p.message.startswith("fault:")):
            st.failing = True
        if st.contact_lost_s is not None and st.alive:
            events += self._regain_contact(st, now_s)
        if p.event == "failed" and not st.terminal:
            events += self._lose(st, f"abort: {p.message}", now_s, state="failed")
            return events
        if p.state != st.state and not (st.terminal and p.state not in TERMINAL_STATES):
            old, st.state = st.state, p.state
            events.append(Event(now_s, "state", p.uav, f"UAV {p.uav}: {old} -> {p.state}",
                                {"from": old, "to": p.state}))
            if p.state == "holding" and p.uav not in self.landing_queue:
                self.landing_queue.append(p.uav)
            if p.state == "recalled" and st.assignment.energy is not None:
                events += self.recall(p.uav, now_s)  # recalled for good, from its pad
        if st.reconcile:
            events += self._reconcile(st, now_s)
        return events

    def on_capture(self, c: Capture, now_s: float) -> list[Event]:
        """A photo a vehicle confirmed: recorded; on a camera mission it covers its PoI
        when it lies within the tolerance of it."""
        if self._mine(c.uav, c.mission_id) is None:
            return self._stale("capture", c.uav, c.mission_id, now_s)
        new, poi = self.photos.add(c, self.pois_m, self.frame)
        if poi is None or not new:
            return []
        return [Event(now_s, "poi_captured", c.uav,
                      f"UAV {c.uav} photographed PoI {poi} (image {c.image_index})",
                      {"poi": poi, "image_index": c.image_index})]

    def on_sortie(self, s: Sortie, now_s: float) -> list[Event]:
        """A sortie started or ended: kept (a copy again, or a start after its end, is
        dropped); its PoIs visited count as visited."""
        st = self._mine(s.uav, s.mission_id)
        if st is None:
            return self._stale("sortie", s.uav, s.mission_id, now_s)
        had = st.sorties.get(s.index)
        if had is not None and (had.state != "flying" or s.state == "flying"):
            return []
        st.sorties[s.index] = s
        events = self._merge_visited(st, s.visited, now_s) if s.visited else []
        if s.state == "flying":
            events.append(Event(now_s, "sortie_started", s.uav,
                                f"UAV {s.uav} sortie {s.index}: {len(s.poi_ids)} PoIs, "
                                f"{s.predicted_wh:.1f} Wh predicted",
                                {"sortie": s.index, "pois": len(s.poi_ids)}))
            return events
        used = "energy not measured" if s.used_wh is None else \
            f"{s.used_wh:.1f} Wh used of {s.predicted_wh:.1f} predicted"
        events.append(Event(now_s, "sortie_ended", s.uav,
                            f"UAV {s.uav} sortie {s.index} {s.state}: {len(s.visited)}/"
                            f"{len(s.poi_ids)} PoIs, {used}",
                            {"sortie": s.index, "state": s.state,
                             "used_wh": s.used_wh, "predicted_wh": s.predicted_wh}))
        return events

    def on_track(self, t: Track, now_s: float) -> list[Event]:
        """Positions a UAV flew while out of the ground's reach (its telemetry of that time
        never arrived), into its flown track where the track has a hole: past its last
        position, before its first, or inside a stretch of more than 3 x
        :data:`TRACK_PERIOD_S` without one (a point the track has, same ``t_s``, or one
        inside a stretch it covers changes nothing; one older than a new vehicle clock's
        first position is left out). ``flown_m`` gains the path through the points in
        place of the straight line it counted across the hole; a point past the end
        becomes the UAV's last position. One ``track_backfill`` event when points were
        taken."""
        from bisect import bisect_right
        from collections.abc import Sequence
        from itertools import pairwise

        st = self._mine(t.uav, t.mission_id)
        if st is None:
            return self._stale("track", t.uav, t.mission_id, now_s)
        gap_s = 3 * TRACK_PERIOD_S
        start = next((i for i in range(len(st.track) - 1, 0, -1)
                      if st.track[i][0] < st.track[i - 1][0]), 0)  # this vehicle clock's
        life = st.track[start:]
        times = [r[0] for r in life]
        known = {r[0] for r in st.track}
        end_t = max(times[-1] if times else -math.inf,
                    st.last.t_s if st.last is not None else -math.inf)
        fill: list[tuple[float, float, float, float, float, float, float]] = []
        tail: list[tuple[float, float, float, float, float, float, float]] = []
        for ts, lat, lon, alt in t.points:
            if ts in known:
                continue
            i = bisect_right(times, ts)
            if ts > end_t:
                into = tail
            elif (i == 0 and start == 0) or (0 < i < len(times)
                                              and times[i] - times[i - 1] > gap_s):
                into = fill
            else:
                continue
            e, n, _ = self.frame.point_to_enu(lat, lon)
            into.append((ts, e, n, alt, lat, lon, alt))
        if not fill and not tail:
            return []

        def length(rows: Sequence[tuple[float, ...]]) -> float:
            return sum(math.hypot(b[1] - a[1], b[2] - a[2]) for a, b in pairwise(rows))

        merged = sorted(life + fill, key=lambda r: r[0])
        st.flown_m += length(merged) - length(life)
        if tail:
            if st.last_enu_m is not None:
                st.flown_m += math.hypot(tail[0][1] - st.last_enu_m[0],
                                         tail[0][2] - st.last_enu_m[1])
            st.flown_m += length(tail)
            st.last_enu_m = (tail[-1][1], tail[-1][2])
        st.track[start:] = merged + tail
        got = sorted(r[0] for r in fill + tail)
        return [Event(now_s, "track_backfill", t.uav,
                      f"UAV {t.uav}: {len(got)} track points flown out of contact received "
                      f"(vehicle time {got[0]:.1f}-{got[-1]:.1f} s)",
                      {"points": len(got), "from_t_s": got[0], "to_t_s": got[-1]})]

    def landing_clearances(self, now_s: float) -> list[Event]:
        """Landing one at a time: clear the first holding UAV once nobody is landing;
        re-send a clearance not acted on (still ``holding``) after ``resend_s``. Each
        ``landing_cleared`` event asks the shell to send that UAV a ``land`` command."""
        cur = self.landing_uav
        if cur is not None:
            st = self.uavs[cur]
            if st.state == "holding":
                if now_s - self._cleared_at_s < self.fleet.resend_s:
                    return []
                self._cleared_at_s = now_s
                return [Event(now_s, "landing_cleared", cur,
                              f"UAV {cur} cleared to land (again)", {"resend": True})]
            if st.state == "landing":
                return []
            self.landing_uav = None  # landed, done, failed or lost: the base is free
        self.landing_queue = [u for u in self.landing_queue if self.uavs[u].state == "holding"]
        if not self.landing_queue:
            return []
        nxt = self.landing_uav = self.landing_queue.pop(0)
        self._cleared_at_s = now_s
        waiting = len(self.landing_queue)
        return [Event(now_s, "landing_cleared", nxt,
                      f"UAV {nxt} cleared to land ({waiting} more holding)",
                      {"resend": False})]

    def tick(self, now_s: float) -> list[Event]:
        """Time passing: agents gone longer than ``lost_after_s`` are given up."""
        events: list[Event] = []
        for st in self.uavs.values():
            if st.terminal:
                continue
            if st.out_of_contact and now_s - (st.contact_lost_s or now_s) >= st.grace_s:
                away = now_s - (st.contact_lost_s or now_s)
                events += self._lose(st, f"out of contact {away:.0f} s", now_s)
            elif not st.alive and st.rejoin_by_s is not None and now_s >= st.rejoin_by_s:
                events += self._lose(st, "not back after the ground station restarted", now_s)
            elif (st.alive and not st.out_of_contact and st.state in _AIRBORNE
                  and st.last_rx_s is not None
                  and now_s - st.last_rx_s > self.fleet.telemetry_timeout_s):
                events += self._lose_contact(
                    st, f"no telemetry for {now_s - st.last_rx_s:.1f} s", st.last_rx_s, now_s)
            if st.reconcile and now_s >= st.reconcile_by_s:
                events += self._reconcile(st, now_s)
        return events + self._cancel_duplicates(now_s)

    def recall(self, uav: int, now_s: float) -> list[Event]:
        """The operator's RTL of ``uav`` was accepted: it flies home, and its unvisited
        PoIs go to the UAVs still flying (its assignment keeps only what it visited)."""
        st = self.uavs[uav]
        if st.recalled or (st.terminal and st.state != "recalled"):
            return []
        if st.assignment.energy is not None and st.state not in ("swapping", "recalled"):
            return [Event(now_s, "sortie_cut", uav,
                          f"UAV {uav} returning to launch on the operator's command: it flies "
                          f"its {len(self.unvisited(uav))} PoIs left after a battery swap "
                          "(rtl again while it swaps to stop it)")]
        st.recalled = True
        orphans = self.unvisited(uav)
        left = set(orphans)
        done = tuple(i for i in st.assignment.poi_ids if i not in left)
        st.assignment = replace(st.assignment, revision=st.assignment.revision + 1,
                                poi_ids=done, pois_enu_m=tuple(self.pois_m[i] for i in done))
        # published and stored like any revision; the agent, already going home, flies
        # no more of it (a restarted one finds nothing left to do)
        self.outbox.append(st.assignment)
        events = [Event(now_s, "recalled", uav,
                        f"UAV {uav} recalled by the operator: returning to launch; "
                        f"{len(orphans)} PoIs unvisited", {"unvisited": orphans})]
        if orphans and self.fleet.replan:
            events += self._replan(orphans, f"UAV {uav}: recalled by the operator", uav, now_s)
        elif orphans:
            self.unassigned += orphans
        return events

    def reachable(self) -> dict[int, str | None]:
        """Every UAV -> None if a command can reach its agent now, else why not."""
        out: dict[int, str | None] = {}
        for uid, st in self.uavs.items():
            out[uid] = (st.state if st.terminal else "recalled" if st.recalled else
                        None if st.out_of_contact else "offline" if not st.alive else None)
        return out

    def out_of_contact_ids(self) -> frozenset[int]:
        """The UAVs out of contact now (a command to them is queued, not refused)."""
        return frozenset(uid for uid, st in self.uavs.items() if st.out_of_contact)

    # ---- loss and re-planning ---------------------------------------------------------

    def _lose(self, st: UavStatus, why: str, now_s: float, state: str = "lost") -> list[Event]:
        """Give ``st`` up (state ``lost`` or ``failed``) and re-plan its unvisited PoIs."""
        st.lost_state = st.state
        st.state = state
        orphans = self.unvisited(st.uav)
        events = [Event(now_s, "uav_lost", st.uav,
                        f"UAV {st.uav} given up ({why}); {len(orphans)} PoIs unvisited",
                        {"reason": why, "unvisited": orphans})]
        if orphans and self.fleet.replan:
            events += self._replan(orphans, f"UAV {st.uav}: {why}", st.uav, now_s)
        elif orphans:
            self.unassigned += orphans
        return events

    def _recipient(self, st: UavStatus) -> Recipient:
        a = st.assignment
        pos = st.last_enu_m if st.last_enu_m is not None else a.pad_enu_m
        elapsed = (st.last.t_s if st.last is not None else 0.0)
        frac = (st.last.battery_pct / 100.0 if st.last is not None
                and st.last.battery_pct is not None else 1.0 - elapsed / a.endurance_s)
        left_s = max(0.0, a.endurance_s * (frac - self.fleet.reserve_fraction))
        if a.energy is not None:  # flown in sorties: more work is more sorties, not a limit
            left_s = math.inf
        return Recipient(st.uav, pos, a.pad_enu_m, tuple(self.unvisited(st.uav)),
                         a.speed_mps, left_s)

    def _replan(self, orphans: list[int], why: str, from_uav: int,
                now_s: float) -> list[Event]:
        recipients = [self._recipient(st) for st in self.uavs.values()
                      if st.alive and st.state in _CAN_TAKE_WORK and not st.recalled]
        result = reallocate(orphans, self.pois_m, recipients)
        self.unassigned += list(result.unassigned)
        for uav, gained in result.gained.items():
            st = self.uavs[uav]
            self._reassign(st, tuple(self.unvisited(uav)) + gained)
        record = {"at_s": round(now_s - self.started_s, 3), "reason": why, "from_uav": from_uav,
                  "moved": {str(u): list(g) for u, g in result.gained.items()},
                  "unassigned": list(result.unassigned)}
        self.replans.append(record)
        moved = ", ".join(f"{len(g)} to UAV {u}" for u, g in result.gained.items()) or "none"
        text = f"re-plan ({why}): {len(orphans)} PoIs moved: {moved}"
        if result.unassigned:
            text += f"; {len(result.unassigned)} no UAV can fly"
        return [Event(now_s, "replan", from_uav, text, record)]

    def _reassign(self, st: UavStatus, poi_ids: tuple[int, ...]) -> None:
        old = st.assignment
        st.assignment = replace(
            old, revision=old.revision + 1, poi_ids=poi_ids,
            pois_enu_m=tuple(self.pois_m[i] for i in poi_ids))
        st.assigned_ever |= set(poi_ids)
        st.tour = None
        self.outbox.append(st.assignment)

    def _rejoin(self, st: UavStatus, now_s: float) -> list[Event]:
        """A UAV presumed lost is back: the same UAV, in the state it was in (its own
        reports correct it); its PoIs are reconciled once it has said what it did while
        away (its next progress), or after a few seconds (:meth:`_reconcile`)."""
        away = now_s - (st.contact_lost_s if st.contact_lost_s is not None else now_s)
        st.state = st.lost_state or "waiting"
        st.contact_lost_s, st.last_rx_s = None, now_s
        st.reconcile, st.reconcile_by_s = True, now_s + RECONCILE_WAIT_S
        return [Event(now_s, "rejoined", st.uav,
                      f"UAV {st.uav} is back after {away:.0f} s, presumed lost: the same UAV "
                      f"({st.state}); its PoIs are re-split once it reports",
                      {"away_s": round(away, 3)})]

    def _reconcile(self, st: UavStatus, now_s: float) -> list[Event]:
        """A UAV back after it was presumed lost: its unvisited PoIs (the others took
        them), and those nobody could take, are pooled and re-split among it and the UAVs
        in contact that hold any of them (:func:`~uavcov.ground.replan.reallocate`), one
        new revision each; what it visited while away is cancelled from the others by
        :meth:`_cancel_duplicates`."""
        st.reconcile = False
        if st.state not in _CAN_TAKE_WORK or st.recalled:
            return [Event(now_s, "reconciled", st.uav,
                          f"UAV {st.uav} back ({st.state}): it takes no PoIs; the others "
                          "keep theirs")]
        pool = set(self.unvisited(st.uav)) | (set(self.unassigned) - self.visited)
        holders = [o for o in self.uavs.values() if o is not st and o.alive
                   and not o.out_of_contact and o.state in _CAN_TAKE_WORK and not o.recalled
                   and pool & set(o.assignment.poi_ids)]
        self.unassigned = [i for i in self.unassigned if i not in pool]
        recipients = []
        for x in (st, *holders):
            r = self._recipient(x)
            recipients.append(replace(r, remaining_poi_ids=tuple(
                i for i in r.remaining_poi_ids if i not in pool)))
        result = reallocate(sorted(pool), self.pois_m, recipients)
        for r in recipients:
            self._reassign(self.uavs[r.uav],
                           r.remaining_poi_ids + result.gained.get(r.uav, ()))
        self.unassigned += list(result.unassigned)
        moved = ", ".join(f"{len(g)} to UAV {u}" for u, g in result.gained.items()) or "none"
        record = {"at_s": round(now_s - self.started_s, 3),
                  "reason": f"UAV {st.uav} back after presumed lost", "from_uav": st.uav,
                  "moved": {str(u): list(g) for u, g in result.gained.items()},
                  "unassigned": list(result.unassigned)}
        self.replans.append(record)
        return [Event(now_s, "reconciled", st.uav,
                      f"re-split (UAV {st.uav} back): {len(pool)} PoIs: {moved}", record)]

    def _cancel_duplicates(self, now_s: float) -> list[Event]:
        """A PoI one UAV visited is dropped from every other UAV's assignment (a new
        revision, only for those in contact that can still take work)."""
        events = []
        for st in self.uavs.values():
            if not st.alive or st.out_of_contact or st.state not in _CAN_TAKE_WORK:
                continue
            own = set(st.visited)
            done = [i for i in st.assignment.poi_ids if i not in own and i in self.visited]
            if not done:
                continue
            self._reassign(st, tuple(self.unvisited(st.uav)))
            events.append(Event(now_s, "duplicates_cancelled", st.uav,
                                f"UAV {st.uav}: {len(done)} PoIs cancelled, already visited "
                                f"by another UAV: {done}", {"cancelled": done}))
        return events

    @property
    def flown_twice(self) -> list[int]:
        """The PoIs more than one UAV visited (e.g. one out of contact and its stand-in)."""
        count: dict[int, int] = {}
        for st in self.uavs.values():
            for i in set(st.visited) & self.poi_ids:
                count[i] = count.get(i, 0) + 1
        return sorted(i for i, c in count.items() if c > 1)

    # ---- persistence ------------------------------------------------------------------

    @staticmethod
    def _seq_ranges(seqs: set[int]) -> list[list[int]]:
        """``seqs`` as sorted ``[first, last]`` runs (a mission's Progress seqs are a run
        or a few: the snapshot stays small)."""
        runs: list[list[int]] = []
        for q in sorted(seqs):
            if runs and q == runs[-1][1] + 1:
                runs[-1][1] = q
            else:
                runs.append([q, q])
        return runs

    def snapshot(self, *, whole: bool = True) -> dict[str, Any]:
        """The mission's state as plain data (JSON-able), without the tracks (the store
        keeps those row by row); :meth:`restore` rebuilds it. ``whole=False`` leaves out
        what does not change between re-plans, for a store that keeps it apart (the PoIs,
        each UAV's assignment and tour: a UAV's ``revision`` and ``tour_revision`` say
        which; :meth:`~uavcov.ground.store.MissionStore.load` puts them back), and each
        UAV's last telemetry (its agent's next message, after a restart, brings it)."""
        uavs: dict[str, dict[str, Any]] = {}
        for uid, st in self.uavs.items():
            d: dict[str, Any] = {
                "revision": st.assignment.revision, "state": st.state,
                "ever_alive": st.ever_alive, "visited": st.visited,
                "assigned_ever": sorted(st.assigned_ever), "flown_m": st.flown_m,
                "last_enu_m": st.last_enu_m, "message": st.message,
                "tour_revision": None if st.tour is None else st.tour.revision,
                "recalled": st.recalled,
                "progress_seqs": self._seq_ranges(st.progress_seqs),
                "progress_sent_s": st.progress_sent_s,
                "sorties": [m.to_map() for _, m in sorted(st.sorties.items())],
            }
            if whole:
                d["last"] = None if st.last is None else st.last.to_map()
                d["assignment"] = st.assignment.to_map()
                d["tour"] = None if st.tour is None else st.tour.to_map()
            uavs[str(uid)] = d
        doc: dict[str, Any] = {
            "version": 1, "mission_id": self.mission_id, "started_s": self.started_s,
            "replans": self.replans, "unassigned": self.unassigned,
            "landing_queue": self.landing_queue, "landing_uav": self.landing_uav,
            "paused": self.paused, "uavs": uavs, "captures": self.photos.snapshot(),
        }
        if whole:
            doc.update(self.static())
        return doc

    def static(self) -> dict[str, Any]:
        """The part of :meth:`snapshot` fixed for the whole mission: the PoIs."""
        return {"poi_ids": sorted(self.poi_ids),
                "pois_m": {str(i): list(p) for i, p in self.pois_m.items()}}

    @classmethod
    def restore(cls, doc: dict[str, Any], *, fleet: FleetSettings,
                tracks: dict[int, list[tuple[float, float, float, float, float, float, float]]],
                now_s: float) -> MissionControl:
        """The MissionControl a :meth:`snapshot` was taken of (every agent offline until
        its liveliness is seen again; one not back within ``fleet.rejoin_grace_s`` of
        ``now_s`` is given up), with the recorded ``tracks``."""
        import msgpack

        from uavcov.common.schema import decode_as

        def msg(kind: type[Any], m: dict[str, Any] | None) -> Any:
            return None if m is None else decode_as(msgpack.packb(m), kind, "state")

        assignments = {int(u): msg(Assignment, d["assignment"]) for u, d in doc["uavs"].items()}
        mc = cls(assignments, started_s=float(doc["started_s"]), fleet=fleet)
        mc.poi_ids = frozenset(int(i) for i in doc["poi_ids"])
        mc.pois_m = {int(i): (float(p[0]), float(p[1])) for i, p in doc["pois_m"].items()}
        mc.replans = list(doc["replans"])
        mc.unassigned = list(doc["unassigned"])
        mc.landing_queue = list(doc["landing_queue"])
        mc.landing_uav = doc["landing_uav"]
        mc.paused = bool(doc.get("paused", False))
        for u, d in doc["uavs"].items():
            st = mc.uavs[int(u)]
            st.state = d["state"]
            st.ever_alive = bool(d["ever_alive"])
            st.visited = list(d["visited"])
            st.assigned_ever = set(d["assigned_ever"])
            st.flown_m = float(d["flown_m"])
            st.last_enu_m = None if d["last_enu_m"] is None else tuple(d["last_enu_m"])
            st.message = d["message"]
            st.recalled = bool(d.get("recalled", False))
            st.progress_seqs = {q for lo, hi in d.get("progress_seqs", ())
                                for q in range(int(lo), int(hi) + 1)}
            st.progress_sent_s = float(d.get("progress_sent_s", 0.0))
            st.tour = msg(Tour, d["tour"])
            st.sorties = {m.index: m for m in (msg(Sortie, x) for x in d.get("sorties", ()))}
            st.last = msg(Telemetry, d.get("last"))
            st.track = list(tracks.get(int(u), []))
            if not st.terminal:
                st.rejoin_by_s = now_s + fleet.rejoin_grace_s
        mc.photos.restore(doc.get("captures", ()), mc.pois_m, mc.frame)
        return mc

    def take_outbox(self) -> list[Assignment]:
        """The new assignments since the last call (to publish)."""
        out, self.outbox = self.outbox, []
        return out

    # ---- views ------------------------------------------------------------------------

    @property
    def finished(self) -> bool:
        """Every UAV is done, failed or lost."""
        return all(st.terminal for st in self.uavs.values())

    @property
    def visited(self) -> frozenset[int]:
        return frozenset(i for st in self.uavs.values() for i in st.visited) & self.poi_ids

    @property
    def covered(self) -> frozenset[int]:
        """The PoIs covered: visited, or on a camera mission photographed (confirmed)."""
        if not self.camera:
            return self.visited
        return frozenset(self.photos.confirmed) & self.poi_ids

    @property
    def coverage_fraction(self) -> float:
        """Covered PoIs / all PoIs."""
        return len(self.covered) / len(self.poi_ids) if self.poi_ids else 1.0

    def unvisited(self, uav: int) -> list[int]:
        """The UAV's current PoIs that nobody has visited yet."""
        st = self.uavs[uav]
        seen = set(st.visited) | self.visited
        return [i for i in st.assignment.poi_ids if i not in seen]

    def status_rows(self, now_s: float | None = None) -> list[dict[str, Any]]:
        """One row per UAV (:func:`~uavcov.ground.mission_views.status_rows`)."""
        return mission_views.status_rows(self, now_s)

    def status_text(self, now_s: float) -> str:
        """The terminal status block (:func:`~uavcov.ground.mission_views.status_text`)."""
        return mission_views.status_text(self, now_s)

    def report(self, now_s: float) -> dict[str, Any]:
        """The mission report, report.json (:func:`~uavcov.ground.mission_views.report`)."""
        return mission_views.report(self, now_s)

    def tracks(self) -> dict[int, np.ndarray]:
        """Each UAV's received track, (k, 7): t_s, e, n, u, lat, lon, alt."""
        return {uid: np.asarray(st.track, dtype=float).reshape(-1, 7)
                for uid, st in self.uavs.items()}

    # ---- helpers ----------------------------------------------------------------------

    def _mine(self, uav: int, mission_id: str) -> UavStatus | None:
        st = self.uavs.get(uav)
        return st if st is not None and mission_id == self.mission_id else None

    def _stale(self, what: str, uav: int, mission_id: str, now_s: float) -> list[Event]:
        why = (f"UAV {uav} is not in this mission" if uav not in self.uavs else
               f"mission {mission_id!r} is not this one ({self.mission_id!r})")
        return [Event(now_s, "dropped", uav, f"{what} from UAV {uav} dropped: {why}")]

    def _merge_visited(self, st: UavStatus, ids: tuple[int, ...],
                       now_s: float) -> list[Event]:
        known = set(st.visited)
        events = []
        for i in ids:
            if i in known:
                continue
            known.add(i)
            st.visited.append(i)
            if i in self.poi_ids:
                events.append(Event(now_s, "poi_visited", st.uav,
                                    f"UAV {st.uav} visited PoI {i}", {"poi": i}))
        return events

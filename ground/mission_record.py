"""A recorded mission read back from its state folder, as plain data.

:func:`load_record` reads what ``ground-station start`` leaves under ``--state-dir``
(finished, interrupted or still running) into one :class:`MissionRecord`:

* the mission's fixed part (:class:`MissionStatic`): the region and the cells from
  ``plan.geojson``, the PoIs, the base, the no-fly zones, the footprint and the ground's
  planned tours from ``plan.json`` (ENU metres of the mission frame); without the plan
  files, what the assignments carry (PoIs, base, no-fly zones, no region);
* the JSON Lines streams of :class:`~uavcov.ground.station._Recorder`: every assignment
  revision (``assignments.jsonl``), every tour with its GA history (``tours.jsonl``), each
  UAV's telemetry track (``telemetry.jsonl``), the agents' progress messages
  (``progress.jsonl``) and the ground's events (``events.jsonl``);
* ``mission.db`` (SQLite: the mission id, start time and state; the assignments, tours,
  tracks and events when their JSONL file is missing) and ``report.json`` if present;
* on a camera mission, the camera (:class:`CameraRecord`, from plan.json's
  ``mission.camera``, else the assignments') and the photos the vehicles confirmed
  (:class:`PhotoRecord`, ``captures.jsonl``, else mission.db's last snapshot), each
  judged by the ground's own rule (:class:`~uavcov.ground.captures.CaptureBook`: the PoI
  a photo confirms, once each, within 5 m).

Unknown fields and unknown files are ignored (newer recordings add some); every file but
one of the recorded ones is optional. Bad input raises
:class:`~uavcov.common.errors.InputError` naming the file, the line and the field; only a
truncated *last* line of a JSONL file (a mission still writing it) is skipped, with a
warning in :attr:`MissionRecord.warnings` and the log.

Times: ``*_unix_s`` are the ground station's wall clock (Unix seconds, what events and
telemetry reception are stamped with); ``t_s`` of telemetry and progress is the
vehicle's own clock. :meth:`MissionRecord.mission_s` turns a Unix time into seconds since
the mission started.
"""

from __future__ import annotations

import json
import logging
import math
import sqlite3
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import Polygon, shape
from shapely.geometry.base import BaseGeometry

from uavcov.common.antimeridian import merge_cut_parts, touches_antimeridian
from uavcov.common.errors import InputError
from uavcov.common.footprint import parse_footprint
from uavcov.common.geometry import EnuFrame
from uavcov.common.mission import NoFlyZone
from uavcov.common.schema import Capture

from .captures import CaptureBook

__all__ = [
    "RECORD_FILES",
    "AssignmentRecord",
    "CameraRecord",
    "EventRecord",
    "MissionRecord",
    "MissionStatic",
    "PhotoRecord",
    "ProgressRecord",
    "ReplanRecord",
    "StateSpan",
    "TourRecord",
    "Track",
    "Visit",
    "load_record",
]

log = logging.getLogger("uavcov.ground.mission_record")

FloatArray = NDArray[np.float64]

#: Files of which at least one makes a folder a mission state folder.
RECORD_FILES = ("events.jsonl", "telemetry.jsonl", "tours.jsonl", "progress.jsonl",
                "assignments.jsonl", "mission.db", "report.json")

#: Event kinds worth a line in a report: problems, losses and failures.
PROBLEM_KINDS = frozenset({"warning", "failed", "uav_lost", "agent_lost", "dropped",
                           "bad_tour", "unknown_agent", "timeout", "out_of_contact",
                           "duplicates_cancelled", "command_expired"})

#: Telemetry this many vehicle seconds older than the last kept is a new vehicle clock
#: (as in :mod:`uavcov.ground.mission_control`); less is a duplicate or late message.
_CLOCK_RESET_S = 5.0


# ------------------------------------------------------------------------- the records


@dataclass(frozen=True)
class CameraRecord:
    """The survey camera of a camera mission, as far as the record knows it (None:
    unknown): the camera's ``name`` and ``preset``, the ground sample distance ``gsd_cm``
    (cm/px) at ``altitude_m`` above the base, ``footprint_m`` (east, north: what the
    overlaps leave of a photo, the mesh's footprint), ``image_footprint_m`` (east, north:
    the ground one photo sees), the ``front_overlap`` and ``side_overlap`` fractions and
    the hover ``hold_s`` before each shot. From plan.json every field is known; from the
    assignments only the altitude, the GSD and the hold."""

    name: str | None = None
    preset: str | None = None
    gsd_cm: float | None = None
    altitude_m: float | None = None
    footprint_m: tuple[float, float] | None = None
    image_footprint_m: tuple[float, float] | None = None
    front_overlap: float | None = None
    side_overlap: float | None = None
    hold_s: float | None = None


@dataclass(frozen=True)
class PhotoRecord:
    """A photo a vehicle confirmed (a ``capture`` message; resends left out): image
    ``image_index`` of UAV ``uav`` at ``lat_deg``, ``lon_deg`` (WGS84), ``alt_m`` above
    home, vehicle time ``t_s``; ``poi_id`` the PoI the agent named (None: none),
    ``distance_m`` the agent's distance to its nearest PoI; ``enu_m`` (east, north) in
    the mission frame (None without a frame), ``distance_to_poi_m`` the ground's distance
    to ``poi_id``; ``confirms`` the PoI this photo confirmed by the ground's rule (None:
    none: at no PoI, too far from the one named, or that PoI had its photo already);
    ``rx_unix_s`` when the ground received it."""

    uav: int
    image_index: int
    t_s: float
    lat_deg: float
    lon_deg: float
    alt_m: float
    poi_id: int | None = None
    distance_m: float | None = None
    enu_m: tuple[float, float] | None = None
    distance_to_poi_m: float | None = None
    confirms: int | None = None
    rx_unix_s: float | None = None


@dataclass(frozen=True)
class MissionStatic:
    """The mission's fixed part, ENU metres of the frame at ``origin_*`` (WGS84 deg, m).

    ``region_m``: the region of interest (None without plan.geojson); ``pois_m`` (n, 2)
    the PoIs, row k being PoI ``poi_ids[k]``; ``cells_m`` (n,) their Voronoi cells (None
    without plan.geojson, an entry None for an empty cell); ``footprint``: the sensor
    footprint spec (``circle:R``, ``square:S``, ``rect:LxW``; None if unknown);
    ``planned_m``: the ground's planned tour per UAV, (m, 2) base -> ... -> base (from
    plan.json; empty without it); ``camera``: the survey camera (None: none, or unknown).
    """

    origin_lat_deg: float
    origin_lon_deg: float
    origin_alt_m: float
    base_m: tuple[float, float]
    region_m: BaseGeometry | None
    no_fly: tuple[NoFlyZone, ...]
    poi_ids: tuple[int, ...]
    pois_m: FloatArray
    cells_m: tuple[BaseGeometry | None, ...] | None
    footprint: str | None
    planned_m: Mapping[int, FloatArray] = field(default_factory=dict)
    camera: CameraRecord | None = None

    def footprints_m(self) -> NDArray[np.object_] | None:
        """(n,) each PoI's sensor footprint polygon (ENU m), None if the spec is unknown."""
        if self.footprint is None:
            return None
        return parse_footprint(self.footprint).polygons_at(self.pois_m)


@dataclass(frozen=True)
class AssignmentRecord:
    """One assignment revision of one UAV (``assignments.jsonl``): its PoIs
    ``poi_ids`` at ``pois_m`` (k, 2) ENU m; the rest None when not recorded (``camera``:
    None without a camera)."""

    uav: int
    revision: int
    poi_ids: tuple[int, ...]
    pois_m: FloatArray
    mission: str | None = None
    mission_id: str | None = None
    base_m: tuple[float, float] | None = None
    pad_m: tuple[float, float] | None = None
    altitude_m: float | None = None
    takeoff_delay_s: float | None = None
    origin: tuple[float, float, float] | None = None  # lat_deg, lon_deg, alt_m
    no_fly_m: tuple[FloatArray, ...] = ()
    camera: CameraRecord | None = None


@dataclass(frozen=True)
class TourRecord:
    """A tour an agent solved (``tours.jsonl``): ``poi_order``, ``path_m`` (m, 2) ENU m,
    ``length_m``, GA ``solve_s``, ``generations`` and ``history_m`` (g,) best length per
    generation; ``rx_unix_s`` when the ground stamped its reception (newer recordings)."""

    uav: int
    revision: int
    poi_order: tuple[int, ...]
    path_m: FloatArray
    length_m: float
    flight_time_s: float | None = None
    solve_s: float | None = None
    generations: int | None = None
    history_m: FloatArray = field(default_factory=lambda: np.zeros(0))
    rx_unix_s: float | None = None


@dataclass(frozen=True)
class Track:
    """One UAV's telemetry in arrival order, duplicates dropped: ``rx_unix_s`` (k,) ground
    reception time (NaN if unknown), ``t_s`` (k,) vehicle time, ``enu_m`` (k, 3) east,
    north (m, mission frame) and altitude above home (m), ``geo`` (k, 3) lat_deg,
    lon_deg, alt_m, ``battery_pct`` (k,) NaN while unknown; ``visited``: every PoI the
    telemetry reported, in order."""

    uav: int
    rx_unix_s: FloatArray
    t_s: FloatArray
    enu_m: FloatArray
    geo: FloatArray
    battery_pct: FloatArray
    visited: tuple[int, ...] = ()

    @property
    def flown_m(self) -> float:
        """Horizontal length of the track (m), a new vehicle clock starting a new leg."""
        if self.enu_m.shape[0] < 2:
            return 0.0
        steps = np.hypot(*np.diff(self.enu_m[:, :2], axis=0).T)
        steps[np.diff(self.t_s) < 0] = 0.0  # the jump to a new vehicle's first fix
        return float(steps[np.isfinite(steps)].sum())

    @property
    def battery_end_pct(self) -> float | None:
        known = self.battery_pct[np.isfinite(self.battery_pct)]
        return float(known[-1]) if known.size else None


@dataclass(frozen=True)
class ProgressRecord:
    """An agent's progress message (``progress.jsonl``): ``event`` (state, visited,
    warning, failed, ...), the agent's ``state``, ``poi_id``, ``message``, vehicle time
    ``t_s``; the agent's ``sent_unix_s`` and the ground's ``rx_unix_s`` when recorded."""

    uav: int
    revision: int
    seq: int
    event: str
    state: str
    t_s: float
    poi_id: int | None = None
    message: str = ""
    sent_unix_s: float | None = None
    rx_unix_s: float | None = None

    @property
    def unix_s(self) -> float | None:
        """Best known wall time of the message: reception, else sending."""
        return self.rx_unix_s if self.rx_unix_s is not None else self.sent_unix_s


@dataclass(frozen=True)
class EventRecord:
    """A ground event (``events.jsonl``): ``t_unix_s``, ``kind``, ``uav`` (0: the
    fleet), ``text``, and every other recorded field in ``data``."""

    t_unix_s: float
    kind: str
    uav: int
    text: str
    data: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class StateSpan:
    """UAV ``uav`` was in ``state`` from ``start_unix_s`` to ``end_unix_s`` (ground
    time). ``offline``: its agent was gone; ``not joined``: it never appeared."""

    uav: int
    state: str
    start_unix_s: float
    end_unix_s: float


@dataclass(frozen=True)
class Visit:
    """PoI ``poi`` first reported visited by UAV ``uav`` at ``t_unix_s`` (ground time)."""

    uav: int
    poi: int
    t_unix_s: float


@dataclass(frozen=True)
class ReplanRecord:
    """A re-plan: ``at_unix_s`` (None if only its mission time is known), ``at_s`` since
    the start, the ``reason``, the UAV given up, which PoIs ``moved`` to which UAV, and
    the PoIs nobody could take."""

    at_unix_s: float | None
    at_s: float
    reason: str
    from_uav: int
    moved: Mapping[int, tuple[int, ...]]
    unassigned: tuple[int, ...]


@dataclass(frozen=True)
class MissionRecord:
    """Everything recorded of one mission (see the module docstring).

    ``state``: ``complete``, ``failed``, ``interrupted`` or ``running`` (no end recorded:
    still flying, or the ground station was killed); ``assignments`` and ``tours``: per
    UAV, by revision (tours in arrival order); ``report``: report.json's document;
    ``warnings``: what the reader skipped; ``sources``: the names of the files it read;
    ``photos``: every photo the vehicles confirmed, in arrival order (none without a
    camera).
    """

    state_dir: Path
    mission: str
    mission_id: str
    started_unix_s: float
    ended_unix_s: float | None
    state: str
    uav_ids: tuple[int, ...]
    static: MissionStatic | None
    assignments: Mapping[int, tuple[AssignmentRecord, ...]]
    tours: Mapping[int, tuple[TourRecord, ...]]
    tracks: Mapping[int, Track]
    progress: tuple[ProgressRecord, ...]
    events: tuple[EventRecord, ...]
    report: Mapping[str, Any] | None
    warnings: tuple[str, ...] = ()
    sources: tuple[str, ...] = ()
    photos: tuple[PhotoRecord, ...] = ()

    # ---- times ------------------------------------------------------------------------

    @property
    def last_unix_s(self) -> float:
        """The end of the mission, or the last time anything was recorded."""
        if self.ended_unix_s is not None:
            return self.ended_unix_s
        times = [self.started_unix_s]
        times += [e.t_unix_s for e in self.events]
        times += [float(np.nanmax(t.rx_unix_s)) for t in self.tracks.values()
                  if np.isfinite(t.rx_unix_s).any()]
        times += [p.unix_s for p in self.progress if p.unix_s is not None]
        return max(times)

    @property
    def duration_s(self) -> float:
        """Mission duration (s): report.json's, else start to :attr:`last_unix_s`."""
        if self.report is not None and _is_number(self.report.get("duration_s")):
            return float(self.report["duration_s"])
        return self.last_unix_s - self.started_unix_s

    def mission_s(self, unix_s: float) -> float:
        """Seconds since the mission started."""
        return unix_s - self.started_unix_s

    # ---- derived views ----------------------------------------------------------------

    @property
    def poi_ids(self) -> tuple[int, ...]:
        """Every PoI of the mission, ascending."""
        if self.static is not None and self.static.poi_ids:
            return tuple(sorted(self.static.poi_ids))
        return tuple(sorted({i for revs in self.assignments.values()
                             for a in revs for i in a.poi_ids}))

    def assigned_ever(self, uav: int) -> frozenset[int]:
        """Every PoI any revision gave ``uav``."""
        return frozenset(i for a in self.assignments.get(uav, ()) for i in a.poi_ids)

    def visits(self) -> tuple[Visit, ...]:
        """First visit of each (UAV, PoI), in time order: from the ``poi_visited`` events,
        else (no events.jsonl) from the telemetry's and progress' visited lists."""
        seen: set[tuple[int, int]] = set()
        out: list[Visit] = []
        events = [e for e in self.events if e.kind == "poi_visited" and "poi" in e.data]
        if events:
            for e in events:
                poi = e.data["poi"]
                if isinstance(poi, int) and (e.uav, poi) not in seen:
                    seen.add((e.uav, poi))
                    out.append(Visit(e.uav, poi, e.t_unix_s))
            return tuple(out)
        for p in self.progress:
            if p.poi_id is not None and p.unix_s is not None and (p.uav, p.poi_id) not in seen:
                seen.add((p.uav, p.poi_id))
                out.append(Visit(p.uav, p.poi_id, p.unix_s))
        for tr in self.tracks.values():
            for i in tr.visited:
                if (tr.uav, i) not in seen:
                    seen.add((tr.uav, i))
                    out.append(Visit(tr.uav, i, math.nan))
        return tuple(sorted(out, key=lambda v: (math.isnan(v.t_unix_s), v.t_unix_s)))

    def visited_by(self) -> dict[int, int]:
        """PoI id -> the UAV that visited it first (PoIs of this mission only)."""
        ids = set(self.poi_ids)
        out: dict[int, int] = {}
        for v in self.visits():
            if v.poi in ids:
                out.setdefault(v.poi, v.uav)
        return out

    @property
    def camera(self) -> CameraRecord | None:
        """The mission's camera: plan.json's, else the assignments'; a camera with every
        field unknown when only report.json says there was one; None: no camera."""
        if self.static is not None and self.static.camera is not None:
            return self.static.camera
        cam = next((a.camera for revs in self.assignments.values() for a in revs
                    if a.camera is not None), None)
        if cam is None and (self.report or {}).get("camera") is True:
            return CameraRecord()
        return cam

    def photographed_by(self) -> dict[int, int]:
        """PoI id -> the UAV whose photo confirmed it (PoIs of this mission only)."""
        ids = set(self.poi_ids)
        return {p.confirms: p.uav for p in self.photos
                if p.confirms is not None and p.confirms in ids}

    def unphotographed(self) -> tuple[int, ...]:
        """The mission's PoIs without a confirmed photo, ascending."""
        done = self.photographed_by()
        return tuple(i for i in self.poi_ids if i not in done)

    def replans(self) -> tuple[ReplanRecord, ...]:
        """Every re-plan: from the ``replan`` events, else from report.json."""
        out = []
        for e in self.events:
            if e.kind == "replan":
                out.append(_replan(e.data, e.t_unix_s, self.mission_s(e.t_unix_s), e.uav))
        if not out and self.report is not None:
            for doc in self.report.get("replans") or ():
                if isinstance(doc, dict):
                    at = doc.get("at_s")
                    out.append(_replan(doc, None, _num(at) if _is_number(at) else math.nan,
                                       0))
        return tuple(out)

    def problems(self) -> tuple[EventRecord, ...]:
        """Warnings, failures, losses, dropped messages and the like, in time order."""
        return tuple(e for e in self.events if e.kind in PROBLEM_KINDS)

    def state_spans(self) -> dict[int, tuple[StateSpan, ...]]:
        """Each UAV's states over mission time (ground time), from the events, else
        (no events.jsonl) from the progress messages. Spans of no duration are left out
        except the last (the UAV's state now), which ends at :attr:`last_unix_s`."""
        end = self.last_unix_s
        changes: dict[int, list[tuple[float, str]]] = {u: [] for u in self.uav_ids}
        if self.events:
            for uav, t, state in _state_changes(self.events):
                changes.setdefault(uav, []).append((t, state))
        else:
            for p in self.progress:
                if p.unix_s is not None:
                    changes.setdefault(p.uav, []).append((p.unix_s, p.state))
        out: dict[int, tuple[StateSpan, ...]] = {}
        for uav, seq in changes.items():
            spans: list[StateSpan] = []
            t0, state = self.started_unix_s, "not joined"
            for t, new in sorted(seq, key=lambda c: c[0]):
                if new == state:
                    continue
                if t > t0:
                    spans.append(StateSpan(uav, state, t0, t))
                t0, state = max(t, t0), new
            spans.append(StateSpan(uav, state, t0, max(end, t0)))  # its state now
            out[uav] = tuple(spans)
        return out


def _state_changes(events: tuple[EventRecord, ...]) -> Iterator[tuple[int, float, str]]:
    """(uav, t_unix_s, state) each time an event changes what the ground knows of a UAV:
    its state events; ``offline`` while its agent is gone; ``lost`` or ``failed`` when
    given up; back to its state (or ``waiting``, a fresh UAV) when its agent returns."""
    current: dict[int, str] = {}
    before_offline: dict[int, str] = {}
    for e in events:
        new: str | None = None
        if e.kind == "state" and isinstance(e.data.get("to"), str):
            new = str(e.data["to"])
        elif e.kind == "uav_lost":
            new = "failed" if str(e.data.get("reason", "")).startswith("abort") else "lost"
        elif e.kind == "agent_lost":
            before_offline[e.uav] = current.get(e.uav, "waiting")
            new = "offline"
        elif e.kind in ("agent_joined", "rejoined"):
            if "fresh UAV" in e.text:
                new = "waiting"
            elif current.get(e.uav, "not joined") in ("not joined", "offline"):
                new = before_offline.pop(e.uav, "waiting")
        if new is not None:
            current[e.uav] = new
            yield e.uav, e.t_unix_s, new


def _replan(doc: Mapping[str, Any], at_unix_s: float | None, at_s: float,
            uav: int) -> ReplanRecord:
    moved: dict[int, tuple[int, ...]] = {}
    raw = doc.get("moved")
    if isinstance(raw, dict):
        for k, ids in raw.items():
            if str(k).isdigit() and isinstance(ids, list):
                moved[int(k)] = tuple(int(i) for i in ids if isinstance(i, int))
    from_uav = doc.get("from_uav")
    unassigned = doc.get("unassigned")
    return ReplanRecord(
        at_unix_s=at_unix_s, at_s=at_s, reason=str(doc.get("reason", "")),
        from_uav=from_uav if isinstance(from_uav, int) else uav, moved=moved,
        unassigned=tuple(i for i in (unassigned if isinstance(unassigned, list) else ())
                         if isinstance(i, int)))


# ---------------------------------------------------------------------- field checks

Check = Callable[[Any], Any]


class _BadError(ValueError):
    """A field value that is wrong: the message says why (the caller names the place)."""


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _num(v: Any) -> float:
    if not _is_number(v):
        raise _BadError(f"{_show(v)} is not a finite number")
    return float(v)


def _int(v: Any) -> int:
    if not isinstance(v, int) or isinstance(v, bool):
        raise _BadError(f"{_show(v)} is not an integer")
    return v


def _text(v: Any) -> str:
    if not isinstance(v, str):
        raise _BadError(f"{_show(v)} is not a string")
    return v


def _ids(v: Any) -> tuple[int, ...]:
    if not isinstance(v, list) or not all(isinstance(i, int) and not isinstance(i, bool)
                                          for i in v):
        raise _BadError(f"{_show(v)} is not a list of integers")
    return tuple(v)


def _points(v: Any) -> FloatArray:
    if not isinstance(v, list) or not all(
            isinstance(p, list) and len(p) == 2 and all(_is_number(x) for x in p) for p in v):
        raise _BadError(f"{_show(v)} is not a list of [x, y] number pairs")
    return np.asarray(v, dtype=float).reshape(-1, 2)


def _numbers(v: Any) -> FloatArray:
    if not isinstance(v, list) or not all(_is_number(x) for x in v):
        raise _BadError(f"{_show(v)} is not a list of finite numbers")
    return np.asarray(v, dtype=float)


def _point(v: Any) -> tuple[float, float]:
    pts = _points([v])
    return float(pts[0, 0]), float(pts[0, 1])


def _camera(v: Any) -> CameraRecord:
    """A camera object (plan.json's ``mission.camera``, an assignment's ``camera``);
    every member optional, a wrong one named."""
    if not isinstance(v, dict):
        raise _BadError(f"{_show(v)} is not an object")

    def member(name: str, check: Check) -> Any:
        if v.get(name) is None:
            return None
        try:
            return check(v[name])
        except _BadError as exc:
            raise _BadError(f"{name}: {exc}") from None

    return CameraRecord(
        name=member("name", _text), preset=member("preset", _text),
        gsd_cm=member("gsd_cm", _num), altitude_m=member("altitude_m", _num),
        footprint_m=member("footprint_m", _point),
        image_footprint_m=member("image_footprint_m", _point),
        front_overlap=member("front_overlap", _num), side_overlap=member("side_overlap", _num),
        hold_s=member("hold_s", _num))


def _optional(check: Check) -> Check:
    def inner(v: Any) -> Any:
        return None if v is None else check(v)
    return inner


def _show(v: Any) -> str:
    text = json.dumps(v) if not isinstance(v, float) or math.isfinite(v) else repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


class _Line:
    """One JSONL line's object: ``need`` and ``may`` read checked fields and raise
    InputError naming the file, the line and the field."""

    def __init__(self, path: Path, number: int, doc: dict[str, Any]) -> None:
        self.path, self.number, self.doc = path, number, doc

    def need(self, name: str, check: Check) -> Any:
        if name not in self.doc:
            raise InputError(f"{self.path}: line {self.number}", name, "missing")
        return self._checked(name, check)

    def may(self, name: str, check: Check, default: Any = None) -> Any:
        if self.doc.get(name) is None:
            return default
        return self._checked(name, check)

    def _checked(self, name: str, check: Check) -> Any:
        try:
            return check(self.doc[name])
        except _BadError as exc:
            raise InputError(f"{self.path}: line {self.number}", name, str(exc)) from None


def _read_jsonl(path: Path, warnings: list[str]) -> Iterator[_Line]:
    """The objects of a JSON Lines file, one :class:`_Line` each (blank lines skipped).

    A last line without its newline that is not valid JSON is a record still being
    written: skipped with a warning. Any other bad line raises InputError.
    """
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(str(path), "file", f"cannot be read: {exc.strerror}") from None
    lines = data.split(b"\n")
    for number, raw in enumerate(lines, start=1):
        if not raw.strip():
            continue
        problem = ""
        try:
            doc = json.loads(raw)
        except UnicodeDecodeError:
            problem = "is not UTF-8 text"
        except json.JSONDecodeError as exc:
            problem = f"is not valid JSON ({exc.msg} at column {exc.colno})"
        if problem:
            if number == len(lines):  # no newline after it: the mission may be writing it
                text = f"{path} line {number}: truncated last line skipped ({problem})"
                warnings.append(text)
                log.warning("truncated last line skipped",
                            extra={"file": str(path), "line": number})
                continue
            raise InputError(str(path), f"line {number}", problem)
        if not isinstance(doc, dict):
            raise InputError(str(path), f"line {number}", f"{_show(doc)} is not a JSON object")
        yield _Line(path, number, doc)


# ---------------------------------------------------------------------- the streams


def _events(lines: Iterable[_Line]) -> list[EventRecord]:
    out = []
    for ln in lines:
        t, kind = ln.need("t_s", _num), ln.need("kind", _text)
        uav, text = ln.need("uav", _int), ln.need("text", _text)
        data = {k: v for k, v in ln.doc.items() if k not in ("t_s", "kind", "uav", "text")}
        out.append(EventRecord(t, kind, uav, text, data))
    return out


def _assignment(ln: _Line) -> AssignmentRecord:
    ids = ln.need("poi_ids", _ids)
    pois = ln.need("pois_enu_m", _points)
    if pois.shape[0] != len(ids):
        raise InputError(f"{ln.path}: line {ln.number}", "pois_enu_m",
                         f"{pois.shape[0]} positions for {len(ids)} poi_ids")
    origin = None
    if all(_is_number(ln.doc.get(k)) for k in ("origin_lat_deg", "origin_lon_deg")):
        origin = (float(ln.doc["origin_lat_deg"]), float(ln.doc["origin_lon_deg"]),
                  ln.may("origin_alt_m", _num, 0.0))
    zones = ln.doc.get("no_fly_enu_m")
    no_fly = tuple(_points(z) for z in zones) if isinstance(zones, list) and all(
        isinstance(z, list) for z in zones) else ()
    return AssignmentRecord(
        uav=ln.need("uav", _int), revision=ln.need("revision", _int), poi_ids=ids,
        pois_m=pois, mission=ln.may("mission", _text), mission_id=ln.may("mission_id", _text),
        base_m=ln.may("base_enu_m", _point), pad_m=ln.may("pad_enu_m", _point),
        altitude_m=ln.may("altitude_m", _num), takeoff_delay_s=ln.may("takeoff_delay_s", _num),
        origin=origin, no_fly_m=no_fly, camera=ln.may("camera", _camera))


def _tour(ln: _Line) -> TourRecord:
    return TourRecord(
        uav=ln.need("uav", _int), revision=ln.need("revision", _int),
        poi_order=ln.need("poi_order", _ids), path_m=ln.need("path_enu_m", _points),
        length_m=ln.need("length_m", _num), flight_time_s=ln.may("flight_time_s", _num),
        solve_s=ln.may("solve_s", _num), generations=ln.may("generations", _int),
        history_m=ln.may("history_m", _numbers, np.zeros(0)),
        rx_unix_s=ln.may("rx_unix_s", _num))


def _progress(lines: Iterable[_Line]) -> list[ProgressRecord]:
    out = []
    for ln in lines:
        out.append(ProgressRecord(
            uav=ln.need("uav", _int), revision=ln.need("revision", _int),
            seq=ln.need("seq", _int), event=ln.need("event", _text),
            state=ln.need("state", _text), t_s=ln.need("t_s", _num),
            poi_id=ln.may("poi_id", _int), message=ln.may("message", _text, ""),
            sent_unix_s=ln.may("sent_unix_s", _num), rx_unix_s=ln.may("rx_unix_s", _num)))
    return out


def _photos(lines: Iterable[_Line], mission_id: str, frame: EnuFrame | None,
            static: MissionStatic | None) -> list[PhotoRecord]:
    """The photos of ``captures`` lines of this mission (another mission's, and resends,
    left out), judged as the ground judges them (a :class:`CaptureBook` fed in the same
    order); without a frame none is placed or confirms anything."""
    book = CaptureBook()
    pois: dict[int, tuple[float, float]] = {}
    if static is not None:
        pois = {int(i): (float(p[0]), float(p[1]))
                for i, p in zip(static.poi_ids, static.pois_m, strict=True)}
    out: list[PhotoRecord] = []
    seen: set[tuple[int, int, float]] = set()
    for ln in lines:
        mid = ln.may("mission_id", _text)
        if mid is not None and mission_id not in (mid, "?"):  # "?": the id is unknown
            continue
        c = Capture(
            uav=ln.need("uav", _int), mission_id=mid or mission_id,
            poi_id=ln.may("poi_id", _int), image_index=ln.need("image_index", _int),
            t_s=ln.need("t_s", _num), lat_deg=ln.need("lat_deg", _num),
            lon_deg=ln.need("lon_deg", _num), alt_m=ln.need("alt_m", _num),
            roll_deg=ln.may("roll_deg", _num, 0.0), pitch_deg=ln.may("pitch_deg", _num, 0.0),
            yaw_deg=ln.may("yaw_deg", _num, 0.0), distance_m=ln.may("distance_m", _num))
        key = (c.uav, c.image_index, c.t_s)
        if key in seen:
            continue  # the agent's resend of the same photo
        seen.add(key)
        enu = to_poi = confirms = None
        if frame is not None:
            _, confirms = book.add(c, pois, frame)
            e, n, _ = frame.point_to_enu(c.lat_deg, c.lon_deg)
            enu = (float(e), float(n))
            if c.poi_id in pois:
                pe, pn = pois[c.poi_id]
                to_poi = math.hypot(e - pe, n - pn)
        out.append(PhotoRecord(
            uav=c.uav, image_index=c.image_index, t_s=c.t_s, lat_deg=c.lat_deg,
            lon_deg=c.lon_deg, alt_m=c.alt_m, poi_id=c.poi_id, distance_m=c.distance_m,
            enu_m=enu, distance_to_poi_m=to_poi, confirms=confirms,
            rx_unix_s=ln.may("rx_unix_s", _num)))
    return out


@dataclass
class _TrackRows:
    """Telemetry of one UAV as columns being filled: rx, t, lat, lon, alt, battery."""

    rows: list[tuple[float, float, float, float, float, float]] = field(default_factory=list)
    visited: dict[int, None] = field(default_factory=dict)

    def add(self, row: tuple[float, float, float, float, float, float]) -> None:
        if self.rows:
            last_t = self.rows[-1][1]
            if row[1] <= last_t and last_t - row[1] <= _CLOCK_RESET_S:
                return  # duplicate or out of order (the ground drops these too)
        self.rows.append(row)


def _telemetry(path: Path, warnings: list[str]) -> dict[int, _TrackRows]:
    out: dict[int, _TrackRows] = {}
    for ln in _read_jsonl(path, warnings):
        d = ln.doc
        uav = ln.need("uav", _int)
        rx: float = (_num(d["rx_unix_s"]) if _is_number(d.get("rx_unix_s"))
                     else ln.may("sent_unix_s", _num, math.nan))
        battery = ln.may("battery_pct", _num, math.nan)
        rows = out.setdefault(uav, _TrackRows())
        rows.add((rx, ln.need("t_s", _num), ln.need("lat_deg", _num),
                  ln.need("lon_deg", _num), ln.need("alt_m", _num), battery))
        for i in ln.may("visited", _ids, ()):
            rows.visited[i] = None
    return out


def _to_track(uav: int, rows: _TrackRows, frame: EnuFrame | None) -> Track:
    a = np.asarray(rows.rows, dtype=float).reshape(-1, 6)
    geo = a[:, 2:5]
    if frame is not None and a.shape[0]:
        en = frame.to_enu(geo[:, 0], geo[:, 1], frame.origin_alt_m)[:, :2]
    else:
        en = np.full((a.shape[0], 2), math.nan)
    return Track(uav=uav, rx_unix_s=a[:, 0], t_s=a[:, 1],
                 enu_m=np.column_stack([en, geo[:, 2]]), geo=geo, battery_pct=a[:, 5],
                 visited=tuple(rows.visited))


# ---------------------------------------------------------------------- the plan files


def _json_file(path: Path) -> dict[str, Any] | None:
    if not path.is_file():
        return None
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(str(path), "file", f"cannot be read: {exc}") from None
    except json.JSONDecodeError as exc:
        raise InputError(str(path), f"line {exc.lineno}",
                         f"is not valid JSON ({exc.msg} at column {exc.colno})") from None
    if not isinstance(doc, dict):
        raise InputError(str(path), "document", "is not a JSON object")
    return doc


def _get(doc: Any, path: Path, *keys: str | int) -> Any:
    """``doc[k0][k1]...``; InputError naming the dotted field if it is missing."""
    where = ""
    for k in keys:
        where += f"[{k}]" if isinstance(k, int) else (f".{k}" if where else k)
        ok = (isinstance(doc, dict) and k in doc) or (
            isinstance(doc, list) and isinstance(k, int) and k < len(doc))
        if not ok:
            raise InputError(str(path), where, "missing")
        doc = doc[k]
    return doc


def _plan_static(plan_path: Path, geojson_path: Path) -> MissionStatic | None:
    """The fixed part from plan.json (and plan.geojson, if there): None without plan.json."""
    doc = _json_file(plan_path)
    if doc is None:
        return None
    try:
        origin = _get(doc, plan_path, "mission", "origin")
        frame = EnuFrame(_num(_get(origin, plan_path, "lat_deg")),
                         _num(_get(origin, plan_path, "lon_deg")),
                         _num(origin.get("alt_m", 0.0)))
        base = _get(doc, plan_path, "mission", "base")
        base_m = (_num(_get(base, plan_path, "x_m")), _num(_get(base, plan_path, "y_m")))
        pois = _get(doc, plan_path, "pois")
        ids = tuple(_int(_get(p, plan_path, "id")) for p in pois)
        pois_m = np.asarray([[_num(p["x_m"]), _num(p["y_m"])] for p in pois],
                            dtype=float).reshape(-1, 2)
        zones = []
        for z in doc["mission"].get("no_fly") or ():
            ring = _points(_get(z, plan_path, "polygon_lonlat"))
            zones.append(NoFlyZone(str(z.get("name", "")), Polygon(_ll_to_m(frame, ring))))
        planned: dict[int, FloatArray] = {}
        for u in doc.get("uavs") or ():
            wps = (u.get("tour") or {}).get("waypoints") or ()
            ll = np.asarray([[_num(w["lon_deg"]), _num(w["lat_deg"])] for w in wps],
                            dtype=float).reshape(-1, 2)
            inner = _ll_to_m(frame, ll) if ll.shape[0] else np.zeros((0, 2))
            planned[_int(u["id"])] = np.vstack([base_m, inner, base_m])
        footprint = doc["mission"].get("footprint")
        camera = doc["mission"].get("camera")  # absent from plans written before it
        camera = None if camera is None else _camera(camera)
    except (_BadError, KeyError, TypeError, AttributeError) as exc:
        raise InputError(str(plan_path), "plan", f"not a uavcov plan.json: {exc}") from None
    region, cells = _geojson_static(geojson_path, frame, ids)
    return MissionStatic(
        origin_lat_deg=frame.origin_lat_deg, origin_lon_deg=frame.origin_lon_deg,
        origin_alt_m=frame.origin_alt_m, base_m=base_m, region_m=region, no_fly=tuple(zones),
        poi_ids=ids, pois_m=pois_m, cells_m=cells,
        footprint=footprint if isinstance(footprint, str) else None, planned_m=planned,
        camera=camera)


def _ll_to_m(frame: EnuFrame, lonlat: FloatArray) -> FloatArray:
    """(k, 2) lon_deg, lat_deg -> (k, 2) ENU m."""
    return frame.to_enu(lonlat[:, 1], lonlat[:, 0], frame.origin_alt_m)[:, :2]


def _geojson_static(path: Path, frame: EnuFrame, ids: tuple[int, ...]
                    ) -> tuple[BaseGeometry | None, tuple[BaseGeometry | None, ...] | None]:
    """The region and the cells (by PoI, in ``ids`` order) of plan.geojson, ENU m."""
    doc = _json_file(path)
    if doc is None:
        return None, None

    def to_m(geom: dict[str, Any]) -> BaseGeometry:
        g = shape(geom)
        m = shapely.transform(g, lambda ll: _ll_to_m(frame, np.asarray(ll, dtype=float)))
        if isinstance(g, shapely.MultiPolygon) and touches_antimeridian(
                shapely.get_coordinates(g)[:, 0]):  # cut at ±180 by the writer: one again
            return merge_cut_parts(list(shapely.get_parts(m)))
        return m

    region: BaseGeometry | None = None
    cells: dict[int, BaseGeometry | None] = {}
    for k, f in enumerate(_get(doc, path, "features")):
        try:
            props = f.get("properties") or {}
            role, geom = props.get("role"), f.get("geometry")
            if role == "area" and geom is not None:
                region = to_m(geom)
            elif role == "cell" and isinstance(props.get("poi_id"), int):
                cells[props["poi_id"]] = None if geom is None else to_m(geom)
        except (AttributeError, TypeError, ValueError, shapely.errors.GEOSException) as exc:
            raise InputError(str(path), f"features[{k}]",
                             f"not a plan.geojson feature: {exc}") from None
    return region, (tuple(cells.get(i) for i in ids) if cells else None)


def _static_from_assignments(assignments: dict[int, list[AssignmentRecord]],
                             db_static: dict[str, Any] | None) -> MissionStatic | None:
    """The fixed part as far as the assignments (and mission.db) know it: no region."""
    first = [revs[0] for revs in assignments.values() if revs]
    if not first:
        return None
    a = first[0]
    pois: dict[int, tuple[float, float]] = {}
    for revs in assignments.values():
        for r in revs:
            pois.update({i: (float(p[0]), float(p[1])) for i, p in zip(r.poi_ids, r.pois_m,
                                                                          strict=True)})
    if db_static is not None and isinstance(db_static.get("pois_m"), dict):
        for k, p in db_static["pois_m"].items():
            if str(k).isdigit() and isinstance(p, list) and len(p) == 2:
                pois.setdefault(int(k), (float(p[0]), float(p[1])))
    ids = tuple(sorted(pois))
    origin = a.origin or (0.0, 0.0, 0.0)
    return MissionStatic(
        origin_lat_deg=origin[0], origin_lon_deg=origin[1], origin_alt_m=origin[2],
        base_m=a.base_m or (0.0, 0.0), region_m=None,
        no_fly=tuple(NoFlyZone("", Polygon(z)) for z in a.no_fly_m if z.shape[0] >= 3),
        poi_ids=ids, pois_m=np.asarray([pois[i] for i in ids], dtype=float).reshape(-1, 2),
        cells_m=None, footprint=None,
        camera=next((r.camera for r in first if r.camera is not None), None))


# ---------------------------------------------------------------------- mission.db


@dataclass
class _Db:
    """What mission.db holds that the report needs (each part empty if absent)."""

    meta: dict[str, str] = field(default_factory=dict)
    assignments: list[dict[str, Any]] = field(default_factory=list)
    tours: list[dict[str, Any]] = field(default_factory=list)
    events: list[dict[str, Any]] = field(default_factory=list)
    tracks: dict[int, list[tuple[float, ...]]] = field(default_factory=dict)
    captures: list[dict[str, Any]] = field(default_factory=list)  # the last snapshot's


def _read_db(path: Path) -> _Db:
    """mission.db read-only (a running ground station may be writing it)."""
    out = _Db()
    if not path.is_file():
        return out
    try:
        db = sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True, timeout=5.0)
    except sqlite3.Error as exc:
        raise InputError(str(path), "database", f"cannot be opened: {exc}") from None
    try:
        tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if "meta" in tables:
            out.meta = {str(k): str(v) for k, v in db.execute("SELECT key, value FROM meta")}
        for table, rows in (("assignment", out.assignments), ("tour", out.tours),
                            ("event", out.events)):
            if table in tables:
                order = "id" if table == "event" else "uav, revision"
                rows += [json.loads(r[0]) for r in
                         db.execute(f"SELECT doc FROM {table} ORDER BY {order}")]
        if "track" in tables:
            for uav, *rest in db.execute("SELECT uav, t_s, lat_deg, lon_deg, alt_m FROM track "
                                         "ORDER BY uav, t_s"):
                out.tracks.setdefault(int(uav), []).append(tuple(rest))
        if "snapshot" in tables:
            row = db.execute("SELECT doc FROM snapshot WHERE id = 1").fetchone()
            snap = json.loads(row[0]) if row is not None else None
            if isinstance(snap, dict) and isinstance(snap.get("captures"), list):
                out.captures = [d for d in snap["captures"] if isinstance(d, dict)]
    except (sqlite3.Error, json.JSONDecodeError) as exc:
        raise InputError(str(path), "database",
                         f"not a readable uavcov mission database: {exc}") from None
    finally:
        db.close()
    return out


def _docs_as_lines(path: Path, docs: list[dict[str, Any]]) -> Iterator[_Line]:
    """mission.db's rows of one table as lines (``number``: the row's rank)."""
    for k, d in enumerate(docs, start=1):
        if isinstance(d, dict):
            yield _Line(path, k, d)


# ---------------------------------------------------------------------- the reader


def load_record(state_dir: Path) -> MissionRecord:
    """Read the mission recorded in ``state_dir`` (see the module docstring).

    Raises InputError if ``state_dir`` is missing, holds none of :data:`RECORD_FILES`, or
    one of its files is malformed (naming the file, the line and the field).
    """
    state_dir = Path(state_dir)
    if not state_dir.is_dir():
        raise InputError(str(state_dir), "state folder",
                         "does not exist" if not state_dir.exists() else "is not a folder")
    if not any((state_dir / name).is_file() for name in RECORD_FILES):
        raise InputError(str(state_dir), "state folder",
                         "holds no recorded mission (none of " + ", ".join(RECORD_FILES)
                         + "): give the --state-dir of a `ground-station start` run")
    warnings: list[str] = []

    db = _read_db(state_dir / "mission.db")
    report = _json_file(state_dir / "report.json")
    sources = [name for name in ("plan.json", "plan.geojson", "report.json", "mission.db")
               if (state_dir / name).is_file()]

    def lines(stream: str, stored: list[dict[str, Any]]) -> Iterator[_Line]:
        """The stream's JSONL file, else what mission.db stored of it."""
        path = state_dir / f"{stream}.jsonl"
        if path.is_file():
            sources.append(path.name)
            return _read_jsonl(path, warnings)
        return _docs_as_lines(state_dir / "mission.db", stored)

    events = _events(lines("events", db.events))
    assignments: dict[int, list[AssignmentRecord]] = {}
    for ln in lines("assignments", db.assignments):
        a = _assignment(ln)
        revs = assignments.setdefault(a.uav, [])
        if all(r.revision != a.revision for r in revs):  # re-published on every join
            revs.append(a)
    for revs in assignments.values():
        revs.sort(key=lambda r: r.revision)
    tours: dict[int, list[TourRecord]] = {}
    for ln in lines("tours", db.tours):
        t = _tour(ln)
        tours.setdefault(t.uav, []).append(t)
    progress = _progress(lines("progress", []))

    static = _plan_static(state_dir / "plan.json", state_dir / "plan.geojson")
    db_static = None
    if "static" in db.meta:
        try:
            db_static = json.loads(db.meta["static"])
        except json.JSONDecodeError:
            db_static = None
    if static is None:
        static = _static_from_assignments(assignments, db_static)
    frame = None
    if static is not None and (static.origin_lat_deg, static.origin_lon_deg) != (0.0, 0.0):
        frame = EnuFrame(static.origin_lat_deg, static.origin_lon_deg, static.origin_alt_m)
    elif any(r.origin for revs in assignments.values() for r in revs):
        o = next(r.origin for revs in assignments.values() for r in revs if r.origin)
        frame = EnuFrame(*o)

    telemetry = state_dir / "telemetry.jsonl"
    if telemetry.is_file():
        sources.append(telemetry.name)
        rows = _telemetry(telemetry, warnings)
    else:
        rows = {}
        for uav, trs in db.tracks.items():
            tr = rows.setdefault(uav, _TrackRows())
            for t_s, lat, lon, alt in trs:
                tr.add((math.nan, float(t_s), float(lat), float(lon), float(alt), math.nan))
    tracks = {uav: _to_track(uav, r, frame) for uav, r in sorted(rows.items())}
    if frame is None and tracks:
        warnings.append("no frame origin recorded (no plan.json nor assignments): "
                        "tracks have no ENU positions")

    mission, mission_id = _identity(report, db.meta, assignments, events, state_dir)
    photos = _photos(lines("captures", db.captures), mission_id, frame, static)
    started = _started(db.meta, events, tracks, progress)
    ended, state = _end(events, report, db.meta)
    uav_ids = _uav_ids(report, assignments, static, tours, tracks)
    return MissionRecord(
        state_dir=state_dir, mission=mission, mission_id=mission_id, started_unix_s=started,
        ended_unix_s=ended, state=state, uav_ids=uav_ids, static=static,
        assignments={u: tuple(v) for u, v in sorted(assignments.items())},
        tours={u: tuple(v) for u, v in sorted(tours.items())}, tracks=tracks,
        progress=tuple(progress), events=tuple(sorted(events, key=lambda e: e.t_unix_s)),
        report=report, warnings=tuple(warnings), sources=tuple(sorted(sources)),
        photos=tuple(photos))


def _identity(report: dict[str, Any] | None, meta: dict[str, str],
              assignments: dict[int, list[AssignmentRecord]], events: list[EventRecord],
              state_dir: Path) -> tuple[str, str]:
    """(mission name, mission id), from the first file that knows them."""
    first = next((r for revs in assignments.values() for r in revs), None)
    name = ((report or {}).get("mission") or meta.get("mission")
            or (first.mission if first else None) or state_dir.name)
    mid = ((report or {}).get("mission_id") or meta.get("mission_id")
           or (first.mission_id if first else None))
    if mid is None:
        started = next((e for e in events if e.kind in ("mission_started", "mission_resumed")),
                       None)
        mid = started.text.split()[1] if started and len(started.text.split()) > 1 else "?"
    return str(name), str(mid)


def _started(meta: dict[str, str], events: list[EventRecord], tracks: dict[int, Track],
             progress: list[ProgressRecord]) -> float:
    """The mission's start (Unix s): mission.db's, else the first recorded time."""
    try:
        return float(meta["started_unix_s"])
    except (KeyError, ValueError):
        pass
    starts = [e.t_unix_s for e in events if e.kind == "mission_started"]
    if starts:
        return min(starts)
    times = [e.t_unix_s for e in events]
    times += [float(np.nanmin(t.rx_unix_s)) for t in tracks.values()
              if np.isfinite(t.rx_unix_s).any()]
    times += [p.unix_s for p in progress if p.unix_s is not None]
    return min(times) if times else math.nan


def _end(events: list[EventRecord], report: dict[str, Any] | None,
         meta: dict[str, str]) -> tuple[float | None, str]:
    """(end time or None, state) from the last mission lifecycle event, else the report
    and mission.db."""
    life = [e for e in events if e.kind in ("mission_started", "mission_resumed",
                                            "mission_ended", "mission_interrupted")]
    reported = (report or {}).get("mission_state")
    if life:
        last = max(life, key=lambda e: e.t_unix_s)
        if last.kind == "mission_interrupted":
            return last.t_unix_s, "interrupted"
        if last.kind == "mission_ended":
            state = reported if reported in ("complete", "failed") else (
                last.text.rsplit(" ", 1)[-1] if last.text else "ended")
            return last.t_unix_s, str(state)
        return None, "running"
    if isinstance(reported, str):
        return None, reported
    return None, "running" if meta.get("state", "flying") == "flying" else meta["state"]


def _uav_ids(report: dict[str, Any] | None, assignments: dict[int, list[AssignmentRecord]],
             static: MissionStatic | None, tours: dict[int, list[TourRecord]],
             tracks: dict[int, Track]) -> tuple[int, ...]:
    """The mission's fleet: the UAVs assigned, reported or planned (else any recorded)."""
    ids = set(assignments)
    ids |= {u["uav"] for u in (report or {}).get("uavs") or ()
            if isinstance(u, dict) and isinstance(u.get("uav"), int)}
    if static is not None:
        ids |= set(static.planned_m)
    if not ids:
        ids = set(tours) | set(tracks)
    return tuple(sorted(ids))

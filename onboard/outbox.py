"""The agent's on-disk outbox: what it reports is kept, in order, until the ground has it.

A radio link drops behind a hill and the vehicle flies on; Zenoh puts made meanwhile go
nowhere, and an agent that restarts forgets what it said. So every
:class:`~uavcov.common.schema.Progress` and :class:`~uavcov.common.schema.Capture` the
agent sends, and a decimated track of where it flew, goes through this store first:

* :class:`Outbox` is the store: SQLite in WAL mode, one file per UAV
  (``<store-dir>/uav-<id>.db``, :func:`store_path`). A record is (``id``: the order,
  ``kind``: ``progress``, ``capture``, ``sortie`` or ``track``, ``mission_id``, ``seq``,
  ``payload``:
  the message's msgpack bytes, or a track point's ``[t_s, lat_deg, lon_deg, alt_m]``,
  ``wall_s``: the agent's wall clock when kept). Each append is committed before the
  message is put on the bus, so an agent killed at any moment has it on disk (committed
  to the operating system: ``synchronous=NORMAL``; a power cut may lose the last
  records not yet checkpointed). ``seq`` of a Progress is the message's own; the store
  gives the next one back after a restart (:meth:`Outbox.last_seq`), so a restarted
  agent numbers on where it stopped.
* The store is bounded (``max_records``, :data:`DEFAULT_MAX_RECORDS`): past it, the
  oldest track points go first, then whatever is kept of *other* missions (an earlier
  mission of this UAV), oldest first; the current mission's Progress and Capture
  records are never dropped: when they alone exceed the bound the store says so in the
  log (once) and keeps them.
* :class:`Courier` decides what goes on the bus. While the ground is reachable (``live``)
  a message is appended, then put. When the ground's liveliness goes (``away``) nothing
  is put (the records wait; putting them into a dead link would only let a later copy
  arrive out of order). When it is back (``catching_up``), every stored Progress and
  Capture of the mission is put again, in order, at most ``batch`` per step (the ground
  drops the copies it has: by ``(uav, mission_id, seq)`` for Progress, by image for
  Capture), then the stored track as :class:`~uavcov.common.schema.Track` messages;
  then ``live`` again: live telemetry resumes with the next record.
* The track: one position every :data:`TRACK_PERIOD_S` vehicle seconds, plus one each
  time a PoI is newly visited (the tour's corners), is kept *also while live*: the link
  is usually dead for a while (up to Zenoh's lease, 10 s by default) before the ground's
  liveliness is seen to go, and the telemetry put then was lost too. On catch-up the
  whole mission's track is sent; the ground fills only the holes of its own track with
  it. A time rule rather than a distance rule: it bounds the store's growth by the
  outage's duration (1,800 points an hour) whatever the speed, and still keeps a
  hovering vehicle (a camera's hold) on the record.

Everything here runs on the agent's main thread; the ground's liveliness is read through
the two callables the courier is given.
"""

from __future__ import annotations

import contextlib
import logging
import math
import sqlite3
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, get_args

import msgpack

from uavcov.common.errors import InputError
from uavcov.common.keys import KeySpace
from uavcov.common.schema import (
    MAX_TRACK_POINTS,
    Capture,
    Progress,
    Sortie,
    Track,
    encode,
)

__all__ = ["DEFAULT_MAX_RECORDS", "DEFAULT_STORE_DIR", "TRACK_PERIOD_S", "Courier", "Outbox",
           "Record", "RecordKind", "TrackPoint", "store_path", "track_messages"]

log = logging.getLogger("uavcov.onboard.outbox")

RecordKind = Literal["progress", "capture", "sortie", "track"]
KINDS: tuple[RecordKind, ...] = get_args(RecordKind)
#: The kinds delivered again on a catch-up, in the order kept (the track goes after them).
REPORT_KINDS: tuple[RecordKind, ...] = ("progress", "capture", "sortie")
#: ``uav-agent --store-dir``'s default (relative to the agent's working folder).
DEFAULT_STORE_DIR = Path("uavcov-agent-store")
#: ``uav-agent --store-max-records``'s default: about 30 MB at most on disk, 55 hours of
#: track at :data:`TRACK_PERIOD_S`.
DEFAULT_MAX_RECORDS = 100_000
#: The kept track's period (vehicle s): 20 m at 10 m/s.
TRACK_PERIOD_S = 2.0
#: Progress and Capture records put again per :meth:`Courier.step`.
DEFAULT_BATCH = 100
#: Layout 2 added the ``sortie`` kind; a layout-1 file is moved to it when opened.
_SCHEMA_VERSION = "2"

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS record (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    kind TEXT NOT NULL CHECK (kind IN ('progress', 'capture', 'sortie', 'track')),
    mission_id TEXT NOT NULL,
    seq INTEGER NOT NULL,
    payload BLOB NOT NULL,
    wall_s REAL NOT NULL);
CREATE INDEX IF NOT EXISTS record_mission ON record (mission_id, kind, id);
CREATE INDEX IF NOT EXISTS record_kind ON record (kind, id);
"""

TrackPoint = tuple[float, float, float, float]
"""``(t_s, lat_deg, lon_deg, alt_m)``: vehicle time, WGS84, altitude above home."""


def store_path(store_dir: Path, uav: int) -> Path:
    """The outbox file of UAV ``uav`` under ``store_dir``."""
    return store_dir / f"uav-{uav}.db"


@dataclass(frozen=True)
class Record:
    """One stored record (see the module docstring)."""

    id: int
    kind: RecordKind
    mission_id: str
    seq: int
    payload: bytes
    wall_s: float


class Outbox:
    """The store of one UAV: ``path`` (None: in memory only, nothing survives the process;
    for tests) holding at most ``max_records`` records (see the module docstring).

    InputError naming the file when it cannot be opened or is not an outbox (another
    SQLite file, a newer layout). A write that fails later (a full disk) is logged and
    the store goes on in memory, so the flight and its live reports go on.
    """

    def __init__(self, path: Path | None, *, max_records: int = DEFAULT_MAX_RECORDS,
                 wall: Callable[[], float] = time.time, uav: int | None = None) -> None:
        if max_records < 1:
            raise InputError("command line", "--store-max-records",
                             f"{max_records} must be at least 1")
        self.path = path
        self.max_records = max_records
        self._wall = wall
        self._uav = uav
        self._warned_full = False
        self._db = self._open(path)
        self._count = int(self._db.execute("SELECT COUNT(*) FROM record").fetchone()[0])
        self._trim_at = max_records  # trim once the count is past this
        self._seqs: dict[tuple[str, str], int] = {}  # (kind, mission) -> the last seq

    @staticmethod
    def _open(path: Path | None) -> sqlite3.Connection:
        where = ":memory:" if path is None else str(path)
        try:
            if path is not None:
                path.parent.mkdir(parents=True, exist_ok=True)
            db = sqlite3.connect(where, isolation_level=None)  # autocommit: one per append
            db.execute("PRAGMA busy_timeout=5000")
            if path is not None:
                db.execute("PRAGMA journal_mode=WAL")
                db.execute("PRAGMA synchronous=NORMAL")
            db.executescript(_SCHEMA)
            row = db.execute("SELECT value FROM meta WHERE key = 'version'").fetchone()
            if row is None:
                db.execute("INSERT INTO meta VALUES ('version', ?)", (_SCHEMA_VERSION,))
            elif row[0] == "1":
                _migrate_from_1(db)
            elif row[0] != _SCHEMA_VERSION:
                db.close()
                raise InputError(where, "--store-dir", f"an outbox of layout version {row[0]}"
                                 f", not {_SCHEMA_VERSION}: give another folder")
            db.execute("SELECT id, kind, mission_id, seq, payload, wall_s FROM record LIMIT 1")
        except OSError as exc:
            raise InputError(where, "--store-dir",
                             f"cannot be created: {exc.strerror or exc}") from None
        except sqlite3.Error as exc:
            if path is not None and path.is_file() and path.stat().st_size > 0:
                raise InputError(where, "--store-dir", f"not a uavcov agent outbox ({exc}): "
                                 "move it away or give another folder") from None
            raise InputError(where, "--store-dir", f"cannot be opened ({exc})") from None
        return db

    # ---- writing ----------------------------------------------------------------------

    def append(self, kind: RecordKind, mission_id: str, payload: bytes,
               seq: int | None = None) -> int:
        """Keep one record; its ``seq`` (None: the mission's last of this kind + 1)."""
        if kind not in KINDS:
            raise ValueError(f"record kind {kind!r} is not one of {', '.join(KINDS)}")
        if seq is None:
            seq = self.last_seq(kind, mission_id) + 1
        row = (kind, mission_id, seq, payload, self._wall())
        try:
            self._db.execute("INSERT INTO record (kind, mission_id, seq, payload, wall_s) "
                             "VALUES (?, ?, ?, ?, ?)", row)
        except sqlite3.Error as exc:
            self._fall_back(exc)
            self._db.execute("INSERT INTO record (kind, mission_id, seq, payload, wall_s) "
                             "VALUES (?, ?, ?, ?, ?)", row)
        key = (kind, mission_id)
        self._seqs[key] = max(seq, self._seqs.get(key, 0))
        self._count += 1
        if self._count > self._trim_at:
            self._trim(mission_id)
        return seq

    def _fall_back(self, exc: sqlite3.Error) -> None:
        """A write failed: go on in memory with what could be read of the file."""
        memory = sqlite3.connect(":memory:", isolation_level=None)
        try:
            self._db.backup(memory)
        except sqlite3.Error:
            memory.executescript(_SCHEMA)
        log.error("outbox write failed: keeping the records in memory from now on (an agent "
                  "restart loses them)", extra={"uav": self._uav, "path": str(self.path),
                                                "error": str(exc)})
        with contextlib.suppress(sqlite3.Error):
            self._db.close()
        self._db = memory
        self.path = None

    def _trim(self, mission_id: str) -> None:
        """Back under the bound, with some room (a tenth) so that trimming is rare; when
        what may not go exceeds it alone, the next try waits for a tenth more records."""
        room = max(1, self.max_records // 10)
        target = self.max_records - room
        excess = self._count - target
        dropped: dict[str, int] = {}
        for what, where, args in (
                ("track", "kind = 'track'", ()),
                ("other missions", "mission_id != ?", (mission_id,))):
            if excess <= 0:
                break
            cur = self._db.execute(f"DELETE FROM record WHERE id IN (SELECT id FROM record "
                                   f"WHERE {where} ORDER BY id LIMIT ?)", (*args, excess))
            n = max(0, cur.rowcount)
            dropped[what] = n
            excess -= n
            self._count -= n
        if dropped:
            log.info("outbox full: oldest records dropped", extra={
                "uav": self._uav, "cap": self.max_records,
                **{f"dropped_{k.replace(' ', '_')}": v for k, v in dropped.items()}})
        self._trim_at = max(self.max_records, self._count + room)
        if self._count > self.max_records and not self._warned_full:
            self._warned_full = True
            log.warning("outbox over its bound with this mission's progress and captures "
                        "alone: keeping them all", extra={
                            "uav": self._uav, "cap": self.max_records,
                            "records": self._count, "mission_id": mission_id})

    # ---- reading ----------------------------------------------------------------------

    def last_seq(self, kind: RecordKind, mission_id: str) -> int:
        """The highest ``seq`` kept of ``kind`` for the mission (0: none)."""
        key = (kind, mission_id)
        if key not in self._seqs:
            row = self._db.execute("SELECT MAX(seq) FROM record WHERE mission_id = ? AND "
                                   "kind = ?", (mission_id, kind)).fetchone()
            self._seqs[key] = int(row[0] or 0)
        return self._seqs[key]

    def count(self, mission_id: str | None = None,
              kinds: Sequence[RecordKind] = KINDS) -> int:
        """How many records are kept (of ``kinds``, of the mission)."""
        marks = ", ".join("?" * len(kinds))
        if mission_id is None:
            row = self._db.execute(f"SELECT COUNT(*) FROM record WHERE kind IN ({marks})",
                                   tuple(kinds)).fetchone()
        else:
            row = self._db.execute(f"SELECT COUNT(*) FROM record WHERE mission_id = ? AND "
                                   f"kind IN ({marks})", (mission_id, *kinds)).fetchone()
        return int(row[0])

    def records(self, mission_id: str, kinds: Sequence[RecordKind] = REPORT_KINDS,
                *, after_id: int = 0, limit: int | None = None) -> list[Record]:
        """The mission's records of ``kinds`` after ``after_id``, in the order kept (at
        most ``limit``)."""
        marks = ", ".join("?" * len(kinds))
        rows = self._db.execute(
            f"SELECT id, kind, mission_id, seq, payload, wall_s FROM record "
            f"WHERE mission_id = ? AND kind IN ({marks}) AND id > ? ORDER BY id LIMIT ?",
            (mission_id, *kinds, after_id, -1 if limit is None else limit)).fetchall()
        return [Record(int(i), k, m, int(s), bytes(p), float(w)) for i, k, m, s, p, w in rows]

    def track(self, mission_id: str) -> list[TrackPoint]:
        """The mission's kept track points, in the order kept."""
        out: list[TrackPoint] = []
        for r in self.records(mission_id, ("track",)):
            t, lat, lon, alt = msgpack.unpackb(r.payload)
            out.append((float(t), float(lat), float(lon), float(alt)))
        return out

    def close(self) -> None:
        with contextlib.suppress(sqlite3.Error):
            self._db.close()


def _migrate_from_1(db: sqlite3.Connection) -> None:
    """Move a layout-1 outbox (no ``sortie`` kind in its CHECK) to layout 2, keeping every
    record and its id, in one transaction."""
    db.executescript("""
BEGIN;
ALTER TABLE record RENAME TO record_v1;
DROP INDEX IF EXISTS record_mission;
DROP INDEX IF EXISTS record_kind;
""" + _SCHEMA.split(";", 1)[1] + """;
INSERT INTO record (id, kind, mission_id, seq, payload, wall_s)
    SELECT id, kind, mission_id, seq, payload, wall_s FROM record_v1;
DROP TABLE record_v1;
UPDATE meta SET value = '2' WHERE key = 'version';
COMMIT;
""")


def pack_point(t_s: float, lat_deg: float, lon_deg: float, alt_m: float) -> bytes:
    """A track point's record payload."""
    data: bytes = msgpack.packb([t_s, lat_deg, lon_deg, alt_m])
    return data


def track_messages(uav: int, mission_id: str, points: Sequence[TrackPoint], sent_unix_s: float,
                   max_points: int = MAX_TRACK_POINTS) -> list[Track]:
    """``points`` as Track messages of at most ``max_points``, each in strictly increasing
    ``t_s`` (a point not after the previous one starts a new message: a new vehicle
    clock); points that are not valid positions (not finite, out of range) are left out."""
    out: list[Track] = []
    run: list[TrackPoint] = []
    for t, lat, lon, alt in points:
        if not (all(math.isfinite(x) for x in (t, lat, lon, alt)) and t >= 0
                and -90 <= lat <= 90 and -180 <= lon <= 180):
            continue
        if run and (t <= run[-1][0] or len(run) >= max_points):
            out.append(Track(uav=uav, mission_id=mission_id, points=tuple(run),
                             sent_unix_s=sent_unix_s))
            run = []
        run.append((t, lat, lon, alt))
    if run:
        out.append(Track(uav=uav, mission_id=mission_id, points=tuple(run),
                         sent_unix_s=sent_unix_s))
    return out


Mode = Literal["live", "away", "catching_up"]


class Courier:
    """What UAV ``uav``'s reports of mission ``mission_id`` go through on their way to the
    bus (``put(key, payload)``); see the module docstring.

    ``ground_gone()``: the ground station's liveliness was seen and is gone now;
    ``ground_back()``: True once each time it came back after having gone (it clears
    what it reports). Both are read at every :meth:`send` and :meth:`telemetry`.
    ``wall``: the Unix time of the Track messages' ``sent_unix_s``; ``batch``: records put
    again per :meth:`step`; ``track_period_s``: the kept track's period (vehicle s).
    """

    def __init__(self, outbox: Outbox, uav: int, mission_id: str, keys: KeySpace,
                 put: Callable[[str, bytes], None], *,
                 ground_gone: Callable[[], bool] = lambda: False,
                 ground_back: Callable[[], bool] = lambda: False,
                 wall: Callable[[], float] = time.time, batch: int = DEFAULT_BATCH,
                 track_period_s: float = TRACK_PERIOD_S,
                 max_points: int = MAX_TRACK_POINTS) -> None:
        if batch < 1:
            raise ValueError(f"batch {batch} must be at least 1")
        self.outbox, self.uav, self.mission_id, self.keys = outbox, uav, mission_id, keys
        self._put, self._gone, self._back, self._wall = put, ground_gone, ground_back, wall
        self.batch, self.track_period_s, self.max_points = batch, track_period_s, max_points
        self.mode: Mode = "live"
        self._cursor = 0              # the last record id put again in this catch-up
        self._redelivered = 0
        self._last_kept_t: float | None = None
        self._visited = -1            # the visited count at the last kept point
        self._latest: TrackPoint | None = None
        self._latest_kept = True

    # ---- what the agent hands over ------------------------------------------------------

    def send(self, message: Progress | Capture | Sortie) -> None:
        """Keep ``message``, then put it if the ground is reachable (else it waits)."""
        self._follow()
        kind: RecordKind = ("progress" if isinstance(message, Progress) else
                            "sortie" if isinstance(message, Sortie) else "capture")
        payload = encode(message)
        self.outbox.append(kind, self.mission_id, payload,
                           message.seq if isinstance(message, Progress) else None)
        if self.mode == "live":
            self._put(self._key(kind), payload)
        elif self.mode == "catching_up":
            self.step()  # it is delivered in its turn, after those kept before it

    def telemetry(self, t_s: float, lat_deg: float, lon_deg: float, alt_m: float,
                  visited: int = 0) -> bool:
        """A filtered position (``visited``: how many PoIs are visited so far): kept for
        the track when due; whether to put its Telemetry message now (only while live:
        the first after a catch-up is the next one)."""
        self._follow()
        self._latest, self._latest_kept = (t_s, lat_deg, lon_deg, alt_m), False
        last = self._last_kept_t
        if last is None or t_s - last >= self.track_period_s or t_s < last \
                or visited != self._visited:
            self._keep_latest()
        self._visited = visited
        if self.mode == "live":
            return True
        if self.mode == "catching_up":
            self.step()
        return False

    # ---- the ground's reachability ------------------------------------------------------

    def _follow(self) -> None:
        if self._back():
            self.back()
        elif self.mode != "away" and self._gone():
            self.away()

    def away(self) -> None:
        """The ground is out of reach: keep, put nothing."""
        if self.mode != "away":
            log.info("ground station out of reach: keeping progress, captures and the "
                     "track", extra={"uav": self.uav, "mission_id": self.mission_id})
        self.mode = "away"

    def back(self, why: str = "the ground station is back") -> None:
        """Deliver everything kept again, from the mission's first record (``why``: for
        the log)."""
        log.info("%s: delivering what was kept", why, extra={
            "uav": self.uav, "mission_id": self.mission_id,
            "records": self.outbox.count(self.mission_id, REPORT_KINDS)})
        self.mode, self._cursor, self._redelivered = "catching_up", 0, 0

    def step(self, limit: int | None = None) -> int:
        """While catching up: put the next ``limit`` (default ``batch``) kept Progress and
        Capture records; once none is left, the track, and live again. How many
        messages were put."""
        if self.mode != "catching_up":
            return 0
        n = self.batch if limit is None else limit
        records = self.outbox.records(self.mission_id, after_id=self._cursor, limit=n)
        for r in records:
            self._put(self._key(r.kind), r.payload)
            self._cursor = r.id
        self._redelivered += len(records)
        if len(records) == n:
            return len(records)
        if not self._latest_kept:
            self._keep_latest()  # the track reaches the last position before live again
        tracks = track_messages(self.uav, self.mission_id, self.outbox.track(self.mission_id),
                                max(0.0, self._wall()), self.max_points)
        for m in tracks:
            self._put(self.keys.track(self.uav), encode(m))
        self.mode = "live"
        log.info("delivered what was kept; live again", extra={
            "uav": self.uav, "mission_id": self.mission_id, "records": self._redelivered,
            "track_points": sum(len(m.points) for m in tracks),
            "track_messages": len(tracks)})
        return len(records) + len(tracks)

    def drain(self) -> int:
        """Finish a catch-up now (before the flight, or after it); messages put."""
        total = 0
        while self.mode == "catching_up":
            total += self.step(limit=10 * self.batch)
        return total

    def finish(self) -> None:
        """The run ends: a ground back (or a catch-up not finished) gets everything now;
        a ground still out of reach finds it all in the outbox after a restart (said in
        the log)."""
        self._follow()
        if self.mode == "catching_up":
            self.drain()
        elif self.mode == "away":
            where = ("kept in the outbox for the next run of this agent"
                     if self.outbox.path is not None else
                     "lost with this run (the outbox is in memory only)")
            log.warning("the ground station is out of reach: what it has not received is "
                        "%s", where, extra={
                            "uav": self.uav, "mission_id": self.mission_id,
                            "path": str(self.outbox.path),
                            "records": self.outbox.count(self.mission_id)})

    # ---- helpers ------------------------------------------------------------------------

    def _keep_latest(self) -> None:
        if self._latest is None:
            return
        self.outbox.append("track", self.mission_id, pack_point(*self._latest))
        self._last_kept_t, self._latest_kept = self._latest[0], True

    def _key(self, kind: RecordKind) -> str:
        if kind == "progress":
            return self.keys.progress(self.uav)
        return self.keys.sortie(self.uav) if kind == "sortie" else self.keys.capture(self.uav)

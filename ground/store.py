"""The ground station's mission database: SQLite in WAL mode under the state folder.

What is stored, as it happens: the mission's identity and its fixed part, the PoIs
(``meta``); the latest :meth:`~uavcov.ground.mission_control.MissionControl.snapshot`
without that part nor the assignments and tours (one row, replaced: a few kB for 50
UAVs); every assignment revision and every tour (their own tables); the flown tracks (as
MissionControl keeps them) and every event. Writes are batched: :meth:`MissionStore.flush`
commits at most every ``commit_every_s`` (the main loop calls it after each batch of
messages), so a SIGKILL loses at most that much, and the agents' next telemetry (each
carries every PoI visited so far) fills the gap. :meth:`MissionStore.load` gives a
restarted ground station what it needs to resume the same mission, the snapshot whole.
"""

from __future__ import annotations

import json
import sqlite3
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["DB_NAME", "MissionStore", "StoredMission"]

DB_NAME = "mission.db"

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS snapshot (id INTEGER PRIMARY KEY CHECK (id = 1), doc TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS track (uav INTEGER NOT NULL, t_s REAL NOT NULL, e_m REAL, n_m REAL,
    u_m REAL, lat_deg REAL, lon_deg REAL, alt_m REAL, PRIMARY KEY (uav, t_s));
CREATE TABLE IF NOT EXISTS assignment (uav INTEGER NOT NULL, revision INTEGER NOT NULL,
    doc TEXT NOT NULL, PRIMARY KEY (uav, revision));
CREATE TABLE IF NOT EXISTS tour (uav INTEGER NOT NULL, revision INTEGER NOT NULL,
    doc TEXT NOT NULL, PRIMARY KEY (uav, revision));
CREATE TABLE IF NOT EXISTS event (id INTEGER PRIMARY KEY AUTOINCREMENT, doc TEXT NOT NULL);
"""

TrackRow = tuple[float, float, float, float, float, float, float]


@dataclass(frozen=True)
class StoredMission:
    """A recorded mission: ``meta`` (mission_id, mission, started_unix_s, state, ...),
    the last ``snapshot`` (None if none was taken) and each UAV's track rows
    (t_s, e, n, u, lat, lon, alt)."""

    meta: dict[str, str]
    snapshot: dict[str, Any] | None
    tracks: dict[int, list[TrackRow]]

    @property
    def ended(self) -> bool:
        return self.meta.get("state") in ("complete", "failed")


class MissionStore:
    """One mission's database (created if missing)."""

    def __init__(self, path: Path, *, commit_every_s: float = 2.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.path = path
        path.parent.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(path, isolation_level="DEFERRED")
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=NORMAL")  # durable at each WAL checkpoint
        self._db.executescript(_SCHEMA)
        self._db.commit()
        self._clock = clock
        self._every = commit_every_s
        self._last_commit = clock()
        self._snapshot: dict[str, Any] | None = None
        self._tracks: list[tuple[int, float, float, float, float, float, float, float]] = []

    # ---- writing ----------------------------------------------------------------------

    def set_meta(self, **values: str) -> None:
        self._db.executemany("INSERT OR REPLACE INTO meta (key, value) VALUES (?, ?)",
                             list(values.items()))

    def add_track(self, uav: int, row: TrackRow) -> None:
        """Queue one track row, written with the others at the next commit by one
        ``executemany`` (row-by-row inserts at 50 UAVs were a fifth of the ground's CPU)."""
        self._tracks.append((uav, *row))

    def add_assignment(self, uav: int, revision: int, doc: dict[str, Any]) -> None:
        self._db.execute("INSERT OR REPLACE INTO assignment VALUES (?, ?, ?)",
                         (uav, revision, json.dumps(doc, default=list)))

    def add_tour(self, uav: int, revision: int, doc: dict[str, Any]) -> None:
        self._db.execute("INSERT OR REPLACE INTO tour VALUES (?, ?, ?)",
                         (uav, revision, json.dumps(doc, default=list)))

    def set_static(self, doc: dict[str, Any]) -> None:
        """The mission's fixed part (:meth:`MissionControl.static`), stored once."""
        self.set_meta(static=json.dumps(doc, default=list))

    def add_event(self, doc: dict[str, Any]) -> None:
        self._db.execute("INSERT INTO event (doc) VALUES (?)", (json.dumps(doc, default=list),))

    def set_snapshot(self, doc: dict[str, Any]) -> None:
        """Keep ``doc`` as the state to write at the next commit."""
        self._snapshot = doc

    def flush(self, *, force: bool = False) -> bool:
        """Commit if ``commit_every_s`` passed (or ``force``); whether it committed."""
        now = self._clock()
        if not force and now - self._last_commit < self._every:
            return False
        if self._tracks:
            self._db.executemany("INSERT OR IGNORE INTO track VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                                 self._tracks)
            self._tracks.clear()
        if self._snapshot is not None:
            self._db.execute("INSERT OR REPLACE INTO snapshot (id, doc) VALUES (1, ?)",
                             (json.dumps(self._snapshot, default=list),))
            self._snapshot = None
        self._db.commit()
        self._last_commit = now
        return True

    def close(self) -> None:
        self.flush(force=True)
        self._db.close()

    # ---- reading ----------------------------------------------------------------------

    def load(self) -> StoredMission:
        meta = dict(self._db.execute("SELECT key, value FROM meta").fetchall())
        row = self._db.execute("SELECT doc FROM snapshot WHERE id = 1").fetchone()
        tracks: dict[int, list[TrackRow]] = {}
        for uav, *rest in self._db.execute(
                "SELECT uav, t_s, e_m, n_m, u_m, lat_deg, lon_deg, alt_m FROM track "
                "ORDER BY uav, t_s"):
            tracks.setdefault(int(uav), []).append(tuple(rest))
        snapshot = None if row is None else self._whole(json.loads(row[0]), meta)
        return StoredMission(meta, snapshot, tracks)

    def _whole(self, doc: dict[str, Any], meta: dict[str, str]) -> dict[str, Any]:
        """A snapshot stored without its fixed parts (``snapshot(whole=False)``) with them
        put back: the PoIs from ``meta``, each UAV's assignment and tour (the revisions it
        names) from their tables."""
        if "static" in meta and "pois_m" not in doc:
            doc.update(json.loads(meta["static"]))
        for u, d in doc["uavs"].items():
            if "assignment" not in d:
                row = self._db.execute("SELECT doc FROM assignment WHERE uav = ? AND "
                                       "revision = ?", (int(u), d["revision"])).fetchone()
                d["assignment"] = None if row is None else json.loads(row[0])
            if "tour" not in d:
                rev = d.get("tour_revision")
                row = None if rev is None else self._db.execute(
                    "SELECT doc FROM tour WHERE uav = ? AND revision = ?",
                    (int(u), rev)).fetchone()
                d["tour"] = None if row is None else json.loads(row[0])
        return doc

"""onboard/outbox.py: the agent's on-disk outbox (order, bound, restarts) and the courier
that delivers it (nothing put while the ground is gone, everything again in order once it
is back, then the track)."""

from __future__ import annotations

import itertools
import logging
import sqlite3
from collections.abc import Iterator
from pathlib import Path

import msgpack
import pytest

from uavcov.common.errors import InputError
from uavcov.common.keys import KeySpace
from uavcov.common.schema import (
    MAX_TRACK_POINTS,
    Capture,
    Progress,
    Track,
    decode,
    encode,
)
from uavcov.onboard.agent import FlightReporter, ProgressLog
from uavcov.onboard.outbox import (
    Courier,
    Outbox,
    pack_point,
    store_path,
    track_messages,
)

KEYS = KeySpace()
MISSION = "m-1"


def progress(seq: int, event: str = "state", sent: float = 1000.0) -> Progress:
    return Progress(uav=2, mission_id=MISSION, revision=0, seq=seq, event=event,
                    state="flying", poi_id=seq if event == "visited" else None,
                    visited=(), message="", t_s=float(seq), sent_unix_s=sent + seq)


def capture(index: int) -> Capture:
    return Capture(uav=2, mission_id=MISSION, poi_id=None, image_index=index,
                   t_s=float(index), lat_deg=45.0, lon_deg=7.6, alt_m=40.0, roll_deg=0.0,
                   pitch_deg=0.0, yaw_deg=0.0, distance_m=None)


@pytest.fixture
def outbox(tmp_path: Path) -> Iterator[Outbox]:
    box = Outbox(store_path(tmp_path, 2), uav=2)
    yield box
    box.close()


@pytest.fixture
def outbox_log() -> Iterator[list[logging.LogRecord]]:
    records: list[logging.LogRecord] = []

    class ListHandler(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            records.append(record)

    logger = logging.getLogger("uavcov.onboard.outbox")
    handler = ListHandler(logging.DEBUG)
    old = logger.level
    logger.addHandler(handler)
    logger.setLevel(logging.DEBUG)
    yield records
    logger.removeHandler(handler)
    logger.setLevel(old)


# ---- the store --------------------------------------------------------------------------------


def test_records_come_back_in_the_order_kept_page_by_page(outbox: Outbox) -> None:
    kinds = ["progress", "capture", "track", "progress", "capture", "progress"]
    for i, kind in enumerate(kinds):
        outbox.append(kind, MISSION, bytes([i]), seq=i + 1 if kind == "progress" else None)  # type: ignore[arg-type]
    outbox.append("progress", "other", b"x", seq=1)
    got = outbox.records(MISSION, ("progress", "capture", "track"))
    assert [r.payload for r in got] == [bytes([i]) for i in range(len(kinds))]
    assert [r.kind for r in got] == kinds
    assert [r.id for r in got] == sorted(r.id for r in got)
    first = outbox.records(MISSION, limit=2)
    rest = outbox.records(MISSION, after_id=first[-1].id)
    assert [r.payload for r in first + rest] == [bytes([i]) for i in (0, 1, 3, 4, 5)]
    assert [r.seq for r in outbox.records(MISSION, ("capture",))] == [1, 2]  # numbered per kind


def test_the_store_survives_a_restart_and_the_progress_numbering_goes_on(
        tmp_path: Path) -> None:
    path = store_path(tmp_path / "store", 2)
    first = Outbox(path, uav=2)
    sent: list[Progress] = []

    def keep(p: Progress) -> None:
        first.append("progress", MISSION, encode(p), p.seq)
        sent.append(p)

    reporter = FlightReporter(ProgressLog(2, MISSION, 0, first.last_seq("progress", MISSION)),
                              (5, 6), keep, lambda: 1.0, lambda: 1e9)
    reporter.set_state("waiting")
    reporter.set_state("solving")
    reporter.merge_visited([5])
    first.close()  # the agent is killed here

    again = Outbox(path, uav=2)
    assert [decode(r.payload) for r in again.records(MISSION)] == sent
    last = again.last_seq("progress", MISSION)
    assert last == 3
    later: list[Progress] = []
    restarted = FlightReporter(ProgressLog(2, MISSION, 0, last), (5, 6), later.append,
                               lambda: 2.0, lambda: 1e9)
    restarted.set_state("waiting")  # announced even though seq does not start at 1
    restarted.set_state("solving")
    assert [p.seq for p in later] == [4, 5]
    assert again.last_seq("progress", "another mission") == 0
    again.close()
    assert path.is_file()
    with sqlite3.connect(path) as db:
        assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"


def test_past_its_bound_the_oldest_track_points_go_first_never_progress_or_captures(
        tmp_path: Path) -> None:
    box = Outbox(store_path(tmp_path, 2), max_records=50, uav=2)
    for i in range(10):
        box.append("progress", MISSION, encode(progress(i + 1)), i + 1)
        box.append("capture", MISSION, encode(capture(i + 1)))
    for i in range(100):
        box.append("track", MISSION, pack_point(float(i), 45.0, 7.6, 40.0))
    assert box.count() <= 50
    assert box.count(MISSION, ("progress",)) == 10
    assert box.count(MISSION, ("capture",)) == 10
    kept = [p[0] for p in box.track(MISSION)]
    assert kept
    assert kept == [float(i) for i in range(100 - len(kept), 100)]  # the newest
    box.close()


def test_other_missions_go_before_this_ones_progress_and_over_the_bound_it_is_said(
        tmp_path: Path, outbox_log: list[logging.LogRecord]) -> None:
    box = Outbox(store_path(tmp_path, 2), max_records=20, uav=2)
    for i in range(15):
        box.append("progress", "earlier", encode(progress(i + 1)), i + 1)
    for i in range(30):
        box.append("progress", MISSION, encode(progress(i + 1)), i + 1)
    assert box.count("earlier") == 0
    assert box.count(MISSION) == 30  # over the bound: all kept
    warnings = [r for r in outbox_log if r.levelno == logging.WARNING]
    assert len(warnings) == 1  # said once, not once per record
    assert "keeping them all" in warnings[0].getMessage()
    assert warnings[0].__dict__["cap"] == 20
    box.close()


def test_a_file_that_is_not_an_outbox_is_bad_input_naming_the_flag(tmp_path: Path) -> None:
    junk = store_path(tmp_path, 2)
    junk.write_bytes(b"not a database at all" * 100)
    with pytest.raises(InputError) as err:
        Outbox(junk, uav=2)
    assert err.value.field == "--store-dir"
    assert str(junk) in str(err.value)
    newer = store_path(tmp_path / "newer", 2)
    Outbox(newer, uav=2).close()
    with sqlite3.connect(newer) as db:
        db.execute("UPDATE meta SET value = '99' WHERE key = 'version'")
    with pytest.raises(InputError, match="layout version 99"):
        Outbox(newer, uav=2)
    with pytest.raises(InputError, match="--store-max-records"):
        Outbox(None, max_records=0)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(InputError, match="cannot be created"):
        Outbox(store_path(blocker / "sub", 2), uav=2)


def test_an_outbox_of_the_first_layout_keeps_its_records_and_takes_sorties(
        tmp_path: Path) -> None:
    old = store_path(tmp_path, 3)
    with sqlite3.connect(old) as db:  # layout 1, as written before sorties existed
        db.executescript("""
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE record (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    kind TEXT NOT NULL CHECK (kind IN ('progress', 'capture', 'track')),
    mission_id TEXT NOT NULL, seq INTEGER NOT NULL, payload BLOB NOT NULL,
    wall_s REAL NOT NULL);
CREATE INDEX record_mission ON record (mission_id, kind, id);
INSERT INTO meta VALUES ('version', '1');
INSERT INTO record (kind, mission_id, seq, payload, wall_s) VALUES
    ('progress', 'm', 1, x'01', 1.0), ('track', 'm', 1, x'02', 2.0),
    ('progress', 'm', 2, x'03', 3.0);
""")
    box = Outbox(old, uav=3)
    assert [(r.kind, r.seq, r.payload) for r in box.records("m", ("progress", "track"))] == \
        [("progress", 1, b"\x01"), ("track", 1, b"\x02"), ("progress", 2, b"\x03")]
    assert box.last_seq("progress", "m") == 2
    box.append("sortie", "m", b"\x04")
    box.close()
    again = Outbox(old, uav=3)
    assert [r.kind for r in again.records("m")] == ["progress", "progress", "sortie"]
    again.close()


class FailingWrites:
    """A connection whose writes fail (a full disk) and whose reads work."""

    def __init__(self, db: sqlite3.Connection) -> None:
        self.db = db

    def execute(self, sql: str, args: tuple[object, ...] = ()) -> sqlite3.Cursor:
        if sql.startswith("INSERT"):
            raise sqlite3.OperationalError("database or disk is full")
        return self.db.execute(sql, args)

    def backup(self, target: sqlite3.Connection) -> None:
        self.db.backup(target)

    def close(self) -> None:
        self.db.close()


def test_a_failing_disk_is_logged_and_the_records_are_kept_in_memory(
        tmp_path: Path, outbox_log: list[logging.LogRecord]) -> None:
    box = Outbox(store_path(tmp_path, 2), uav=2)
    box.append("progress", MISSION, b"a", 1)
    box._db = FailingWrites(box._db)  # type: ignore[assignment]
    box.append("progress", MISSION, b"b", 2)
    assert [r.payload for r in box.records(MISSION)] == [b"a", b"b"]
    assert box.path is None
    (error,) = [r for r in outbox_log if r.levelno == logging.ERROR]
    assert "disk is full" in error.__dict__["error"]
    box.close()


# ---- track messages ---------------------------------------------------------------------------


def test_a_long_track_is_split_and_a_new_vehicle_clock_starts_a_new_message() -> None:
    points = [(float(t), 45.0, 7.6, 40.0) for t in range(2 * MAX_TRACK_POINTS + 5)]
    points += [(3.0, 45.0, 7.6, 40.0), (4.0, 45.0, 7.6, 40.0)]  # a rebooted vehicle
    points.insert(7, (7.5, 95.0, 7.6, 40.0))  # not a position: left out
    msgs = track_messages(2, MISSION, points, 1e9)
    assert [len(m.points) for m in msgs] == [MAX_TRACK_POINTS, MAX_TRACK_POINTS, 5, 2]
    for m in msgs:
        assert decode(encode(m)) == m  # each within the schema's limits
    assert [p for m in msgs for p in m.points] == [p for p in points if p[1] != 95.0]
    assert track_messages(2, MISSION, [], 1e9) == []


# ---- the courier ------------------------------------------------------------------------------


class Link:
    """The bus as the courier sees it, and what a ground at the other end receives (puts
    made while ``cut`` are lost, as Zenoh's are on a dead link)."""

    def __init__(self) -> None:
        self.cut = False
        self.gone = False
        self.came_back = False
        self.received: list[tuple[str, object]] = []
        self.lost: list[str] = []

    def put(self, key: str, payload: bytes) -> None:
        if self.cut:
            self.lost.append(key)
        else:
            self.received.append((key, decode(payload, key)))

    def back(self) -> bool:
        came, self.came_back = self.came_back, False
        return came

    def of(self, cls: type) -> list:  # type: ignore[type-arg]
        return [m for _, m in self.received if isinstance(m, cls)]


def courier(box: Outbox, link: Link, **kw: object) -> Courier:
    return Courier(box, 2, MISSION, KEYS, link.put, ground_gone=lambda: link.gone,
                   ground_back=link.back, wall=lambda: 1e9, **kw)  # type: ignore[arg-type]


def test_nothing_is_put_while_the_ground_is_gone_and_everything_arrives_once_in_order(
        outbox: Outbox) -> None:
    link = Link()
    c = courier(outbox, link, batch=3)
    seq = 0

    def report(n: int) -> None:
        nonlocal seq
        for _ in range(n):
            seq += 1
            c.send(progress(seq, "visited"))

    report(3)                       # live: delivered at once
    link.cut = True
    report(2)                       # the link is dead, the ground not yet seen gone: lost
    link.gone = True
    report(4)                       # the ground is gone: kept, not put
    c.send(capture(1))
    assert link.lost == [KEYS.progress(2)] * 2
    assert len(link.of(Progress)) == 3
    assert not c.telemetry(50.0, 45.0, 7.6, 40.0)  # no telemetry while away either
    link.cut = link.gone = False
    link.came_back = True
    assert not c.telemetry(51.0, 45.0, 7.6, 40.0)  # catching up: a batch, no telemetry
    for _ in range(10):  # a batch of 3 per record: 9 records in 3 or 4
        if c.mode == "live":
            break
        c.telemetry(52.0, 45.0, 7.6, 40.0)
    assert c.mode == "live"
    assert c.telemetry(53.0, 45.0, 7.6, 40.0)  # then live again
    got = link.of(Progress)
    # the ground's dedupe by (uav, mission_id, seq): the first copy of each, in order
    first: dict[int, Progress] = {}
    for p in got:
        first.setdefault(p.seq, p)
    assert list(first) == list(range(1, seq + 1))  # each exactly once, in order
    assert len(got) > seq                          # the first three came twice
    assert [m.image_index for m in link.of(Capture)] == [1]
    keys = [k for k, _ in link.received]
    assert keys.index(KEYS.track(2)) > max(i for i, k in enumerate(keys)
                                           if k == KEYS.progress(2))  # the track last


def test_a_catch_up_puts_a_batch_per_step_and_progress_meanwhile_waits_its_turn(
        outbox: Outbox) -> None:
    link = Link()
    c = courier(outbox, link, batch=4)
    link.gone = True
    for s in range(1, 11):
        c.send(progress(s))
    link.gone, link.came_back = False, True
    c.telemetry(1.0, 45.0, 7.6, 40.0)
    assert len(link.of(Progress)) == 4
    c.send(progress(11))  # while catching up: kept, and delivered after 1..10
    assert [p.seq for p in link.of(Progress)] == list(range(1, 9))
    c.drain()
    assert [p.seq for p in link.of(Progress)] == list(range(1, 12))
    assert c.mode == "live"
    c.send(progress(12))
    assert link.of(Progress)[-1].seq == 12


def test_the_track_is_kept_every_period_and_at_each_new_visit_and_covers_the_outage(
        outbox: Outbox) -> None:
    link = Link()
    c = courier(outbox, link, track_period_s=2.0)
    visited = 0
    for k in range(100):             # 0.5 s telemetry; a PoI visited every 3.25 s
        t = 0.5 * k
        if k % 13 == 5:
            visited += 1
        if k == 30:
            link.cut = True          # the link dies at 15 s ...
        if k == 36:
            link.gone = True         # ... the ground is seen gone at 18 s
        if k == 80:
            link.cut = link.gone = False
            link.came_back = True    # back at 40 s
        c.telemetry(t, 45.0 + t * 1e-5, 7.6, 40.0, visited)
    (track,) = link.of(Track)
    times = [p[0] for p in track.points]
    assert times == sorted(times)
    assert (times[0], times[-1]) == (0.0, 40.0)  # the whole mission, to the catch-up
    assert max(b - a for a, b in itertools.pairwise(times)) <= 2.0
    # a point at each new visit, even between two periods
    assert {0.5 * k for k in range(100) if k % 13 == 5 and 0.5 * k <= 40.0} <= set(times)
    assert c.mode == "live"


def test_finish_delivers_to_a_ground_back_and_keeps_everything_for_a_ground_still_gone(
        tmp_path: Path, outbox_log: list[logging.LogRecord]) -> None:
    box = Outbox(store_path(tmp_path, 2), uav=2)
    link = Link()
    c = courier(box, link)
    link.gone = True
    c.send(progress(1))
    c.finish()
    assert link.received == []
    assert any("kept in the outbox" in r.getMessage() for r in outbox_log)
    link.gone, link.came_back = False, True
    c.finish()
    assert [p.seq for p in link.of(Progress)] == [1]
    box.close()
    reopened = Outbox(store_path(tmp_path, 2), uav=2)
    assert reopened.count(MISSION) == 1  # delivered records stay (the ground dedupes)
    reopened.close()


def test_a_track_point_payload_is_a_plain_msgpack_list() -> None:
    assert msgpack.unpackb(pack_point(1.5, 45.0, 7.6, 40.0)) == [1.5, 45.0, 7.6, 40.0]

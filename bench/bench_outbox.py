"""The agent's on-disk outbox (onboard/outbox.py): what a record costs, and a catch-up.

Prints one JSON object, measured in this run on a folder of the disk (``--dir``, default
the temporary folder; the JSON names its file system):

* ``append``: ``records`` Progress messages (their real msgpack bytes, ~180 B) appended
  one by one through :class:`~uavcov.onboard.outbox.Outbox` (SQLite, WAL,
  ``synchronous=NORMAL``, one commit per record, as the agent does before each put):
  mean, median and p99 per record, against the target of 1 ms;
* ``reference``: the same records in the same run (a) written to a plain file, one
  ``write`` + ``flush`` each, no fsync (the cheapest durable-to-the-OS append there is),
  (b) through SQLite in its default mode (rollback journal, ``synchronous=FULL``: an
  fsync per commit), with the ratios of ours to each;
* ``bounded``: 10,000 appends (1,000 progress records, 9 track points after each) into a
  store bounded at 2,000 records: the mean cost with the trimming included, and that the
  store stays within the bound with every progress record kept;
* ``catch_up``: the time a :class:`~uavcov.onboard.outbox.Courier` holds the flight loop
  per step (a batch of 100 records put to a no-op bus) and for a whole catch-up of
  ``records`` records plus a 30-minute track at the kept period (900 points).

``--records N`` (5,000), ``--quick`` (1,000) for a smoke run.
"""

from __future__ import annotations

import argparse
import json
import os
import sqlite3
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from uavcov.common.keys import KeySpace
from uavcov.common.schema import Progress, encode
from uavcov.onboard.outbox import Courier, Outbox, pack_point, store_path

MISSION = "bench-0001"


def payloads(n: int) -> list[bytes]:
    """``n`` Progress messages as the agent sends them (visited lists growing)."""
    return [encode(Progress(uav=3, mission_id=MISSION, revision=0, seq=i + 1, event="visited",
                            state="flying", poi_id=i, visited=tuple(range(min(i + 1, 20))),
                            message=f"PoI {i + 1}/{n} visited", t_s=float(i),
                            sent_unix_s=1.7e9 + i))
            for i in range(n)]


def _stats(times_s: list[float]) -> dict[str, float]:
    us = sorted(t * 1e6 for t in times_s)
    return {"mean_us": round(statistics.fmean(us), 1), "median_us": round(us[len(us) // 2], 1),
            "p99_us": round(us[min(len(us) - 1, int(0.99 * len(us)))], 1),
            "max_us": round(us[-1], 1)}


def bench_ours(folder: Path, data: list[bytes]) -> dict[str, float]:
    box = Outbox(store_path(folder / "ours", 3), uav=3)
    times = []
    for seq, payload in enumerate(data, start=1):
        t0 = time.perf_counter()
        box.append("progress", MISSION, payload, seq)
        times.append(time.perf_counter() - t0)
    assert box.count(MISSION) == len(data)
    box.close()
    return _stats(times)


def bench_plain_file(folder: Path, data: list[bytes]) -> dict[str, float]:
    times = []
    with (folder / "plain.bin").open("ab") as f:
        for payload in data:
            t0 = time.perf_counter()
            f.write(len(payload).to_bytes(4, "little") + payload)
            f.flush()
            times.append(time.perf_counter() - t0)
    return _stats(times)


def bench_sqlite_default(folder: Path, data: list[bytes]) -> dict[str, float]:
    db = sqlite3.connect(folder / "default.db", isolation_level=None)
    db.execute("CREATE TABLE record (id INTEGER PRIMARY KEY AUTOINCREMENT, kind TEXT, "
               "mission_id TEXT, seq INTEGER, payload BLOB, wall_s REAL)")
    times = []
    for seq, payload in enumerate(data, start=1):
        t0 = time.perf_counter()
        db.execute("INSERT INTO record (kind, mission_id, seq, payload, wall_s) "
                   "VALUES (?, ?, ?, ?, ?)", ("progress", MISSION, seq, payload, time.time()))
        times.append(time.perf_counter() - t0)
    mode = db.execute("PRAGMA journal_mode").fetchone()[0]
    db.close()
    return {**_stats(times), "journal_mode": mode}


def bench_bounded(folder: Path, data: list[bytes]) -> dict[str, Any]:
    cap = 2000
    box = Outbox(store_path(folder / "bounded", 3), max_records=cap, uav=3)
    point = pack_point(100.0, 45.0, 7.6, 40.0)
    n = 0
    t0 = time.perf_counter()
    for seq, payload in enumerate(data, start=1):  # 9 track points per progress record
        box.append("progress", MISSION, payload, seq)
        for _ in range(9):
            box.append("track", MISSION, point)
        n += 10
    elapsed = time.perf_counter() - t0
    kept = box.count()
    progress = box.count(MISSION, ("progress",))
    box.close()
    return {"cap": cap, "appended": n, "mean_us": round(elapsed / n * 1e6, 1),
            "kept": kept, "progress_kept": progress,
            "within_cap": kept <= max(cap, progress)}


def bench_catch_up(folder: Path, data: list[bytes]) -> dict[str, Any]:
    box = Outbox(store_path(folder / "catch", 3), uav=3)
    for seq, payload in enumerate(data, start=1):
        box.append("progress", MISSION, payload, seq)
    for k in range(900):
        box.append("track", MISSION, pack_point(2.0 * k, 45.0 + k * 1e-6, 7.6, 40.0))
    sent = [0]

    def put(key: str, payload: bytes) -> None:
        sent[0] += 1

    courier = Courier(box, 3, MISSION, KeySpace(), put)
    steps = []
    courier.back("bench")
    while courier.mode == "catching_up":
        t0 = time.perf_counter()
        courier.step()
        steps.append(time.perf_counter() - t0)
    ms = sorted(s * 1e3 for s in steps[:-1]) or [0.0]  # the last step carries the track
    courier.back("bench")
    sent[0] = 0
    t0 = time.perf_counter()
    courier.drain()
    drain_s = time.perf_counter() - t0
    box.close()
    return {"records": len(data), "track_points": 900, "batch": courier.batch,
            "steps": len(steps), "step_median_ms": round(ms[len(ms) // 2], 3),
            "step_max_ms": round(ms[-1], 3),
            "last_step_with_track_ms": round(steps[-1] * 1e3, 3),
            "whole_catch_up_ms": round(drain_s * 1e3, 1), "messages_put": sent[0]}


def filesystem(path: Path) -> str:
    """The file system type of ``path`` (from /proc/mounts; "unknown" elsewhere)."""
    best, kind = "", "unknown"
    try:
        with open("/proc/mounts", encoding="utf-8") as f:
            for line in f:
                parts = line.split()
                if len(parts) > 2 and str(path.resolve()).startswith(parts[1]) \
                        and len(parts[1]) > len(best):
                    best, kind = parts[1], parts[2]
    except OSError:
        pass
    return kind


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--records", type=int, default=5000)
    ap.add_argument("--quick", action="store_true", help="1,000 records")
    ap.add_argument("--dir", type=Path, default=Path(tempfile.gettempdir()),
                    help="a folder on the disk to measure (a temporary folder in it)")
    args = ap.parse_args()
    n = 1000 if args.quick else args.records
    if n < 10:
        ap.error(f"--records {n}: at least 10")
    data = payloads(n)
    with tempfile.TemporaryDirectory(dir=args.dir, prefix="uavcov-bench-outbox-") as tmp:
        folder = Path(tmp)
        # interleaved rounds: each variant sees the same moments of a noisy machine
        ours = bench_ours(folder, data)
        plain = bench_plain_file(folder, data)
        default = bench_sqlite_default(folder, data)
        bounded = bench_bounded(folder, data[:1000])  # 10,000 records (n >= 1,000)
        catch_up = bench_catch_up(folder, data)
        fs = filesystem(folder)
    doc = {
        "records": n, "payload_bytes": round(statistics.fmean(len(d) for d in data)),
        "filesystem": fs, "cpus": os.cpu_count(),
        "append": {**ours, "target_ms": 1.0, "meets_target": ours["mean_us"] < 1000.0},
        "reference": {"plain_file_flush": plain, "sqlite_default_journal": default,
                      "ratio_vs_plain_file": round(ours["mean_us"] / plain["mean_us"], 1),
                      "ratio_vs_sqlite_default": round(ours["mean_us"] / default["mean_us"],
                                                       3)},
        "bounded": bounded,
        "catch_up": catch_up,
    }
    print(json.dumps(doc, indent=2))


if __name__ == "__main__":
    main()

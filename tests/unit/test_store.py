"""The mission database: what a restarted ground station reads back."""

from __future__ import annotations

from pathlib import Path

from uavcov.ground.store import MissionStore


def _row(t_s: float) -> tuple[float, float, float, float, float, float, float]:
    return (t_s, t_s * 10.0, 0.0, 30.0, 45.0, 7.6, 30.0)


def test_track_rows_are_read_back_per_uav_in_time_order(tmp_path: Path) -> None:
    store = MissionStore(tmp_path / "m.db")
    for k in (3, 1, 2):
        store.add_track(1, _row(k * 0.5))
        store.add_track(2, _row(k * 0.5 + 0.1))
    store.add_track(1, _row(0.5))  # a row already stored (a resent message): kept once
    store.close()
    tracks = MissionStore(tmp_path / "m.db").load().tracks
    assert tracks[1] == [_row(0.5), _row(1.0), _row(1.5)]
    assert [round(r[0], 2) for r in tracks[2]] == [0.6, 1.1, 1.6]


def test_nothing_is_written_before_a_commit_and_everything_after(tmp_path: Path) -> None:
    now = [0.0]
    store = MissionStore(tmp_path / "m.db", commit_every_s=1.0, clock=lambda: now[0])
    store.add_track(1, _row(0.0))
    store.set_snapshot({"version": 1, "uavs": {}})
    assert not store.flush()  # too soon
    reader = MissionStore(tmp_path / "m.db")
    assert reader.load().tracks == {}
    assert reader.load().snapshot is None
    now[0] = 1.5
    assert store.flush()
    loaded = reader.load()
    assert loaded.tracks == {1: [_row(0.0)]}
    assert loaded.snapshot == {"version": 1, "uavs": {}}
    store.close()
    reader.close()


def test_a_snapshot_stored_without_its_fixed_parts_is_whole_again_when_loaded(
        tmp_path: Path) -> None:
    store = MissionStore(tmp_path / "m.db")
    store.set_static({"poi_ids": [0, 1], "pois_m": {"0": [1.0, 2.0], "1": [3.0, 4.0]}})
    store.add_assignment(1, 0, {"uav": 1, "revision": 0})
    store.add_assignment(1, 1, {"uav": 1, "revision": 1})
    store.add_tour(1, 1, {"uav": 1, "revision": 1, "length_m": 10.0})
    store.add_assignment(2, 0, {"uav": 2, "revision": 0})
    store.set_snapshot({"version": 1, "uavs": {
        "1": {"revision": 1, "tour_revision": 1, "state": "flying"},
        "2": {"revision": 0, "tour_revision": None, "state": "waiting"}}})
    store.close()
    doc = MissionStore(tmp_path / "m.db").load().snapshot
    assert doc is not None
    assert doc["pois_m"] == {"0": [1.0, 2.0], "1": [3.0, 4.0]}
    assert doc["uavs"]["1"]["assignment"] == {"uav": 1, "revision": 1}
    assert doc["uavs"]["1"]["tour"] == {"uav": 1, "revision": 1, "length_m": 10.0}
    assert doc["uavs"]["2"]["assignment"] == {"uav": 2, "revision": 0}
    assert doc["uavs"]["2"]["tour"] is None

"""flight.geojson and the planned-vs-flown figure: structure, coordinate order, distances,
downsampling, unvisited PoIs, the never-flown UAV, and a real, non-blank PNG."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from matplotlib.image import imread
from shapely.geometry import Polygon

from uavcov.common.geometry import EnuFrame
from uavcov.ground.flight_outputs import (
    GEOJSON_MAX_POINTS,
    FlownUav,
    downsample_indices,
    flight_figure,
    flown_distance_m,
    tracks_geojson,
)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
FRAME = EnuFrame(48.8566, 2.3522, 35.0)
BASE = np.array([0.0, 0.0])
POIS = np.array([[100.0, 50.0], [200.0, 150.0], [-120.0, 80.0], [-60.0, 200.0],
                 [300.0, -40.0]])
REGION = Polygon([(-200, -100), (400, -100), (400, 300), (-200, 300)])
NO_FLY = [Polygon([(20, 100), (80, 100), (80, 160), (20, 160)])]


def make_uav(uav: int, waypoints: np.ndarray, poi_ids: tuple[int, ...],
             visited: tuple[int, ...], samples: int, alt_m: float = 30.0) -> FlownUav:
    """A UAV whose track follows its planned path at ``alt_m``, sampled ``samples`` times
    at 10 Hz (vehicle time from 100 s)."""
    planned = np.vstack([BASE, waypoints, BASE])
    seg = np.hypot(*np.diff(planned, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    q = np.linspace(0.0, s[-1], samples)
    xy = np.column_stack([np.interp(q, s, planned[:, 0]), np.interp(q, s, planned[:, 1])])
    track = np.column_stack([xy, np.full(samples, alt_m)])
    return FlownUav(uav=uav, planned_path_m=planned, track_m=track,
                    track_t_s=np.asarray(100.0 + 0.1 * np.arange(samples), dtype=np.float64),
                    track_geo=FRAME.to_geodetic(track), poi_ids=poi_ids, visited=visited)


def two_uavs(samples: int = 500) -> list[FlownUav]:
    """UAV 1 visits both its PoIs; UAV 2 visits one of its three (4 and 3 unvisited)."""
    return [make_uav(1, POIS[[0, 1]], (0, 1), (0, 1), samples),
            make_uav(2, POIS[[2, 3, 4]], (2, 3, 4), (2,), samples, alt_m=40.0)]


def never_flew(uav: int = 3) -> FlownUav:
    """A UAV assigned PoI 4 that never took off: no telemetry at all."""
    return FlownUav(uav=uav, planned_path_m=np.vstack([BASE, POIS[4], BASE]),
                    track_m=np.empty((0, 3)), track_t_s=np.empty(0),
                    track_geo=np.empty((0, 3)), poi_ids=(4,), visited=())


def features(doc: dict[str, Any], kind: str) -> list[dict[str, Any]]:
    feats = doc["features"]
    assert isinstance(feats, list)
    return [f for f in feats if f["properties"]["kind"] == kind]


# ------------------------------------------------------------------------------ metrics


def test_flown_distance_of_a_known_polyline_is_horizontal() -> None:
    track = np.array([[0.0, 0.0, 10.0], [3.0, 4.0, 50.0], [3.0, 10.0, 0.0], [0.0, 6.0, 5.0]])
    assert flown_distance_m(track) == pytest.approx(5.0 + 6.0 + 5.0)
    assert flown_distance_m(track[:, :2]) == pytest.approx(16.0)
    assert flown_distance_m(np.empty((0, 3))) == 0.0
    assert flown_distance_m(track[:1]) == 0.0


def test_downsampling_keeps_endpoints_and_bound() -> None:
    for k in (2, 3, 1999, 2000, 2001, 4999, 123_457):
        idx = downsample_indices(k, 2000)
        assert idx.size == min(k, 2000)
        assert idx[0] == 0
        assert idx[-1] == k - 1
        assert np.all(np.diff(idx) > 0)
    assert downsample_indices(0, 2000).size == 0
    with pytest.raises(ValueError, match="at least 2"):
        downsample_indices(10, 1)


# ------------------------------------------------------------------------------ GeoJSON


def test_geojson_structure_and_properties() -> None:
    uavs = two_uavs()
    doc = tracks_geojson(uavs, "test mission", FRAME.to_geodetic)
    assert doc["type"] == "FeatureCollection"
    assert doc["mission"] == "test mission"
    json.loads(json.dumps(doc, allow_nan=False))  # plain, finite JSON values
    flown = features(doc, "flown_track")
    planned = features(doc, "planned_path")
    assert [f["properties"]["uav"] for f in flown] == [1, 2]
    assert [f["properties"]["uav"] for f in planned] == [1, 2]
    for f, u in zip(flown, uavs, strict=True):
        assert f["type"] == "Feature"
        assert f["geometry"]["type"] == "LineString"
        p = f["properties"]
        assert p["points"] == p["points_kept"] == 500
        assert p["duration_s"] == pytest.approx(49.9)
        assert p["flown_distance_m"] == pytest.approx(flown_distance_m(u.track_m), abs=1e-4)
        # Sampled along the planned path: only the corners are cut.
        assert p["flown_distance_m"] == pytest.approx(flown_distance_m(u.planned_path_m),
                                                      rel=2e-3)
    p1, p2 = flown[0]["properties"], flown[1]["properties"]
    assert (p1["pois_assigned"], p1["pois_visited"], p1["pois_unvisited"]) == (2, 2, 0)
    assert (p2["pois_assigned"], p2["pois_visited"], p2["pois_unvisited"]) == (3, 1, 2)
    assert p2["visited_ids"] == [2]
    assert p2["unvisited_ids"] == [3, 4]
    assert planned[0]["properties"]["points"] == 4
    assert planned[0]["properties"]["length_m"] == pytest.approx(
        flown_distance_m(uavs[0].planned_path_m))


def test_geojson_coordinates_are_lon_lat_alt_and_round_trip() -> None:
    uavs = two_uavs()
    doc = tracks_geojson(uavs, "m", FRAME.to_geodetic)
    for f, u in zip(features(doc, "flown_track"), uavs, strict=True):
        coords = np.asarray(f["geometry"]["coordinates"], dtype=np.float64)
        assert coords.shape == (500, 3)
        # Near Paris: lon ~2.35, lat ~48.86, so the order is unmistakable.
        assert np.all(np.abs(coords[:, 0] - 2.3522) < 0.01)
        assert np.all(np.abs(coords[:, 1] - 48.8566) < 0.01)
        np.testing.assert_allclose(coords[:, 0], u.track_geo[:, 1], atol=1e-9)
        np.testing.assert_allclose(coords[:, 1], u.track_geo[:, 0], atol=1e-9)
        np.testing.assert_allclose(coords[:, 2], u.track_geo[:, 2], atol=1e-4)
        back = FRAME.to_enu(coords[:, 1], coords[:, 0], coords[:, 2])
        np.testing.assert_allclose(back, u.track_m, atol=1e-3)
    # Base at the frame origin: first and last flown positions at the origin, 30 m up.
    first = features(doc, "flown_track")[0]["geometry"]["coordinates"][0]
    assert first == pytest.approx([2.3522, 48.8566, 65.0], abs=1e-6)
    for f, u in zip(features(doc, "planned_path"), uavs, strict=True):
        ll = np.asarray(f["geometry"]["coordinates"], dtype=np.float64)
        assert ll.shape == (u.planned_path_m.shape[0], 2)
        back = FRAME.to_enu(ll[:, 1], ll[:, 0], FRAME.to_geodetic(u.planned_path_m)[:, 2])
        np.testing.assert_allclose(back[:, :2], u.planned_path_m, atol=1e-3)


def test_geojson_without_to_geodetic_has_no_planned_features() -> None:
    doc = tracks_geojson(two_uavs(), "m")
    assert features(doc, "planned_path") == []
    assert len(features(doc, "flown_track")) == 2


def test_long_tracks_are_downsampled_keeping_endpoints() -> None:
    uavs = two_uavs(samples=12_345)
    doc = tracks_geojson(uavs, "m")
    for f, u in zip(features(doc, "flown_track"), uavs, strict=True):
        coords = f["geometry"]["coordinates"]
        p = f["properties"]
        assert p["points"] == 12_345
        assert p["points_kept"] == len(coords) <= GEOJSON_MAX_POINTS
        assert len(coords) > GEOJSON_MAX_POINTS // 2
        assert coords[0][:2] == pytest.approx([u.track_geo[0, 1], u.track_geo[0, 0]])
        assert coords[-1][:2] == pytest.approx([u.track_geo[-1, 1], u.track_geo[-1, 0]])
        # The distance is measured on the full-resolution ENU track.
        assert p["flown_distance_m"] == pytest.approx(flown_distance_m(u.track_m), abs=1e-3)
    small = tracks_geojson(uavs, "m", max_points=10)
    assert all(len(f["geometry"]["coordinates"]) == 10
               for f in features(small, "flown_track"))


def test_never_flown_uav_keeps_a_null_geometry_feature() -> None:
    doc = tracks_geojson([*two_uavs(), never_flew()], "m", FRAME.to_geodetic)
    json.dumps(doc, allow_nan=False)
    f = features(doc, "flown_track")[2]
    assert f["geometry"] is None
    p = f["properties"]
    assert (p["uav"], p["points"], p["points_kept"]) == (3, 0, 0)
    assert (p["duration_s"], p["flown_distance_m"]) == (0.0, 0.0)
    assert (p["pois_assigned"], p["pois_visited"], p["pois_unvisited"]) == (1, 0, 1)
    assert features(doc, "planned_path")[2]["geometry"]["type"] == "LineString"


def test_one_sample_track_is_a_point() -> None:
    one = np.array([[1.0, 2.0, 3.0]])
    u = FlownUav(uav=5, planned_path_m=np.vstack([BASE, BASE]), track_m=one,
                 track_t_s=np.array([7.0]), track_geo=FRAME.to_geodetic(one))
    doc = tracks_geojson([u], "m", FRAME.to_geodetic)
    f = features(doc, "flown_track")[0]
    assert f["geometry"]["type"] == "Point"
    assert len(f["geometry"]["coordinates"]) == 3
    assert features(doc, "planned_path")[0]["geometry"] is None  # base -> base only


def test_mismatched_track_lengths_are_refused() -> None:
    with pytest.raises(ValueError, match="UAV 9"):
        FlownUav(uav=9, planned_path_m=np.zeros((2, 2)), track_m=np.zeros((4, 3)),
                 track_t_s=np.zeros(3), track_geo=np.zeros((4, 3)))


# ------------------------------------------------------------------------------- figure


def draw(path: Path, uavs: list[FlownUav]) -> None:
    flight_figure(path, region=REGION, no_fly=NO_FLY, base_m=BASE, pois_m=POIS,
                  poi_ids=list(range(len(POIS))), uavs=uavs, title="test $mission$: flown")


def test_figure_is_a_non_blank_png(tmp_path: Path) -> None:
    out = tmp_path / "flight.png"
    draw(out, two_uavs())
    assert out.read_bytes()[:8] == PNG_MAGIC
    img = imread(out)
    assert img.ndim == 3
    assert img.shape[0] > 300
    assert img.shape[1] > 600
    assert float(img[..., :3].var()) > 1e-3
    # Both halves carry drawing, not just the left one.
    half = img.shape[1] // 2
    assert float(img[:, :half, :3].var()) > 1e-3
    assert float(img[:, half:, :3].var()) > 1e-3


def test_figure_with_a_never_flown_uav_and_no_uavs(tmp_path: Path) -> None:
    draw(tmp_path / "a.png", [*two_uavs(), never_flew()])
    assert (tmp_path / "a.png").read_bytes()[:8] == PNG_MAGIC
    draw(tmp_path / "b.png", [])
    assert (tmp_path / "b.png").read_bytes()[:8] == PNG_MAGIC


def test_figure_refuses_mismatched_poi_ids(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="poi_ids"):
        flight_figure(tmp_path / "x.png", region=REGION, no_fly=[], base_m=BASE,
                      pois_m=POIS, poi_ids=[0, 1], uavs=[], title="t")


def test_figure_is_fast_for_four_long_tracks(tmp_path: Path) -> None:
    uavs = [make_uav(k + 1, POIS[[k, (k + 1) % 5]], (k, (k + 1) % 5), (k,), 5000)
            for k in range(4)]
    draw(tmp_path / "warm.png", uavs[:1])  # font cache, imports
    start = time.perf_counter()
    draw(tmp_path / "fast.png", uavs)
    assert time.perf_counter() - start < 1.0

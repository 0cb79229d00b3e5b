"""The location matrix: the whole pipeline at five places on Earth.

One area, given in local metres around each site's origin (a 1.1 km x 0.5 km field with a
no-fly mast, its base off the south-west corner), is planned, flown by one agent on the
built-in simulator (``uav-agent --id 1 fly``), flown by a two-UAV local fleet over
loopback Zenoh (``ground-station start --local-fleet 2``), exported, replayed as dashboard
frames and reported, at:

* the southern hemisphere (Canberra), the western hemisphere (Denver), a high latitude
  (Tromsø), the equator on the prime meridian (the field straddles both: every sign of
  latitude and longitude in one mission), and the antimeridian (Fiji: the field crosses
  ±180°, its GeoJSON is written cut in two).

Checked at every site: the PoIs and tour lengths are those of the same area planned
in-process (ENU metres, within 0.1 %) and the exported lat/lon, measured with an
independent geodesic (pyproj.Geod), give the same distances; every PoI is flown within
5 m; the exports (.plan, .waypoints read by pymavlink's own loader, plan.geojson,
tracks.geojson) load back with the right signs and no geometry wraps round the globe;
the dashboard frames and the mission report show full coverage. The same area written as
WGS84 GeoJSON at each site (and cut at ±180° as RFC 7946 writers do) is fully covered.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import shapely
from fleet_support import Proc
from pymavlink import mavwp
from pyproj import Geod
from shapely.geometry import shape

from uavcov.common.antimeridian import merge_cut_parts, touches_antimeridian
from uavcov.common.argv import option
from uavcov.common.geometry import EnuFrame
from uavcov.common.mission_file import load_mission, mission_from_geojson
from uavcov.ground.exports import read_qgc_plan
from uavcov.ground.local_fleet import AUTOPILOTS, free_loopback_port
from uavcov.ground.planner import plan_mission


@dataclass(frozen=True)
class Site:
    name: str
    lat_deg: float
    lon_deg: float


SITES = [
    Site("canberra-south", -35.36, 149.17),
    Site("denver-west", 39.74, -104.99),
    Site("tromso-arctic", 69.65, 18.96),
    Site("null-island", 0.0, 0.0),
    Site("fiji-antimeridian", -16.8, 179.995),  # ±180° runs through the field at x = 533 m
]
IDS = [s.name for s in SITES]

#: the field (ENU m around the origin), the mast (no-fly) and the base
FIELD_M = [(-200.0, -250.0), (900.0, -250.0), (900.0, 250.0), (-200.0, 250.0)]
MAST_M = [(600.0, -40.0), (680.0, -40.0), (680.0, 40.0), (600.0, 40.0)]
BASE_M = (-250.0, -300.0)
FIELD_AREA_M2 = 1100.0 * 500.0 - 80.0 * 80.0
SPEEDUP = 60.0
GEOD = Geod(ellps="WGS84")


def mission_toml(site: Site) -> str:
    ring = ", ".join(f"[{x}, {y}]" for x, y in FIELD_M)
    mast = ", ".join(f"[{x}, {y}]" for x, y in MAST_M)
    uav = "".join(f"[[uav]]\nid = {i}\nspeed_mps = 12.0\nendurance_s = 1500.0\n"
                  f"altitude_m = 30.0\n\n" for i in (1, 2))
    return (f'version = 1\nname = "{site.name}"\nseed = 11\n\n'
            f'[frame]\ncoordinates = "local"\norigin_lat_deg = {site.lat_deg}\n'
            f"origin_lon_deg = {site.lon_deg}\n\n[region]\nouter = [{ring}]\n\n"
            f'[[no_fly]]\nname = "mast"\npolygon = [{mast}]\n\n'
            f"[base]\nposition = [{BASE_M[0]}, {BASE_M[1]}]\n\n"
            f'[sensor]\nfootprint = "circle:150"\n\n[meshing]\npois = "auto"\n'
            f'max_iterations = 40\n\n{uav}')


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The area planned in-process (its frame's origin does not enter the ENU plan):
    PoIs (n, 2) ENU m and each UAV's tour length (m)."""
    path = tmp_path_factory.mktemp("reference") / "m.toml"
    path.write_text(mission_toml(SITES[0]))
    plan = plan_mission(load_mission(path))
    return {"pois_m": np.asarray(plan.pois_m, dtype=float),
            "tour_m": {int(s.uav.id): float(s.tour.length_m) for s in plan.shares}}


def geodesic_m(lat: np.ndarray, lon: np.ndarray) -> float:
    """Length (m) of a polyline of WGS84 points, on the ellipsoid (pyproj.Geod)."""
    return float(GEOD.line_length(lon, lat))


def jsonl(path: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def all_lonlat(geometry: dict[str, Any] | None) -> np.ndarray:
    if geometry is None:
        return np.zeros((0, 2))
    return np.asarray(shapely.get_coordinates(shape(geometry)), dtype=float).reshape(-1, 2)


def assert_flown_within_5_m(frame: EnuFrame, pois: dict[int, tuple[float, float]],
                            records: list[dict[str, Any]], uav: int) -> None:
    """Every PoI of ``pois`` (id -> lat, lon) passed within 5 m by UAV ``uav``'s track
    (its telemetry fixes joined in time order)."""
    rows = sorted((r for r in records if r.get("uav") == uav), key=lambda r: r["t_s"])
    assert len(rows) >= 2, f"no track from UAV {uav}"
    track = shapely.LineString(
        frame.to_enu([r["lat_deg"] for r in rows], [r["lon_deg"] for r in rows])[:, :2])
    for poi, (lat, lon) in pois.items():
        miss = float(track.distance(shapely.Point(frame.to_enu(lat, lon)[0, :2])))
        assert miss <= 5.0, f"UAV {uav} passed PoI {poi} {miss:.1f} m away"


def check_plan_matches_reference(site: Site, doc: dict[str, Any],
                                 reference: dict[str, Any]) -> None:
    """plan.json: the reference's PoIs and tour lengths, and lat/lon that an independent
    geodesic puts at the same distances and bearings from the origin."""
    pois = doc["pois"]
    xy = np.asarray([[p["x_m"], p["y_m"]] for p in pois])
    assert xy.shape == reference["pois_m"].shape
    np.testing.assert_allclose(xy, reference["pois_m"], atol=0.01)
    lat = np.asarray([p["lat_deg"] for p in pois])
    lon = np.asarray([p["lon_deg"] for p in pois])
    assert np.all(np.abs(lon) <= 180.0)
    assert np.all(np.abs(lat) <= 90.0)
    az, _, dist = GEOD.inv(np.full_like(lon, site.lon_deg), np.full_like(lat, site.lat_deg),
                           lon, lat)
    np.testing.assert_allclose(dist, np.hypot(xy[:, 0], xy[:, 1]), rtol=1e-3)
    bearing = np.degrees(np.arctan2(xy[:, 0], xy[:, 1]))
    assert np.all(np.abs((np.asarray(az) - bearing + 180.0) % 360.0 - 180.0) < 0.1)
    base = doc["mission"]["base"]
    for u in doc["uavs"]:
        tour = u["tour"]
        assert tour["length_m"] == pytest.approx(reference["tour_m"][u["id"]], rel=1e-3)
        wps = tour["waypoints"]
        lat_w = np.asarray([base["lat_deg"], *(w["lat_deg"] for w in wps), base["lat_deg"]])
        lon_w = np.asarray([base["lon_deg"], *(w["lon_deg"] for w in wps), base["lon_deg"]])
        # the flown legs are the tour's (a detour round the mast adds its own vertices)
        assert geodesic_m(lat_w, lon_w) == pytest.approx(tour["length_m"], rel=1e-3)


def check_exports(site: Site, state: Path, doc: dict[str, Any]) -> None:
    """.plan, .waypoints (pymavlink's loader) and the GeoJSON files, read back."""
    frame = EnuFrame(site.lat_deg, site.lon_deg)
    for u in doc["uavs"]:
        expected = [(w["lat_deg"], w["lon_deg"]) for w in u["tour"]["waypoints"]]
        qgc = read_qgc_plan(state / f"uav-{u['id']}.plan")
        got = [(w.lat_deg, w.lon_deg) for w in qgc.waypoints]
        np.testing.assert_allclose(got, expected, atol=1e-7)
        loader = mavwp.MAVWPLoader()
        assert loader.load(str(state / f"uav-{u['id']}.waypoints")) == loader.count() > 0
        items = [loader.wp(i) for i in range(loader.count())]
        assert (items[0].x, items[0].y) == pytest.approx(
            (doc["mission"]["base"]["lat_deg"], doc["mission"]["base"]["lon_deg"]), abs=1e-7)
        nav = [(it.x, it.y) for it in items[2:] if it.command == 16]  # NAV_WAYPOINT
        np.testing.assert_allclose(nav[:len(expected)], expected, atol=1e-7)

    plan_geo = json.loads((state / "plan.geojson").read_text())
    area = next(f for f in plan_geo["features"] if f["properties"]["role"] == "area")
    ll = all_lonlat(area["geometry"])
    assert np.all(np.abs(ll[:, 0]) <= 180.0)
    parts = [shapely.transform(p, lambda c: frame.to_enu(c[:, 1], c[:, 0])[:, :2])
             for p in shapely.get_parts(shape(area["geometry"]))]
    if site.name.startswith("fiji"):
        assert area["geometry"]["type"] == "MultiPolygon"  # RFC 7946 3.1.9: cut at ±180
        assert touches_antimeridian(ll[:, 0])
        assert ll[:, 0].min() < 0 < ll[:, 0].max()
        region = merge_cut_parts(parts)
    else:
        assert area["geometry"]["type"] == "Polygon"
        region = parts[0]
    assert region.geom_type == "Polygon"
    assert region.area == pytest.approx(1100.0 * 500.0, rel=1e-3)  # not a band round Earth
    for f in plan_geo["features"]:
        if f["properties"]["role"] == "poi":
            lon, lat = f["geometry"]["coordinates"]
            p = doc["pois"][f["properties"]["id"]]
            assert (lat, lon) == pytest.approx((p["lat_deg"], p["lon_deg"]), abs=1e-8)

    for f in json.loads((state / "tracks.geojson").read_text())["features"]:
        coords = all_lonlat(f["geometry"])
        assert coords.size
        assert np.all(np.abs(coords[:, 0]) <= 180.0)
        for line in shapely.get_parts(shape(f["geometry"])):
            x = np.asarray(line.coords)[:, 0]
            assert x.max() - x.min() < 0.1, f"{f['properties']['kind']} wraps round the globe"


def check_dashboard(site: Site, state: Path) -> None:
    frames = jsonl(state / "dashboard.jsonl")
    static = next(f for f in frames if f["kind"] == "static")
    assert static["origin"] == {"lat_deg": site.lat_deg, "lon_deg": site.lon_deg}
    x0, y0, x1, y1 = static["bounds"]
    assert (x0, y0, x1, y1) == pytest.approx((BASE_M[0], BASE_M[1], 900.0, 250.0), abs=1.0)
    last = [f for f in frames if f["kind"] == "frame"][-1]
    assert last["view"]["coverage"] == 1.0
    assert last["view"]["state"] == "complete"
    flown = np.asarray([p for f in frames if f["kind"] == "frame"
                        for track in f["tracks"].values() for p in track])
    assert flown.size  # the UAVs drawn where they flew: on the field, in metres
    assert np.all((flown[:, 0] > x0 - 30) & (flown[:, 0] < x1 + 30)
                  & (flown[:, 1] > y0 - 30) & (flown[:, 1] < y1 + 30))


#: the sites the default suite flies (the antimeridian and the Arctic); the others fly
#: with ``-m matrix`` (every site), as the suite's other fleet tests fly elsewhere
#: (Santiago, Reykjavik, the Falklands, Hobart, ...)
IN_SUITE = ("fiji-antimeridian", "tromso-arctic")
FLIGHTS = [s if s.name in IN_SUITE else pytest.param(s, marks=pytest.mark.matrix)
           for s in SITES]


@pytest.mark.parametrize("site", FLIGHTS, ids=IDS)
def test_the_whole_pipeline_flies_the_same_field_at(site: Site, tmp_path: Path,
                                                    procs: list[Proc],
                                                    reference: dict[str, Any]) -> None:
    mission = tmp_path / "m.toml"
    mission.write_text(mission_toml(site))
    state = tmp_path / "state"
    port = free_loopback_port()
    # a mixed fleet at every site, UAV 1 on one autopilot in the fleet and on the other alone
    order = AUTOPILOTS if SITES.index(site) % 2 == 0 else AUTOPILOTS[::-1]
    gs = Proc(["-m", "uavcov.ground", "start", str(mission), option("local-fleet", 2),
               option("speedup", SPEEDUP), option("listen", f"tcp/127.0.0.1:{port}"),
               option("state-dir", state), option("timeout", 150), "--no-figure",
               option("autopilot", ",".join(order))],
              tmp_path, tmp_path / "ground.err")
    procs.append(gs)
    gs.wait_for(lambda line: line.startswith("ground station on"), 60)
    assert gs.finish(150) == 0, "\n".join(gs.lines[-30:])
    # then UAV 1's share alone, on a simulator of its own (after the fleet: the agents time
    # the vehicle as wall time x speedup, so a starved simulator would look slow to them)
    fly = Proc(["-m", "uavcov.onboard", option("id", 1), "fly", str(state / "plan.json"),
                option("speedup", SPEEDUP), option("telemetry", tmp_path / "fly.jsonl"),
                option("timeout", 120), option("sim-arg", option("autopilot", order[1]))],
               tmp_path, tmp_path / "fly.err")
    procs.append(fly)
    assert fly.finish(150) == 0, "\n".join(fly.lines[-20:]) + (tmp_path / "fly.err").read_text()
    assert any("done: " in line and "landed and disarmed" in line for line in fly.lines)

    doc = json.loads((state / "plan.json").read_text())
    check_plan_matches_reference(site, doc, reference)
    assert doc["coverage"]["covered_fraction"] == pytest.approx(1.0)
    frame = EnuFrame(site.lat_deg, site.lon_deg)
    pois = {p["id"]: (p["lat_deg"], p["lon_deg"]) for p in doc["pois"]}
    shares = {u["id"]: {i: pois[i] for i in u["poi_ids"]} for u in doc["uavs"]}
    assert_flown_within_5_m(frame, shares[1], jsonl(tmp_path / "fly.jsonl"), 1)
    fleet_telemetry = jsonl(state / "telemetry.jsonl")
    for uav, share in shares.items():
        assert_flown_within_5_m(frame, share, fleet_telemetry, uav)
    report = json.loads((state / "report.json").read_text())
    assert report["complete"]
    assert report["pois_visited"] == report["pois"] == len(pois)

    check_exports(site, state, doc)
    check_dashboard(site, state)
    rep = Proc(["-m", "uavcov.ground", "report", str(state)], tmp_path, tmp_path / "rep.err")
    procs.append(rep)
    assert rep.finish(90) == 0, (tmp_path / "rep.err").read_text()[-2000:]
    md = (state / "mission-report.md").read_text()
    assert f"{len(pois)} of {len(pois)} PoIs (100 %)" in md
    assert "footprints cover 100 % of the region" in md
    assert (state / "mission-report.png").stat().st_size > 10_000


def field_geojson(site: Site, *, cut: bool = False) -> dict[str, Any]:
    """The field, mast and base as RFC 7946 WGS84 GeoJSON at ``site``: longitudes as a
    writer gives them (each in [-180, 180], so jumping at ±180); with ``cut`` the field is
    a MultiPolygon cut along ±180 (RFC 7946 3.1.9)."""
    frame = EnuFrame(site.lat_deg, site.lon_deg)

    def lonlat(points: list[tuple[float, float]]) -> list[list[float]]:
        geo = frame.to_geodetic(np.asarray([*points, points[0]]))
        return [[float(lon), float(lat)] for lat, lon, _ in geo]

    field = {"type": "Polygon", "coordinates": [lonlat(FIELD_M)]}
    if cut:
        from uavcov.common.antimeridian import split_at_antimeridian, unwrap_lon

        ring = np.asarray(field["coordinates"][0])
        ring[:, 0] = unwrap_lon(ring[:, 0], site.lon_deg)
        parts = split_at_antimeridian(shapely.Polygon(ring))
        assert isinstance(parts, shapely.MultiPolygon)
        field = {"type": "MultiPolygon", "coordinates": [
            [np.asarray(p.exterior.coords).tolist()] for p in parts.geoms]}
    base = frame.to_geodetic(np.asarray([BASE_M]))[0]
    features = [
        {"type": "Feature", "properties": {"role": "area"}, "geometry": field},
        {"type": "Feature", "properties": {"role": "no_fly", "name": "mast"},
         "geometry": {"type": "Polygon", "coordinates": [lonlat(MAST_M)]}},
        {"type": "Feature", "properties": {"role": "base"},
         "geometry": {"type": "Point", "coordinates": [float(base[1]), float(base[0])]}},
    ]
    return {"type": "FeatureCollection", "features": features}


@pytest.mark.parametrize(("site", "cut"), [*((s, False) for s in SITES), (SITES[-1], True)],
                         ids=[*IDS, "fiji-antimeridian-cut"])
def test_the_field_as_wgs84_geojson_is_fully_covered_at(site: Site, cut: bool,
                                                        tmp_path: Path) -> None:
    path = tmp_path / "field.geojson"
    path.write_text(json.dumps(field_geojson(site, cut=cut)))
    mission = mission_from_geojson(path, uavs=2, footprint="circle:150", pois="auto",
                                   seed=11, speed_mps=12.0, endurance_s=1500.0,
                                   max_iterations=40)
    assert mission.frame.origin_lat_deg == pytest.approx(
        site.lat_deg + (BASE_M[1] / 6.36e6) * 180 / math.pi, abs=1e-3)
    assert mission.area.geom_type == "Polygon"  # cut or not: one field, never a band
    assert mission.area.area == pytest.approx(1100.0 * 500.0, rel=1e-3)
    plan = plan_mission(mission)
    assert plan.coverage_fraction == pytest.approx(1.0)
    region = shapely.difference(mission.area, shapely.union_all(
        [z.polygon for z in mission.no_fly]))
    assert region.area == pytest.approx(FIELD_AREA_M2, rel=1e-3)
    assert shapely.contains_xy(mission.area.buffer(1e-6), *np.asarray(plan.pois_m).T).all()

"""plan.json / plan.geojson / plan.png: schema, geodesy, geometry, determinism, atomicity."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import shapely
from shapely.geometry import MultiPolygon, Polygon, shape

from uavcov.common.footprint import parse_footprint, union_coverage
from uavcov.common.geometry import EnuFrame
from uavcov.common.mission import (
    AllocationSettings,
    MeshSettings,
    Mission,
    NoFlyZone,
    UavSpec,
)
from uavcov.common.planning.lloyd import lloyd_step, random_points_in
from uavcov.common.planning.voronoi import Domain, clipped_voronoi
from uavcov.ground.figures import render_plan_figure
from uavcov.ground.plan_files import plan_to_geojson, plan_to_json, write_plan_outputs
from uavcov.ground.plan_model import Plan, UavShare

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _tour_m(base: np.ndarray, pts: np.ndarray) -> float:
    """Nearest-neighbour closed tour base -> pts -> base (m)."""
    here, left, total = base, list(range(len(pts))), 0.0
    while left:
        j = min(left, key=lambda i: float(np.hypot(*(pts[i] - here))))
        total += float(np.hypot(*(pts[j] - here)))
        here = pts[j]
        left.remove(j)
    return total + float(np.hypot(*(base - here)))


def build_plan(n_pois: int = 12, seed: int = 7, lloyd_steps: int = 4) -> Plan:
    """A small real plan over a 1 km x 600 m L-shaped area with a hole and a no-fly zone."""
    area = Polygon(
        [(0, 0), (1000, 0), (1000, 300), (450, 300), (450, 600), (0, 600)],
        holes=[[(120, 380), (220, 380), (220, 470), (120, 470)]],
    )
    no_fly = NoFlyZone("tower", Polygon([(700, 100), (820, 100), (820, 200), (700, 200)]))
    fleet = (UavSpec(1, 10.0, 1200.0, 60.0), UavSpec(2, 12.0, 1500.0, 70.0))
    mission = Mission(
        name="L-shape test",
        source="tests/unit/test_plan_files.py",
        frame=EnuFrame(45.0621, 7.6784, 240.0),
        area=area,
        no_fly=(no_fly,),
        base_m=(-40.0, -30.0),
        footprint=parse_footprint("circle:150"),
        mesh=MeshSettings(pois=n_pois, method="lloyd"),
        allocation=AllocationSettings(mode="kmeans", reserve_fraction=0.2),
        fleet=fleet,
        seed=seed,
    )
    domain = Domain(mission.region)
    rng = np.random.default_rng(seed)
    z = random_points_in(domain, n_pois, rng)
    energies = []
    for _ in range(lloyd_steps):
        z, mom, _move = lloyd_step(z, domain)
        energies.append(float(mom.energy.sum()))
    final = clipped_voronoi(z, domain, with_cells=True)
    assert final.cells is not None
    labels = (z[:, 0] > np.median(z[:, 0])).astype(np.intp)
    base = np.asarray(mission.base_m)
    shares = []
    for k, uav in enumerate(fleet):
        ids = tuple(int(i) for i in np.flatnonzero(labels == k))
        tour = _tour_m(base, z[list(ids)])
        c = z[list(ids)].mean(axis=0)
        shares.append(UavShare(uav, ids, (float(c[0]), float(c[1])), tour, tour / uav.speed_mps))
    cov, over = union_coverage(mission.region, mission.footprint.polygons_at(z))
    return Plan(
        mission=mission,
        pois_m=z,
        pois_geo=mission.frame.to_geodetic(z),
        cells=final.cells,
        labels=labels,
        shares=tuple(shares),
        mesh_iterations=len(energies),
        mesh_converged=False,
        energy_history=np.asarray(energies),
        coverage_fraction=cov,
        overlap_fraction=over,
        lower_bound_pois=mission.footprint.lower_bound_pois(mission.region.area),
        timings_s={"mesh": 0.25, "allocate": 0.01},
    )


@pytest.fixture(scope="module")
def plan() -> Plan:
    return build_plan()


# ------------------------------------------------------------------------------ plan.json


def test_plan_json_has_every_documented_field(plan: Plan) -> None:
    doc = plan_to_json(plan)
    assert list(doc) == ["version", "kind", "mission", "pois", "uavs", "coverage", "meshing",
                         "timings_s"]
    assert doc["version"] == 1
    assert doc["kind"] == "uavcov.plan"
    m = doc["mission"]
    assert set(m) == {"name", "source", "seed", "footprint", "pois_requested", "method",
                      "allocation", "reserve_fraction", "origin", "base", "no_fly"}
    assert m["footprint"] == "circle:150"
    assert m["pois_requested"] == 12
    assert m["allocation"] == "kmeans"
    assert set(m["origin"]) == {"lat_deg", "lon_deg", "alt_m"}
    assert set(m["base"]) == {"x_m", "y_m", "lat_deg", "lon_deg"}
    assert [set(z) for z in m["no_fly"]] == [{"name", "polygon_lonlat"}]
    ring = m["no_fly"][0]["polygon_lonlat"]
    assert ring[0] == ring[-1]
    assert len(ring) == 5
    assert len(doc["pois"]) == 12
    assert all(set(p) == {"id", "x_m", "y_m", "lat_deg", "lon_deg"} for p in doc["pois"])
    assert [p["id"] for p in doc["pois"]] == list(range(12))
    uav_fields = {"id", "speed_mps", "endurance_s", "altitude_m", "poi_ids", "poi_count",
                  "centroid", "estimated_tour_m", "estimated_flight_s", "autonomy_m"}
    assert all(set(u) == uav_fields for u in doc["uavs"])
    assert [u["id"] for u in doc["uavs"]] == [1, 2]
    assert all(u["poi_count"] == len(u["poi_ids"]) for u in doc["uavs"])
    assert doc["uavs"][0]["autonomy_m"] == pytest.approx(12000.0)
    assert set(doc["coverage"]) == {"covered_fraction", "overlap_fraction", "lower_bound_pois",
                                    "pois_per_bound"}
    assert doc["coverage"]["pois_per_bound"] == pytest.approx(12 / plan.lower_bound_pois)
    assert set(doc["meshing"]) == {"iterations", "converged", "final_energy_m4"}
    assert doc["meshing"]["final_energy_m4"] == pytest.approx(plan.energy_history[-1])
    assert doc["timings_s"] == {"mesh": 0.25, "allocate": 0.01}


def test_plan_json_auto_poi_count_is_the_string_auto(plan: Plan) -> None:
    mission = dataclasses.replace(plan.mission, mesh=MeshSettings(pois=None))
    doc = plan_to_json(dataclasses.replace(plan, mission=mission))
    assert doc["mission"]["pois_requested"] == "auto"


def test_every_poi_id_belongs_to_exactly_one_uav(plan: Plan) -> None:
    doc = plan_to_json(plan)
    ids = [i for u in doc["uavs"] for i in u["poi_ids"]]
    assert sorted(ids) == [p["id"] for p in doc["pois"]]


def test_plan_json_holds_only_plain_python_values(plan: Plan) -> None:
    def walk(v: object) -> None:
        if isinstance(v, dict):
            for x in v.values():
                walk(x)
        elif isinstance(v, list):
            for x in v:
                walk(x)
        else:
            assert v is None or type(v) in (bool, int, float, str), type(v)

    walk(plan_to_json(plan))
    walk(plan_to_geojson(plan))


def test_poi_and_base_lat_lon_round_trip_through_the_enu_frame(plan: Plan) -> None:
    doc = plan_to_json(plan)
    frame = plan.mission.frame
    lat = [p["lat_deg"] for p in doc["pois"]]
    lon = [p["lon_deg"] for p in doc["pois"]]
    # A reader knows lat/lon only: it projects them at the origin's height.
    back = frame.to_enu(lat, lon, frame.origin_alt_m)
    assert np.max(np.hypot(*(back[:, :2] - plan.pois_m).T)) < 1e-3
    xy = np.asarray([[p["x_m"], p["y_m"]] for p in doc["pois"]])
    assert np.max(np.abs(xy - plan.pois_m)) <= 0.5e-4 + 1e-12
    b = doc["mission"]["base"]
    base_back = frame.to_enu(b["lat_deg"], b["lon_deg"], frame.origin_alt_m)[0]
    assert math.hypot(base_back[0] - b["x_m"], base_back[1] - b["y_m"]) < 1e-3


def test_non_finite_number_is_refused_with_the_field_named(plan: Plan) -> None:
    bad = dataclasses.replace(plan, coverage_fraction=float("nan"))
    with pytest.raises(ValueError, match="covered_fraction"):
        plan_to_json(bad)


# --------------------------------------------------------------------------- plan.geojson


def _to_enu(frame: EnuFrame, geom: shapely.Geometry) -> shapely.Geometry:
    return shapely.transform(geom, lambda ll: frame.to_enu(ll[:, 1], ll[:, 0])[:, :2])


def test_geojson_features_reopen_as_valid_shapely_geometries(plan: Plan) -> None:
    doc = json.loads(json.dumps(plan_to_geojson(plan)))
    assert doc["type"] == "FeatureCollection"
    roles = [f["properties"]["role"] for f in doc["features"]]
    assert roles.count("area") == 1
    assert roles.count("no_fly") == 1
    assert roles.count("base") == 1
    assert roles.count("cell") == 12
    assert roles.count("poi") == 12
    assert roles.count("cluster_centroid") == 2
    for f in doc["features"]:
        geom = shape(f["geometry"])
        assert geom.is_valid, f["properties"]
        assert not geom.is_empty
    area = shape(next(f for f in doc["features"] if f["properties"]["role"] == "area")
                 ["geometry"])
    assert isinstance(area, Polygon)
    assert len(area.interiors) == 1  # the hole survives


def test_geojson_polygons_follow_the_right_hand_rule(plan: Plan) -> None:
    for f in plan_to_geojson(plan)["features"]:
        geom = shape(f["geometry"])
        for poly in shapely.get_parts(geom):
            if isinstance(poly, Polygon):
                assert poly.exterior.is_ccw
                assert all(not r.is_ccw for r in poly.interiors)


def test_geojson_cells_tile_the_region(plan: Plan) -> None:
    frame = plan.mission.frame
    cells = [_to_enu(frame, shape(f["geometry"]))
             for f in plan_to_geojson(plan)["features"] if f["properties"]["role"] == "cell"]
    union = shapely.union_all(cells)
    region = plan.mission.region
    assert union.area == pytest.approx(region.area, rel=1e-3)
    assert shapely.symmetric_difference(union, region).area < 1e-3 * region.area


def test_geojson_cells_and_pois_carry_the_uav_of_their_cluster(plan: Plan) -> None:
    owner = {i: s.uav.id for s in plan.shares for i in s.poi_ids}
    for f in plan_to_geojson(plan)["features"]:
        p = f["properties"]
        if p["role"] == "cell":
            assert p["uav_id"] == owner[p["poi_id"]]
        elif p["role"] == "poi":
            assert p["uav_id"] == owner[p["id"]]


def test_geojson_coordinates_keep_at_most_nine_decimals(plan: Plan) -> None:
    coords = shapely.get_coordinates(
        [shape(f["geometry"]) for f in plan_to_geojson(plan)["features"]])
    assert np.allclose(coords, np.round(coords, 9), rtol=0.0, atol=1e-12)


# ---------------------------------------------------------------------------------- files


def test_writing_twice_gives_byte_identical_files(plan: Plan, tmp_path: Path) -> None:
    first = write_plan_outputs(plan, tmp_path / "a", figure=None)
    second = write_plan_outputs(build_plan(), tmp_path / "b", figure=None)
    assert [p.name for p in first] == ["plan.json", "plan.geojson"]
    for p, q in zip(first, second, strict=True):
        assert p.read_bytes() == q.read_bytes()
    again = write_plan_outputs(plan, tmp_path / "a", figure=None)
    assert [p.read_bytes() for p in again] == [q.read_bytes() for q in second]


def test_written_files_parse_back_to_the_serialised_documents(plan: Plan,
                                                              tmp_path: Path) -> None:
    json_path, geojson_path = write_plan_outputs(plan, tmp_path / "x" / "y", figure=None)
    assert json.loads(json_path.read_text(encoding="utf-8")) == plan_to_json(plan)
    assert json.loads(geojson_path.read_text(encoding="utf-8")) == plan_to_geojson(plan)


def test_failing_figure_leaves_no_file_in_out_dir(plan: Plan, tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")

    def broken(_plan: Plan, path: Path) -> None:
        path.write_bytes(b"half a png")
        raise RuntimeError("renderer exploded")

    with pytest.raises(RuntimeError, match="renderer exploded"):
        write_plan_outputs(plan, out, figure=broken)
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]
    assert (out / "notes.txt").read_text() == "keep me"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no staging dir left


def test_failing_figure_keeps_the_previous_run_files(plan: Plan, tmp_path: Path) -> None:
    out = tmp_path / "out"
    old = write_plan_outputs(plan, out, figure=None)
    before = [p.read_bytes() for p in old]
    changed = dataclasses.replace(plan, coverage_fraction=0.5)

    def broken(_plan: Plan, _path: Path) -> None:
        raise RuntimeError("no")

    with pytest.raises(RuntimeError):
        write_plan_outputs(changed, out, figure=broken)
    assert [p.read_bytes() for p in old] == before


def test_failing_move_rolls_back_the_files_already_moved(plan: Plan, tmp_path: Path,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "out"
    old = write_plan_outputs(plan, out, figure=None)
    before = [p.read_bytes() for p in old]
    real_replace = os.replace

    def flaky(src: os.PathLike[str], dst: os.PathLike[str]) -> None:
        if Path(dst).name == "plan.png":
            raise OSError("disk full")
        real_replace(src, dst)

    monkeypatch.setattr(os, "replace", flaky)
    with pytest.raises(OSError, match="disk full"):
        write_plan_outputs(dataclasses.replace(plan, coverage_fraction=0.5), out,
                           figure=render_plan_figure)
    monkeypatch.undo()
    assert sorted(p.name for p in out.iterdir()) == ["plan.geojson", "plan.json"]
    assert [p.read_bytes() for p in old] == before


def test_missing_out_dir_gets_created_with_every_file(plan: Plan, tmp_path: Path) -> None:
    out = tmp_path / "new" / "nested"
    paths = write_plan_outputs(plan, out, figure=render_plan_figure)
    assert paths == [out / "plan.json", out / "plan.geojson", out / "plan.png"]
    assert all(p.is_file() for p in paths)


# --------------------------------------------------------------------------------- figure


def test_plan_png_is_a_real_png_of_reasonable_size(plan: Plan, tmp_path: Path) -> None:
    path = tmp_path / "plan.png"
    render_plan_figure(plan, path)
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC
    assert len(data) > 20_000


def test_figure_handles_an_empty_energy_history(plan: Plan, tmp_path: Path) -> None:
    path = tmp_path / "plan.png"
    render_plan_figure(dataclasses.replace(plan, energy_history=np.zeros(0)), path)
    assert path.read_bytes()[:8] == PNG_MAGIC


def test_figures_module_never_imports_pyplot() -> None:
    code = ("import sys, uavcov.ground.figures, uavcov.ground.plan_files; "
            "sys.exit('matplotlib.pyplot' in sys.modules)")
    result = subprocess.run([sys.executable, "-c", code], env=dict(os.environ),
                            capture_output=True, text=True, timeout=120, check=False)
    assert result.returncode == 0, result.stderr


def test_mission_without_no_fly_zones_writes_every_file(plan: Plan, tmp_path: Path) -> None:
    open_plan = dataclasses.replace(plan, mission=dataclasses.replace(plan.mission, no_fly=()))
    paths = write_plan_outputs(open_plan, tmp_path / "out", figure=render_plan_figure)
    doc = json.loads(paths[0].read_text(encoding="utf-8"))
    assert doc["mission"]["no_fly"] == []
    roles = [f["properties"]["role"] for f in plan_to_geojson(open_plan)["features"]]
    assert "no_fly" not in roles


def test_multipart_and_mixed_cells_become_valid_geojson_polygons(plan: Plan) -> None:
    cells = plan.cells.copy()
    # A clockwise two-part cell, and a clip result with a stray line next to its polygon.
    cells[0] = shapely.MultiPolygon([Polygon([(0, 0), (0, 50), (50, 50), (50, 0)]),
                                     Polygon([(100, 0), (100, 40), (140, 40), (140, 0)])])
    cells[1] = shapely.GeometryCollection([Polygon([(200, 0), (260, 0), (260, 60)]),
                                           shapely.LineString([(260, 60), (300, 90)])])
    cells[2] = Polygon()
    features = plan_to_geojson(dataclasses.replace(plan, cells=cells))["features"]
    by_poi = {f["properties"]["poi_id"]: f["geometry"]
              for f in features if f["properties"]["role"] == "cell"}
    multi = shape(by_poi[0])
    assert isinstance(multi, MultiPolygon)
    assert multi.is_valid
    assert all(p.exterior.is_ccw for p in multi.geoms)
    assert shape(by_poi[1]).geom_type == "Polygon"
    assert by_poi[2] is None

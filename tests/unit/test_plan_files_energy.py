"""plan.json, plan.geojson, plan.png and the flight exports of a mission flown in sorties."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import shape

from uavcov.common.mission_file import load_mission
from uavcov.ground.exports import read_qgc_plan
from uavcov.ground.figures import render_plan_figure
from uavcov.ground.plan_files import (
    flight_plans,
    flights_by_uav,
    plan_to_geojson,
    plan_to_json,
    write_plan_outputs,
)
from uavcov.ground.plan_model import Plan
from uavcov.ground.planner import plan_mission

#: A camera survey on Taveuni (Fiji, 16.8 S) whose area runs across the antimeridian (the
#: origin is 300 m west of it), by two UAVs whose battery takes half a share or less.
TAVEUNI = """\
version = 1
name = "taveuni-sorties"
seed = 8

[frame]
coordinates = "local"
origin_lat_deg = -16.80
origin_lon_deg = 179.997

[region]
outer = [[0.0, 0.0], [600.0, 0.0], [600.0, 400.0], [0.0, 400.0]]

[base]
position = [-20.0, -20.0]

[camera]
preset = "dji-phantom-4-pro"
altitude_m = 120.0

[meshing]
pois = 16

[routing]
time_budget_s = 0.5

[energy]
battery_wh = 9.0
reserve_fraction = 0.25
p_hover_w = 130.0
p_cruise_w = 120.0
cruise_mps = 9.0
climb_j_per_m = 20.0
wind_mps = 2.0
wind_from_deg = 90.0
swap_s = 150.0

[[uav]]
id = 3
speed_mps = 9.0

[[uav]]
id = 7
speed_mps = 9.0
"""


@pytest.fixture(scope="module")
def mission_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("energy") / "taveuni.toml"
    path.write_text(TAVEUNI, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def plan(mission_path: Path) -> Plan:
    return plan_mission(load_mission(mission_path))


def test_the_plan_flies_sorties_across_the_antimeridian(plan: Plan) -> None:
    assert max(s.sortie_count for s in plan.shares) >= 2
    lons = plan.pois_geo[:, 1]
    assert lons.min() < -179.9  # PoIs on both sides of 180
    assert lons.max() > 179.9


def test_the_same_mission_gives_the_same_sorties(plan: Plan, mission_path: Path) -> None:
    again = plan_mission(load_mission(mission_path))
    first, second = plan_to_json(plan), plan_to_json(again)
    del first["timings_s"], second["timings_s"]
    assert first == second
    assert plan_to_geojson(plan) == plan_to_geojson(again)


def test_plan_json_gives_the_energy_model_and_every_sortie(plan: Plan) -> None:
    doc = plan_to_json(plan)
    assert doc["version"] == 1
    assert doc["mission"]["energy"] == {
        "battery_wh": 9.0, "reserve_fraction": 0.25, "usable_wh": 6.75, "p_hover_w": 130.0,
        "p_cruise_w": 120.0, "cruise_mps": 9.0, "climb_j_per_m": 20.0, "descent_fraction": 0.0,
        "wind_mps": 2.0, "wind_from_deg": 90.0, "swap_s": 150.0}
    flights = flights_by_uav(plan)
    for u, share, fps in zip(doc["uavs"], plan.shares, flights, strict=True):
        sorties = share.sorties
        assert sorties is not None
        assert [s["index"] for s in u["sorties"]] == list(range(1, sorties.count + 1))
        assert set(u["sorties"][0]) == {"index", "poi_ids", "energy_wh", "flight_s", "length_m",
                                        "waypoints", "leg_speeds_mps"}
        assert [i for s in u["sorties"] for i in s["poi_ids"]] == u["tour"]["poi_ids"]
        assert sorted(u["tour"]["poi_ids"]) == u["poi_ids"]
        assert all(s["energy_wh"] <= 6.75 for s in u["sorties"])
        assert u["estimated_flight_s"] == pytest.approx(
            sum(s["flight_s"] for s in u["sorties"]) + 150.0 * (sorties.count - 1))
        assert u["estimated_tour_m"] == pytest.approx(sum(s["length_m"] for s in u["sorties"]),
                                                      abs=1e-3)
        # a sortie's waypoints are its flight plan's; the tour's are all of them, the base
        # between two sorties
        assert len(fps) == sorties.count
        base = (doc["mission"]["base"]["lat_deg"], doc["mission"]["base"]["lon_deg"])
        tour_wps = u["tour"]["waypoints"]
        at_base = [k for k, w in enumerate(tour_wps) if (w["lat_deg"], w["lon_deg"]) == base]
        assert len(at_base) == sorties.count - 1
        for s, fp, path in zip(u["sorties"], fps, sorties.paths_m, strict=True):
            assert [w["poi_id"] for w in s["waypoints"]] == [w.poi_id for w in fp.waypoints]
            assert [w["poi_id"] for w in s["waypoints"] if w["poi_id"] is not None] == \
                s["poi_ids"]
            assert len(s["waypoints"]) == len(path) - 2
            assert len(s["leg_speeds_mps"]) == len(path) - 1
            assert all(-180.0 <= w["lon_deg"] <= 180.0 for w in s["waypoints"])
        assert len(tour_wps) == sum(len(s["waypoints"]) for s in u["sorties"]) + len(at_base)
    assert len(flight_plans(plan)) == sum(s.sortie_count for s in plan.shares)


def test_plan_geojson_has_one_line_per_sortie_from_the_base_and_back(plan: Plan) -> None:
    doc = plan_to_geojson(plan)
    roles = [f["properties"]["role"] for f in doc["features"]]
    assert roles.index("tour") < roles.index("sortie")
    sorties = [f for f in doc["features"] if f["properties"]["role"] == "sortie"]
    expected = [(s.uav.id, k + 1) for s in plan.shares for k in range(s.sortie_count)]
    assert [(f["properties"]["uav_id"], f["properties"]["index"]) for f in sorties] == expected
    base = next(f for f in doc["features"] if f["properties"]["role"] == "base")
    for f, share in zip(sorties, [s for s in plan.shares for _ in range(s.sortie_count)],
                        strict=True):
        assert share.sorties is not None
        k = f["properties"]["index"] - 1
        assert f["properties"]["of"] == share.sorties.count
        assert f["properties"]["poi_count"] == len(share.sorties.poi_orders[k])
        assert f["properties"]["energy_wh"] == share.sorties.energy_wh[k]
        geom = f["geometry"]
        assert geom["type"] in ("LineString", "MultiLineString")  # cut at 180 when it crosses
        lines = [geom["coordinates"]] if geom["type"] == "LineString" else geom["coordinates"]
        vertices = [v for line in lines for v in line]
        assert base["geometry"]["coordinates"] in vertices
        if geom["type"] == "LineString":
            assert lines[0][0] == lines[0][-1] == base["geometry"]["coordinates"]
        assert shape(geom).is_valid
    crossing = [f for f in sorties if f["geometry"]["type"] == "MultiLineString"]
    assert crossing  # some sortie flies across the antimeridian


def test_the_exports_are_one_plan_and_one_waypoints_file_per_sortie(plan: Plan,
                                                                    tmp_path: Path) -> None:
    written = write_plan_outputs(plan, tmp_path, figure=None)
    names = [p.name for p in written]
    expected = [f"uav-{s.uav.id}-sortie-{k}.{ext}" for s in plan.shares
                for k in range(1, s.sortie_count + 1) for ext in ("plan", "waypoints")]
    assert names == ["plan.json", "plan.geojson", *expected]
    for share, fps in zip(plan.shares, flights_by_uav(plan), strict=True):
        for k, fp in enumerate(fps, start=1):
            back = read_qgc_plan(tmp_path / f"uav-{share.uav.id}-sortie-{k}.plan")
            assert back == fp
            text = (tmp_path / f"uav-{share.uav.id}-sortie-{k}.waypoints").read_text()
            # header, home, take-off, mount, a row per waypoint and per photo, RTL
            assert text.count("\n") == 5 + len(fp.waypoints) + len(fp.poi_ids)
    assert json.loads((tmp_path / "plan.json").read_text())["uavs"][0]["sorties"]


def test_a_sortie_that_does_not_fly_the_tour_order_is_refused_naming_the_uav(
        plan: Plan) -> None:
    share = plan.shares[0]
    assert share.sorties is not None
    orders = share.sorties.poi_orders
    swapped = (orders[1], orders[0], *orders[2:])
    bad_sorties = dataclasses.replace(share.sorties, poi_orders=swapped)
    bad = dataclasses.replace(plan, shares=(dataclasses.replace(share, sorties=bad_sorties),
                                            *plan.shares[1:]))
    with pytest.raises(ValueError, match=f"UAV {share.uav.id}: the PoIs along sortie 1 "
                                         "path_m are not its poi_order"):
        flight_plans(bad)


def test_the_figure_draws_the_sorties(plan: Plan, tmp_path: Path) -> None:
    render_plan_figure(plan, tmp_path / "plan.png")
    assert (tmp_path / "plan.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    one_flight = dataclasses.replace(plan, shares=tuple(
        dataclasses.replace(s, sorties=None) for s in plan.shares))
    # the same plan without its sorties draws differently (dashes, numbers, legend)
    render_plan_figure(one_flight, tmp_path / "one.png")
    assert (tmp_path / "one.png").read_bytes() != (tmp_path / "plan.png").read_bytes()
    assert np.all([s.sortie_count == 1 for s in one_flight.shares])


def test_uav_agent_fly_flies_one_sortie_of_the_plan_and_names_them_otherwise(
        plan: Plan) -> None:
    from uavcov.common.errors import InputError
    from uavcov.onboard.autopilot.base import ItemKind
    from uavcov.onboard.mission_items import mission_from_plan

    doc = json.loads(json.dumps(plan_to_json(plan)))  # as read back from plan.json
    share = plan.shares[0]
    assert share.sorties is not None
    uav = share.uav.id
    with pytest.raises(InputError, match=f"--sortie=K \\(1 to {share.sorties.count}\\)"):
        mission_from_plan(doc, uav, "plan.json")
    with pytest.raises(InputError, match="--sortie"):
        mission_from_plan(doc, uav, "plan.json", share.sorties.count + 1)
    for k in range(share.sorties.count):
        m = mission_from_plan(doc, uav, "plan.json", k + 1)
        assert m.poi_ids == share.sorties.poi_orders[k]
        assert m.items[-1].kind is ItemKind.RETURN_TO_LAUNCH
        # the way home ends over the base, at its leg's ground speed, before the RTL
        assert m.items[-2].kind is ItemKind.WAYPOINT
        assert m.items[-2].poi_id is None
    # in this mission's wind some legs are flown at other ground speeds
    speeds = {it.speed_mps for k in range(share.sorties.count)
              for it in mission_from_plan(doc, uav, "plan.json", k + 1).items
              if it.kind is ItemKind.CHANGE_SPEED}
    assert speeds

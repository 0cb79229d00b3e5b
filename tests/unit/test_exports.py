"""Flight exports: .waypoints loads in pymavlink, .plan round-trips and has QGC's structure."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavwp

from uavcov.common.flight_plan import FlightPlan, Waypoint
from uavcov.ground.exports import (
    EXTRA_MEMBER,
    PlanFileError,
    qgc_plan,
    qgc_plan_text,
    read_qgc_plan,
    waypoints_file,
    write_flight_exports,
    write_qgc_plan,
    write_waypoints,
)

HOME = (45.06210000123, 7.67840000456)
FENCE_RING = ((45.0640, 7.6800), (45.0650, 7.6800), (45.0650, 7.6815), (45.0641, 7.6812))


def make_plan(uav_id: int = 2, *, fence: bool = True, detours: bool = True) -> FlightPlan:
    """A short tour: three PoIs, two detour points between the second and the third."""
    waypoints = [
        Waypoint(45.0631234567, 7.6794123456, 30.0, 4),
        Waypoint(45.0635987654, 7.6803214567, 32.5, 9),
    ]
    if detours:
        waypoints += [
            Waypoint(45.0639111111, 7.6798222222, 35.0, None),
            Waypoint(45.0652333333, 7.6797444444, 35.0, None),
        ]
    waypoints.append(Waypoint(45.0655001122, 7.6820003344, 30.25, 1))
    return FlightPlan(
        uav_id=uav_id,
        home_lat_deg=HOME[0],
        home_lon_deg=HOME[1],
        home_alt_m=241.7,
        takeoff_alt_m=20.0,
        cruise_speed_mps=8.5,
        waypoints=tuple(waypoints),
        fence=(FENCE_RING,) if fence else (),
    )


def load_waypoints(path: Path) -> list[Any]:
    loader = mavwp.MAVWPLoader()
    count = loader.load(str(path))
    assert count == loader.count()
    return [loader.wp(i) for i in range(loader.count())]


# ------------------------------------------------------------------------ .waypoints


def test_pymavlink_loads_the_waypoints_file_back_to_the_same_items(tmp_path: Path) -> None:
    plan = make_plan()
    items = load_waypoints(write_waypoints(plan, tmp_path / "uav-2.waypoints"))

    n = len(plan.waypoints)
    assert len(items) == n + 3  # home, takeoff, waypoints, RTL
    assert [w.seq for w in items] == list(range(n + 3))
    assert [w.command for w in items] == [16, 22] + [16] * n + [20]
    assert [w.frame for w in items] == [0] + [3] * (n + 2)
    assert [w.current for w in items] == [1] + [0] * (n + 2)
    assert all(w.autocontinue == 1 for w in items)

    home, takeoff, legs, rtl = items[0], items[1], items[2:-1], items[-1]
    assert home.x == pytest.approx(plan.home_lat_deg, abs=1e-7)
    assert home.y == pytest.approx(plan.home_lon_deg, abs=1e-7)
    assert home.z == pytest.approx(plan.home_alt_m, abs=1e-6)  # absolute, frame 0
    assert takeoff.z == pytest.approx(plan.takeoff_alt_m, abs=1e-6)
    for item, wp in zip(legs, plan.waypoints, strict=True):
        assert item.x == pytest.approx(wp.lat_deg, abs=1e-7)
        assert item.y == pytest.approx(wp.lon_deg, abs=1e-7)
        assert item.z == pytest.approx(wp.alt_m, abs=1e-6)  # relative to home, frame 3
    assert (rtl.x, rtl.y, rtl.z) == (0.0, 0.0, 0.0)


def test_waypoints_rows_have_twelve_tab_separated_fields_and_8_decimal_positions() -> None:
    # QGroundControl's text reader splits each row on "\t" and needs exactly 12 fields,
    # and the header on single spaces.
    lines = waypoints_file(make_plan()).split("\n")
    assert lines[0] == "QGC WPL 110"
    assert lines[-1] == ""  # one final newline, no blank row (QGC would call it corrupt)
    for index, row in enumerate(lines[1:-1]):
        fields = row.split("\t")
        assert len(fields) == 12
        assert fields[0] == str(index)
        lat, lon = fields[8], fields[9]
        assert len(lat.split(".")[1]) == 8
        assert len(lon.split(".")[1]) == 8


def test_waypoints_file_is_byte_identical_for_the_same_plan() -> None:
    assert waypoints_file(make_plan()) == waypoints_file(make_plan())


# ------------------------------------------------------------------------------ .plan


def test_plan_file_round_trips_to_an_equal_flight_plan(tmp_path: Path) -> None:
    plan = make_plan()
    assert read_qgc_plan(write_qgc_plan(plan, tmp_path / "uav-2.plan")) == plan


def test_plan_without_fence_or_waypoints_round_trips(tmp_path: Path) -> None:
    plan = dataclasses.replace(make_plan(fence=False), waypoints=())
    assert read_qgc_plan(write_qgc_plan(plan, tmp_path / "p.plan")) == plan


def test_plan_has_qgc_top_level_structure() -> None:
    doc = qgc_plan(make_plan())
    assert doc["fileType"] == "Plan"
    assert doc["version"] == 1
    assert isinstance(doc["groundStation"], str)
    mission = doc["mission"]
    assert mission["version"] == 2
    assert mission["firmwareType"] == 3  # MAV_AUTOPILOT_ARDUPILOTMEGA
    assert mission["vehicleType"] == 2  # MAV_TYPE_QUADROTOR
    assert mission["cruiseSpeed"] == 8.5
    assert mission["plannedHomePosition"] == [HOME[0], HOME[1], 241.7]
    assert doc["geoFence"]["version"] == 2
    assert doc["geoFence"]["circles"] == []
    assert doc["rallyPoints"] == {"points": [], "version": 2}


def test_plan_items_are_takeoff_then_waypoints_then_rtl_with_jump_ids_in_sequence() -> None:
    plan = make_plan()
    items = qgc_plan(plan)["mission"]["items"]
    n = len(plan.waypoints)
    assert [item["command"] for item in items] == [22] + [16] * n + [20]
    assert [item["doJumpId"] for item in items] == list(range(1, n + 3))
    for item in items:
        assert item["type"] == "SimpleItem"
        assert item["frame"] == 3
        assert item["autoContinue"] is True
        assert len(item["params"]) == 7
    for item in items[:-1]:  # items with a position carry QGC's altitude members
        assert item["AltitudeMode"] == 1
        assert item["Altitude"] == item["params"][6]
    assert items[0]["params"][6] == plan.takeoff_alt_m
    for item, wp in zip(items[1:-1], plan.waypoints, strict=True):
        assert item["params"][4:7] == [wp.lat_deg, wp.lon_deg, wp.alt_m]


def test_fence_polygons_are_open_exclusion_rings_of_lat_lon() -> None:
    # QGCMapPolygon keeps an open vertex list ([lat, lon] pairs) and closes it implicitly;
    # its KML import drops the repeated closing vertex. So: open rings, as in FlightPlan.
    polygons = qgc_plan(make_plan())["geoFence"]["polygons"]
    assert len(polygons) == 1
    assert polygons[0]["inclusion"] is False
    assert polygons[0]["version"] == 1
    ring = polygons[0]["polygon"]
    assert ring == [list(v) for v in FENCE_RING]
    assert ring[0] != ring[-1]


def test_detour_points_stay_in_order_with_poi_id_none(tmp_path: Path) -> None:
    plan = make_plan(detours=True)
    doc = qgc_plan(plan)
    assert doc[EXTRA_MEMBER]["poi_ids"] == [4, 9, None, None, 1]
    assert doc[EXTRA_MEMBER]["uav_id"] == 2
    back = read_qgc_plan(write_qgc_plan(plan, tmp_path / "d.plan"))
    assert [w.poi_id for w in back.waypoints] == [4, 9, None, None, 1]
    assert back.waypoints == plan.waypoints
    assert back.poi_ids == (4, 9, 1)


def test_plan_text_is_deterministic_sorted_and_indented_by_4() -> None:
    text = qgc_plan_text(make_plan())
    assert text == qgc_plan_text(make_plan())
    assert text.endswith("}\n")
    assert text.splitlines()[1].startswith('    "fileType"')
    assert list(json.loads(text)) == sorted(json.loads(text))


# ---------------------------------------------------------------------------- errors


def _write_doc(path: Path, doc: Any) -> Path:
    path.write_text(json.dumps(doc), encoding="utf-8")
    return path


@pytest.mark.parametrize(
    ("mutate", "member"),
    [
        (lambda d: d.pop("mission"), "mission"),
        (lambda d: d.update(fileType="Mission"), "fileType"),
        (lambda d: d.pop(EXTRA_MEMBER), EXTRA_MEMBER),
        (lambda d: d[EXTRA_MEMBER]["poi_ids"].pop(), f"{EXTRA_MEMBER}.poi_ids"),
        (lambda d: d["mission"]["items"][2].update(params=[0, 0, 0]), "mission.items[2].params"),
        (lambda d: d["mission"]["items"][1]["params"].__setitem__(4, "x"),
         "mission.items[1].params[4]"),
        (lambda d: d["mission"]["items"][0].update(command=16), "mission.items[0].command"),
        (lambda d: d["mission"]["items"][3].update(frame=0), "mission.items[3].frame"),
        (lambda d: d["geoFence"]["polygons"][0].update(inclusion=True),
         "geoFence.polygons[0].inclusion"),
        (lambda d: d["mission"].update(plannedHomePosition=[1.0, 2.0]),
         "mission.plannedHomePosition"),
    ],
)
def test_malformed_plan_raises_value_error_naming_file_and_member(
    tmp_path: Path, mutate: Any, member: str
) -> None:
    doc = qgc_plan(make_plan())
    mutate(doc)
    path = _write_doc(tmp_path / "bad.plan", doc)
    with pytest.raises(ValueError, match=r"bad\.plan") as info:
        read_qgc_plan(path)
    assert isinstance(info.value, PlanFileError)
    assert info.value.field == member
    assert str(info.value).startswith(f"{path}: {member}: ")


def test_unparseable_plan_names_the_file(tmp_path: Path) -> None:
    path = tmp_path / "broken.plan"
    path.write_text('{"fileType": "Plan",', encoding="utf-8")
    with pytest.raises(ValueError, match=r"broken\.plan: \(file\): not JSON"):
        read_qgc_plan(path)


def test_non_finite_values_are_refused_before_writing(tmp_path: Path) -> None:
    bad = dataclasses.replace(make_plan(), takeoff_alt_m=float("nan"))
    with pytest.raises(ValueError, match="takeoff_alt_m"):
        write_qgc_plan(bad, tmp_path / "nan.plan")
    with pytest.raises(ValueError, match="takeoff_alt_m"):
        waypoints_file(bad)
    assert not list(tmp_path.iterdir())


def test_closed_fence_ring_is_refused() -> None:
    closed = (*FENCE_RING, FENCE_RING[0])
    with pytest.raises(ValueError, match=r"fence\[0\]"):
        qgc_plan(dataclasses.replace(make_plan(), fence=(closed,)))


# ----------------------------------------------------------------------------- fleet


def test_write_flight_exports_writes_a_plan_and_a_waypoints_file_per_uav(tmp_path: Path) -> None:
    plans = [make_plan(1), make_plan(7, detours=False)]
    out = tmp_path / "exports" / "run1"
    paths = write_flight_exports(plans, out)
    assert [p.name for p in paths] == [
        "uav-1.plan", "uav-1.waypoints", "uav-7.plan", "uav-7.waypoints",
    ]
    assert sorted(p.name for p in out.iterdir()) == sorted(p.name for p in paths)
    for plan in plans:
        assert read_qgc_plan(out / f"uav-{plan.uav_id}.plan") == plan
        items = load_waypoints(out / f"uav-{plan.uav_id}.waypoints")
        assert len(items) == len(plan.waypoints) + 3


def test_write_flight_exports_refuses_two_plans_for_one_uav(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="UAV 3"):
        write_flight_exports([make_plan(3), make_plan(3)], tmp_path / "out")
    assert not (tmp_path / "out").exists()

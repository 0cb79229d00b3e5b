"""The dashboard on a camera mission (ground/dashboard/frames.py): the map carries the
camera, frames carry each photo once (where, which PoI, how far, what it confirmed), the
view counts the PoIs still without a photo and each UAV's photos; the recording replays
them, and a restarted ground sends them again. Without a camera nothing of it appears."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
from shapely.geometry import Polygon

from uavcov.common.camera import PRESETS, camera_plan
from uavcov.common.geometry import EnuFrame
from uavcov.common.mission import (
    AllocationSettings,
    MeshSettings,
    Mission,
    RoutingSettings,
    UavSpec,
)
from uavcov.common.schema import Assignment, AssignmentCamera, Capture, Telemetry
from uavcov.ground.dashboard.feed import FrameRecorder, LiveFeed, RecordedMission
from uavcov.ground.dashboard.frames import (
    PHOTO_FIELDS,
    Cursor,
    DashboardModel,
    FrameBuilder,
    static_map,
)
from uavcov.ground.mission_control import FleetSettings, MissionControl
from uavcov.ground.planner import plan_mission

CAMERA = AssignmentCamera(hold_s=2.0, yaw_deg=0.0, trigger="digicam", altitude_m=30.0,
                          gsd_cm=0.82)
POIS = {1: [(0, (100.0, 0.0)), (1, (200.0, 0.0))], 2: [(2, (0.0, 100.0)), (3, (0.0, 200.0))]}


def _assignment(uav: int, camera: AssignmentCamera | None) -> Assignment:
    pois = POIS[uav]
    return Assignment(
        uav=uav, mission="m", mission_id="m-1", revision=0, origin_lat_deg=45.0,
        origin_lon_deg=7.6, origin_alt_m=0.0, base_enu_m=(0.0, 0.0),
        pad_enu_m=(5.0 * (uav - 1), 0.0), poi_ids=tuple(i for i, _ in pois),
        pois_enu_m=tuple(p for _, p in pois), no_fly_enu_m=(), altitude_m=30.0,
        speed_mps=10.0, endurance_s=1500.0, takeoff_delay_s=0.0, land_on_clearance=True,
        hold_timeout_s=900.0, ga="paper", population=None, generations=None,
        time_budget_s=None, clearance_m=5.0, seed=1, camera=camera)


def _core(camera: AssignmentCamera | None = CAMERA) -> MissionControl:
    core = MissionControl({u: _assignment(u, camera) for u in POIS}, started_s=1000.0)
    for uav in POIS:
        core.on_alive(uav, True, 1000.0)
    return core


def _at(core: MissionControl, e: float, n: float) -> tuple[float, float]:
    lat, lon, _ = core.frame.point_to_geodetic(e, n, 30.0)
    return lat, lon


def _visit(core: MissionControl, uav: int, e: float, n: float, t_s: float,
           visited: tuple[int, ...], now_s: float) -> None:
    lat, lon = _at(core, e, n)
    core.on_telemetry(Telemetry(
        uav=uav, mission="m", mission_id="m-1", t_s=t_s, lat_deg=lat, lon_deg=lon,
        alt_m=30.0, vel_enu_mps=(0.0, 0.0, 0.0), pos_std_m=0.4, vel_std_mps=0.1,
        mode="AUTO", armed=True, battery_pct=90.0, current_seq=2, visited=visited,
        sent_unix_s=0.0), now_s)


def _shoot(core: MissionControl, uav: int, index: int, poi: int | None, e: float, n: float,
           now_s: float, distance_m: float | None = None) -> None:
    lat, lon = _at(core, e, n)
    core.on_capture(Capture(
        uav=uav, mission_id="m-1", poi_id=poi, image_index=index, t_s=10.0 + index,
        lat_deg=lat, lon_deg=lon, alt_m=30.0, roll_deg=0.0, pitch_deg=0.0, yaw_deg=0.0,
        distance_m=distance_m), now_s)


def _fly(core: MissionControl, builder: FrameBuilder) -> tuple[dict[str, Any],
                                                               dict[str, Any]]:
    """Two frames: UAV 1 photographs PoI 0; then PoI 1 from 20 m off, PoI 0 again, and
    UAV 2 visits PoI 2 without a photo and shoots at no PoI."""
    _visit(core, 1, 100.0, 0.0, 10.0, (0,), 1001.0)
    _shoot(core, 1, 1, 0, 101.0, 0.0, 1001.0)
    f1 = builder.frame(1001.0, [], "flying")
    _visit(core, 1, 200.0, 0.0, 20.0, (0, 1), 1002.0)
    _shoot(core, 1, 2, 1, 200.0, 20.0, 1002.0)
    _shoot(core, 1, 3, 0, 100.0, 0.5, 1002.0)
    _visit(core, 2, 0.0, 100.0, 20.0, (2,), 1002.0)
    _shoot(core, 2, 1, None, 50.0, 50.0, 1002.0, distance_m=50.0)
    f2 = builder.frame(1002.0, [], "flying")
    return f1, f2


def _rows(frame: dict[str, Any]) -> list[dict[str, Any]]:
    return [dict(zip(PHOTO_FIELDS, p, strict=True)) for p in frame["photos"]]


def test_each_photo_is_sent_once_with_its_place_poi_distance_and_what_it_confirmed() -> None:
    core = _core()
    f1, f2 = _fly(core, FrameBuilder(core))

    (first,) = _rows(f1)
    assert first == {"uav": 1, "image_index": 1, "poi": 0, "e_m": 101.0, "n_m": 0.0,
                     "distance_m": 1.0, "status": "c"}
    rows = _rows(f2)
    assert [(r["uav"], r["image_index"], r["poi"], r["status"]) for r in rows] == [
        (1, 2, 1, "f"), (1, 3, 0, "r"), (2, 1, None, "n")]
    assert rows[0]["distance_m"] == 20.0  # the ground's own measure from PoI 1
    assert (rows[0]["e_m"], rows[0]["n_m"]) == (200.0, 20.0)
    assert rows[1]["distance_m"] == 0.5
    assert rows[2]["distance_m"] == 50.0  # at no PoI: the agent's distance to its nearest


def test_the_view_counts_the_pois_without_a_photo_and_each_uav_s_photos() -> None:
    core = _core()
    _, f2 = _fly(core, FrameBuilder(core))

    view = f2["view"]
    assert (view["photos"], view["photographed"], view["no_photo"]) == (4, 1, 3)
    assert view["visited_no_photo"] == 2  # PoI 1 (too far) and PoI 2 (no shot)
    assert view["visited"] == 3
    assert view["coverage"] == 0.25  # coverage by photo
    uav1, uav2 = view["uavs"]
    assert (uav1["photos"], uav1["photographed"]) == (3, 1)
    assert (uav2["photos"], uav2["photographed"]) == (1, 0)


def test_without_a_camera_no_photo_fields_appear() -> None:
    core = _core(camera=None)
    builder = FrameBuilder(core)
    _visit(core, 1, 100.0, 0.0, 10.0, (0,), 1001.0)
    _shoot(core, 1, 1, 0, 101.0, 0.0, 1001.0)  # recorded by the ground, not shown
    frame = builder.frame(1001.0, [], "flying")

    assert frame["photos"] == []
    assert not {"photos", "photographed", "no_photo", "visited_no_photo"} & set(frame["view"])
    assert all("photos" not in u for u in frame["view"]["uavs"])
    assert frame["view"]["coverage"] == 0.25  # a visit covers its PoI


def test_the_model_folds_the_photos_and_gives_a_new_reader_all_of_them() -> None:
    core = _core()
    model = DashboardModel({})
    for f in _fly(core, FrameBuilder(core)):
        model.apply(f)

    full, cursor = model.since(Cursor())
    assert [p[1] for p in full["photos"]] == [1, 2, 3, 1]
    assert cursor.photos == 4
    again, _ = model.since(cursor)
    assert again["photos"] == []
    model.apply({"t": 1003.0, "reset": True, "photos": []})
    assert model.photos == []


def test_the_recording_replays_the_photos_up_to_the_slider(tmp_path: Path) -> None:
    core = _core()
    feed = LiveFeed({"mission": "m", "uavs": [], "camera": {"gsd_cm": 0.82}})
    rec = FrameRecorder(tmp_path / "dashboard.jsonl", feed, every_s=1.0)
    for f in _fly(core, FrameBuilder(core)):
        feed.push(f)
        rec.maybe_write(f["t"])
    rec.close()

    mission = RecordedMission.load(tmp_path)

    assert mission.static["camera"] == {"gsd_cm": 0.82}
    assert len(mission.at(1001.5)[0]["photos"]) == 1
    full, _ = mission.at(1002.0)
    assert len(full["photos"]) == 4
    assert full["view"]["no_photo"] == 3


def test_a_restarted_ground_sends_the_restored_photos_in_its_first_frame() -> None:
    core = _core()
    f1, f2 = _fly(core, FrameBuilder(core))
    again = MissionControl.restore(core.snapshot(), fleet=FleetSettings(), tracks={},
                                   now_s=1010.0)

    first = FrameBuilder(again).frame(1010.0, [], "flying")

    assert first["reset"]
    assert first["photos"] == f1["photos"] + f2["photos"]
    assert first["view"]["photographed"] == f2["view"]["photographed"]


# ---- the map ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def camera_mission() -> Mission:
    cam = camera_plan(PRESETS["dji-phantom-4-pro"], 30.0, front_overlap=0.1,
                      side_overlap=0.2, preset="dji-phantom-4-pro")
    return Mission(
        name="cam", source="cam.toml", frame=EnuFrame(45.0, 7.6),
        area=Polygon([(0, 0), (120, 0), (120, 80), (0, 80)]), no_fly=(),
        base_m=(-10.0, -10.0), footprint=cam.footprint, camera=cam,
        mesh=MeshSettings(pois=6), allocation=AllocationSettings(mode="kmeans"),
        fleet=(UavSpec(1, 10.0, 900.0, 30.0),), seed=1, routing=RoutingSettings(ga="paper"))


def test_the_map_carries_the_camera_gsd_altitude_and_footprint(camera_mission: Mission) -> None:
    plan = plan_mission(camera_mission)
    cam = camera_mission.camera
    assert cam is not None

    doc = static_map(plan, "cam-1", {1: (-10.0, -10.0)})["camera"]

    assert (doc["name"], doc["preset"]) == ("DJI Phantom 4 Pro", "dji-phantom-4-pro")
    assert doc["gsd_cm"] == round(cam.gsd_cm, 2)
    assert doc["altitude_m"] == 30.0
    assert doc["footprint_m"] == [round(v, 1) for v in cam.footprint_m]
    assert doc["image_footprint_m"] == [45.0, 30.0]  # 13.2 x 8.8 mm at 30 m / 8.8 mm
    assert (doc["front_overlap_pct"], doc["side_overlap_pct"]) == (10.0, 20.0)
    assert math.isclose(doc["footprint_m"][0], 0.8 * 45.0, abs_tol=0.05)
    plain = replace(plan, mission=replace(camera_mission, camera=None))
    assert static_map(plain, "cam-1", {1: (-10.0, -10.0)})["camera"] is None

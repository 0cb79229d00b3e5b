"""``ground-station report`` on a camera mission: a real ground station (in-memory bus)
records two scripted agents that photograph their PoIs. UAV 2's first shot is lost (its
PoI is visited, never photographed), UAV 1 sends one photo again (a resend: the same
photo) and one more 30 m off the PoI it names (it confirms nothing). The report names
the camera, counts each UAV's photos, lists the PoI without a photo and marks it on the
coverage map."""

from __future__ import annotations

import io
import json
import shutil
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from matplotlib.image import imread
from shapely.geometry import Polygon

from uavcov.common.bus import MemoryNetwork
from uavcov.common.camera import PRESETS, CameraPlan, camera_plan
from uavcov.common.footprint import format_coverage
from uavcov.common.geometry import EnuFrame
from uavcov.common.keys import KeySpace
from uavcov.common.mission import (
    AllocationSettings,
    MeshSettings,
    Mission,
    RoutingSettings,
    UavSpec,
)
from uavcov.common.schema import Assignment, Capture, Progress, Telemetry, Tour, decode_as, encode
from uavcov.ground.mission_record import load_record
from uavcov.ground.mission_report import (
    camera_text,
    coverage,
    mission_figure,
    report_markdown,
    uav_rows,
    unphotographed,
)
from uavcov.ground.plan_files import write_plan_outputs
from uavcov.ground.planner import plan_mission
from uavcov.ground.station import StationOptions, run_station

KEYS = KeySpace("repcam")
FRAME = EnuFrame(44.84, -0.58)
CAM: CameraPlan = camera_plan(PRESETS["dji-phantom-4-pro"], 30.0, front_overlap=0.1,
                              side_overlap=0.1, hold_s=1.0, preset="dji-phantom-4-pro")
#: the colour of a PoI visited without a photo in mission-report.png
AMBER = np.array([0xE6, 0x9F, 0x00]) / 255.0


class _CameraAgent:
    """Visits its PoIs by telemetry and photographs each (1 m east of it) after the visit,
    but for the quirks of the module docstring; then ``done``."""

    def __init__(self, net: MemoryNetwork, uav: int, *, drop_first: bool = False,
                 resend_and_stray: bool = False) -> None:
        self.bus = net.session()
        self.uav = uav
        self.drop_first = drop_first
        self.resend_and_stray = resend_and_stray
        self.seen: set[int] = set()
        self.seq = 0
        self.t_s = 0.0
        self.visited: list[int] = []
        self.bus.subscribe(KEYS.assignment(uav), self._on_assignment)
        self.token = self.bus.declare_alive(KEYS.alive_uav(uav))

    def _on_assignment(self, key: str, payload: bytes) -> None:
        a = decode_as(payload, Assignment, key)
        if a.revision in self.seen:
            return
        self.seen.add(a.revision)
        threading.Thread(target=self._fly, args=(a,), daemon=True).start()

    def _progress(self, a: Assignment, state: str) -> None:
        self.seq += 1
        self.bus.put(KEYS.progress(self.uav), encode(Progress(
            uav=self.uav, mission_id=a.mission_id, revision=a.revision, seq=self.seq,
            event="state", state=state, poi_id=None,
            visited=tuple(self.visited), message="", t_s=self.t_s, sent_unix_s=1.0)))

    def _photo(self, a: Assignment, poi: int, index: int, east_m: float) -> Capture:
        where = dict(zip(a.poi_ids, a.pois_enu_m, strict=True))[poi]
        lat, lon, _ = FRAME.to_geodetic([[where[0] + east_m, where[1]]])[0]
        return Capture(uav=self.uav, mission_id=a.mission_id, poi_id=poi,
                       image_index=index, t_s=self.t_s, lat_deg=float(lat),
                       lon_deg=float(lon), alt_m=30.0, roll_deg=0.0, pitch_deg=0.0,
                       yaw_deg=0.0, distance_m=abs(east_m))

    def _fly(self, a: Assignment) -> None:
        self.bus.put(KEYS.tour(self.uav), encode(Tour(
            uav=a.uav, mission_id=a.mission_id, revision=a.revision, poi_order=a.poi_ids,
            path_enu_m=(a.pad_enu_m, *a.pois_enu_m, a.pad_enu_m), length_m=500.0,
            flight_time_s=50.0, solve_s=0.01, generations=10, history_m=(600.0, 500.0))))
        self._progress(a, "flying")
        where = dict(zip(a.poi_ids, a.pois_enu_m, strict=True))
        index = 0
        for k, poi in enumerate(a.poi_ids):
            self.t_s += 1.0
            self.visited.append(poi)
            lat, lon, _ = FRAME.to_geodetic([where[poi]])[0]
            self.bus.put(KEYS.telemetry(self.uav), encode(Telemetry(
                uav=a.uav, mission=a.mission, mission_id=a.mission_id, t_s=self.t_s,
                lat_deg=float(lat), lon_deg=float(lon), alt_m=30.0,
                vel_enu_mps=(0.0, 0.0, 0.0), pos_std_m=0.2, vel_std_mps=0.1, mode="AUTO",
                armed=True, battery_pct=80.0, current_seq=k + 1, visited=tuple(self.visited),
                sent_unix_s=1.0)))
            if self.drop_first and k == 0:
                continue  # the camera never confirmed this shot
            index += 1
            photo = self._photo(a, poi, index, 1.0)
            self.bus.put(KEYS.capture(self.uav), encode(photo))
            if self.resend_and_stray and k == 0:
                self.bus.put(KEYS.capture(self.uav), encode(photo))  # the same photo again
        if self.resend_and_stray:
            index += 1
            self.t_s += 1.0
            stray = self._photo(a, a.poi_ids[-1], index, 30.0)
            self.bus.put(KEYS.capture(self.uav), encode(stray))
        self._progress(a, "done")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The state folder of the mission in the module docstring."""
    mission = Mission(
        name="repcam", source="repcam.toml", frame=FRAME,
        area=Polygon([(0, 0), (160, 0), (160, 110), (0, 110)]), no_fly=(),
        base_m=(-20.0, -20.0), footprint=CAM.footprint, camera=CAM,
        mesh=MeshSettings(pois=8), allocation=AllocationSettings(mode="kmeans"),
        fleet=tuple(UavSpec(i, 10.0, 900.0, 30.0) for i in (1, 2)), seed=2,
        routing=RoutingSettings(ga="paper"))
    plan = plan_mission(mission)
    state = tmp_path_factory.mktemp("mission") / "state"
    write_plan_outputs(plan, state, figure=None)
    net = MemoryNetwork()
    agents: list[_CameraAgent] = []

    def on_ready() -> None:
        agents.extend([_CameraAgent(net, 1, resend_and_stray=True),
                       _CameraAgent(net, 2, drop_first=True)])

    status = run_station(plan, net.session(), StationOptions(
        state_dir=state, namespace="repcam", timeout_s=20.0, status_interval_s=5.0,
        figure=False), on_ready=on_ready, out=io.StringIO())
    assert status == 1  # incomplete: one PoI without a photo
    return state


@pytest.fixture
def report(recorded: Path) -> dict[str, Any]:
    doc: dict[str, Any] = json.loads((recorded / "report.json").read_text())
    assert doc["camera"] is True
    assert len(doc["uncaptured"]) == 1
    return doc


def _copy(recorded: Path, tmp_path: Path) -> Path:
    out = tmp_path / "copy"
    shutil.copytree(recorded, out)
    return out


def _running(state: Path) -> None:
    """Make ``state`` a mission still flying: no report.json, no end event."""
    (state / "report.json").unlink()
    events = (state / "events.jsonl").read_text().splitlines()
    assert json.loads(events[-1])["kind"] == "mission_ended"
    (state / "events.jsonl").write_text("\n".join(events[:-1]) + "\n")


def _section(md: str, heading: str) -> str:
    return md.split(f"## {heading}\n", 1)[1].split("\n## ", 1)[0]


def _table(md: str, heading: str) -> list[list[str]]:
    rows = [line for line in _section(md, heading).splitlines() if line.startswith("|")]
    return [[c.strip() for c in r.strip("|").split("|")] for r in rows[2:]]


def _amber_pixels(png: Path) -> int:
    img = imread(png)[..., :3]
    return int((np.abs(img - AMBER).max(axis=-1) < 0.04).sum())


# ---- the record ---------------------------------------------------------------------


def test_the_record_has_the_camera_and_each_photo_once_judged_as_the_ground_did(
        recorded: Path, report: dict[str, Any]) -> None:
    rec = load_record(recorded)

    cam = rec.camera
    assert cam is not None
    assert (cam.name, cam.preset) == ("DJI Phantom 4 Pro", "dji-phantom-4-pro")
    assert cam.gsd_cm == pytest.approx(CAM.gsd_cm)
    assert cam.altitude_m == 30.0
    assert cam.footprint_m == pytest.approx(CAM.footprint_m, abs=1e-3)
    assert cam.image_footprint_m == pytest.approx(CAM.image_footprint_m, abs=1e-3)
    assert (cam.front_overlap, cam.side_overlap, cam.hold_s) == (0.1, 0.1, 1.0)
    assert "captures.jsonl" in rec.sources
    lines = (recorded / "captures.jsonl").read_text().splitlines()
    assert len(rec.photos) == len(lines) - 1 == report["captures"]  # the resend once
    assert rec.unphotographed() == tuple(report["uncaptured"])
    assert len(rec.photographed_by()) == report["pois_captured"] == report["pois"] - 1
    (stray,) = [p for p in rec.photos if p.confirms is None]
    assert stray.uav == 1
    assert stray.distance_to_poi_m == pytest.approx(30.0, abs=0.05)
    for p in rec.photos:
        if p.confirms is not None:
            assert p.confirms == p.poi_id
            assert p.distance_to_poi_m == pytest.approx(1.0, abs=0.05)
    by = rec.photographed_by()
    for row in report["uavs"]:
        assert sum(1 for p in rec.photos if p.uav == row["uav"]) == row["captures"]
        assert sum(1 for u in by.values() if u == row["uav"]) == row["pois_captured"]


def test_without_captures_jsonl_mission_db_gives_the_photos(recorded: Path, tmp_path: Path,
                                                            report: dict[str, Any]) -> None:
    state = _copy(recorded, tmp_path)
    (state / "captures.jsonl").unlink()

    rec = load_record(state)

    assert "captures.jsonl" not in rec.sources
    assert len(rec.photos) == report["captures"]
    assert rec.unphotographed() == tuple(report["uncaptured"])


def test_a_bad_capture_line_is_named_by_file_line_and_field(recorded: Path,
                                                            tmp_path: Path) -> None:
    from uavcov.common.errors import InputError

    state = _copy(recorded, tmp_path)
    lines = (state / "captures.jsonl").read_text().splitlines()
    doc = json.loads(lines[1])
    doc["image_index"] = "seven"
    lines[1] = json.dumps(doc)
    (state / "captures.jsonl").write_text("\n".join(lines) + "\n")

    with pytest.raises(InputError) as err:
        load_record(state)

    assert str(err.value) == (f"{state / 'captures.jsonl'}: line 2: image_index: "
                              '"seven" is not an integer')


# ---- the Markdown -------------------------------------------------------------------


def test_the_markdown_names_the_camera_and_counts_the_photos(recorded: Path,
                                                             report: dict[str, Any]) -> None:
    md = report_markdown(load_record(recorded))

    n = report["pois"]
    assert (f"| Coverage | {n - 1} of {n} PoIs photographed "
            f"({format_coverage((n - 1) / n)}), {report['pois_visited']} visited; ") in md
    (camera_row,) = [line for line in md.splitlines() if line.startswith("| Camera |")]
    assert "DJI Phantom 4 Pro (preset `dji-phantom-4-pro`)" in camera_row
    assert f"GSD {CAM.gsd_cm:.2f} cm/px at 30.0 m above the base" in camera_row
    east, north = CAM.footprint_m
    assert f"footprint {east:.1f} x {north:.1f} m" in camera_row
    assert "overlaps 10 % front, 10 % side" in camera_row
    assert f"| Photos | {report['captures']} confirmed by the vehicles |" in md
    rows = {int(r[0]): r for r in _table(md, "UAVs")}
    for want in report["uavs"]:
        row = rows[want["uav"]]
        assert len(row) == 11
        assert (int(row[4]), int(row[5]), int(row[6])) == (
            want["pois_visited"], want["captures"], want["pois_captured"])


def test_the_markdown_lists_the_poi_without_a_photo_and_who_visited_it(
        recorded: Path, report: dict[str, Any]) -> None:
    rec = load_record(recorded)
    md = report_markdown(rec)

    (missing,) = report["uncaptured"]
    photos = _section(md, "Photos")
    assert f"PoIs without a confirmed photo (1): {missing}." in photos
    ((poi, who, nearest),) = _table(md, "Photos")
    assert (int(poi), who) == (missing, f"UAV {rec.visited_by()[missing]}")
    assert who == "UAV 2"  # the agent whose first shot was lost
    assert nearest.startswith("UAV ")
    assert f"1 of {report['captures']} photos confirmed no PoI" in photos
    assert "`photos.geojson`, `geo.txt`" in photos
    assert "Every PoI photographed." not in md


def test_a_running_camera_mission_is_reported_from_its_records(
        recorded: Path, tmp_path: Path, report: dict[str, Any]) -> None:
    state = _copy(recorded, tmp_path)
    _running(state)

    rec = load_record(state)
    rows = {r.uav: r for r in uav_rows(rec)}

    assert rec.state == "running"
    for want in report["uavs"]:
        assert (rows[want["uav"]].photos, rows[want["uav"]].pois_photographed) == (
            want["captures"], want["pois_captured"])
    assert unphotographed(rec) == report["uncaptured"]
    assert coverage(rec).photographed == report["pois_captured"]


def test_once_the_missing_photo_arrives_every_poi_is_photographed(
        recorded: Path, tmp_path: Path, report: dict[str, Any]) -> None:
    state = _copy(recorded, tmp_path)
    _running(state)
    (missing,) = report["uncaptured"]
    rec = load_record(state)
    pois = dict(zip(rec.static.poi_ids, rec.static.pois_m, strict=True)) \
        if rec.static is not None else {}
    lat, lon, _ = FRAME.to_geodetic([pois[missing]])[0]
    late = {"v": 1, "kind": "capture", "uav": 2, "mission_id": rec.mission_id,
            "poi_id": missing, "image_index": 99, "t_s": 500.0, "lat_deg": float(lat),
            "lon_deg": float(lon), "alt_m": 30.0, "roll_deg": 0.0, "pitch_deg": 0.0,
            "yaw_deg": 0.0, "distance_m": 0.0, "rx_unix_s": 1.0}
    with (state / "captures.jsonl").open("a") as f:
        f.write(json.dumps(late) + "\n")

    rec = load_record(state)
    md = report_markdown(rec)

    assert rec.unphotographed() == ()
    assert "Every PoI photographed." in _section(md, "Photos")
    n = report["pois"]
    assert f"| Coverage | {n} of {n} PoIs photographed ({format_coverage(1.0)})" in md


# ---- the figure ---------------------------------------------------------------------


def test_the_coverage_map_marks_the_poi_visited_without_a_photo(
        recorded: Path, tmp_path: Path, report: dict[str, Any]) -> None:
    state = _copy(recorded, tmp_path)
    _running(state)
    missing_png, complete_png = tmp_path / "missing.png", tmp_path / "complete.png"
    mission_figure(load_record(state), missing_png)
    # the same mission with the lost shot's photo after all
    (missing,) = report["uncaptured"]
    lines = (state / "captures.jsonl").read_text().splitlines()
    docs = [json.loads(line) for line in lines]
    donor = next(d for d in docs if d["uav"] == 2)
    rec = load_record(state)
    assert rec.static is not None
    where = dict(zip(rec.static.poi_ids, rec.static.pois_m, strict=True))[missing]
    lat, lon, _ = FRAME.to_geodetic([where])[0]
    late = {**donor, "poi_id": missing, "image_index": 99, "t_s": 500.0,
            "lat_deg": float(lat), "lon_deg": float(lon)}
    (state / "captures.jsonl").write_text("\n".join([*lines, json.dumps(late)]) + "\n")
    mission_figure(load_record(state), complete_png)

    assert _amber_pixels(missing_png) > 30
    assert _amber_pixels(complete_png) == 0


def test_the_camera_line_leaves_out_what_the_assignments_do_not_know() -> None:
    from uavcov.ground.mission_record import CameraRecord

    assert camera_text(CameraRecord(gsd_cm=1.1, altitude_m=40.0, hold_s=2.0)) == (
        "camera: GSD 1.10 cm/px at 40.0 m above the base, hold 2 s before each shot")
    assert camera_text(CameraRecord()).startswith("unknown")
